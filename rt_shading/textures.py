"""Texture upload: the exact path and the GPU-filtered (native) path.

Exact (``texture_mode = "exact"`` with ``nearest`` / ``bilinear``): float32 texel data (colour
maps sRGB-decoded on the CPU by ``validate.scene.assets``, data maps raw) in an R32F / RGB32F texture
that the shader reads with texelFetch and filters itself (textures.glsl) exactly like Mitsuba's
``bitmap``. No mipmaps, no GPU filtering.

GPU-filtered (``texture_mode = "native"``, or the raster-only filters ``trilinear`` and
``anisotropic`` in either mode): the GPU's sampler filters, with these storage formats:
- native, 8-bit file: colour maps as GL_SRGB8_ALPHA8 (the GPU decodes sRGB per texel before
  filtering), data maps as GL_RGBA8 / GL_R8 unorm (raw);
- native, 16-bit PNG or EXR: the decoded float values as GL_RGBA16F / GL_R16F;
- exact mode with trilinear / anisotropic: the float32 data as GL_RGBA32F / GL_R32F.
Mipmaps (trilinear and anisotropic only) are built on the CPU from the linear float data, each
level the area average of the level above (a 2 x 2 box for even sizes), and only then quantized
to the level's storage format: GL's own glGenerateMipmap is implementation-defined and may
average sRGB-encoded values.

Sampler state: nearest -> NEAREST; bilinear -> LINEAR; trilinear -> LINEAR_MIPMAP_LINEAR;
anisotropic -> LINEAR_MIPMAP_LINEAR with the largest anisotropy the driver allows. Wrap:
repeat -> GL_REPEAT, clamp -> GL_CLAMP_TO_EDGE, mirror -> GL_MIRRORED_REPEAT (set through the
GL library directly: moderngl exposes only repeat and clamp).

Rows are uploaded top row first, so texel row 0 (t = 0) is the top of the file, i.e. v = 0.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import moderngl
import numpy as np

from rt_shading.context import get_context
from rt_shading.errors import RtShadingError
from rt_shading.gpu_cache import ResourceCache, release_object
from validate.scene import assets, imageio
from validate.scene.model import Material, TextureFilter, TextureMode, TextureWrap

# "display": a colour map's display (file) values, sRGB-encoded, not decoded (diagnostics)
MapKind = Literal["color", "data", "display"]

GL_TEXTURE_2D = 0x0DE1
GL_TEXTURE_WRAP_S = 0x2802
GL_TEXTURE_WRAP_T = 0x2803
GL_MIRRORED_REPEAT = 0x8370
GL_SRGB8_ALPHA8 = 0x8C43
MAX_ANISOTROPY = 16.0

# The raster's interpolated uv and Mitsuba's ray-traced uv (per unit uv) differ by at most
# UV_AGREEMENT * max(1, density x distance) / |n.v| on interior samples: a few ulp where the
# surface faces the viewer, more where the view grazes it and the hit point is ill-conditioned
# along the surface, and more where uv is dense (uv per metre, times the distance to the eye:
# the hit point's error grows with the distance; surface.frag). Measured on every textured
# reference scene by tests/test_texture_bounds.py and tests/test_uv_agreement.py (at most
# 10.2 eps after the density scaling); the shader marks samples within that reach of a texel
# edge where a lookup jumps, and the texture budget moves uv by it.
UV_AGREEMENT = 16.0 * 2.0**-24

_cache: ResourceCache[moderngl.Texture] = ResourceCache("textures", 64, release_object)


@dataclass(frozen=True)
class Sampling:
    """How a material's maps are stored and filtered (the same for all its maps)."""

    filter: TextureFilter
    wrap: TextureWrap
    mode: TextureMode

    @property
    def gpu_filtered(self) -> bool:
        """True when the GPU's sampler filters (texture()), False for the exact shader path."""
        return self.mode == "native" or self.filter in ("trilinear", "anisotropic")

    @property
    def mipmapped(self) -> bool:
        return self.filter in ("trilinear", "anisotropic")

    @classmethod
    def of(cls, material: Material) -> Sampling:
        return cls(material.texture_filter, material.texture_wrap, material.texture_mode)


def _file_key(path: Path) -> tuple[str, int, int]:
    st = os.stat(path)
    return (str(path), st.st_size, st.st_mtime_ns)


def _texels(path: Path, kind: MapKind) -> np.ndarray:
    """(H, W, C) float32: linear colour (C = 3), raw data (C = 1, 3 or 4) or display colour."""
    if kind == "display":  # decoded and encoded again: an 8-bit file's own values to ~1e-7
        return imageio.linear_to_srgb(assets.load_color_texture(path))
    return assets.load_color_texture(path) if kind == "color" else assets.load_data_texture(path)


def exact_texture(path: Path, kind: MapKind = "color") -> moderngl.Texture:
    """The file's float32 texels as an R32F / RGB32F / RGBA32F texture for texelFetch."""
    def make() -> moderngl.Texture:
        data = _texels(path, kind)
        h, w, c = data.shape
        tex = get_context().texture((w, h), c, np.ascontiguousarray(data, np.float32).tobytes(),
                                    dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        return tex

    return _cache.get(("exact", kind, *_file_key(path)), make)


# -- mip chains ------------------------------------------------------------------------------
def _area_weights(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) float64: output texel j averages the input interval it covers."""
    edges = np.arange(n_out + 1) * (n_in / n_out)
    lo, hi = edges[:-1, None], edges[1:, None]
    cells = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, cells + 1) - np.maximum(lo, cells), 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def mip_chain(level0: np.ndarray) -> list[np.ndarray]:
    """[(H, W, C), (max(1, H/2), max(1, W/2), C), ..., (1, 1, C)] float64 area averages."""
    levels = [np.asarray(level0, np.float64)]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        a = levels[-1]
        h, w = max(1, a.shape[0] // 2), max(1, a.shape[1] // 2)
        a = np.einsum("yi,ixc->yxc", _area_weights(a.shape[0], h), a)
        a = np.einsum("xj,yjc->yxc", _area_weights(a.shape[1], w), a)
        levels.append(a)
    return levels


# -- GPU-filtered textures -------------------------------------------------------------------
def _gl_library() -> ctypes.CDLL:
    for name in ("libGL.so.1", "libOpenGL.so.0"):
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    raise RtShadingError("mirror wrapping needs glTexParameteri from libGL.so.1 or "
                         "libOpenGL.so.0, and neither could be loaded")


def _set_mirrored(tex: moderngl.Texture) -> None:
    tex.use(location=0)
    gl = _gl_library()
    gl.glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_MIRRORED_REPEAT)
    gl.glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_MIRRORED_REPEAT)


def _storage(path: Path, kind: MapKind, mode: TextureMode, channels: int
             ) -> tuple[int, str, int | None]:
    """(components, moderngl dtype, internal format or None) of a GPU-filtered texture."""
    if mode == "native" and assets.texture_is_8bit(path) and not _is_16bit(path):
        if kind == "color":
            return 4, "f1", GL_SRGB8_ALPHA8
        return (1 if channels == 1 else 4), "f1", None
    comps = 1 if channels == 1 else 4
    return comps, ("f2" if mode == "native" else "f4"), None


def _is_16bit(path: Path) -> bool:
    return imageio.read_png(path).dtype == np.uint16


def _encode(level: np.ndarray, kind: MapKind, dtype: str, comps: int) -> bytes:
    """One level's float64 (h, w, C) data in the texture's storage format, as bytes (RGB
    levels of a 4-component texture get alpha = 1)."""
    h, w, c = level.shape
    if comps == 4 and c == 3:
        level = np.concatenate([level, np.ones((h, w, 1))], axis=-1)
    if dtype != "f1":
        return np.ascontiguousarray(level, np.float16 if dtype == "f2" else np.float32).tobytes()
    if kind == "color":  # sRGB-encode the colour channels, alpha stays linear
        level = np.concatenate([imageio.linear_to_srgb(level[..., :3]), level[..., 3:]], axis=-1)
    return np.clip(np.rint(np.asarray(level, np.float64) * 255.0), 0, 255).astype(np.uint8).tobytes()


def gpu_texture(path: Path, kind: MapKind, sampling: Sampling) -> moderngl.Texture:
    """The map as a GPU-filtered texture with the sampler state of ``sampling``."""
    return _cache.get(("gpu", kind, sampling, *_file_key(path)),
                      lambda: _make_gpu_texture(path, kind, sampling))


def _make_gpu_texture(path: Path, kind: MapKind, sampling: Sampling) -> moderngl.Texture:
    ctx = get_context()
    texels = _texels(path, kind)
    h, w, channels = texels.shape
    comps, dtype, internal = _storage(path, kind, sampling.mode, channels)
    levels = mip_chain(texels) if sampling.mipmapped else [np.asarray(texels, np.float64)]
    # Level 0 of an 8-bit file is its own 8-bit data: the decode to float and the encode here
    # round-trip exactly (the float32 decode errs by far less than half a code value).
    tex = ctx.texture((w, h), comps, _encode(levels[0], kind, dtype, comps), dtype=dtype,
                      internal_format=internal)
    if sampling.mipmapped:
        tex.build_mipmaps()  # allocates the levels; their contents are replaced below
        for i, level in enumerate(levels[1:], start=1):
            tex.write(_encode(level, kind, dtype, comps), level=i)
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        if sampling.filter == "anisotropic":
            tex.anisotropy = MAX_ANISOTROPY
    elif sampling.filter == "nearest":
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    else:
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    if sampling.wrap == "mirror":
        _set_mirrored(tex)
    else:
        tex.repeat_x = tex.repeat_y = sampling.wrap == "repeat"
    return tex


def material_texture(path: Path, kind: MapKind, material: Material) -> moderngl.Texture:
    """The texture the shader samples for one of ``material``'s maps."""
    sampling = Sampling.of(material)
    return gpu_texture(path, kind, sampling) if sampling.gpu_filtered else exact_texture(path, kind)
