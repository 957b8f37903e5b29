"""Decoding the assets a scene names (textures, environments, meshes), shared by both renderers.

Decoded data is cached per file (keyed by path, size and modification time), so the loader's
validity check and the two renderers decode each file once. Returned arrays are read-only.

- colour textures: ``(H, W, 3)`` float32 LINEAR; 8-bit/16-bit PNG is sRGB-decoded per texel
  (before any filtering), EXR is taken as linear. Grey images are broadcast, alpha is dropped.
- data textures (normal and bump maps): ``(H, W, C)`` float32 in [0, 1], raw (no sRGB decode).
- environments: ``(H, W, 3)`` float32 linear HDR from EXR (PNG is sRGB-decoded).
Row 0 is the top of the file, i.e. v = 0 (DESIGN.md, texture coordinates).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from validate.scene import imageio
from validate.scene.errors import ImageError


class AssetDecodeError(Exception):
    """An asset exists but cannot be used; the scene loader adds the file and key."""


def _stat_key(path: Path) -> tuple[str, int, int]:
    st = os.stat(path)
    return (str(path), st.st_size, st.st_mtime_ns)


def _freeze(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


def _check_finite(a: np.ndarray) -> None:
    bad = int(np.count_nonzero(~np.isfinite(a)))
    if bad:
        raise AssetDecodeError(f"contains {bad} non-finite values (NaN or Inf)")


def _exr_channels(path: Path) -> dict[str, np.ndarray]:
    """An EXR asset's channels; its data window must be its display window. A lat-long map
    or texture is the display window's picture: a cropped data window (an EXR stored as the
    region where pixels are non-zero) or an overscan one would otherwise be read as the
    whole image, and both renderers would use a map that means another one."""
    windows: dict[str, tuple[int, int, int, int]] = {}
    try:
        channels, _ = imageio.read_exr_window(path, windows=windows)
    except ImageError as err:
        raise AssetDecodeError(err.message) from None
    data, display = windows["dataWindow"], windows["displayWindow"]
    if data != display:
        raise AssetDecodeError(
            f"EXR data window ({data[0]}, {data[1]})-({data[2]}, {data[3]}) is not its "
            f"display window ({display[0]}, {display[1]})-({display[2]}, {display[3]}): "
            "only the display window's picture is an image (pad or crop the file to it, "
            "e.g. oiiotool FILE --fullpixels -o out.exr)")
    return channels


def _srgb_declared(path: Path) -> None:
    """An 8/16-bit PNG to be sRGB-decoded must not declare another transfer (a gAMA 1.0
    file holds linear codes: decoding it as sRGB gives other radiances than the file states,
    and both renderers would agree on them)."""
    problem = imageio.png_transfer_problem(path)
    if problem is not None:
        raise AssetDecodeError(
            f"a colour PNG is decoded as sRGB, but {problem}: save it with sRGB encoding "
            "(or as a linear EXR)")


def _read_raw(path: Path) -> tuple[np.ndarray, str]:
    """(data, kind): kind 'srgb8' / 'srgb16' for PNG (values in [0,1]), 'linear' for EXR."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".exr":
            data = imageio.rgb_of_channels(_exr_channels(path), path)
            return data, "linear"
        if suffix in (".png", ".jpg", ".jpeg"):
            raw = imageio.read_png(path)
            scale = 255.0 if raw.dtype == np.uint8 else 65535.0
            return raw.astype(np.float64) / scale, "srgb8" if raw.dtype == np.uint8 else "srgb16"
    except ImageError as err:
        raise AssetDecodeError(err.message) from None
    raise AssetDecodeError(f"unsupported image type {suffix!r} (use .png or .exr)")


@functools.lru_cache(maxsize=64)
def _color_texture(key: tuple[str, int, int]) -> np.ndarray:
    data, kind = _read_raw(Path(key[0]))
    if kind != "linear":
        _srgb_declared(Path(key[0]))
    channels = data.shape[2]
    if channels == 2 or channels > 4:
        raise AssetDecodeError(f"colour texture needs 1, 3 or 4 channels, got {channels}")
    rgb = np.repeat(data[..., :1], 3, axis=-1) if channels == 1 else data[..., :3]
    linear = rgb.astype(np.float32) if kind == "linear" else imageio.srgb_to_linear(rgb)
    _check_finite(linear)
    return _freeze(linear)


def _read_exr_data(path: Path) -> np.ndarray:
    """An EXR's channels as raw data: a lone channel (Y, or any single name) stays one channel,
    else R, G, B (and A)."""
    channels = _exr_channels(path)
    if len(channels) == 1:
        return next(iter(channels.values()))[..., None]
    if not all(c in channels for c in "RGB"):
        raise AssetDecodeError(f"EXR data texture needs R, G, B or a single channel, has "
                               f"{sorted(channels)}")
    names = "RGBA" if "A" in channels else "RGB"
    return np.stack([channels[c] for c in names], axis=-1)


@functools.lru_cache(maxsize=64)
def _data_texture(key: tuple[str, int, int]) -> np.ndarray:
    path = Path(key[0])
    data = _read_exr_data(path) if path.suffix.lower() == ".exr" else _read_raw(path)[0]
    if data.shape[2] == 2 or data.shape[2] > 4:
        raise AssetDecodeError(f"data texture needs 1, 3 or 4 channels, got {data.shape[2]}")
    out = data.astype(np.float32)
    _check_finite(out)
    return _freeze(out)


@functools.lru_cache(maxsize=16)
def _environment(key: tuple[str, int, int]) -> np.ndarray:
    data, kind = _read_raw(Path(key[0]))
    if kind != "linear":
        _srgb_declared(Path(key[0]))
    # grey (1 channel) and grey + alpha (2: a PNG's LA) are broadcast, alpha is dropped
    rgb = np.repeat(data[..., :1], 3, axis=-1) if data.shape[2] <= 2 else data[..., :3]
    linear = rgb.astype(np.float32) if kind == "linear" else imageio.srgb_to_linear(rgb)
    _check_finite(linear)
    negative = linear < 0
    if np.any(negative):
        row, col, ch = np.unravel_index(int(np.argmin(linear)), linear.shape)
        raise AssetDecodeError(
            f"environment has negative radiance values: {int(negative.sum())} of "
            f"{linear.size} texel channels, the lowest {float(linear.min()):.6g} "
            f"(row {row}, column {col}, {'RGB'[ch]}); lossy EXR compression (DWAA, DWAB, "
            f"B44) rounds dark texels below 0: clamp them to 0 and save the map losslessly")
    return _freeze(linear)


def load_color_texture(path: str | os.PathLike[str]) -> np.ndarray:
    """Linear ``(H, W, 3)`` float32 colour texture (sRGB decoded per texel for 8-bit files)."""
    return _color_texture(_stat_key(Path(path)))


def load_data_texture(path: str | os.PathLike[str]) -> np.ndarray:
    """Raw ``(H, W, C)`` float32 data texture in [0, 1] (normal map, height map)."""
    return _data_texture(_stat_key(Path(path)))


def load_environment(path: str | os.PathLike[str]) -> np.ndarray:
    """Linear ``(H, W, 3)`` float32 lat-long (or cube-face) environment image."""
    return _environment(_stat_key(Path(path)))


def texture_is_8bit(path: str | os.PathLike[str]) -> bool:
    return Path(path).suffix.lower() in (".png", ".jpg", ".jpeg")


# -- checks used by the scene loader ------------------------------------------------------
def check_color_texture(path: Path) -> None:
    load_color_texture(path)


def check_data_texture(path: Path) -> None:
    load_data_texture(path)


NORMAL_MAP_SLACK = 1.0 / 256.0


def check_normal_map(path: Path) -> None:
    """A tangent-space normal map: 3 channels (RGB = xyz), or 4 with the alpha ignored, each
    texel in [0, 1] (n = 2 c - 1: a unit n never encodes outside it, and both bounds are exact
    in half and single floats), to within NORMAL_MAP_SLACK. An EXR storing n itself, in [-1, 1], would otherwise be read
    as 2 n - 1 by both renderers alike: the scene passes with a map that means another one."""
    data = load_data_texture(path)
    channels = data.shape[2]
    if channels not in (3, 4):
        raise AssetDecodeError(
            f"a normal map needs 3 channels (RGB = tangent-space xyz), got {channels}")
    lo, hi = float(data[..., :3].min()), float(data[..., :3].max())
    # A little outside is rounding, not another convention: a baking tool's (n + 1) / 2 of an
    # n a few ulps longer than 1, or a filtered EXR; both renderers normalise 2 c - 1 anyway.
    # NORMAL_MAP_SLACK (1/256, under one 8-bit code step) is far above such rounding (~1e-7)
    # and far below what a map storing n in [-1, 1] shows (components down to about -1).
    if lo < -NORMAL_MAP_SLACK or hi > 1.0 + NORMAL_MAP_SLACK:
        raise AssetDecodeError(
            f"a normal map's texels must lie in [0, 1] (n = 2 c - 1), got values in "
            f"[{lo:g}, {hi:g}]" + (": a map that stores n in [-1, 1] must be saved as "
                                   "(n + 1) / 2" if lo < 0.0 else ""))


def check_height_map(path: Path) -> None:
    """A bump (height) map: one channel (grey)."""
    channels = load_data_texture(path).shape[2]
    if channels != 1:
        raise AssetDecodeError(
            f"a bump map needs 1 channel (a grey height map), got {channels}")


def check_environment(path: Path) -> None:
    load_environment(path)


# Mitsuba's envmap (3.9.1) pads a map of fewer than 3 rows to 3 by repeating its last row, so
# the rows of a 2-row map sit at v = 0 and v = 1/2 there instead of at +Y and -Y (y = v (H - 1));
# a 1-row map has no row convention at all (its top row would be both poles). Later Mitsuba
# versions refuse maps below 2 x 3 ("the environment map resolution must be at least 2x3").
MIN_LATLONG_ROWS = 3
# The raster's lat-long baseline holds the map in one 2D texture: OpenGL 4.1+ guarantees
# GL_MAX_TEXTURE_SIZE >= 16384 (llvmpipe's value); a wider map made the texture invalid and the
# baseline black, which failed the scene as a 'convention mismatch'.
MAX_LATLONG_SIZE = 16384


def check_latlong_environment(path: Path) -> None:
    """A lat-long ``environment.map``: decodable, non-negative, at least MIN_LATLONG_ROWS rows,
    at most MAX_LATLONG_SIZE texels per side."""
    height, width = load_environment(path).shape[:2]
    if max(height, width) > MAX_LATLONG_SIZE:
        raise AssetDecodeError(
            f"a lat-long map may have at most {MAX_LATLONG_SIZE} texels per side (the "
            f"largest 2D texture OpenGL guarantees), got {width}x{height}: downsample it")
    if height < MIN_LATLONG_ROWS:
        raise AssetDecodeError(
            f"a lat-long map needs at least {MIN_LATLONG_ROWS} rows (row 0 is +Y, the last row "
            f"-Y), got {width}x{height}: Mitsuba's envmap pads fewer rows to 3, which moves "
            "them off that convention")


def check_mesh(path: Path) -> None:
    """A mesh file (OBJ, PLY, glTF) that both renderers can draw (validate.scene.meshes)."""
    from validate.scene import shapes

    try:
        shapes.load_mesh(path)
    except shapes.MeshError as err:
        raise AssetDecodeError(str(err)) from None


check_obj = check_mesh  # the name before PLY and glTF


def file_digest(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes (for cache keys and provenance)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
