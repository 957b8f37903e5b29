"""The viewer's data of one scene: ``scenes/<name>/view.js``, written beside its images.

What the page's HDR viewer shows: the linear RGB of the reference, the raster and every deviation
image, the worst-channel relative error (DESIGN.md; ``falsecolor.worst_relative_error``), the
FLIP map and the interior mask. The images are stored as IEEE half floats (binary16: 11
significant bits, a relative rounding error of at most 2^-11 = 4.9e-4, about 3.3 decimal
digits), each array scaled by a power of two first (``scale_log2``, exact) so that its largest
finite magnitude sits just under 2^15: nothing overflows to infinity, and values down to 2^-29
of the largest keep the full 11 bits (below that they are half subnormals, with fewer bits, or
0). A power-of-two scale changes no significant bit, so the stored value is the float32 value
rounded to 11 bits, nothing else. The page shows these values with 4 significant digits and says
they are half floats; the float32 images of record are raster.exr and reference.exr.

Layout of an array: planar (channel by channel, row 0 at the top), the 16-bit codes
delta-coded along that order (each code minus the previous one, modulo 2^16), their low bytes
then their high bytes. A scene's arrays (and its mask, one byte a pixel) are concatenated into
one zlib stream, base64 (``"blob"``), each entry naming its ``offset`` and ``length`` in the
inflated bytes: the page inflates once per scene and undoes each step (report.js).

The file is a script (a ``file://`` page may not fetch files): its first line is a ``//``
comment holding the JSON the report's template needs (``read_meta``), so re-rendering the
report never decodes the images; the rest registers the data under the id of the script element
that loads it (``document.currentScript.dataset.viewId``), so the file does not depend on the
scene's place in the report (``validate merge`` reorders scenes).
"""

from __future__ import annotations

import base64
import json
import math
import re
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from validate.errors import ImageError
from validate.judge import falsecolor
from validate.scene import imageio

__all__ = ["ENCODING", "VIEW_DATA_FILE", "error_log10_range", "pack", "read_meta",
           "read_view", "unpack", "write_view"]

VIEW_DATA_FILE = "view.js"
ENCODING = "half+delta+bytes, one deflate+base64 blob"
ERROR_LOG10_RANGE = falsecolor.ERROR_LOG10_RANGE
ERROR_LOG10_MAX = 2.0  # the relative-error colour scale never reaches beyond 10^2
LAYER_LABELS = {"reference": "Mitsuba (sum of passes)", "raster": "rt_shading",
                "ambient_occlusion": "ambient_occlusion: Mitsuba, the ambient term alone, "
                                     "occluded (against that pass, not the sum)",
                "parallax": "parallax: Mitsuba, the reflection alone, the environment at its "
                            "finite distance (against that pass, not the sum)"}


def layer_label(name: str) -> str:
    """The viewer's label of a layer: a deviation (Mitsuba's shadowed / occluded render of one
    model pass) says which pass it departs from, so that flipping it against the sum of passes
    is not read as a darkening of the whole image."""
    shadow = re.fullmatch(r"shadow\[(\d+)\]", name)
    if shadow:
        return (f"{name}: Mitsuba, light[{shadow.group(1)}] alone, shadowed (against that "
                "pass, not the sum)")
    return LAYER_LABELS.get(name, name)
HALF_TOP_LOG2 = 15  # the scaled largest magnitude is below 2^15 (half's largest: 65504)
SCALE_LOG2_LIMIT = 100
_REGISTER = "(window.RT_VIEW_DATA = window.RT_VIEW_DATA || {})[document.currentScript.dataset.viewId] = "


def error_log10_range(relerr: np.ndarray, interior: np.ndarray) -> tuple[float, float]:
    """The colour scale of one scene's relative-error map: ERROR_LOG10_RANGE (float32
    round-off .. a visible 10 %), its top raised to the decade above the largest finite
    interior error, at most 10^ERROR_LOG10_MAX, so an approximation's errors are not all
    one saturated colour. Errors above the top still take the top colour; the legend says so."""
    lo, hi = ERROR_LOG10_RANGE
    v = relerr[interior & np.isfinite(relerr)]
    if v.size and float(v.max()) > 10.0**hi:
        hi = min(float(math.ceil(math.log10(float(v.max())))), ERROR_LOG10_MAX)
    return float(lo), float(hi)


def _scale_log2(a: np.ndarray) -> int:
    finite = np.abs(a[np.isfinite(a)])
    top = float(finite.max()) if finite.size else 0.0
    if top <= 0.0:
        return 0
    k = HALF_TOP_LOG2 - 1 - math.floor(math.log2(top))  # top * 2^k in [2^14, 2^15)
    return max(-SCALE_LOG2_LIMIT, min(SCALE_LOG2_LIMIT, k))


def pack(array: np.ndarray) -> tuple[int, bytes]:
    """``(k, bytes)`` of ``array`` ((H, W) or (H, W, C)) as halves of ``array * 2^k``, in the
    layout of the module docstring."""
    a = np.asarray(array, np.float64)
    k = _scale_log2(a)
    planar = np.moveaxis(a, -1, 0) if a.ndim == 3 else a
    with np.errstate(over="ignore", invalid="ignore"):
        codes = np.ascontiguousarray(np.ldexp(planar, k).astype(np.float16)).view(np.uint16)
    flat = codes.ravel().astype(np.int32)
    delta = (np.diff(flat, prepend=0) & 0xFFFF).astype(np.uint16)
    raw = np.concatenate([(delta & 0xFF).astype(np.uint8), (delta >> 8).astype(np.uint8)])
    return k, raw.tobytes()


def unpack(k: int, data: bytes, shape: tuple[int, ...]) -> np.ndarray:
    """The float32 values ``pack`` stored (the halves, scale undone exactly), ``shape``."""
    raw = np.frombuffer(data, np.uint8)
    n = raw.size // 2
    delta = raw[:n].astype(np.uint32) | (raw[n:].astype(np.uint32) << 8)
    codes = (np.cumsum(delta) & 0xFFFF).astype(np.uint16)
    values = np.ldexp(codes.view(np.float16).astype(np.float64), -int(k))
    if len(shape) == 3:
        return np.moveaxis(values.reshape(shape[2], shape[0], shape[1]), 0, -1).astype(np.float32)
    return values.reshape(shape).astype(np.float32)


class _Blob:
    """The concatenated bytes of a scene's arrays; ``add`` returns the entry naming them."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0

    def add(self, data: bytes, **entry: Any) -> dict[str, Any]:
        self.parts.append(data)
        entry.update(offset=self.size, length=len(data))
        self.size += len(data)
        return entry

    def halves(self, array: np.ndarray, **entry: Any) -> dict[str, Any]:
        k, data = pack(array)
        return self.add(data, scale_log2=k, **entry)

    def text(self) -> str:
        return base64.b64encode(zlib.compress(b"".join(self.parts), 6)).decode("ascii")


def write_view(folder: Path, raster: np.ndarray, interior: np.ndarray,
               reference: np.ndarray | None = None,
               others: dict[str, np.ndarray] | None = None,
               flip: np.ndarray | None = None) -> dict[str, Any]:
    """Write ``folder/view.js``; returns its meta (what the report's template needs).

    raster, reference : (H, W, 3) linear RGB; others: layer name -> (H, W, 3) (deviation
    passes; images of another size are left out: nothing to align them with); flip: (H, W)."""
    h, w = raster.shape[:2]
    mask = np.asarray(interior, bool)
    blob = _Blob()
    layers: list[dict[str, Any]] = []
    named = ([("reference", reference)] if reference is not None else []) + [("raster", raster)]
    named += sorted((others or {}).items(), key=lambda kv: f"{kv[0]}_exr")
    for name, rgb in named:
        if rgb.shape[:2] != (h, w) or rgb.ndim != 3:
            continue
        layers.append(blob.halves(rgb, name=name, label=layer_label(name)))
    error_range = ERROR_LOG10_RANGE
    relerr = None
    if reference is not None:
        rel = falsecolor.worst_relative_error(raster, reference, mask)
        error_range = error_log10_range(rel, mask)
        relerr = blob.halves(rel)
    flip_entry = blob.halves(flip) if flip is not None and flip.shape == (h, w) else None
    mask_entry = blob.add(np.ascontiguousarray(mask, dtype=np.uint8).tobytes())
    meta = {"width": w, "height": h, "encoding": ENCODING,
            "layers": [{"name": x["name"], "label": x["label"]} for x in layers],
            "has_reference": reference is not None, "has_flip": flip_entry is not None,
            "error_range": list(error_range)}
    data = {**meta, "layers": layers, "interior": mask_entry, "relerr": relerr,
            "flip": flip_entry, "blob": blob.text()}
    text = ("// " + json.dumps(meta, separators=(",", ":")) + "\n" + _REGISTER
            + json.dumps(data, separators=(",", ":")) + ";\n")
    imageio.write_bytes_atomic(folder / VIEW_DATA_FILE, text.encode("ascii"))
    return meta


def read_meta(path: Path) -> dict[str, Any] | None:
    """The meta line of a view.js ``write_view`` wrote; None when the file is absent or older
    (then the report builds it again from the EXRs)."""
    try:
        with open(path, encoding="ascii") as f:
            line = f.readline()
    except (OSError, UnicodeDecodeError):
        return None
    if not line.startswith("// {"):
        return None
    try:
        meta = json.loads(line[3:])
    except ValueError:
        return None
    return meta if isinstance(meta, dict) and meta.get("encoding") == ENCODING else None


def read_view(path: Path) -> dict[str, Any]:
    """The whole data of a view.js, arrays decoded (float32, or bool for the mask)."""
    text = Path(path).read_text(encoding="ascii")
    body = text.split("\n", 1)[1]
    if not body.startswith(_REGISTER):
        raise ImageError(str(path), "not a view.js written by validate.report.viewdata")
    data = json.loads(body[len(_REGISTER):].rstrip().rstrip(";"))
    h, w = data["height"], data["width"]
    blob = zlib.decompress(base64.b64decode(data["blob"]))

    def part(e: dict[str, Any]) -> bytes:
        return blob[e["offset"]: e["offset"] + e["length"]]

    def halves(e: dict[str, Any] | None, shape: tuple[int, ...]) -> np.ndarray | None:
        return None if e is None else unpack(e["scale_log2"], part(e), shape)

    out: dict[str, Any] = {"meta": {k: v for k, v in data.items()
                                    if k not in ("interior", "relerr", "flip", "blob")}}
    out["layers"] = {x["name"]: halves(x, (h, w, 3)) for x in data["layers"]}
    out["interior"] = np.frombuffer(part(data["interior"]), np.uint8).reshape(h, w).astype(bool)
    out["relerr"] = halves(data["relerr"], (h, w))
    out["flip"] = halves(data["flip"], (h, w))
    return out
