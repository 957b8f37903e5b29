"""Per-pixel geometry and light of a scene, for the diagnosis's models
(``validate.judge.diagnosis``): world position and interpolated normal from rt_shading's
``position`` / ``normal`` fill programs over the scene's meshes, the direction, distance and
irradiance of one delta light, and the lecture's model of one delta pass evaluated there.

Arrays: (H, W, 3) float64 (world space, metres; unit vectors; W/m^2 for irradiance), masks and
ids (H, W); pixel values are evaluated at the pixel's mean point and normal (box-averaged over
its k x k samples), a second-order approximation of the pixel's mean shading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from validate.scene.model import Scene


@dataclass
class Geometry:
    position: np.ndarray  # (H, W, 3) float64 world metres
    # (H, W, 3) float64 unit world: the shading normal, the interpolated one turned toward the
    # viewer on two-sided materials (their back sides shade with -n)
    normal: np.ndarray
    view: np.ndarray  # (H, W, 3) float64 unit, toward the camera
    ids: np.ndarray  # (H, W) int, 0 background, i + 1 scene.objects[i]
    # (H, W, 3) float64 world, the interpolated normal, not renormalised (flipped as ``normal``)
    normal_raw: np.ndarray
    # (H, W) float64: |mean of the pixel's k x k unit sample normals|, 1 where they agree, well
    # below 1 on a crease (a cube's edge: two faces' normals averaged)
    normal_agreement: np.ndarray | None = None


def geometry(scene: Scene) -> Geometry:
    import rt_shading

    def aov(shader: str) -> Any:
        return rt_shading.render(scene, rt_shading.RenderOptions(
            shader=shader, lights=(), ambient=False, reflection=False, background=False))  # type: ignore[arg-type]

    pos = aov("position")
    nrm = aov("normal").rgb.astype(np.float64)  # the pixel mean of unit sample normals
    agreement = np.linalg.norm(nrm, axis=-1)
    nrm /= np.maximum(agreement[..., None], 1e-30)
    p = pos.rgb.astype(np.float64)
    v = np.asarray(scene.camera.position, np.float64) - p
    v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)
    k = scene.render.ssaa
    ids = pos.object_ids[k // 2::k, k // 2::k]
    raw = aov("normal_raw").rgb.astype(np.float64)
    # ``two_sided`` flips n toward the viewer first (DESIGN.md): every model shades a
    # two-sided back side with -n, and so must the models fitted here. A pixel within 0.02 of
    # n.v = 0 may have samples on both sides of the flip, whose flipped normals disagree: it
    # counts as a crease (``normal_agreement`` 0)
    nv = np.einsum("...i,...i", nrm, v)
    two = np.zeros(ids.shape, bool)
    for obj in scene.objects:
        if scene.material_of(obj).two_sided:
            two |= ids == obj.index + 1
    back = two & (nv < 0)
    nrm = np.where(back[..., None], -nrm, nrm)
    raw = np.where(back[..., None], -raw, raw)
    agreement = np.where(two & (np.abs(nv) < 0.02), 0.0, agreement)
    return Geometry(p, nrm, v, ids, raw, agreement)


def per_object(scene: Scene, ids: np.ndarray, value: Any) -> np.ndarray:
    """(H, W, 3) float64: ``value(material)`` (a colour) of each pixel's object."""
    out = np.zeros((*ids.shape, 3))
    for obj in scene.objects:
        out[ids == obj.index + 1] = np.asarray(value(scene.material_of(obj)), np.float64)
    return out


# -- the light of a delta pass ---------------------------------------------------------------
@dataclass
class LightField:
    to_light: np.ndarray  # (H, W, 3) unit, toward the light
    r: np.ndarray | None  # (H, W) distance, None for directional lights
    e: np.ndarray  # (H, W, 3) irradiance at the point (falloff included)
    e_unramped: np.ndarray  # the same without a spot's falloff
    spot_theta: np.ndarray | None = None  # (H, W) radians from the spot axis
    spot: Any = None


def light_field(scene: Scene, index: int, g: Geometry) -> LightField:
    from rt_shading.lights import spot_constants

    light: Any = scene.lights[index]  # a delta light (point, spot or directional)
    if light.type == "directional":
        d = -np.asarray(light.direction, np.float64)
        d /= np.linalg.norm(d)
        e = np.broadcast_to(np.asarray(light.irradiance, np.float64), g.position.shape)
        return LightField(np.broadcast_to(d, g.position.shape), None, e, e)
    d = np.asarray(light.position, np.float64) - g.position
    r = np.linalg.norm(d, axis=-1)
    to_light = d / np.maximum(r, 1e-30)[..., None]
    e0 = np.asarray(light.intensity, np.float64) / np.maximum(r * r, 1e-30)[..., None]
    if light.type != "spot":
        return LightField(to_light, r, e0, e0)
    axis = np.subtract(light.target, light.position).astype(np.float64)
    axis /= np.linalg.norm(axis)
    theta = np.arccos(np.clip(-(to_light @ axis), -1.0, 1.0))
    c = spot_constants(light)
    f = np.clip((c["cutoff_rad"] - theta) * c["inv_transition_rad"], 0.0, 1.0)
    return LightField(to_light, r, e0 * f[..., None], e0, theta, c)


def pass_model(scene: Scene, g: Geometry, light: LightField, normal: np.ndarray,
               view_gate: bool = True) -> np.ndarray:
    """(H, W, 3) the model of one delta pass at the pixels' mean points with ``normal``
    (constant materials; zero where n.v <= 0 (unless not ``view_gate``) or n.l <= 0).
    ``normal`` is the shading normal, turned toward the viewer on two-sided materials as
    ``Geometry.normal`` is (a normal derived from it keeps that side)."""
    out = np.zeros(g.position.shape)
    cos = np.einsum("...i,...i", normal, light.to_light)
    nv = np.einsum("...i,...i", normal, g.view)
    for obj in scene.objects:
        m = scene.material_of(obj)
        sel = (g.ids == obj.index + 1) & (cos > 0) & ((nv > 0) | (not view_gate))
        n, to_light, v, e, c = normal[sel], light.to_light[sel], g.view[sel], light.e[sel], cos[sel]
        value = np.asarray(m.kd) / math.pi * c[:, None]
        if m.has_specular:
            if m.model == "blinn-phong":
                h = to_light + v
                h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-30)
                x = np.maximum(np.einsum("...i,...i", n, h), 0.0)
            else:
                x = np.maximum(np.einsum("...i,...i", 2.0 * c[:, None] * n - to_light, v), 0.0)
            lobe = np.ones_like(x) if m.shininess == 0 else x ** m.shininess
            value = value + np.asarray(m.ks) * m.specular_norm * lobe[:, None]
        out[sel] = value * e
    return out


def masked(light: LightField, mask: np.ndarray) -> LightField:
    return LightField(light.to_light[mask], light.r[mask] if light.r is not None else None,
                  light.e[mask], light.e_unramped[mask])
