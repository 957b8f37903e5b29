"""What a failing pass's error looks like, and the bug that likely made it (issue 12).

``diagnose(scene, passes, interior, tolerance)`` looks at each failing model pass's image pair
(the renderer under test against the reference) and fits the ratio test / reference, or the test
image itself, against a list of models, each the signature of a classic shading bug:

| finding | model fitted | the bug it points to |
|---|---|---|
| ``missing_inv_pi`` | log(T/R) = c, c = log(pi) | the diffuse term lacks 1/pi |
| ``constant_factor`` | log(T/R) = c, c != 0 | a light or material scaled by exp(c) |
| ``no_falloff`` | log(T/R) = a + p log r, p = 2 | no inverse-square falloff |
| ``missing_cosine`` | log(T/R) = a + p log(n.l), p = -1 | n.l missing in the diffuse term |
| ``missing_clamp`` | the error lies where n.l < 0, fitted by the signed diffuse term and the ungated lobe | max(n.l, 0) missing, or the lobe not zeroed there |
| ``phong_blinn_swapped`` | T = D + b S(lobe', n') with the other lobe fitting best | Phong and Blinn swapped |
| ``wrong_exponent`` | the same with n' != shininess | a wrong specular exponent |
| ``spot_ramp`` | the error lies in the spot's transition; the effective ramp f_T = f T/R fitted by candidate ramps | the ramp |
| ``silhouette_growth`` | log abs(log(T/R)) = a + p log(1/(n.v)), p > 0 | normal not renormalised, or not through the inverse transpose |
| ``normal_not_renormalised`` | T = the model shaded with the raw interpolated normal | the normal not renormalised |
| ``normal_not_inverse_transpose`` | T = the model shaded with normalize(M M^T n) | normals through M, not its inverse transpose |
| ``normal_map_green_inverted`` | T = rt_shading's model with the map's green negated | green inverted (normal-map convention) |
| ``cube_map_convention`` | T = kr env(A r) for the 48 signed axis permutations A, A != I | a cube-map face or axis convention |
| ``srgb_encoded`` | T = encode(R), sRGB (clipped or not) or gamma 1/2.2 | sRGB / gamma applied to the output |
| ``light_reversed`` | T = the model with the direction to the light negated (point, directional) | l reversed |
| ``specular_times_cos`` | T = D + b S n.l, the declared lobe times n.l | n.l in the specular term |
| ``feature_not_implemented`` | T = rt_shading's model with ``two_sided``, the normal map or the bump map switched off | a declared feature not implemented |
| ``non_finite`` | where the test's NaN / Inf pixels lie (n.l <= 0, the lobe's base <= 0) | an unguarded pow, division, normalize, sqrt or acos |

The images decide: geometry per pixel (world position and interpolated normal, rendered by
rt_shading's ``position`` / ``normal`` fill programs over the scene's meshes) and the scene's
lights and materials give the models their variables; no shader source is read. A finding
carries its fitted parameter(s), the residual of its fit and the residual of the no-bug model
(``baseline_residual``), both as RMS over the pixels fitted (of log(T/R) for the ratio models,
of T relative to the RMS of T for the image models). Findings are sorted by
residual / baseline_residual, the most likely first; a model that explains less than half of
the error (ratio above ``EXPLAINS``) is not reported.

Arrays: images (H, W, 3) float32 linear radiance, row 0 = top; masks (H, W) bool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from itertools import permutations, product
from typing import Any

import numpy as np

from validate.judge.pixel_geometry import (
    Geometry,
    LightField,
    geometry,
    light_field,
    masked,
    pass_model,
    per_object,
)
from validate.scene.imageio import SRGB_LINEAR_MAX, linear_to_srgb
from validate.scene.model import Scene

# A model "explains" the error when its residual is at most this fraction of the no-bug one
EXPLAINS = 0.5
# Fitted exponents within this of the bug's signature value match it: the fits below run on
# box-averaged pixels of float32 images, whose log-ratio noise is far below 0.01; 0.15 leaves
# room for the pixel-averaged geometry (positions and normals are pixel means, the shading is
# evaluated at the mean, a second-order error of the pixel footprint)
EXPONENT_MATCH = 0.15
# The specular fit's exponents: a grid in octaves of the declared shininess (refined between
# neighbours); an exponent within half a step of the declared one is the declared one
EXPONENT_GRID = 0.25
# The share of the error inside a region for "the error lies there" findings
REGION_SHARE = 0.85
MIN_PIXELS = 32
# Pixels whose samples' unit normals disagree (a crease: a cube's edge, a flat-shaded mesh's
# edges) are left out of every fit. The models are evaluated at the pixel's mean point and
# normal; with the k x k unit sample normals n_i and m = mean(n_i), a lit diffuse pixel's mean
# shading is kd/pi E mean(n_i . l) = kd/pi E |m| (m/|m|) . l, so the model at the normalised
# mean normal overestimates it by the factor 1/|m| - 1 (more for the specular lobe). Where that
# exceeds the relative error a pixel may have and still count as agreeing (1e-2, the default
# max_rel of ``_fails``), the no-bug model is itself wrong there, and any model that happens to
# shorten the normal (the raw interpolated one: the un-renormalised fit) fits such pixels
# better than the truth. A smooth surface's pixel spreads its normals by its curvature times
# the footprint: 1 - |m| ~ (angle / 2)^2 / 2, about 3e-5 across a 64-pixel sphere, so only
# pixels at a grazing silhouette or on a crease go.
NORMAL_AGREEMENT_MIN = 1.0 / (1.0 + 1e-2)


@dataclass
class Finding:
    bug: str  # a key of BUGS
    pass_name: str
    parameters: dict[str, float | str]
    residual: float
    baseline_residual: float
    detail: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def score(self) -> float:
        return self.residual / self.baseline_residual if self.baseline_residual > 0 else 1.0

    def to_dict(self) -> dict[str, Any]:
        pattern, likely = BUGS[self.bug]
        params = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                           for k, v in self.parameters.items())
        return {
            "bug": self.bug, "pass": self.pass_name, "looks_like": pattern,
            "likely_bug": likely, "parameters": self.parameters,
            "residual": self.residual, "baseline_residual": self.baseline_residual,
            "score": self.score, "detail": self.detail,
            "summary": f"{self.pass_name}: {pattern} ({params}; residual {self.residual:.3g} "
                       f"vs {self.baseline_residual:.3g} without it): {likely}",
        }


# bug -> (what the error looks like, likely bug)
BUGS: dict[str, tuple[str, str]] = {
    "missing_inv_pi": ("ratio constant at pi", "missing 1/pi in the diffuse term"),
    "constant_factor": ("ratio constant", "a light or material term scaled by a constant"),
    "no_falloff": ("ratio proportional to r^2", "no inverse-square falloff"),
    "missing_cosine": ("ratio proportional to 1/cos(theta)", "n.l missing"),
    "missing_clamp": ("error only where n.l < 0", "missing clamp max(n.l, 0)"),
    "phong_blinn_swapped": ("highlight displaced or the wrong size: the other lobe fits",
                            "Phong and Blinn swapped"),
    "wrong_exponent": ("highlight the wrong size", "a wrong specular exponent"),
    "spot_ramp": ("spot edge too hard or too soft", "the spot ramp"),
    "silhouette_growth": ("error growing towards silhouettes",
                          "normal not renormalised after interpolation, or not taken through "
                          "the inverse transpose"),
    "normal_not_renormalised": ("shading as if the interpolated normal were unit: the model "
                                "with the raw interpolated normal fits",
                                "normal not renormalised after interpolation"),
    "normal_not_inverse_transpose": ("shading of a non-uniformly scaled object as if its "
                                     "normals went through the object's matrix",
                                     "normal not taken through the inverse transpose"),
    "normal_map_green_inverted": ("bumps lit from the wrong side: the model with the normal "
                                  "map's green negated fits", "green inverted: the normal-map "
                                  "convention (green up in the image, Mitsuba's)"),
    "cube_map_convention": ("mirror image rotated or flipped",
                            "cube-map face or axis convention"),
    "srgb_encoded": ("the test is the reference display-encoded (sRGB or gamma 1/2.2)",
                     "sRGB or gamma encoding applied to the output: write linear radiance"),
    "light_reversed": ("lit where the reference is dark: the model with the light's direction "
                       "negated fits", "the direction to the light reversed (p - light "
                       "instead of light - p, or the light's direction of travel used as l)"),
    "specular_times_cos": ("highlight dimmed toward the light's horizon: the lobe times n.l "
                           "fits", "n.l multiplied into the specular term (the model's lobe "
                           "has no n.l factor)"),
    "feature_not_implemented": ("the model with a declared feature switched off fits",
                                "a feature the shader declares (#pragma rt_features) is not "
                                "implemented"),
    "non_finite": ("NaN or infinite values in the test image",
                   "a NaN or Inf: pow of a negative base (an unclamped lobe), normalize of a "
                   "zero vector, a division by zero, sqrt or acos outside [-1, 1]"),
}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else 0.0


def _linear_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(slope, intercept, RMS residual) of y = a + p x."""
    a = np.vstack([x, np.ones_like(x)]).T
    (p, c), *_ = np.linalg.lstsq(a, y, rcond=None)
    return float(p), float(c), _rms(y - (p * x + c))


# -- the findings -----------------------------------------------------------------------------
def _ratio_findings(name: str, lq: np.ndarray, light: LightField, cos: np.ndarray) -> list[Finding]:
    out: list[Finding] = []
    base = _rms(lq)
    c = float(np.mean(lq))
    res = _rms(lq - c)
    if abs(math.exp(c) / math.pi - 1.0) < 0.02:
        out.append(Finding("missing_inv_pi", name, {"ratio": math.exp(c), "expected": math.pi},
                           res, base))
    elif abs(c) > 0.01:
        out.append(Finding("constant_factor", name, {"ratio": math.exp(c)}, res, base))
    if light.r is not None and np.ptp(np.log(light.r)) > 0.05:
        p, a, res_r = _linear_fit(np.log(light.r), lq)
        if abs(p - 2.0) < EXPONENT_MATCH:
            out.append(Finding("no_falloff", name, {"exponent_of_r": p, "expected": 2.0,
                                                    "factor": math.exp(a)}, res_r, base))
    ok = cos > 0.05
    if ok.sum() >= MIN_PIXELS and np.ptp(np.log(cos[ok])) > 0.05:
        p, a, res_c = _linear_fit(np.log(cos[ok]), lq[ok])
        if abs(p + 1.0) < EXPONENT_MATCH:
            out.append(Finding("missing_cosine", name, {"exponent_of_cos": p, "expected": -1.0,
                                                        "factor": math.exp(a)},
                               res_c, _rms(lq[ok])))
    return out


def _lobes(g: Geometry, light: LightField, normal: np.ndarray | None = None
           ) -> dict[str, np.ndarray]:
    """(H, W) the base of each model's lobe, r.v (Phong, r = reflect(-l, n)) and n.h
    (Blinn-Phong), unclamped, for ``normal`` (default the pixels' normal)."""
    n = g.normal if normal is None else normal
    cos = np.einsum("...i,...i", n, light.to_light)
    rv = np.einsum("...i,...i", 2.0 * cos[..., None] * n - light.to_light, g.view)
    h = light.to_light + g.view
    h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-30)
    return {"phong": rv, "blinn-phong": np.einsum("...i,...i", n, h)}


def _ungated_specular(scene: Scene, g: Geometry, light: LightField) -> np.ndarray:
    """(H, W, 3) ks S E max(base, 0)^shininess of each pixel's material, with no n.l gate: the
    specular term a shader adds below the light's horizon when only its diffuse n.l is
    clamped."""
    lobes = _lobes(g, light)
    out = np.zeros(g.position.shape)
    for obj in scene.objects:
        m = scene.material_of(obj)
        sel = g.ids == obj.index + 1
        if not m.has_specular or not sel.any():
            continue
        x = np.maximum(lobes[m.model][sel], 0.0)
        lobe = np.ones_like(x) if m.shininess == 0 else x ** m.shininess
        out[sel] = np.asarray(m.ks) * m.specular_norm * lobe[:, None] * light.e[sel]
    return out


def _clamp_finding(name: str, test: np.ndarray, ref: np.ndarray, interior: np.ndarray,
                   cos: np.ndarray, diffuse_signed: np.ndarray,
                   specular_ungated: np.ndarray) -> Finding | None:
    """The error lies where n.l < 0 (the reference is black there): the test below the horizon
    fitted by the terms a missing clamp leaves there, the signed diffuse kd/pi E n.l (max(n.l,
    0) missing) and the specular lobe (the lobe not zeroed where n.l <= 0), each with a fitted
    slope (1 for the bug as such)."""
    # pixels within 0.02 of the horizon (n.l at the pixel's mean normal) may have samples on
    # both sides of it: neither below nor above, they count on neither side of the share
    below = interior & (cos < -0.02)
    if below.sum() < MIN_PIXELS:
        return None
    err = np.abs(test - ref).sum(axis=-1)
    total = float(err[below].sum() + err[interior & (cos > 0.02)].sum())
    share = float(err[below].sum()) / total if total > 0 else 0.0
    if share < REGION_SHARE:
        return None
    t = test[below].ravel()
    scale = _rms(t)
    if scale == 0:
        return None
    columns = {"diffuse": diffuse_signed[below].ravel(),
               "specular": specular_ungated[below].ravel()}

    def fit(terms: tuple[str, ...]) -> tuple[float, dict[str, float]]:
        a = np.stack([columns[k] for k in terms], axis=1)
        if not (a * a).sum(axis=0).all():
            return math.inf, {}
        coef, *_ = np.linalg.lstsq(a, t, rcond=None)
        return _rms(t - a @ coef) / scale, dict(zip(terms, map(float, coef), strict=True))

    singles = {k: fit((k,)) for k in columns}
    terms = min(singles, key=lambda k: singles[k][0])
    res, slopes = singles[terms]
    both = fit(("diffuse", "specular"))
    # the second term is named only where it explains at least half of what the first leaves
    # (the diagnosis's EXPLAINS, applied to the remainder)
    if both[0] <= EXPLAINS * res:
        terms, (res, slopes) = "diffuse and specular", both
    if not math.isfinite(res):
        return None
    params: dict[str, float | str] = {"error_share_below_horizon": share,
                                      "unclamped_term": terms}
    if "diffuse" in slopes:
        params["slope_against_signed_kd_E_cos_over_pi"] = slopes["diffuse"]
    if "specular" in slopes:
        params["slope_against_ungated_ks_S_E_lobe"] = slopes["specular"]
    what = {"diffuse": "the diffuse kd/pi E n.l, negative",
            "specular": "the specular lobe, not zeroed where n.l <= 0",
            "diffuse and specular": "the signed diffuse term and the ungated specular lobe"}
    return Finding("missing_clamp", name, params, res, 1.0,
                   "the test is non-zero where the reference is black (n.l < 0): "
                   + what[terms])


def _specular_findings(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                       g: Geometry, light: LightField, cos: np.ndarray) -> list[Finding]:
    mats = {scene.material_of(o).name: scene.material_of(o) for o in scene.objects
            if (g.ids[mask] == o.index + 1).any()}
    if len(mats) != 1:
        return []  # one specular material in view: the fit has one exponent
    m = next(iter(mats.values()))
    if not m.has_specular or m.diffuse_map is not None or m.shininess <= 0:
        return []
    lit = cos > 0
    e = light.e
    diffuse = np.asarray(m.kd) / math.pi * e * np.maximum(cos, 0.0)[..., None]
    lobes = {k: np.maximum(x, 0.0) for k, x in _lobes(g, light).items()}
    spec_e = np.asarray(m.ks) * m.specular_norm * e
    sel = mask & lit
    t = test[sel]
    scale = _rms(t)
    if scale == 0 or sel.sum() < MIN_PIXELS:
        return []

    d = diffuse[sel].ravel()

    tv = t.ravel()

    def fit_joint(model: str, n: float, factor: np.ndarray | float = 1.0) -> float:
        """The residual of T = a D + b S(model, n) factor, a and b least squares."""
        s = (spec_e * np.where(lit, lobes[model] ** n * factor, 0.0)[..., None])[sel].ravel()
        if not (s * s).sum() > 0:
            a = float(tv @ d / (d @ d)) if d @ d > 0 else 0.0
            return _rms(tv - a * d) / scale
        (a, b), *_ = np.linalg.lstsq(np.stack([d, s], axis=1), tv, rcond=None)
        return _rms(tv - a * d - b * s) / scale

    def fit(model: str, n: float, factor: np.ndarray | float = 1.0) -> tuple[float, float]:
        s = (spec_e * np.where(lit, lobes[model] ** n * factor, 0.0)[..., None])[sel].ravel()
        ss = float(s @ s)
        b = float((tv - d) @ s / ss) if ss > 0 else 0.0
        return _rms(tv - d - b * s) / scale, b

    declared, _ = fit(m.model, m.shininess)
    # n.l multiplied into the lobe: the declared lobe times max(n.l, 0), its scale fitted; the
    # same two tests as the lobes' below (EXPLAINS, and again with a diffuse scale fitted)
    res_c, b_c = fit(m.model, m.shininess, np.maximum(cos, 0.0))
    cos_finding = None
    if (res_c <= EXPLAINS * declared and fit_joint(m.model, m.shininess, np.maximum(cos, 0.0))
            <= EXPLAINS * fit_joint(m.model, m.shininess)):
        cos_finding = Finding("specular_times_cos", name,
                              {"scale": b_c, "lobe": m.model, "shininess": m.shininess},
                              res_c, declared, "the test matches the declared lobe times n.l")
    best: tuple[float, str, float, float] = (declared, m.model, m.shininess, 1.0)
    for model in lobes:
        for k in range(-16, 17):
            n = m.shininess * 2.0 ** (k * EXPONENT_GRID)
            res, b = fit(model, n)
            if res < best[0]:
                best = (res, model, n, b)
    res, model, n, b = best
    # refine the exponent between the grid's neighbours (golden-section search in log n)
    lo, hi = (math.log(n) - math.log(2.0) * EXPONENT_GRID,
              math.log(n) + math.log(2.0) * EXPONENT_GRID)
    for _ in range(20):
        a1, a2 = hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo)
        if fit(model, math.exp(a1))[0] < fit(model, math.exp(a2))[0]:
            hi = a2
        else:
            lo = a1
    refined = math.exp(0.5 * (lo + hi))
    r2, b2 = fit(model, refined)
    if r2 < res:
        res, n, b = r2, refined, b2
    if cos_finding is not None and cos_finding.residual <= res:
        return [cos_finding]
    if res > EXPLAINS * declared:
        return []
    # A lobe broad enough to look like n.l (n ~ 1) fits an error of the diffuse term (no 1/pi,
    # no falloff, a gamma) better than the declared lobe while the diffuse term is held at
    # kd/pi. A specular bug leaves the diffuse term as declared: with a diffuse scale a fitted
    # too (T = a D + b S), the lobe must still explain the error (EXPLAINS) against the
    # declared lobe with its own fitted a; else the error is one a diffuse scale explains.
    if fit_joint(model, n) > EXPLAINS * fit_joint(m.model, m.shininess):
        return []
    if model != m.model and not _swap_exponent_plausible(m.model, m.shininess, n):
        return []
    params: dict[str, float | str] = {"lobe": model, "shininess": n, "scale": b,
                                      "declared_lobe": m.model,
                                      "declared_shininess": m.shininess}
    if model != m.model:
        return [Finding("phong_blinn_swapped", name, params, res, declared)]
    if abs(math.log2(n / m.shininess)) <= EXPONENT_GRID / 2:
        return []  # the declared exponent, within the grid's resolution: a fit of round-off
    return [Finding("wrong_exponent", name, params, res, declared)]


def _swap_exponent_plausible(declared_model: str, declared: float, fitted: float) -> bool:
    """Whether the other lobe fitted at ``fitted`` is what a swapped shader draws. It uses the
    other lobe with the declared exponent n, or with the exponent converted to keep the
    highlight's size: near the peak the angle between r and v is twice the angle between n and
    h, so (r.v)^n ~ (n.h)^(4n), and a Blinn lobe stands in for Phong's at 4n (a Phong lobe for
    Blinn's at n/4). Anything outside [n, 4n] (Blinn fitted) or [n/4, n] (Phong fitted), with
    half the exponent grid's step (EXPONENT_GRID) on each side, is no swap: a broader lobe
    than either fits an error elsewhere (e.g. a diffuse term the lobe soaks up)."""
    octaves = math.log2(fitted / declared)
    lo, hi = (0.0, 2.0) if declared_model == "phong" else (-2.0, 0.0)
    return lo - EXPONENT_GRID / 2 <= octaves <= hi + EXPONENT_GRID / 2


def _normal_transform_finding(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                              g: Geometry, light: LightField) -> Finding | None:
    """Normals through world_from_object M instead of its inverse transpose: the object-space
    normal is M^T n (up to length), so the bug's normal is normalize(M M^T n). Fitted where the
    objects in view are non-uniformly scaled and have constant materials."""
    from validate.scene import shapes

    bent = np.array(g.normal)
    found = False
    for obj in scene.objects:
        sel = g.ids == obj.index + 1
        m = scene.material_of(obj)
        if not (sel & mask).any():
            continue
        if m.diffuse_map is not None or m.normal_map is not None or m.bump_map is not None:
            return None
        linear = shapes.world_from_object(obj)[:3, :3]
        sv = np.linalg.svd(linear, compute_uv=False)
        if sv.max() / sv.min() < 1.05:
            continue  # a uniform scale: the two transforms give the same normal
        found = True
        nb = g.normal[sel] @ (linear @ linear.T).T
        bent[sel] = nb / np.maximum(np.linalg.norm(nb, axis=-1, keepdims=True), 1e-30)
    if not found or mask.sum() < MIN_PIXELS:
        return None
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    right = _rms(t - pass_model(scene, g, light, g.normal)[mask]) / scale
    wrong = _rms(t - pass_model(scene, g, light, bent)[mask]) / scale
    angle = np.degrees(np.arccos(np.clip(np.einsum("...i,...i", bent, g.normal)[mask], -1, 1)))
    return Finding("normal_not_inverse_transpose", name,
                   {"mean_normal_tilt_deg": float(angle.mean())}, wrong, right,
                   "the test matches the model shaded with normalize(M M^T n)")


def _renormalise_finding(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                         g: Geometry, light: LightField) -> Finding | None:
    """The interpolated normal used without renormalising: the model shaded with the raw
    interpolated normal (shorter than 1 inside triangles whose vertex normals differ) fits."""
    length = np.linalg.norm(g.normal_raw, axis=-1)
    if mask.sum() < MIN_PIXELS or float(np.mean(1.0 - length[mask])) < 1e-5:
        return None  # flat triangles: the raw normal is already unit
    for obj in scene.objects:
        m = scene.material_of(obj)
        if (g.ids[mask] == obj.index + 1).any() and (
                m.diffuse_map is not None or m.normal_map is not None or m.bump_map is not None):
            return None
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    right = _rms(t - pass_model(scene, g, light, g.normal)[mask]) / scale
    wrong = _rms(t - pass_model(scene, g, light, g.normal_raw)[mask]) / scale
    return Finding("normal_not_renormalised", name,
                   {"mean_normal_length": float(length[mask].mean()),
                    "min_normal_length": float(length[mask].min())}, wrong, right,
                   "the test matches the model shaded with the interpolated normal as it is")


_RAMPS = {
    "linear in angle (Mitsuba's)": lambda th, c: np.clip((c["cutoff_rad"] - th)
                                                         * c["inv_transition_rad"], 0, 1),
    "linear in cos": lambda th, c: np.clip((np.cos(th) - c["cos_cutoff"])
                                           / (c["cos_beam"] - c["cos_cutoff"]), 0, 1),
    "smoothstep in cos": lambda th, c: _smoothstep((np.cos(th) - c["cos_cutoff"])
                                                   / (c["cos_beam"] - c["cos_cutoff"])),
    "hard edge at the cutoff": lambda th, c: (th < c["cutoff_rad"]).astype(np.float64),
    "hard edge at the beam width": lambda th, c: (np.cos(th) >= c["cos_beam"]).astype(
        np.float64),
}


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _spot_finding(name: str, test: np.ndarray, ref: np.ndarray, interior: np.ndarray,
                  light: LightField) -> Finding | None:
    c, th = light.spot, light.spot_theta
    if c is None or th is None or c["cutoff_rad"] <= math.acos(min(c["cos_beam"], 1.0)):
        return None
    beam = math.acos(min(c["cos_beam"], 1.0))
    zone = interior & (th > beam - 1e-3) & (th < c["cutoff_rad"] * 1.25 + 1e-3)
    err = np.abs(test - ref).sum(axis=-1)
    total = float(err[interior].sum())
    share = float(err[zone].sum()) / total if total > 0 else 0.0
    if share < REGION_SHARE or zone.sum() < MIN_PIXELS:
        return None
    # The test's effective ramp: its image over the unramped model (both channels summed)
    unramped = ref.sum(axis=-1) / np.maximum(_RAMPS["linear in angle (Mitsuba's)"](th, c),
                                             1e-12)
    inside = zone & (th < c["cutoff_rad"])
    if inside.sum() < MIN_PIXELS:
        return None
    eff = test.sum(axis=-1)[inside] / np.maximum(unramped[inside], 1e-30)
    fits = {k: _rms(eff - f(th[inside], c)) for k, f in _RAMPS.items()}
    best = min(fits, key=fits.__getitem__)
    base = fits["linear in angle (Mitsuba's)"]
    return Finding("spot_ramp", name, {"error_share_in_transition": share,
                                       "best_ramp": best},
                   fits[best], base, "ramp residuals: " + ", ".join(
                       f"{k} {v:.3g}" for k, v in fits.items()))


def _silhouette_finding(name: str, lq: np.ndarray, nv: np.ndarray) -> Finding | None:
    e = np.abs(lq)
    outer, inner = nv < 0.4, nv > 0.8
    if outer.sum() < MIN_PIXELS or inner.sum() < MIN_PIXELS:
        return None
    ratio = float(e[outer].mean() / max(e[inner].mean(), 1e-30))
    ok = e > 0
    if ratio < 3.0 or ok.sum() < MIN_PIXELS:
        return None
    p, _, res = _linear_fit(np.log(1.0 / np.maximum(nv[ok], 1e-6)), np.log(e[ok]))
    if p <= 0.5:
        return None
    base = _rms(np.log(e[ok]) - np.mean(np.log(e[ok])))
    return Finding("silhouette_growth", name, {"growth_exponent_of_1_over_nv": p,
                                               "error_ratio_rim_to_centre": ratio},
                   res, base)


def _green_finding(scene: Scene, spec: Any, test: np.ndarray, mask: np.ndarray
                   ) -> Finding | None:
    """The normal map read with the other green convention: rt_shading's own model with the
    map's green negated (``RenderOptions.flip_normal_map_green``) against the test, where the
    model as specified (rt_shading's pass) fits worse."""
    import rt_shading
    from rt_shading.passes import raster_options_for

    if not any(scene.material_of(o).normal_map is not None for o in scene.objects):
        return None
    if mask.sum() < MIN_PIXELS:
        return None
    options = raster_options_for(spec)
    right = rt_shading.render(scene, options).rgb[mask]
    flipped = rt_shading.render(scene, replace(options, flip_normal_map_green=True)).rgb[mask]
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    return Finding("normal_map_green_inverted", spec.name, {"green": "negated"},
                   _rms(t - flipped) / scale, _rms(t - right) / scale,
                   "the test matches the model with the normal map's green channel negated")


def _reversed_finding(scene: Scene, name: str, test: np.ndarray, good: np.ndarray,
                      g: Geometry, light: LightField) -> Finding | None:
    """The direction to the light negated: the model with -l (the same irradiance) against the
    model as specified, over every judged pixel (the two light different pixels, so the
    fitted region is not only where the reference is lit). Point and directional lights (a
    spot's ramp would be taken at the reversed direction too); constant materials."""
    if light.spot is not None or good.sum() < MIN_PIXELS:
        return None
    for obj in scene.objects:
        m = scene.material_of(obj)
        if (g.ids[good] == obj.index + 1).any() and (
                m.diffuse_map is not None or m.normal_map is not None or m.bump_map is not None):
            return None
    flipped = LightField(-light.to_light, light.r, light.e, light.e_unramped)
    wrong = pass_model(scene, g, flipped, g.normal)[good]
    right = pass_model(scene, g, light, g.normal)[good]
    if (wrong.sum(-1) > 0).sum() < MIN_PIXELS:
        return None  # the reversed light reaches no pixel: a black test could be anything
    t = test[good]
    scale = max(_rms(t), _rms(right))
    if scale == 0:
        return None
    return Finding("light_reversed", name, {"direction_to_light": "negated"},
                   _rms(t - wrong) / scale, _rms(t - right) / scale,
                   "the test matches the model lit from the opposite direction")


_FEATURES = {  # feature -> (the material field, its value switched off)
    "two_sided": ("two_sided", False),
    "normal_map": ("normal_map", None),
    "bump_map": ("bump_map", None),
}


def _feature_findings(scene: Scene, spec: Any, test: np.ndarray, good: np.ndarray
                      ) -> list[Finding]:
    """A declared feature not implemented: rt_shading's model of the pass with the feature
    switched off in every material (one-sided, no normal map, no bump map) against the model
    as specified, over every judged pixel (a one-sided back side is black, so the test may be
    black where the reference is not)."""
    import rt_shading
    from rt_shading.passes import raster_options_for

    if good.sum() < MIN_PIXELS:
        return []
    out = []
    options = raster_options_for(spec)
    right: np.ndarray | None = None
    for feature, (attr, off) in _FEATURES.items():
        if not any(getattr(m, attr) not in (None, False) for m in scene.materials.values()):
            continue
        if right is None:
            right = np.asarray(rt_shading.render(scene, options).rgb, np.float64)[good]
        without = replace(scene, materials={k: replace(m, **{attr: off})
                                            for k, m in scene.materials.items()})
        wrong = np.asarray(rt_shading.render(without, options).rgb, np.float64)[good]
        t = test[good]
        scale = max(_rms(t), _rms(right))
        if scale == 0:
            continue
        out.append(Finding("feature_not_implemented", spec.name, {"feature": feature},
                           _rms(t - wrong) / scale, _rms(t - right) / scale,
                           f"the test matches the model without {feature}"))
    return out


def _axis_maps() -> list[tuple[str, np.ndarray]]:
    out = []
    for perm in permutations(range(3)):
        for signs in product((1.0, -1.0), repeat=3):
            a = np.zeros((3, 3))
            for row, (col, s) in enumerate(zip(perm, signs, strict=True)):
                a[row, col] = s
            label = "(" + ", ".join(("-" if s < 0 else "") + "xyz"[col]
                                    for col, s in zip(perm, signs, strict=True)) + ")"
            out.append((label, a))
    return out


def _cube_finding(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                  g: Geometry) -> Finding | None:
    from validate.scene.environments import environment_latlong, sample_latlong

    env = scene.environment
    if env is None or mask.sum() < MIN_PIXELS:
        return None
    latlong = environment_latlong(env)
    cos_nv = np.einsum("...i,...i", g.normal, g.view)
    r = (2.0 * cos_nv[..., None] * g.normal - g.view)[mask]
    kr = per_object(scene, g.ids, lambda m: m.kr)[mask]
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    fits = {}
    for label, a in _axis_maps():
        pred = kr * sample_latlong(latlong, r @ a.T) * env.scale
        fits[label] = _rms(t - pred) / scale
    best = min(fits, key=fits.__getitem__)
    identity = fits["(x, y, z)"]
    if best == "(x, y, z)" or fits[best] > EXPLAINS * identity:
        return None
    return Finding("cube_map_convention", name, {"lookup_direction": best}, fits[best],
                   identity, "the test's reflection matches env(A r) with A = " + best)


def _srgb_unclipped(x: np.ndarray) -> np.ndarray:
    high = 1.055 * np.power(np.maximum(x, SRGB_LINEAR_MAX), 1.0 / 2.4) - 0.055
    return np.where(x > SRGB_LINEAR_MAX, high, 12.92 * x)


_ENCODINGS = {
    "sRGB, clipped to [0, 1]": lambda x: np.asarray(linear_to_srgb(x), np.float64),
    "sRGB curve, unclipped": _srgb_unclipped,
    "gamma 1/2.2": lambda x: np.power(np.maximum(x, 0.0), 1.0 / 2.2),
}


def _encoding_finding(name: str, test: np.ndarray, ref: np.ndarray, mask: np.ndarray
                      ) -> Finding | None:
    """The output display-encoded: T = encode(R) for an sRGB or gamma curve, where T = R (the
    model as specified) fits worse. Each pass is one program's output, so each is encoded on
    its own."""
    if mask.sum() < MIN_PIXELS:
        return None
    t, r = test[mask], ref[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    fits = {k: _rms(t - f(r)) / scale for k, f in _ENCODINGS.items()}
    best = min(fits, key=fits.__getitem__)
    return Finding("srgb_encoded", name, {"encoding": best}, fits[best], _rms(t - r) / scale,
                   "encoding residuals: " + ", ".join(f"{k} {v:.3g}" for k, v in fits.items()))


def _nonfinite_finding(scene: Scene, name: str, test: np.ndarray, interior: np.ndarray,
                       g: Geometry, light: LightField | None) -> Finding | None:
    """Where the test's NaN / Inf pixels lie: below the light's horizon (n.l <= 0), or where
    the specular lobe's base (r.v or n.h of the declared model) is <= 0, the places an
    unguarded pow, division or normalize breaks."""
    bad = ~np.isfinite(test).all(-1)  # anywhere: the pass's metrics count them all
    if not bad.any():
        return None
    params: dict[str, float | str] = {"nonfinite_pixels": float(bad.sum()),
                                      "in_interior": float((bad & interior).sum())}
    bad &= g.ids > 0  # where the geometry is known
    if light is not None and bad.any():
        cos = np.einsum("...i,...i", g.normal, light.to_light)
        params["share_where_n_dot_l_le_0"] = float((bad & (cos <= 0)).sum() / bad.sum())
        rv = np.einsum("...i,...i", 2.0 * cos[..., None] * g.normal - light.to_light, g.view)
        h = light.to_light + g.view
        h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-30)
        base = np.full(cos.shape, np.nan)
        for obj in scene.objects:
            m = scene.material_of(obj)
            if m.has_specular:
                sel = g.ids == obj.index + 1
                base[sel] = (np.einsum("...i,...i", g.normal, h) if m.model == "blinn-phong"
                             else rv)[sel]
        if np.isfinite(base[bad]).any():
            params["share_where_lobe_base_le_0"] = float((bad & (base <= 0)).sum() / bad.sum())
    return Finding("non_finite", name, params, 0.0, 1.0,
                   "the test has non-finite pixels where the reference is finite")


# -- the whole scene --------------------------------------------------------------------------
def diagnose(scene: Scene, passes: dict[str, Any], interior: np.ndarray | None,
             tolerance: Any = None) -> list[dict[str, Any]]:
    """Findings for the failing model passes of a scene (``validate.runner.PassResult`` per
    name), the most likely first (see the module doc)."""
    failing = [p for p in passes.values() if _fails(p, tolerance)]
    if not failing or interior is None:
        return []
    g = geometry(scene)
    findings: list[Finding] = []
    for p in failing:
        test = np.asarray(p.raster_rgb, np.float64)
        ref = np.asarray(p.reference.rgb, np.float64)
        if p.metrics.nonfinite_test:
            light = (light_field(scene, p.spec.light_index, g) if p.spec.kind == "delta"
                     else None)
            f = _nonfinite_finding(scene, p.spec.name, test, interior, g, light)
            findings.extend([f] if f else [])
            if not _fails(p, tolerance, finite=True):
                continue  # the finite pixels agree: a fit would only chase round-off
        good = interior & np.isfinite(test).all(-1) & np.isfinite(ref).all(-1)
        if g.normal_agreement is not None:
            good &= g.normal_agreement >= NORMAL_AGREEMENT_MIN
        t_sum, r_sum = test.sum(-1), ref.sum(-1)
        floor = 1e-3 * float(r_sum[good].max()) if good.any() else 0.0
        mask = good & (r_sum > floor) & (t_sum > 0)
        f = _encoding_finding(p.spec.name, test, ref, mask)
        findings.extend([f] if f else [])
        if p.spec.kind in ("delta", "reflection"):
            f = _green_finding(scene, p.spec, test, mask)
            findings.extend([f] if f else [])
        if p.spec.kind in ("delta", "ambient", "reflection"):
            findings.extend(_feature_findings(scene, p.spec, test, good))
        if p.spec.kind == "reflection":
            f = _cube_finding(scene, p.spec.name, test, mask, g)
            findings.extend([f] if f else [])
            continue
        if p.spec.kind != "delta":
            continue
        light = light_field(scene, p.spec.light_index, g)
        cos = np.einsum("...i,...i", g.normal, light.to_light)
        kd = per_object(scene, g.ids, lambda m: m.kd)
        diffuse_signed = kd / math.pi * light.e * cos[..., None]
        # before the lit pixels are counted: a pass whose reference is black (a light below
        # every surface) can fail by this alone
        f = _clamp_finding(p.spec.name, test, ref, good, cos, diffuse_signed,
                           _ungated_specular(scene, g, light))
        findings.extend([f] if f else [])
        f = _reversed_finding(scene, p.spec.name, test, good, g, light)
        findings.extend([f] if f else [])
        if mask.sum() < MIN_PIXELS:
            continue
        lq = np.log(t_sum[mask] / r_sum[mask])
        nv = np.einsum("...i,...i", g.normal, g.view)[mask]
        if _rms(lq) > 0:
            findings.extend(_ratio_findings(p.spec.name, lq, masked(light, mask), cos[mask]))
        for f in (_spot_finding(p.spec.name, test, ref, good, light),
                  _silhouette_finding(p.spec.name, lq, nv) if _rms(lq) > 0 else None):
            if f is not None:
                findings.append(f)
        findings.extend(_specular_findings(scene, p.spec.name, test, mask, g, light, cos))
        for f in (_normal_transform_finding(scene, p.spec.name, test, mask, g, light),
                  _renormalise_finding(scene, p.spec.name, test, mask, g, light)):
            findings.extend([f] if f else [])
    findings = [f for f in findings if f.score <= EXPLAINS]
    findings.sort(key=lambda f: f.score)
    return [f.to_dict() for f in findings]


def _fails(p: Any, tolerance: Any, finite: bool = False) -> bool:
    """Whether pass ``p`` fails ``tolerance``; ``finite``: by its finite pixels alone."""
    m = p.metrics
    if m.nonfinite and not finite:
        return True
    rel_mae = tolerance.rel_mae if tolerance is not None else 1e-3
    max_rel = tolerance.max_rel if tolerance is not None else 1e-2
    return bool(m.rel_mae > rel_mae or m.max_rel > max_rel)
