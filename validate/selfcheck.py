"""``validate selfcheck``: both renderers, and Mitsuba's BSDF itself, against float64 closed forms.

The suite's scenes compare the raster with Mitsuba; where both evaluate one shared piece of
project code (the specular normalisation S of ``Material.specular_norm``, the reflect
convention of ``rt_phong`` and the GLSL), a mistake in it would be identical on both sides and
pass. Here each renderer is compared with a closed form written out in float64 from DESIGN.md
alone (S included), on scenes whose answer is known per pixel:

- a point light on a plane: E = I cos(theta) / r^2 (inverse-square and cosine falloff);
- a spot light on a plane at several cone angles: the ramp, linear in angle;
- a directional light with a normalised Phong highlight; point lights with a normalised
  Blinn-Phong and a default-S Phong highlight;
- the energy of the normalised Phong and Blinn-Phong lobes, the integral of ``rt_phong.eval``
  (f cos) over the hemisphere by Gauss-Legendre quadrature at normal incidence, against
  (n+2)/(n+1) and (n+8)/(n+2) (1 - 2^-(n+2)/2) (Mitsuba only: the raster has no BSDF to
  integrate; its S and lobes are checked pixel by pixel in the highlight cases);
- a uniform environment on a mirror sphere: kr * c on the sphere, c in the background;
- nearest and bilinear textures (DESIGN.md's texel conventions, repeat wrap).

Each image case is judged like an exact scene: max_rel beyond the pixel's float32 budget
(sample displacement times the closed form's gradient) must stay within the exact scenes'
bound (``validate.scene.classes.exact_bounds``, raised by a spot's precision floor). The closed
forms share no code with either renderer.
"""

from __future__ import annotations

import math
import tempfile
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from validate.judge import metrics as m
from validate.judge import tolerances as compare
from validate.scene import imageio
from validate.scene.classes import exact_bounds
from validate.scene.loader import parse_scene
from validate.scene.model import Scene

W, H = 40, 30  # small images: every case runs in the default tests

CAMERA = """
[render]
width = {w}
height = {h}
[camera]
position = [0.0, 2.0, 0.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov = 60.0
"""
PLANE = """
[[objects]]
shape = "plane"
material = "m"
scale = {scale}
"""


@dataclass(frozen=True)
class CaseResult:
    """One row of the selfcheck table: each renderer's error against the closed form."""

    case: str
    quantity: str
    raster: float | None  # max_rel beyond the float32 budget (None: not applicable)
    mitsuba: float
    bound: float
    bound_why: str
    raster_max_rel: float | None = None  # the raw max_rel against the closed form
    mitsuba_max_rel: float | None = None

    @property
    def ok(self) -> bool:
        return self.mitsuba <= self.bound and (self.raster is None or self.raster <= self.bound)

    def to_dict(self) -> dict[str, object]:
        return {"case": self.case, "quantity": self.quantity, "raster": self.raster,
                "mitsuba": self.mitsuba, "raster_max_rel": self.raster_max_rel,
                "mitsuba_max_rel": self.mitsuba_max_rel, "bound": self.bound,
                "bound_why": self.bound_why, "ok": self.ok}


# -- float64 closed forms ------------------------------------------------------------------
def _rays(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(camera position (3,), (H, W, 3) unit directions through the pixel centres): DESIGN.md's
    camera, written out again (world space)."""
    cam = scene.camera
    o = np.asarray(cam.position, float)
    f = np.subtract(cam.target, cam.position)
    f = f / np.linalg.norm(f)
    right = np.cross(f, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    t = math.tan(math.radians(cam.fov) / 2)
    w, h = scene.render.width, scene.render.height
    x = (np.arange(w) + 0.5) / w
    y = (np.arange(h) + 0.5) / h
    d = (f + ((2 * x - 1) * t)[None, :, None] * right
         + ((1 - 2 * y) * t * h / w)[:, None, None] * up)
    return o, d / np.linalg.norm(d, axis=-1, keepdims=True)


def _floor_points(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) world points where the pixel-centre rays meet the plane y = 0, and the unit
    directions from them to the camera."""
    o, d = _rays(scene)
    p = o + (-o[1] / d[..., 1])[..., None] * d
    return p, -d


def _lambert_phong(p: np.ndarray, v: np.ndarray, l_vec: np.ndarray, irradiance: np.ndarray,
                   kd: float, ks: float, n_exp: float, model: str, normalized: bool
                   ) -> np.ndarray:
    """(H, W) radiance of DESIGN.md's model on the plane y = 0 (normal +Y), float64; S written
    out here, not taken from the scene model."""
    n = np.array([0.0, 1.0, 0.0])
    n_dot_l = l_vec @ n
    value = kd / math.pi * np.maximum(n_dot_l, 0.0)
    if ks > 0:
        if model == "blinn-phong":
            half = l_vec + v
            x = np.maximum((half / np.linalg.norm(half, axis=-1, keepdims=True)) @ n, 0.0)
            s = (n_exp + 8) / (8 * math.pi) if normalized else 1 / math.pi
        else:
            r = 2 * n_dot_l[..., None] * n - l_vec
            x = np.maximum(np.einsum("...i,...i->...", r, v), 0.0)
            s = (n_exp + 2) / (2 * math.pi) if normalized else 1 / math.pi
        value = value + np.where(n_dot_l > 0, ks * s * x**n_exp, 0.0)
    return value * irradiance


def _point_on_plane(scene: Scene, light: np.ndarray, intensity: float, **mat: float | str | bool
                    ) -> np.ndarray:
    p, v = _floor_points(scene)
    to_light = light - p
    r2 = np.einsum("...i,...i->...", to_light, to_light)
    l_vec = to_light / np.sqrt(r2)[..., None]
    return _lambert_phong(p, v, l_vec, intensity / r2, **mat)  # type: ignore[arg-type]


def _spot_on_plane(scene: Scene, light: np.ndarray, intensity: float, cutoff: float,
                   beam: float, kd: float) -> np.ndarray:
    p, v = _floor_points(scene)
    to_point = p - light
    r2 = np.einsum("...i,...i->...", to_point, to_point)
    axis = np.array([0.0, -1.0, 0.0])  # the spot points straight down
    theta = np.degrees(np.arccos(np.clip((to_point @ axis) / np.sqrt(r2), -1.0, 1.0)))
    ramp = np.clip((cutoff - theta) / (cutoff - beam), 0.0, 1.0)
    return _lambert_phong(p, v, -to_point / np.sqrt(r2)[..., None], intensity * ramp / r2,
                          kd=kd, ks=0.0, n_exp=1.0, model="phong", normalized=False)


def lobe_energy(shininess: float, model: str) -> float:
    """The closed form of the integral of f cos over the hemisphere at normal incidence, ks = 1,
    normalised lobe (the lecture's specular term f cos = S max(r.v, 0)^n, no n.l factor):
    Phong (n+2)/(2 pi) * 2 pi/(n+1); Blinn-Phong (n+8)/(8 pi) * 8 pi (1 - 2^-(n+2)/2) / (n+2)
    (n.h = cos(theta/2) = sqrt((1 + cos theta) / 2) at normal incidence)."""
    n = shininess
    if model == "blinn-phong":
        return (n + 8) / (n + 2) * (1.0 - 2.0 ** (-(n + 2) / 2))
    return (n + 2) / (n + 1)


def _bilinear(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """DESIGN.md's bilinear lookup: around texel coordinates (u W - 0.5, v H - 0.5), repeat."""
    th, tw = tex.shape[:2]
    x, y = u * tw - 0.5, v * th - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    xi, yi = x0.astype(int), y0.astype(int)

    def at(dy: int, dx: int) -> np.ndarray:
        return tex[(yi + dy) % th, (xi + dx) % tw]

    return ((1 - fy) * ((1 - fx) * at(0, 0) + fx * at(0, 1))
            + fy * ((1 - fx) * at(1, 0) + fx * at(1, 1)))


# -- judging one image case ----------------------------------------------------------------
def _excess(scene: Scene, image: np.ndarray, exact: np.ndarray, mask: np.ndarray,
            displacement_px: float) -> tuple[float, float]:
    """(max_rel of ``image`` against the closed form beyond each pixel's float32 budget, the
    raw max_rel)."""
    if not mask.any():
        from validate.errors import ValidateError

        raise ValidateError("selfcheck: a case has no pixel to compare (a broken case)")
    budget = compare.float32_budget(scene, exact, mask, displacement_px)
    return (compare.excess_error(image, exact, mask, budget)[0],
            m.compute(image, exact, mask).max_rel)


def _result(case: str, quantity: str, scene: Scene, raster: tuple[float, float],
            mitsuba: tuple[float, float]) -> CaseResult:
    bounds = exact_bounds(scene)
    return CaseResult(case, quantity, raster[0], mitsuba[0], bounds.max_rel, bounds.why,
                      raster[1], mitsuba[1])


def _renders(scene: Scene, variant: str | None) -> tuple[np.ndarray, np.ndarray, float, float,
                                                         np.ndarray, np.ndarray]:
    """(raster rgb, Mitsuba model sum, raster and Mitsuba sample displacements in pixels,
    the interior both agree on, the raster's background), images (H, W, 3) float32 linear."""
    import rt_shading
    from validate.judge.masks import coverage_masks
    from validate.reference.sources import DirectReferences, model_sum

    raster = rt_shading.render(scene, rt_shading.RenderOptions(timing_frames=0, warmup_frames=0))
    references = DirectReferences(variant)
    reference = model_sum(scene, references).rgb
    bits = str(raster.meta.get("subpixel_bits", ""))
    d_raster = compare.sample_displacement_px(scene, int(bits) if bits.isdigit() else None)
    d_mitsuba = compare.sample_displacement_px(scene, None)
    # judged where both renderers see the same surface (a ray can slip between two triangles
    # of Mitsuba's sphere mesh: validate.judge.masks), as in every scene
    interior = coverage_masks(scene, raster, references, {}).interior
    return raster.rgb, reference, d_raster, d_mitsuba, interior, raster.background


def _image_case(case: str, quantity: str, scene: Scene, exact: np.ndarray, variant: str | None,
                mask: np.ndarray | None = None) -> CaseResult:
    rgb, ref, d_raster, d_mitsuba, interior, _ = _renders(scene, variant)
    mask = interior if mask is None else mask & interior
    return _result(case, quantity, scene, _excess(scene, rgb, exact, mask, d_raster),
                   _excess(scene, ref, exact, mask, d_mitsuba))


def _scene(text: str, folder: Path) -> Scene:
    return parse_scene(tomllib.loads(text), "selfcheck.toml", folder, text)


def _grey(image: np.ndarray) -> np.ndarray:
    return np.repeat(image[..., None], 3, axis=-1)


# -- the cases -------------------------------------------------------------------------------
def _point_cases(folder: Path, variant: str | None) -> list[CaseResult]:
    out = []
    for name, pos in (("point light high", (0.3, 1.2, -0.2)), ("point light low", (1.4, 0.3, 0.9))):
        text = (CAMERA.format(w=W, h=H) + PLANE.format(scale=8.0)
                + f'[[lights]]\ntype = "point"\nposition = {list(pos)}\nintensity = 3.0\n'
                + "[materials.m]\nkd = 0.7\n")
        scene = _scene(text, folder)
        exact = _grey(_point_on_plane(scene, np.array(pos), 3.0, kd=0.7, ks=0.0, n_exp=1.0,
                                      model="phong", normalized=False))
        out.append(_image_case(name, "E = I cos(theta) / r^2 on a plane", scene, exact, variant))
    return out


def _spot_cases(folder: Path, variant: str | None) -> list[CaseResult]:
    out = []
    for cutoff, beam in ((20.0, 10.0), (35.0, 30.0), (45.0, 5.0)):
        text = (CAMERA.format(w=W, h=H) + PLANE.format(scale=8.0)
                + '[[lights]]\ntype = "spot"\nposition = [0.1, 1.5, 0.05]\n'
                + f"target = [0.1, 0.0, 0.05]\nintensity = 4.0\ncutoff_angle = {cutoff}\n"
                + f"beam_width = {beam}\n[materials.m]\nkd = 0.8\n")
        scene = _scene(text, folder)
        exact = _grey(_spot_on_plane(scene, np.array([0.1, 1.5, 0.05]), 4.0, cutoff, beam, 0.8))
        out.append(_image_case(f"spot ramp {beam:g}-{cutoff:g} deg",
                               "f linear in angle between beam_width and cutoff", scene, exact,
                               variant))
    return out


def _highlight_cases(folder: Path, variant: str | None) -> list[CaseResult]:
    out = []
    d = np.array([0.4, -1.0, 0.3])
    text = (CAMERA.format(w=W, h=H) + PLANE.format(scale=8.0)
            + f'[[lights]]\ntype = "directional"\ndirection = {d.tolist()}\nirradiance = 2.0\n'
            + "[materials.m]\nkd = 0.3\nks = 0.5\nshininess = 20.0\nnormalized = true\n")
    scene = _scene(text, folder)
    p, v = _floor_points(scene)
    l_vec = np.broadcast_to(-d / np.linalg.norm(d), p.shape)
    exact = _grey(_lambert_phong(p, v, l_vec, np.asarray(2.0), kd=0.3, ks=0.5, n_exp=20.0,
                                 model="phong", normalized=True))
    out.append(_image_case("directional light", "kd/pi E n.l + ks (n+2)/(2 pi) E (r.v)^20",
                           scene, exact, variant))
    for model, n_exp, normalized, what in (
            ("blinn-phong", 50.0, True, "ks (n+8)/(8 pi) I/r^2 (n.h)^50"),
            ("phong", 5.0, False, "ks / pi I/r^2 (r.v)^5")):
        pos = (-0.5, 0.8, -0.4)
        text = (CAMERA.format(w=W, h=H) + PLANE.format(scale=8.0)
                + f'[[lights]]\ntype = "point"\nposition = {list(pos)}\nintensity = 1.5\n'
                + f'[materials.m]\nmodel = "{model}"\nkd = 0.2\nks = 0.6\n'
                + f"shininess = {n_exp}\nnormalized = {str(normalized).lower()}\n")
        scene = _scene(text, folder)
        exact = _grey(_point_on_plane(scene, np.array(pos), 1.5, kd=0.2, ks=0.6, n_exp=n_exp,
                                      model=model, normalized=normalized))
        out.append(_image_case(f"{model} highlight", what, scene, exact, variant))
    return out


def _eval_cos(mi, bsdf, wo: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The red channel of ``bsdf.eval`` (f cos) for wi along the normal and each column of
    ``wo`` (3, N): one vectorised call on a JIT variant (llvm_*, cuda_*), one call per direction
    on a scalar one (``scalar_rgb``, the fallback where LLVM is unusable), whose vectors hold a
    single value."""
    ctx = mi.BSDFContext()
    si = mi.SurfaceInteraction3f()
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    if mi.variant().startswith("scalar"):
        si.wi = mi.Vector3f(0, 0, 1)
        return np.array([float(bsdf.eval(ctx, si, mi.Vector3f(*map(float, w)))[0])
                         for w in wo.T.astype(np.float32)], np.float64)
    n = wo.shape[1]
    si.wi = mi.Vector3f(np.zeros(n, np.float32), np.zeros(n, np.float32),
                        np.ones(n, np.float32))
    value = np.array(bsdf.eval(ctx, si, mi.Vector3f(wo.astype(np.float32))), np.float64)
    return value[0]


def _lobe_cases(folder: Path, variant: str | None) -> list[CaseResult]:
    """The integral of ``rt_phong.eval`` (f cos) over the hemisphere, wi along the normal,
    by a product rule: Gauss-Legendre in cos(theta) (exact for Phong's polynomial cos^n up to
    n = 2 * nodes - 1; smooth for Blinn-Phong) times the periodic trapezoid rule in phi."""
    import mitsuba as mi

    from validate.reference.mitsuba import adapter, variants

    variants.activate(variant)
    nodes, phis = 600, 8
    u, wu = np.polynomial.legendre.leggauss(nodes)
    u, wu = 0.5 * (u + 1.0), 0.5 * wu  # nodes and weights on [0, 1]
    phi = (np.arange(phis) + 0.5) * 2 * math.pi / phis
    cos_t = np.repeat(u, phis)
    sin_t = np.sqrt(np.maximum(1.0 - cos_t**2, 0.0))
    ph = np.tile(phi, nodes)
    wo = np.stack([sin_t * np.cos(ph), sin_t * np.sin(ph), cos_t])
    weights = np.repeat(wu, phis) * (2 * math.pi / phis)
    out = []
    for model in ("phong", "blinn-phong"):
        for n_exp in (1.0, 10.0, 100.0, 1000.0):
            text = (CAMERA.format(w=4, h=4) + PLANE.format(scale=1.0)
                    + f'[materials.m]\nmodel = "{model}"\nkd = 0.0\nks = 1.0\n'
                    + f"shininess = {n_exp}\nnormalized = true\n")
            scene = _scene(text, folder)
            obj = scene.objects[0]
            bsdf = mi.load_dict(adapter.model_bsdf(scene.material_of(obj), obj))
            energy = float(np.sum(_eval_cos(mi, bsdf, wo) * weights))
            exact = lobe_energy(n_exp, model)
            bound = exact_bounds(scene).max_rel
            error = abs(energy - exact) / exact
            why = ("float32 evaluation of x^n (the exact scenes' bound 1e-4 max(1, n/100)); "
                   "the quadrature is exact to float64 for Phong, converged for Blinn-Phong")
            out.append(CaseResult(f"{model} lobe energy n={n_exp:g}",
                                  "integral of f cos over the hemisphere", None, error, bound,
                                  why, None, error))
    return out


def _environment_case(folder: Path, variant: str | None) -> CaseResult:
    c = np.array([0.5, 0.8, 1.2])
    imageio.write_exr(folder / "uniform.exr", np.broadcast_to(c, (8, 16, 3)).astype(np.float32))
    text = (CAMERA.format(w=W, h=H)
            + '[environment]\nmap = "uniform.exr"\ncube_size = 8\n'
            + "[materials.m]\nkd = 0.0\nkr = 0.9\n"
            + '[[objects]]\nshape = "sphere"\nmaterial = "m"\nradius = 0.6\n')
    scene = _scene(text, folder)
    rgb, ref, d_raster, d_mitsuba, interior, background = _renders(scene, variant)
    from validate.judge.masks import erode_with

    exact = np.where(interior[..., None], 0.9 * c, c)
    mask = interior | erode_with(background, True)
    return _result("uniform environment on a mirror", "kr c on the sphere, c behind it", scene,
                   _excess(scene, rgb, exact, mask, d_raster),
                   _excess(scene, ref, exact, mask, d_mitsuba))


def _texture_cases(folder: Path, variant: str | None) -> list[CaseResult]:
    rng = np.random.default_rng(13)
    tex = rng.uniform(0.1, 1.0, (4, 4, 3))
    imageio.write_exr(folder / "texels.exr", tex.astype(np.float32))
    tex = tex.astype(np.float32).astype(np.float64)  # what the file holds
    out = []
    for filt in ("nearest", "bilinear"):
        text = (CAMERA.format(w=W, h=H) + PLANE.format(scale=2.0)
                + '[[lights]]\ntype = "directional"\ndirection = [0.0, -1.0, 0.0]\n'
                + f"irradiance = {math.pi}\n"
                + '[materials.m]\nkd = 1.0\ndiffuse_map = "texels.exr"\n'
                + f'texture_filter = "{filt}"\n')
        scene = _scene(text, folder)
        p, _ = _floor_points(scene)
        u, v = p[..., 0] / 2.0 + 0.5, p[..., 2] / 2.0 + 0.5  # plane of scale 2
        mask = np.ones((H, W), bool)
        if filt == "nearest":
            th, tw = tex.shape[:2]
            texel = tex[np.floor(v * th).astype(int) % th, np.floor(u * tw).astype(int) % tw]
            # pixels whose sample lies within float32 reach of a texel edge read either texel
            near = [np.abs(t * k - np.rint(t * k)) < 1e-4 for t, k in ((u, tw), (v, th))]
            mask = ~(near[0] | near[1])
        else:
            texel = _bilinear(tex, u, v)
        out.append(_image_case(f"{filt} texture", "kd tex(u, v) / pi E, DESIGN.md's texels",
                               scene, texel, variant, mask))
    return out


CASES: tuple[Callable[[Path, str | None], list[CaseResult]], ...] = (
    _point_cases, _spot_cases, _highlight_cases, _lobe_cases,
    lambda folder, variant: [_environment_case(folder, variant)], _texture_cases)


def run_selfcheck(variant: str | None = None) -> list[CaseResult]:
    """Every closed-form case, with both renderers (assets written to a temporary folder)."""
    results: list[CaseResult] = []
    with tempfile.TemporaryDirectory(prefix="validate-selfcheck-") as tmp:
        for case in CASES:
            results.extend(case(Path(tmp), variant))
    return results


__all__ = ["CASES", "CaseResult", "lobe_energy", "run_selfcheck"]
