"""Error models' arrays on disk, keyed by content: a model computed from arrays (the lat-long
map, the cube size, the lookup directions of a frame) is computed once, then read back by every
later run that gives it the same inputs.

Key: SHA-256 over a canonical JSON of the model's name, its inputs (an array by dtype, shape and
the SHA-256 of its C-order bytes; a number or a string by its ``repr``), numpy's version and the
source of the modules that compute it (``code``: each by importable name, its file's bytes).
Changing any input's content, or any of that code, selects another entry; file names, paths and
``os.stat`` times play no part.

Entry: ``<root>/models/<key[:2]>/<key>.npz`` holding ``value`` (the array), ``key`` and the
SHA-256 of the value's bytes, read and written by ``rt_shading.cubecache``'s entry I/O: written to a temporary file and renamed (``imageio``'s atomic
write), so concurrent runs see a whole entry or none. An entry that fails its checks (unreadable,
another key, a checksum mismatch) is ignored and rewritten.

Root: the raster's cube-face cache's (``rt_shading.cubecache.root``: the CLI's ``--cache-dir``,
else ``$VALIDATE_CACHE_DIR``, else the user's cache directory), beside its ``cubemaps`` folder;
off where that cache is off (``--no-cache``, ``$RT_SHADING_NO_DISK_CACHE=1``): the model is
then computed every time.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from rt_shading import cubecache

__all__ = ["entry_path", "load_or_build", "model_key", "root"]

FORMAT = 1  # bump when the entry layout or the key material changes meaning
Input = np.ndarray | int | float | str


def root() -> Path | None:
    """The folder entries live under, or None when the disk cache is off."""
    faces = cubecache.root()
    return None if faces is None else faces.parent / "models"


def _describe(value: Input) -> object:
    if isinstance(value, np.ndarray):
        data = np.ascontiguousarray(value)
        return {"dtype": data.dtype.str, "shape": list(data.shape),
                "sha256": hashlib.sha256(data.tobytes()).hexdigest()}
    if isinstance(value, bool | int | float | str):
        return repr(value)
    raise TypeError(f"model cache input of type {type(value).__name__}")


def model_key(name: str, inputs: Mapping[str, Input], code: tuple[str, ...]) -> str:
    """The entry's key (hex SHA-256) of model ``name`` on ``inputs``, computed by ``code``."""
    material = {"format": FORMAT, "model": name, "numpy": np.__version__,
                "inputs": {k: _describe(v) for k, v in sorted(inputs.items())},
                "code": cubecache.code_digest(code)}
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def entry_path(folder: Path, key: str) -> Path:
    return folder / key[:2] / f"{key}.npz"


def load_or_build(name: str, inputs: Mapping[str, Input], code: tuple[str, ...],
                  build: Callable[[], np.ndarray]) -> tuple[np.ndarray, bool]:
    """(the model's array, read from disk): the entry for these inputs and this code if one is
    valid, else ``build()`` written as a new entry (when the disk cache is on)."""
    folder = root()
    if folder is None:
        return np.ascontiguousarray(build()), False
    key = model_key(name, inputs, code)
    path = entry_path(folder, key)
    value = cubecache.read_entry(path, key, "value")
    if value is not None:
        return value, True
    value = np.ascontiguousarray(build())
    cubecache.write_entry(path, key, "value", value, "error-model cache",
                          f"the model {name} will be computed again next time")
    return value, False
