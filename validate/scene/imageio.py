"""Image files: EXR (linear float32, OpenEXR), PNG (8-bit sRGB, Pillow), PFM (read only: the
float map a renderer without an EXR library writes) and sRGB transfer.

Arrays are ``(H, W, C)`` with row 0 the top of the image. Writes are atomic: the data goes to a
temporary file in the destination folder, which is then renamed over the target, so a killed
process never leaves a half-written image.
"""

from __future__ import annotations

import io
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from validate.scene.errors import ImageError


# -- sRGB transfer (IEC 61966-2-1), float64 internally ------------------------------------
def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """Decode sRGB-encoded values in [0, 1] to linear, per DESIGN.md (float32 result)."""
    c = np.asarray(c, dtype=np.float64)
    out = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return out.astype(np.float32)


SRGB_LINEAR_MAX = 0.0031308  # IEC 61966-2-1: the encoding is linear up to here, a power above
# Values encoded at a time: whole-image float64 temporaries are fresh memory each time (glibc
# maps large blocks anew and returns them on free), and their page faults cost more than the
# arithmetic; chunks reuse what the last one freed and stay in cache
SRGB_CHUNK = 32768


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Encode linear values to sRGB in [0, 1] (float32, the shape of ``c``); input is clipped to
    [0, 1] first, NaN stays NaN. Float64 inside: ``12.92 c`` up to SRGB_LINEAR_MAX, else
    ``1.055 c^(1/2.4) - 0.055``, rounded to float32 once. The power is taken only where it is
    used (a render's black background needs none), a chunk at a time."""
    flat = np.ascontiguousarray(c).reshape(-1)
    out = np.empty(flat.shape, np.float32)
    for start in range(0, flat.size, SRGB_CHUNK):
        x = np.clip(flat[start:start + SRGB_CHUNK].astype(np.float64), 0.0, 1.0)  # NaN stays
        encoded = x * 12.92
        curve = x > SRGB_LINEAR_MAX  # False for NaN, and 12.92 NaN is NaN
        high = x[curve]
        np.power(high, 1.0 / 2.4, out=high)
        high *= 1.055
        high -= 0.055
        encoded[curve] = high
        out[start:start + SRGB_CHUNK] = encoded  # rounded to float32, as astype rounds
    return out.reshape(np.shape(c))


def to_srgb8(linear: np.ndarray, exposure_ev: float = 0.0) -> np.ndarray:
    """Display encoding: scale by 2^EV, clip, sRGB-encode, round to uint8."""
    scaled = np.nan_to_num(np.asarray(linear, dtype=np.float64) * 2.0**exposure_ev, nan=0.0)
    return np.round(linear_to_srgb(scaled) * 255.0).astype(np.uint8)


# -- atomic writes ---------------------------------------------------------------------------
def default_mode(directory: bool = False) -> int:
    """The permission bits ``open()`` / ``mkdir()`` would give under the current umask.

    ``tempfile`` creates files 0600 and folders 0700; a finished output gets the mode a plain
    write would have given it, so a run folder is as readable as any other file the user makes.
    """
    mask = os.umask(0)
    os.umask(mask)
    return (0o777 if directory else 0o666) & ~mask


@contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it over ``target`` on success."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp" + target.suffix,
                               dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, default_mode())
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes_atomic(target: str | os.PathLike[str], data: bytes) -> None:
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


# -- EXR -------------------------------------------------------------------------------------
def read_exr(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """All channels of an EXR file as float32 ``(H, W)`` arrays, keyed by channel name.

    An interleaved "RGB"/"RGBA" layer is split into R, G, B (and A). The arrays are the stored
    pixels, the data window (``read_exr_window`` also gives where it lies).
    """
    return read_exr_window(path)[0]


@contextmanager
def stdout_captured() -> Iterator[list[str]]:
    """Send what Python and native code write to stdout (file descriptor 1) into the yielded
    list instead, for a command whose stdout is a document (``validate compare --json``).

    OpenEXR's Python binding prints its warnings about a damaged file (a truncated file, a
    corrupt chunk table: "Warning: Exception raised reading pixel data ...") on stdout, where
    they would come before the document and make it invalid JSON. Not thread-safe (it swaps
    the process's descriptor 1): for a single-threaded command only, never in the run's
    writer threads."""
    said: list[str] = []
    text = io.StringIO()  # the binding prints through Python's sys.stdout (pybind11's print)
    with redirect_stdout(text):
        try:
            sys.__stdout__.flush()
            saved = os.dup(1)
        except (AttributeError, OSError, ValueError):  # no usable fd 1
            saved = None
        if saved is None:
            try:
                yield said
            finally:
                said.extend(text.getvalue().splitlines())
            return
        with tempfile.TemporaryFile() as sink:  # and native code to the descriptor
            os.dup2(sink.fileno(), 1)
            try:
                yield said
            finally:
                _flush_c_stdio()
                os.dup2(saved, 1)
                os.close(saved)
                sink.seek(0)
                said.extend(text.getvalue().splitlines())
                said.extend(sink.read().decode("utf-8", "replace").splitlines())


def _flush_c_stdio() -> None:
    """fflush(NULL): C stdio's buffered stdout goes to the descriptor it was written for."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (AttributeError, OSError, TypeError):  # not a C library we can reach
        pass


class _MultiPart(Exception):
    """Raised inside ``read_exr_window``'s reading block for a multi-part file."""


def read_exr_window(path: str | os.PathLike[str], types: dict[str, str] | None = None,
                    windows: dict[str, tuple[int, int, int, int]] | None = None
                    ) -> tuple[dict[str, np.ndarray], tuple[int, int]]:
    """``read_exr``'s channels, and the (x, y) of the data window's top-left pixel (the first
    stored pixel's coordinates in the EXR's pixel space; (0, 0) for most files). ``types``,
    when given, receives each channel's stored numpy type name ("float16", "float32",
    "uint32"), which the float32 arrays no longer show; ``windows`` receives the header's
    ``dataWindow`` and ``displayWindow``, each (x_min, y_min, x_max, y_max), inclusive."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ImageError(str(path), "is a directory, not an image file" if path.is_dir()
                         else "file not found")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            if len(f.parts) > 1:
                # f.channels() is part 0's alone: another tool's multi-part file (a beauty and
                # its AOVs, one part each; stereo views) would be read as whichever part
                # happens to come first, without saying so
                listed = "; ".join(f"{part.name() or '#' + str(part.part_index)!r} "
                                   f"({', '.join(sorted(part.channels)) or 'no channels'})"
                                   for part in f.parts)
                raise _MultiPart(f"multi-part EXR ({len(f.parts)} parts: {listed}): only "
                                 "single-part files are read; extract the part to compare "
                                 "(oiiotool FILE --subimage NAME -o part.exr)")
            stored = f.channels()
            # a subsampled channel (x / y sampling > 1: the chroma of a luminance / chroma
            # image, say) holds fewer pixels than the data window; the arrays would not line up
            subsampled = {name: (ch.xSampling, ch.ySampling) for name, ch in stored.items()
                          if (ch.xSampling, ch.ySampling) != (1, 1)}
            channels = {name: np.array(ch.pixels, dtype=np.float32)
                        for name, ch in stored.items()}
            if types is not None:
                types.update({name: np.asarray(ch.pixels).dtype.name
                              for name, ch in stored.items()})
            header = f.header()
            window_min = header["dataWindow"][0]
            origin = (int(window_min[0]), int(window_min[1]))
            if windows is not None:
                for name in ("dataWindow", "displayWindow"):
                    lo, hi = header[name]
                    windows[name] = (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
    except _MultiPart as err:
        raise ImageError(str(path), str(err)) from None
    except Exception as err:  # OpenEXR raises plain RuntimeError/Exception on bad files
        raise ImageError(str(path), f"not a readable EXR file ({err})") from None
    if subsampled:
        listed = ", ".join(f"{name} ({x} x {y})" for name, (x, y) in sorted(subsampled.items()))
        raise ImageError(str(path), f"EXR has subsampled channels, {listed} (x / y sampling): "
                         "only channels stored at every pixel can be compared; convert it "
                         "to full-resolution RGB")
    if not channels:
        raise ImageError(str(path), "EXR file has no channels")
    return channels, origin


def read_exr_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """The R, G, B channels of an EXR as ``(H, W, 3)`` float32 (Y is broadcast to grey)."""
    return rgb_of_channels(read_exr(path), path)


def rgb_of_channels(channels: dict[str, np.ndarray], path: str | os.PathLike[str]) -> np.ndarray:
    """``read_exr_rgb`` of channels already read (``read_exr_window``) from ``path``."""
    if all(c in channels for c in "RGB"):
        return np.stack([channels["R"], channels["G"], channels["B"]], axis=-1)
    if "Y" in channels:
        return np.repeat(channels["Y"][..., None], 3, axis=-1)
    raise ImageError(str(path), f"EXR has no R, G, B channels (has {sorted(channels)})")


def write_exr(
    path: str | os.PathLike[str],
    rgb: np.ndarray,
    extra: dict[str, np.ndarray] | None = None,
    *,
    half: bool = False,
) -> None:
    """Write ``(H, W, 3)`` linear RGB (plus named ``(H, W)`` channels) to an EXR, atomically."""
    import OpenEXR

    rgb = np.ascontiguousarray(rgb, dtype=np.float16 if half else np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ImageError(str(path), f"expected an (H, W, 3) image, got shape {rgb.shape}")
    channels: dict[str, np.ndarray] = {c: np.ascontiguousarray(rgb[..., i]) for i, c in
                                       enumerate("RGB")}
    for name, data in (extra or {}).items():
        if data.shape != rgb.shape[:2]:
            raise ImageError(str(path), f"channel {name!r} has shape {data.shape}, "
                                        f"image is {rgb.shape[:2]}")
        channels[name] = np.ascontiguousarray(data, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels) as f:
            f.write(str(tmp))


def write_exr_channels(path: str | os.PathLike[str], channels: dict[str, np.ndarray]) -> None:
    """Write named ``(H, W)`` float32 channels (e.g. a one-channel ``Y`` map) to an EXR, atomically."""
    import OpenEXR

    if not channels:
        raise ImageError(str(path), "no channels to write")
    shapes = {name: np.shape(data) for name, data in channels.items()}
    first = next(iter(shapes.values()))
    if len(first) != 2 or any(shape != first for shape in shapes.values()):
        raise ImageError(str(path), f"channels must be (H, W) arrays of one shape, got {shapes}")
    data = {name: np.ascontiguousarray(arr, dtype=np.float32) for name, arr in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, data) as f:
            f.write(str(tmp))


# -- PNG -------------------------------------------------------------------------------------
# -- PFM (Portable Float Map), read only --------------------------------------------------
PFM_MAGICS = {b"PF": ("R", "G", "B"), b"Pf": ("Y",)}
_PFM_WHITESPACE = b" \t\n\v\f\r"
_PFM_TOKEN_MAX = 64  # a header token longer than this is not a number: not a PFM header
_PFM_INTEGER = re.compile(rb"[0-9]+")
_PFM_FLOAT = re.compile(rb"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


def _shown(raw: bytes) -> str:
    """Header bytes quoted for a message, control and non-ASCII bytes as escapes."""
    return repr(raw.decode("latin-1"))


def is_pfm(path: str | os.PathLike[str]) -> bool:
    """Whether the file starts with a PFM magic, ``PF`` (RGB) or ``Pf`` (grey), whatever its
    name. (An EXR starts with 0x76 0x2f 0x31 0x01, a PNG with 0x89 P N G.)"""
    try:
        with open(path, "rb") as f:
            return f.read(2) in PFM_MAGICS
    except OSError:
        return False


@dataclass(frozen=True)
class PfmImage:
    """A PFM file decoded: ``pixels`` (H, W, C) float32 with row 0 the TOP of the image (the
    file stores the bottom row first), native byte order, multiplied by ``abs(scale)``;
    ``channels`` ("R", "G", "B") for ``PF`` or ("Y",) for ``Pf``; ``scale`` as written (its sign
    is the byte order: negative little-endian, positive big-endian)."""

    pixels: np.ndarray
    channels: tuple[str, ...]
    scale: float


def read_pfm(path: str | os.PathLike[str]) -> PfmImage:
    """Read a PFM: ``PF`` or ``Pf``, whitespace, width, whitespace, height, whitespace, scale,
    ONE whitespace byte (usually a newline), then width x height x C float32 values, rows from
    the bottom of the image up, each row left to right (RGB interleaved), in the byte order the
    scale's sign gives. ``abs(scale)`` multiplies the values, as pbrt's and Mitsuba's readers
    do (1 for most writers: the float64 product is rounded to float32, exact when it is 1).
    Refused with ``ImageError``: another magic, a header that is truncated or malformed (not
    decimal digits, width or height 0, a scale that is 0 or not a finite decimal number), and
    pixel data that is shorter or longer than the header's size asks for. NaN and Inf values
    are kept as they are (the caller's judgement fails them)."""
    path = Path(path)
    if not path.is_file():
        raise ImageError(str(path), "is a directory, not an image file" if path.is_dir()
                         else "file not found")
    data = path.read_bytes()
    channels = PFM_MAGICS.get(data[:2])
    if channels is None:
        raise ImageError(str(path), f"not a PFM file (it starts with {_shown(data[:8])}; a PFM "
                                    "starts with 'PF' (RGB) or 'Pf' (grey))")
    pos = 2
    if pos < len(data) and data[pos] not in _PFM_WHITESPACE:
        magic = data[:2] + data[2:16].split(None, 1)[0]  # the first word
        raise ImageError(str(path), f"malformed PFM header: magic {_shown(magic)} is not 'PF' "
                                    "or 'Pf' followed by whitespace")
    tokens: list[bytes] = []
    for what in ("width", "height", "scale"):
        while pos < len(data) and data[pos] in _PFM_WHITESPACE:
            pos += 1
        start = pos
        while (pos < len(data) and data[pos] not in _PFM_WHITESPACE
               and pos - start <= _PFM_TOKEN_MAX):
            pos += 1
        token = data[start:pos]
        if pos >= len(data):
            # the header ends before its last token's whitespace: no pixel data can follow
            read = b" ".join([data[:2], *tokens, *([token] if token else [])])
            raise ImageError(str(path), f"truncated PFM header: the file ends within it, after "
                                        f"{_shown(read)} (a PFM header is 'PF' or 'Pf', width, "
                                        "height and scale, each followed by whitespace; then "
                                        "the pixel data)")
        if pos - start > _PFM_TOKEN_MAX:
            raise ImageError(str(path), f"malformed PFM header: the {what} is not a number "
                                        f"(starts {_shown(token[:16])})")
        tokens.append(token)
    pos += 1  # the one whitespace byte that ends the header
    width_s, height_s, scale_s = tokens
    for what, token in (("width", width_s), ("height", height_s)):
        if not _PFM_INTEGER.fullmatch(token) or int(token) == 0:
            raise ImageError(str(path), f"malformed PFM header: {what} {_shown(token)} is not a "
                                        "positive integer")
    scale = float(scale_s) if _PFM_FLOAT.fullmatch(scale_s) else math.nan
    if not math.isfinite(scale) or scale == 0:
        raise ImageError(str(path), f"malformed PFM header: scale {_shown(scale_s)} is not a "
                                    "finite non-zero number (its sign gives the byte order: "
                                    "negative little-endian, positive big-endian)")
    width, height = int(width_s), int(height_s)
    need = width * height * len(channels) * 4
    have = len(data) - pos
    if have != need:
        kind = "RGB" if len(channels) == 3 else "grey"
        how = ("truncated" if have < need else "trailing data after the pixels (a wrong "
               "width or height?)")
        if have == need + 1 and data[pos - 1:pos + 1] == b"\r\n":
            how = ("the header ends in '\\r\\n', and one whitespace byte ends a PFM header "
                   "(write '\\n', or open the file in binary mode)")
        raise ImageError(str(path), f"PFM pixel data is {have} bytes, a {width} x {height} "
                                    f"{kind} PFM holds {need} ({width} x {height} x "
                                    f"{len(channels)} float32): {how}")
    stored = np.frombuffer(data, "<f4" if scale < 0 else ">f4", count=need // 4, offset=pos)
    pixels = stored.reshape(height, width, len(channels))[::-1].astype(np.float32)
    if abs(scale) != 1.0:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is an Inf: judged
            pixels = (pixels.astype(np.float64) * abs(scale)).astype(np.float32)
    return PfmImage(np.ascontiguousarray(pixels), channels, scale)


def read_png(path: str | os.PathLike[str]) -> np.ndarray:
    """An 8/16-bit PNG as an ``(H, W, C)`` array (uint8 or uint16), C in 1..4."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise ImageError(str(path), "is a directory, not an image file" if path.is_dir()
                         else "file not found")
    try:
        with Image.open(path) as im:
            rawmode = im.tile[0][3] if im.format == "PNG" and len(im.tile) == 1 else None
            im.load()
            if im.mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif im.mode == "1":  # a bilevel image is grey (0 or 255), not colour
                im = im.convert("L")
            elif im.mode in ("CMYK", "YCbCr", "LAB", "HSV"):
                im = im.convert("RGB")
            arr = np.asarray(im)
        codes16 = _png16_codes(path, rawmode, arr)
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise ImageError(str(path), f"not a readable image ({err})") from None
    if codes16 is not None:
        arr = codes16
    if arr.dtype == np.int32:  # Pillow's 16-bit grey mode "I"
        arr = arr.astype(np.uint16)
    if arr.ndim == 2:
        arr = arr[..., None]
    return arr


# Pillow has no 16-bit RGB, RGBA or grey + alpha mode: it opens such a PNG as 8-bit, keeping the
# high byte of each sample (its PNG plugin's raw modes "RGB;16B", "RGBA;16B"; "LA;16B" into
# RGBA as L, L, L, A). Decoding the same stream once more with a raw mode of the same width (the
# same 48 / 64 / 32 bits a pixel, so the same unfiltering and interlacing) that takes the other
# byte gives the low bytes: "RGB;16L" / "RGBA;16L" read each big-endian pair's second byte;
# "ARGB" reads the bytes L_hi L_lo A_hi A_lo as A, R, G, B, so R = L_lo and B = A_lo.
_PNG16_LOW_RAWMODE = {"RGB;16B": "RGB;16L", "RGBA;16B": "RGBA;16L", "LA;16B": "ARGB"}


# (bit depth, colour type) of the PNGs Pillow opens as 8-bit: 16-bit RGB, grey + alpha, RGBA
_PNG16_COLOUR = {(16, 2), (16, 4), (16, 6)}


def _png_header(path: Path) -> tuple[int, int] | None:
    """(bit depth, colour type) from a PNG's IHDR chunk (bytes 24 and 25), None if not a PNG."""
    with open(path, "rb") as f:
        head = f.read(26)
    if len(head) < 26 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return head[24], head[25]


# gAMA values read as sRGB (stored gamma x 100000): 1/2.2 = 45455 (or 45454) is what PNG
# writers store for sRGB content, 0.45 = 45000 what older ones store for the same. Taken
# literally each is a pure power law, not sRGB's curve (which is linear below code 10: at code 1
# sRGB decodes to 60 x what x^2.2 gives); a file that states one of these means "sRGB-like
# display encoding", and viewers decode it as sRGB, as this suite does. Any other gamma (1.0:
# linear codes) is refused rather than guessed
SRGB_LIKE_GAMA = (45000, 45500)


def png_transfer_problem(path: str | os.PathLike[str]) -> str | None:
    """Why the PNG at ``path`` is not sRGB-encoded by its own declaration, or None: its cICP
    chunk names a transfer other than sRGB's (13), or, without sRGB / cICP / iCCP chunks, its
    gAMA chunk a gamma far from sRGB's conventional 1/2.2 (stored 45455, or 45454 rounded
    down; older writers store 0.45, 45000: ``SRGB_LIKE_GAMA``). The PNG specification has a decoder use these; reading such a file as sRGB would
    give other linear values than the file states (a gAMA 1.0 file holds linear codes). An
    iCCP profile is not interpreted (an embedded sRGB profile is common). None for a file that
    is not a PNG or has none of these chunks."""
    try:
        with open(path, "rb") as f:
            data = f.read(1 << 16)  # the colour chunks come before the first IDAT
    except OSError:
        return None
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    pos, found = 8, {}
    while pos + 8 <= len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        tag = data[pos + 4:pos + 8]
        if tag in (b"IDAT", b"IEND"):
            break
        body = data[pos + 8:pos + 8 + length]
        if tag in (b"gAMA", b"sRGB", b"cICP", b"iCCP"):
            found[tag] = body
        pos += 12 + length
    cicp = found.get(b"cICP")
    if cicp is not None and len(cicp) >= 2:
        if cicp[1] != 13:
            return (f"its cICP chunk declares transfer characteristics {cicp[1]} (ITU-T H.273; "
                    "sRGB is 13)")
        return None
    if b"sRGB" in found or b"iCCP" in found:
        return None
    gama = found.get(b"gAMA")
    if gama is not None and len(gama) == 4:
        stored = int.from_bytes(gama, "big")
        if not SRGB_LIKE_GAMA[0] <= stored <= SRGB_LIKE_GAMA[1]:
            return (f"its gAMA chunk declares gamma {stored / 100000:g} (sRGB's is 1/2.2 = "
                    "0.45455)")
    return None


def _png16_codes(path: Path, rawmode: object, high: np.ndarray) -> np.ndarray | None:
    """The (H, W, C) uint16 codes of a 16-bit RGB / RGBA / grey + alpha PNG (C = 3, 4, 2) whose
    Pillow raw mode (its one tile's) is ``rawmode`` and whose 8-bit decoding by Pillow is
    ``high``; None for any other PNG (Pillow reads those whole: 16-bit grey as "I;16")."""
    low_mode = _PNG16_LOW_RAWMODE.get(rawmode) if isinstance(rawmode, str) else None
    if low_mode is None or high.dtype != np.uint8:
        if high.dtype == np.uint8 and _png_header(path) in _PNG16_COLOUR:
            # a 16-bit colour PNG that this Pillow opens some other way: never its high bytes
            # alone (that would compare two different images as equal)
            raise ImageError(str(path), "a 16-bit colour PNG that cannot be read with all 16 "
                             "bits here; convert it to EXR")
        return None
    from PIL import Image

    with Image.open(path) as im:
        tile = im.tile[0]
        im.tile = [tile._replace(args=low_mode) if hasattr(tile, "_replace")
                   else (*tile[:3], low_mode, *tile[4:])]
        im.load()
        low = np.asarray(im)
    if low.shape != high.shape:
        raise ImageError(str(path), f"16-bit PNG decoded as {high.shape} and {low.shape}")
    if rawmode == "LA;16B":  # high: L, L, L, A_hi; low: L_lo, A_hi, A_lo, L_hi
        high, low = high[..., [0, 3]], low[..., [0, 2]]
    return (high.astype(np.uint16) << 8) | low


def write_png(path: str | os.PathLike[str], image_u8: np.ndarray) -> None:
    """Write an ``(H, W, 3|4)`` or ``(H, W)`` uint8 array as PNG, atomically."""
    from PIL import Image

    arr = np.ascontiguousarray(image_u8)
    if arr.dtype != np.uint8:
        raise ImageError(str(path), f"PNG data must be uint8, got {arr.dtype}")
    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG")


def read_image_linear(path: str | os.PathLike[str]) -> np.ndarray:
    """Any supported image as linear ``(H, W, 3)`` float32: EXR as stored, PNG sRGB-decoded."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".exr":
        return read_exr_rgb(path)
    if suffix == ".png":
        data = read_png(path)
        scale = 255.0 if data.dtype == np.uint8 else 65535.0
        rgb = data[..., :3] if data.shape[2] >= 3 else np.repeat(data[..., :1], 3, axis=-1)
        return srgb_to_linear(rgb.astype(np.float64) / scale)
    raise ImageError(str(path), f"unsupported image type {suffix!r} (use .exr or .png)")
