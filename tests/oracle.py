"""An independent float64 implementation of DESIGN.md's model, in closed form.

``model`` shades world points with given normals; ``camera_rays`` are DESIGN.md's pixel-centre
rays; ``shade_plane`` intersects them with a plane, whose surface is exact in both renderers
(two triangles, constant normal), so its radiance is a formula of the ray and the lights.
Used by the closed-form tests; it shares no code with either renderer (only the scene model).
"""

from __future__ import annotations

import math

import numpy as np

from validate.scene.model import AmbientLight, DirectionalLight, Material, Scene, SpotLight

EPS32 = 2.0**-24  # float32 unit round-off
# A renderer's float32 result against the float64 closed form, where the shading point is exact
# or its error does not move the value (a plane's constant normal, a light's smooth falloff):
# about 20 correctly rounded operations from the inputs to the value (a normalisation, a few dot
# products, the falloff, the BRDF's products and the sum over lights), each at most 1/2 ulp,
# plus the hit point's relative error C_HIT = 8 eps (validate.judge.tolerances) seen through
# distances and directions: 10 + 8 < 34 eps = 2e-6.
FLOAT32 = 34 * EPS32
# How far (relative, in units of EPS32) a renderer's float32 lobe argument x = r.v (or n.h) can
# sit from the exact one when its inputs are exact (no hit-point error): the shading normal's
# normalisation (2 ulps: a rounded sqrt, a division), the light and view directions'
# normalisations (2 each), the reflection r = 2 (n.l) n - l or the half vector's sum and
# normalisation (3), and the dot product of unit vectors near x = 1, where its terms add without
# cancellation (2): 11 in all; 12 with the rounding of x itself.
LOBE_ULPS = 12


def lobe_rtol(shininess: float, floor: float) -> float:
    """Relative error float32 can cause in ks S x^n: x^n's condition number in x is n, so the
    argument's LOBE_ULPS become n LOBE_ULPS eps; pow's own evaluation (exp2(n log2 x)) adds
    n * eps * ln 2 < n eps, counted as one more ulp. ``floor``: the caller's allowance for the
    rest of the model's arithmetic."""
    return max(floor, shininess * (LOBE_ULPS + 1) * EPS32)


def _rotation(deg: tuple[float, float, float]) -> np.ndarray:
    def rx(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rz(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    x, y, z = (math.radians(v) for v in deg)
    return rz(z) @ ry(y) @ rx(x)


def camera_rays(scene: Scene) -> np.ndarray:
    """(H, W, 3) unit world directions through each pixel centre (ssaa 1)."""
    cam = scene.camera
    w, h = scene.render.width, scene.render.height
    f = np.subtract(cam.target, cam.position).astype(float)
    f /= np.linalg.norm(f)
    right = np.cross(f, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    t = math.tan(math.radians(cam.fov) / 2)
    x = (np.arange(w) + 0.5) / w
    y = (np.arange(h) + 0.5) / h
    d = (f[None, None] + ((2 * x - 1) * t)[None, :, None] * right
         + ((1 - 2 * y) * t * h / w)[:, None, None] * up)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def spot_falloff(light: SpotLight, to_point: np.ndarray) -> np.ndarray:
    axis = np.subtract(light.target, light.position).astype(float)
    axis /= np.linalg.norm(axis)
    theta = np.degrees(np.arccos(np.clip(to_point @ axis, -1.0, 1.0)))
    ramp = (light.cutoff_angle - theta) / max(light.cutoff_angle - light.beam_width, 1e-300)
    return np.where(theta <= light.beam_width, 1.0, np.where(theta >= light.cutoff_angle,
                                                             0.0, ramp))


def model(scene: Scene, p: np.ndarray, n: np.ndarray, material: Material | None = None,
          lights: tuple[int, ...] | None = None) -> np.ndarray:
    """DESIGN.md's model at world points p (..., 3) with normals n (..., 3), float64: ambient +
    Lambert + Phong / Blinn-Phong for every light type, zero where n.v <= 0 (two_sided flips n
    toward the viewer). ``material``: default the scene's only material (or the one named m);
    ``lights``: indices of the delta lights to include, None for all lights and the ambient."""
    if material is None:
        material = scene.materials["m"] if "m" in scene.materials else next(
            iter(scene.materials.values()))
    mat = material
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    v = np.asarray(scene.camera.position, float) - p
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    n_dot_v = np.einsum("...i,...i->...", n, v)
    if mat.two_sided:
        n = np.where(n_dot_v[..., None] < 0, -n, n)
        n_dot_v = np.abs(n_dot_v)
    kd, ks, ka = (np.asarray(c, float) for c in (mat.kd, mat.ks, mat.ka))
    out = np.zeros(np.broadcast_shapes(p.shape, n.shape))
    for i, light in enumerate(scene.lights):
        if isinstance(light, AmbientLight):
            if lights is None:
                out += ka * np.asarray(light.radiance)
            continue
        if lights is not None and i not in lights:
            continue
        if isinstance(light, DirectionalLight):
            l_vec = np.broadcast_to(-np.asarray(light.direction), out.shape)
            irradiance = np.broadcast_to(np.asarray(light.irradiance), out.shape)
        else:
            to_light = np.asarray(light.position) - p
            r2 = np.einsum("...i,...i->...", to_light, to_light)
            l_vec = to_light / np.sqrt(r2)[..., None]
            scale = 1.0 / r2
            if isinstance(light, SpotLight):
                scale = scale * spot_falloff(light, -l_vec)
            irradiance = np.asarray(light.intensity) * scale[..., None]
        n_dot_l = np.einsum("...i,...i->...", n, l_vec)
        lit = (n_dot_l > 0)[..., None]
        value = kd / math.pi * np.maximum(n_dot_l, 0)[..., None]
        if mat.has_specular:
            if mat.model == "blinn-phong":
                h = l_vec + v
                h = h / np.linalg.norm(h, axis=-1, keepdims=True)
                x = np.maximum(np.einsum("...i,...i->...", n, h), 0)
            else:
                r = 2 * n_dot_l[..., None] * n - l_vec
                x = np.maximum(np.einsum("...i,...i->...", r, v), 0)
            lobe = np.ones_like(x) if mat.shininess == 0 else x**mat.shininess
            value = value + ks * mat.specular_norm * lobe[..., None]
        out += np.where(lit, value * irradiance, 0.0)
    return np.where((n_dot_v > 0)[..., None], out, 0.0)


def shade_plane(scene: Scene, object_index: int = 0,
                lights: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(radiance (H, W, 3), hit mask (H, W)) of one plane object, ssaa 1, in float64."""
    obj = scene.objects[object_index]
    linear = _rotation(obj.rotation) @ np.diag(obj.scale)
    normal = np.linalg.inv(linear).T @ np.array([0.0, 1.0, 0.0])
    normal /= np.linalg.norm(normal)
    centre = np.asarray(obj.position, float)
    o = np.asarray(scene.camera.position, float)
    d = camera_rays(scene)
    denom = d @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((centre - o) @ normal) / denom
    p = o + t[..., None] * d
    local = (p - centre) @ np.linalg.inv(linear).T
    hit = (t > 0) & (np.abs(local[..., 0]) <= 0.5) & (np.abs(local[..., 2]) <= 0.5)
    n = np.broadcast_to(normal, d.shape)
    out = model(scene, np.where(hit[..., None], p, o + d), n, scene.material_of(obj), lights)
    return np.where(hit[..., None], out, 0.0), hit
