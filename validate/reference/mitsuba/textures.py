"""The Mitsuba side of a material's texture maps: ``bitmap`` textures and the ``normalmap`` /
``bumpmap`` wrappers around a material's BSDF.

Every map goes to Mitsuba as the very float32 data the raster's exact path fetches
(``validate.scene.assets``: colour maps sRGB-decoded per texel, data maps raw), with ``raw = true``
so Mitsuba decodes nothing again, the material's ``texture_wrap`` and ``to_uv = scale(uv_scale)``
(the raster multiplies uv by uv_scale before wrapping). ``bitmap`` knows only ``nearest`` and
``bilinear`` and has no mipmaps: the raster-only filters (``trilinear``, ``anisotropic``) are
referenced by the bilinear bitmap integrated over each pixel (``[reference] supersample``).

Perturbed normals (DESIGN.md, normal maps): ``normalmap`` expresses 2 c - 1 in the shading
frame (s = dp_du made orthogonal to the interpolated normal, t = n x s); ``bumpmap`` perturbs
dp_du and dp_dv by ``bump_scale`` times the exact uv gradient of the bilinear height interpolant.
Both are built with ``use_shadowing_function = false`` (the raster model has no shadowing
term) and Mitsuba's default ``flip_invalid_normals = true``, which the raster reproduces.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from validate.scene import assets
from validate.scene.model import Material, SceneObject

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def _mi() -> Any:
    import mitsuba as mi

    return mi


def bitmap_filter(material: Material) -> str:
    """Mitsuba's filter for the material's maps: nearest stays nearest, every other filter is
    referenced by the bilinear interpolant (Mitsuba's bitmap has no mipmaps)."""
    return "nearest" if material.texture_filter == "nearest" else "bilinear"


def bitmap_texture(data: np.ndarray, material: Material, obj: SceneObject) -> dict[str, Any]:
    """A ``bitmap`` of ``(H, W, C)`` float32 texel data, row 0 = v = 0, with the material's
    filter and wrap mode and the object's uv_scale."""
    mi = _mi()
    return {
        "type": "bitmap",
        "bitmap": mi.Bitmap(np.array(data, np.float32, order="C")),  # a writable copy
        "raw": True,
        "filter_type": bitmap_filter(material),
        "wrap_mode": material.texture_wrap,
        "to_uv": mi.ScalarTransform4f().scale([obj.uv_scale[0], obj.uv_scale[1], 1.0]),
    }


def constant_reflectance(c: tuple[float, float, float]) -> dict[str, Any]:
    """A constant reflectance. Mitsuba's ``rgb`` refuses reflectances above 1 in a BSDF
    ("Invalid RGB reflectance value"), but the model allows any ka, kd >= 0 (a gain): those go
    in as a 1 x 1 raw float32 bitmap read with nearest filtering, which returns the value
    exactly."""
    if max(c) <= 1.0:
        return {"type": "rgb", "value": [float(v) for v in c]}
    import mitsuba as mi

    texel = np.array(c, np.float32).reshape(1, 1, 3)
    return {"type": "bitmap", "bitmap": mi.Bitmap(texel), "raw": True, "filter_type": "nearest"}


def diffuse_reflectance(material: Material, obj: SceneObject) -> tuple[Any, float]:
    """(kd or kd times the diffuse map, premultiplied because filtering is linear; the mean
    luminance of that reflectance, for the sampling mixture of ``rt_phong``)."""
    kd = np.asarray(material.kd, np.float32)
    if material.diffuse_map is None:
        return constant_reflectance(material.kd), float(kd @ LUMINANCE)
    data = assets.load_color_texture(material.diffuse_map) * kd
    mean = float(data.reshape(-1, 3).mean(axis=0) @ LUMINANCE)
    return bitmap_texture(data, material, obj), mean


def is_perturbed(material: Material) -> bool:
    return material.normal_map is not None or material.bump_map is not None


def perturbed(bsdf: dict[str, Any], material: Material, obj: SceneObject) -> dict[str, Any]:
    """``bsdf`` inside the material's ``normalmap`` or ``bumpmap`` (unchanged without one)."""
    if material.normal_map is not None:
        normals = assets.load_data_texture(material.normal_map)[..., :3]  # alpha is ignored
        return {
            "type": "normalmap",
            "normalmap": bitmap_texture(normals, material, obj),
            "bsdf": bsdf,
            "flip_invalid_normals": True,
            "use_shadowing_function": False,
        }
    if material.bump_map is not None:
        heights = assets.load_data_texture(material.bump_map)
        return {
            # Mitsuba's bumpmap with its tangent frame fixed (plugins.RtBumpMap)
            "type": "rt_bumpmap",
            "height": bitmap_texture(heights, material, obj),
            "bsdf": bsdf,
            "scale": float(material.bump_scale),
            "flip_invalid_normals": True,
        }
    return bsdf
