"""The exception types of the scene package: the base of every error the suite raises, and
those about scene files, their assets and image files.

Library code raises these; only the CLI (``validate.cli``) turns them into messages and exit
codes. Every error about user input names where the bad value came from:
``file: key: what is wrong``. ``validate.errors`` holds the rest and re-exports these.
"""

from __future__ import annotations


class ValidateError(Exception):
    """Base class of every error this suite raises on purpose."""


class SceneError(ValidateError):
    """A scene file is malformed or invalid. ``str(err)`` is ``file: key: message``."""

    def __init__(self, file: str, key: str, message: str) -> None:
        self.file = file
        self.key = key
        self.message = message
        where = f"{file}: {key}" if key else file
        super().__init__(f"{where}: {message}")


class AssetError(SceneError):
    """An asset (texture, mesh, environment) named by a scene is missing or unreadable."""


class ImageError(ValidateError):
    """An image file cannot be read or written, or has the wrong shape."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}")


class SweepError(SceneError):
    """A sweep definition (file or command line) is malformed: ``file: key: message``."""
