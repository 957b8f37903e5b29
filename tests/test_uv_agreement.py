"""The raster marks samples whose texture lookups are within float32 reach of a jump (texel
edges of nearest lookups, the cells of the exact bump gradient, the per-triangle tangent frame,
the cuts of a perturbed normal). That reach rests on one measured fact (rt_shading/textures.py):
the raster's interpolated uv and Mitsuba's ray-traced uv differ by at most UV_AGREEMENT / |n.v|
on interior samples. Measure it per sample on every textured reference scene: both render at k
times the resolution with one sample per pixel, the raster's ``uv`` shader against Mitsuba's
``uv`` AOV, with n.v from Mitsuba's shading normal and position AOVs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.conftest import reference_scene_files
from validate.scene.loader import load_scene
from validate.scene.model import Scene

EPS32 = 2.0**-24
GRAZING_COS = 0.05  # lighting.glsl: samples below it are not interior


def _textured(path) -> bool:  # type: ignore[no-untyped-def]
    scene = load_scene(path)
    return scene.reference.supersample == 1 and any(
        m.diffuse_map or m.normal_map or m.bump_map for m in scene.materials.values())


TEXTURED = [p for p in reference_scene_files() if _textured(p)]
# The reach scales with the uv density times the distance to the eye above one (surface.frag):
# the hit points' float32 error grows with the distance and moves uv by that times the density.
# Measured before that scaling (issue 17's finding): the real figure's thin limbs and small head
# map uv 4 to 14 times denser and its uv differed by up to 31 eps / |n.v| at density x distance
# 3.4 (16 eps x 3.4 = 54 eps now); every other textured scene stays within 16 eps at density x
# distance up to 1.8 (at most 0.46 of the scaled reach).


def spread(uv: np.ndarray, position: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """(H, W) max(1, uv density x distance to the eye) per sample, as surface.frag scales its
    reach: density = the largest uv step per metre to a horizontal or vertical neighbour."""
    def density(axis: int) -> np.ndarray:
        du = np.abs(np.diff(uv, axis=axis)).max(axis=-1)
        dp = np.linalg.norm(np.diff(position, axis=axis), axis=-1)
        r = np.where(dp > 0, du / np.maximum(dp, 1e-300), 0.0)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        return np.pad(r, pad, mode="edge")
    distance = np.linalg.norm(position - camera, axis=-1)
    return np.maximum(1.0, np.maximum(density(0), density(1)) * distance)


def per_sample(scene: Scene) -> Scene:
    """The scene at k times the resolution with one sample per pixel (the same sample points)."""
    k = scene.render.ssaa
    render = dataclasses.replace(scene.render, width=scene.render.width * k,
                                 height=scene.render.height * k, ssaa=1)
    return dataclasses.replace(scene, render=render)


def mitsuba_uv_and_cos(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 2) uv, (H, W) |n.v| with the shading normal) of Mitsuba's first hits."""
    import mitsuba as mi

    from validate.reference.mitsuba import adapter

    d = {"type": "scene",
         "sensor": adapter.sensor_dict(scene, {"type": "stratified", "sample_count": 1,
                                               "jitter": False}),
         "integrator": {"type": "aov", "aovs": "uv:uv,n:sh_normal,p:position"}}
    for obj in scene.objects:
        d[f"object_{obj.index}"] = adapter.object_shape(obj, {"type": "diffuse"})
    aov = np.array(mi.render(mi.load_dict(d), spp=1), np.float64)
    to_camera = np.asarray(scene.camera.position) - aov[..., 5:8]
    to_camera /= np.maximum(np.linalg.norm(to_camera, axis=-1, keepdims=True), 1e-30)
    return aov[..., :2], np.abs(np.sum(aov[..., 2:5] * to_camera, axis=-1))


def test_there_are_textured_scenes_to_measure() -> None:
    assert len(TEXTURED) >= 6


@pytest.mark.parametrize("path", TEXTURED, ids=[p.stem for p in TEXTURED])
def test_interpolated_uv_agrees_within_the_reach(path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    import rt_shading
    from rt_shading.textures import UV_AGREEMENT

    scene = load_scene(path)
    k = scene.render.ssaa
    # interior as the runner judges it: samples where two surfaces cross within the depth
    # budget (rt_shading.layers) may see either surface in either renderer, so they are edges
    raster = rt_shading.render(scene, rt_shading.RenderOptions(surface_layers=True))
    assert raster.intersection is not None
    interior = np.kron(raster.interior & ~raster.intersection, np.ones((k, k), bool))
    fine = per_sample(scene)
    raster_uv = rt_shading.render(fine, rt_shading.RenderOptions(shader="uv")).rgb[..., :2]
    uv, cos = mitsuba_uv_and_cos(fine)
    d = raster_uv - uv
    # uv that differ by a whole number read the same texel under repeat wrapping at an integer
    # uv_scale: the sphere's seam, where the two renderers may take the triangles on either side
    wraps = all(m.texture_wrap == "repeat" for m in scene.materials.values()) and all(
        float(s).is_integer() for o in scene.objects for s in o.uv_scale)
    diff = (np.abs(d - np.rint(d)) if wraps else np.abs(d)).max(axis=-1)
    position = rt_shading.render(fine, rt_shading.RenderOptions(shader="position")).rgb
    # the camera-relative offset is added back by the position program: world metres
    scale = spread(np.asarray(raster_uv, np.float64), np.asarray(position, np.float64),
                   np.asarray(scene.camera.position, np.float64))
    scaled = diff * np.maximum(cos, GRAZING_COS) / scale
    assert interior.sum() > 1000
    worst = float(scaled[interior].max())
    print(f"{scene.name}: max |duv| {diff[interior].max() / EPS32:.1f} eps, "
          f"max |duv| |n.v| / spread {worst / EPS32:.1f} eps, spread up to "
          f"{scale[interior].max():.2f}")
    assert worst <= UV_AGREEMENT, (
        f"{scene.name}: |uv_raster - uv_mitsuba| |n.v| / spread reaches {worst / EPS32:.1f} "
        f"eps on interior samples, > UV_AGREEMENT = {UV_AGREEMENT / EPS32:.0f} eps")
