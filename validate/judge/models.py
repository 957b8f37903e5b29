"""Models of an approximation's error: a per-pixel bound derived from the approximation itself,
instead of a measured number plus a margin.

``cubemap_resampling``: the raster reflects and shows a cube map resampled from the scene's
lat-long map (``rt_shading.cubemaps``: each cube texel the solid-angle-weighted mean of the map
over its footprint), Mitsuba looks the lat-long map up directly. A cube lookup at direction d is
a convex combination of the 2 x 2 cube texels around d, each a mean of the lat-long function f
over its footprint; so cube(d) and f(d) both lie in [min f, max f] over those four footprints,
and |cube(d) - f(d)| <= the oscillation of f there: about the cube texel size times f's
gradient where the map is smooth, the full contrast of a step the texels straddle. The
oscillation is taken on a 9 x 9 grid a quarter texel apart over the four footprints; an extreme
of the bilinear f between grid points is off by at most half a grid step times f's largest
texel-to-texel difference there (``validate.judge.lookups.lookup_bound``), which is added.
Near a face edge the grid runs on into the face's plane, approximately the neighbour face's
texels that seamless filtering reads. A pixel's bound is the mean of its k x k samples' bounds,
weighted by kr (reflection) and the environment's scale.

A model returns None where it does not apply (another approximation is present, mipmaps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from validate.judge import modelcache
from validate.judge.lookups import lookup_bound
from validate.scene import environments
from validate.scene.classes import approximations
from validate.scene.model import Scene

GRID = 9  # grid points per side over the 2 x 2 texel footprints (a quarter texel apart)
# The modules whose source decides ``cube_oscillation``'s result (its disk cache's key)
OSCILLATION_CODE = ("validate.judge.models", "validate.judge.lookups",
                    "validate.scene.environments")


@dataclass(frozen=True)
class ModelBound:
    """A per-pixel absolute bound of an approximation's error.

    bound : (H, W, 3) float64 linear radiance, >= 0
    name  : the model; why: its derivation, quoted in the verdict
    """

    name: str
    bound: np.ndarray
    why: str


def cube_oscillation(latlong: np.ndarray, size: int, d: np.ndarray) -> np.ndarray:
    """(n, 3) float64: the oscillation of the bilinear lat-long function ``latlong`` (H, W, 3)
    over the footprints of the 2 x 2 cube texels (faces of ``size``^2) around unit directions
    ``d`` (n, 3), plus the slack for extremes between the grid points."""
    face, s, t = environments.face_st_from_direction(d)
    i0 = np.floor(s * size - 0.5).astype(np.int64)  # the cell's lower texel: footprints
    j0 = np.floor(t * size - 0.5).astype(np.int64)  # i0 .. i0 + 2 (in units of 1/size)
    # one oscillation per cube cell (samples share cells wherever the map is magnified)
    key = (face * (size + 2) + (i0 + 1)) * (size + 2) + (j0 + 1)
    cells, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    cf, ci, cj = face[first], i0[first], j0[first]
    steps = np.linspace(0.0, 2.0, GRID)
    gs = (ci[:, None] + steps[None, :]) / size  # (cells, GRID)
    gt = (cj[:, None] + steps[None, :]) / size
    ss = np.repeat(gs, GRID, axis=1).ravel()
    tt = np.tile(gt, (1, GRID)).ravel()
    ff = np.repeat(cf, GRID * GRID)
    values = environments.sample_latlong(latlong, environments.direction_from_face_st(ff, ss, tt))
    values = values.reshape(len(cells), GRID * GRID, -1)
    osc = (values.max(axis=1) - values.min(axis=1))[inverse.reshape(-1)]
    # half a grid step's angle (<= 2 / size per texel at the face centre), in lat-long texels
    height, width = latlong.shape[:2]
    half_step = 0.5 * (2.0 / size) * (2.0 / (GRID - 1))
    sin_theta = np.sqrt(np.maximum(1.0 - np.clip(d[:, 1], -1.0, 1.0) ** 2, 0.0))
    per_radian = np.maximum(width / (2 * math.pi * np.maximum(sin_theta, 1.0 / height)),
                            (height - 1) / math.pi)
    return osc + lookup_bound(latlong, d, np.minimum(half_step * per_radian, 1.0))


def cached_cube_oscillation(latlong: np.ndarray, size: int, d: np.ndarray) -> np.ndarray:
    """``cube_oscillation``, read back from the error-model disk cache
    (``validate.judge.modelcache``) when an earlier run computed it for the same map, cube
    size and directions with the same code; else computed and stored."""
    value, _ = modelcache.load_or_build(
        "cube_oscillation", {"latlong": latlong, "size": int(size), "d": d, "grid": GRID},
        OSCILLATION_CODE, lambda: cube_oscillation(latlong, size, d))
    return value


def _modelled(scene: Scene) -> bool:
    env = scene.environment
    if env is None or env.faces is not None or env.mipmaps:
        return False
    reasons = approximations(scene)
    return len(reasons) == 1 and "resamples the lat-long map to a cube map" in reasons[0]


def cubemap_resampling(scene: Scene) -> ModelBound | None:
    """The cube-map resampling bound of every pixel of ``scene``'s full frame (reflection on
    the objects, the environment on the background), or None where the model does not apply."""
    if not _modelled(scene):
        return None
    import rt_shading
    from rt_shading.passes import raster_options_for
    from validate.scene.passes import model_passes

    env = scene.environment
    assert env is not None
    k = scene.render.ssaa
    h, w = scene.render.height, scene.render.width
    hi = replace(scene, render=replace(scene.render, width=w * k, height=h * k, ssaa=1))
    latlong = environments.environment_latlong(env)
    total = np.zeros((h * k, w * k, 3))
    for spec in model_passes(scene):
        if spec.kind not in ("reflection", "background"):
            continue
        options = replace(raster_options_for(spec), environment_lookup="direction")
        image: Any = rt_shading.render(hi, options)
        d = image.rgb.reshape(-1, 3).astype(np.float64)
        ids = image.object_ids.reshape(-1)
        if spec.kind == "reflection":
            kr = np.zeros((len(scene.objects) + 1, 3))
            for obj in scene.objects:
                kr[obj.index + 1] = scene.material_of(obj).kr
            weight = kr[ids]
        else:
            weight = np.where((ids == 0)[:, None], 1.0, 0.0) * np.ones((1, 3))
        sel = np.any(d != 0, axis=1) & np.any(weight > 0, axis=1)
        if not sel.any():
            continue
        unit = d[sel] / np.linalg.norm(d[sel], axis=1, keepdims=True)
        bound = np.zeros_like(d)
        bound[sel] = cached_cube_oscillation(latlong, env.cube_size, unit) * weight[sel] * env.scale
        total += bound.reshape(h * k, w * k, 3)
    per_pixel = total.reshape(h, k, w, k, 3).mean(axis=(1, 3))
    return ModelBound(
        "cubemap_resampling", per_pixel,
        f"cube-map resampling ({env.cube_size}^2 per face): a lookup lies within the "
        "oscillation of the lat-long map over the 2 x 2 cube texels' footprints "
        "(validate.judge.models)")


def error_model(scene: Scene) -> ModelBound | None:
    """The model of ``scene``'s approximation, where the suite has one."""
    return cubemap_resampling(scene)
