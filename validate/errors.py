"""The project's exception types.

Library code raises these; only the CLI (``validate.cli``) turns them into messages and exit codes.
Every error about user input names where the bad value came from: ``file: key: what is wrong``.
The base class and the errors about scenes, assets and images live in ``validate.scene.errors``
(the scene package imports nothing else of validate) and are re-exported here.
"""

from __future__ import annotations

from validate.scene.errors import AssetError, ImageError, SceneError, SweepError, ValidateError

__all__ = ["AssetError", "ComparisonError", "ExternalRendererError", "ImageError", "ImageMismatchError", "MitsubaError",
           "ReportError", "SceneError", "SweepError", "ValidateError"]


class MitsubaError(ValidateError):
    """The Mitsuba reference could not be rendered (no usable variant, plugin failure)."""


class ComparisonError(ValidateError):
    """Two images cannot be compared, or a metric is undefined for them (FLIP of a black HDR
    reference, SSIM of an image smaller than its window)."""


class ImageMismatchError(ComparisonError):
    """Two images (or an image and its mask) differ in size or in their colour channels."""


class ExternalRendererError(ValidateError):
    """An external renderer command (``--renderer-cmd``) crashed, timed out, wrote nothing or
    wrote an unusable image; the message names the pass and the command."""


class ReportError(ValidateError):
    """A run folder cannot be turned into a report (no or a malformed results.json)."""
