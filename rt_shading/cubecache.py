"""The raster's cube faces on disk, keyed by content: a lat-long -> cube conversion (or a face
resampling) is computed once per environment and face size, then read back by every later run.

Key: SHA-256 over a canonical JSON of the environment files' bytes (by SHA-256), ``cube_size``,
what is built (``latlong`` conversion or ``faces`` resampling), numpy's version and the source
of the modules that decide the faces (``FACE_CODE``: the conversion, the environment
conventions, asset decoding and image I/O). Changing any of them selects another entry;
``os.stat`` times play no part, so a fresh clone hits the entries a CI cache restored.

Entry: ``<root>/cubemaps/<key[:2]>/<key>.npz`` holding ``faces`` (6, N, N, 3) float32 (the
``CubeFaces.faces`` layout, linear radiance without the environment's scale), ``key`` and the
SHA-256 of the faces' bytes; written to a temporary file and renamed (``imageio``'s atomic
write), so concurrent runs see a whole entry or none. An entry that fails its checks (unreadable,
another key, another shape, a checksum mismatch) is ignored and rewritten.

Root: ``configure(folder)`` (the CLI passes ``--cache-dir``), else ``$VALIDATE_CACHE_DIR``, else
the user's cache directory (the reference cache's default root); ``configure(None)`` or
``$RT_SHADING_NO_DISK_CACHE=1`` turns the disk cache off (the faces are then computed per process).
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import os
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from validate.scene import imageio

__all__ = ["FACE_CODE", "code_digest", "configure", "entry_path", "face_key", "load_or_build",
           "read_entry", "root", "write_entry"]

FORMAT = 1  # bump when the entry layout or the key material changes meaning
ENV_VAR = "VALIDATE_CACHE_DIR"
OFF_VAR = "RT_SHADING_NO_DISK_CACHE"
APP_NAME = "rt-shading-validate"
FACE_CODE = ("rt_shading.cubemaps", "validate.scene.environments", "validate.scene.assets",
             "validate.scene.imageio")

_configured: list[Path | None] = []  # empty: not configured (environment / default root)


def configure(folder: str | os.PathLike[str] | None) -> None:
    """Put the cache under ``folder`` (``folder/cubemaps``); None: no disk cache."""
    _configured[:] = [Path(folder) if folder is not None else None]


def root() -> Path | None:
    """The folder entries live under, or None when the disk cache is off."""
    if os.environ.get(OFF_VAR):
        return None
    if _configured:
        base = _configured[0]
    elif os.environ.get(ENV_VAR):
        base = Path(os.environ[ENV_VAR])
    else:
        from platformdirs import user_cache_dir

        base = Path(user_cache_dir(APP_NAME))
    return None if base is None else base / "cubemaps"


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def code_digest(names: tuple[str, ...]) -> str:
    """SHA-256 over the source of the modules ``names`` (each by importable name, its file's
    bytes): the ``code`` of an entry's key."""
    h = hashlib.sha256()
    for name in names:
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None, name
        h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes())
    return h.hexdigest()


def face_key(files: tuple[Path, ...], cube_size: int, built: str) -> str:
    """The entry's key (hex SHA-256) for faces ``built`` ("latlong" or "faces") at
    ``cube_size`` from the environment ``files`` (their bytes, not their names)."""
    material = {"format": FORMAT, "files": [_file_sha256(Path(p)) for p in files],
                "cube_size": cube_size, "built": built, "numpy": np.__version__,
                "code": code_digest(FACE_CODE)}
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def entry_path(folder: Path, key: str) -> Path:
    return folder / key[:2] / f"{key}.npz"


def read_entry(path: Path, key: str, field: str) -> np.ndarray | None:
    """The array ``field`` of the .npz entry at ``path`` if it is readable, holds ``key`` and
    its bytes match the stored SHA-256; None otherwise (the caller rebuilds it)."""
    try:
        raw = path.read_bytes()
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            value = np.array(data[field])
            stored_key = str(data["key"])
            digest = str(data["sha256"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # missing or unreadable: rebuilt
    if stored_key != key or hashlib.sha256(value.tobytes()).hexdigest() != digest:
        return None
    return value


def write_entry(path: Path, key: str, field: str, value: np.ndarray, cache: str,
                consequence: str) -> None:
    """Write ``value`` (C-contiguous) as the .npz entry ``field`` with ``key`` and its SHA-256,
    atomically; a folder that cannot be written costs the next run a rebuild, no more: a
    RuntimeWarning names the ``cache``, the path and the ``consequence``."""
    buf = io.BytesIO()
    np.savez(buf, **{field: value}, key=np.array(key),
             sha256=np.array(hashlib.sha256(value.tobytes()).hexdigest()))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        imageio.write_bytes_atomic(path, buf.getvalue())
    except OSError as err:
        warnings.warn(f"{cache} {path}: cannot write ({err.strerror or err}); {consequence}",
                      RuntimeWarning, stacklevel=3)


def _read(path: Path, key: str, size: int) -> np.ndarray | None:
    faces = read_entry(path, key, "faces")
    if faces is None or faces.shape != (6, size, size, 3) or faces.dtype != np.float32:
        return None
    return faces


def load_or_build(files: tuple[Path, ...], cube_size: int, built: str,
                  build: Callable[[], np.ndarray]) -> tuple[np.ndarray, bool]:
    """(faces (6, N, N, 3) float32, read from disk): the entry for this content if one is
    valid, else ``build()`` written as a new entry (when the disk cache is on)."""
    folder = root()
    if folder is None:
        return np.ascontiguousarray(build(), np.float32), False
    key = face_key(files, cube_size, built)
    path = entry_path(folder, key)
    faces = _read(path, key, cube_size)
    if faces is not None:
        return faces, True
    faces = np.ascontiguousarray(build(), np.float32)
    write_entry(path, key, "faces", faces, "cube-face cache",
                "the faces will be converted again next time")
    return faces, False
