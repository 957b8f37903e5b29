"""The diagnosis's findings about the specular lobe (``validate.judge.diagnosis`` has the table
of findings): the base of each model's lobe per pixel, the lobe a shader adds below the light's
horizon (fitted by ``missing_clamp``, in ``findings_lighting``), and the test fitted by the
declared lobe, the other lobe and other exponents (``phong_blinn_swapped``, ``wrong_exponent``)
and by the declared lobe times n.l (``specular_times_cos``); the model with the lobe's base or
the view vector computed another way (``phong_reflect_sign``, ``half_vector_not_normalised``,
``view_from_origin``).

Arrays as in ``validate.judge.diagnosis``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from validate.judge.diagnosis_common import (
    EXPLAINS,
    EXPONENT_GRID,
    MIN_PIXELS,
    Finding,
    _rms,
)
from validate.judge.pixel_geometry import Geometry, LightField, pass_model
from validate.scene.model import Material, Scene

FLOAT32_MAX = float(np.finfo(np.float32).max)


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


def _ungated_specular(scene: Scene, g: Geometry, light: LightField,
                      lobes: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """(H, W, 3) ks S E max(base, 0)^shininess of each pixel's material, with no n.l gate: the
    specular term a shader adds below the light's horizon when only its diffuse n.l is
    clamped. ``lobes``: each model's base (default ``_lobes(g, light)``)."""
    lobes = _lobes(g, light) if lobes is None else lobes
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


def _specular_findings(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                       g: Geometry, light: LightField, cos: np.ndarray) -> list[Finding]:
    mats = {scene.material_of(o).name: scene.material_of(o) for o in scene.objects
            if (g.ids[mask] == o.index + 1).any()}
    specular = [k for k, x in mats.items() if x.has_specular]
    if len(specular) != 1 and len(mats) != 1:
        # one specular material in view: the fit has one exponent. With several, only the
        # highlight's scale is fitted, each material's on its own objects (the slips' factors
        # differ with the exponent and the model)
        out = []
        for material in specular:
            own = mask & np.isin(g.ids, [o.index + 1 for o in scene.objects
                                         if scene.material_of(o).name == material])
            for f in _specular_findings(scene, name, test, own, g, light, cos):
                if f.bug == "specular_factor":
                    f.parameters["material"] = material
                    out.append(f)
        return out
    m = mats[specular[0]] if len(specular) == 1 else next(iter(mats.values()))
    # the fit over that material's objects alone: a diffuse-only floor beside a glossy ball
    # has no lobe to fit, and its own kd would be read as the ball's
    mask = mask & np.isin(g.ids, [o.index + 1 for o in scene.objects
                                  if scene.material_of(o).name == m.name])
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
    # the declared lobe at the declared exponent with its scale fitted (T = D + c S)
    s_declared = (spec_e * np.where(lit, lobes[m.model] ** m.shininess, 0.0)[..., None]
                  )[sel].ravel()
    s_reflected = None
    if m.model == "phong":  # the lobe of reflect(l, n): base -r.v
        s_reflected = (spec_e * np.where(lit, np.maximum(-_lobes(g, light)["phong"], 0.0)
                                         ** m.shininess, 0.0)[..., None])[sel].ravel()
    factor = _factor_finding(name, m, tv, d, s_declared, scale, declared, s_reflected)
    if factor is not None and abs(factor.parameters["scale"]) <= NO_LOBE:  # type: ignore[arg-type]
        # no highlight at all: every lobe and exponent fits it alike (at scale 0)
        return [factor]
    keep = [factor] if factor is not None else []
    if res > EXPLAINS * declared:
        return keep
    # A lobe broad enough to look like n.l (n ~ 1) fits an error of the diffuse term (no 1/pi,
    # no falloff, a gamma) better than the declared lobe while the diffuse term is held at
    # kd/pi. A specular bug leaves the diffuse term as declared: with a diffuse scale a fitted
    # too (T = a D + b S), the lobe must still explain the error (EXPLAINS) against the
    # declared lobe with its own fitted a; else the error is one a diffuse scale explains.
    if fit_joint(model, n) > EXPLAINS * fit_joint(m.model, m.shininess):
        return keep
    if model != m.model and not _swap_exponent_plausible(m.model, m.shininess, n):
        return keep
    params: dict[str, float | str] = {"lobe": model, "shininess": n, "scale": b,
                                      "declared_lobe": m.model,
                                      "declared_shininess": m.shininess}
    if model != m.model:
        return [Finding("phong_blinn_swapped", name, params, res, declared)]
    if abs(math.log2(n / m.shininess)) <= EXPONENT_GRID / 2:
        return keep  # the declared exponent, within the grid's resolution: a fit of round-off
    return [Finding("wrong_exponent", name, params, res, declared)]


# |c| at or below which the fitted highlight scale is "no highlight" (``specular_factor``)
NO_LOBE = 0.05
# A specular bug leaves the diffuse term as declared: with a diffuse scale a fitted beside c
# (T = a D + c S), a lies within this of 1 (float32 round-off and the pixel-mean geometry, a
# second-order error of the footprint, are far below it); a diffuse error (no 1/pi, a gamma)
# moves a itself. The same 2 % names a factor among the candidates (``missing_inv_pi``'s match)
FACTOR_MATCH_REL = 0.02


def _factor_candidates(m: Material) -> dict[str, float]:
    """The constants a specular term scaled by mistake is typically off by, for material
    ``m``: c = the shader's S ks / (the declared S ks)."""
    n = m.shininess
    phong_norm, blinn_norm = (n + 2.0) / (2.0 * math.pi), (n + 8.0) / (8.0 * math.pi)
    s = m.specular_norm
    out = {"ks doubled": 2.0, "ks halved": 0.5,
           "S (specular_norm) left out": 1.0 / s, "S applied twice": s}
    if m.normalized:
        out["the normalisation missing (1/pi for a normalized material)"] = (1.0 / math.pi) / s
        other = phong_norm if m.model == "blinn-phong" else blinn_norm
        out["the other model's normalisation"] = other / s
    else:
        out["the normalisation (n + 2) / (2 pi) applied to a material that is not "
            "normalized"] = phong_norm / s
        out["the normalisation (n + 8) / (8 pi) applied to a material that is not "
            "normalized"] = blinn_norm / s
    return out


def _factor_finding(name: str, m: Material, tv: np.ndarray, d: np.ndarray, s: np.ndarray,
                    scale: float, declared: float, s_reflected: np.ndarray | None
                    ) -> Finding | None:
    """``specular_factor``: T = D + c S, the declared lobe at the declared exponent scaled by c
    with the diffuse term as declared (D, S: the flattened lit pixels' kd/pi E n.l and
    ks S E lobe; ``declared``: the residual of that fit, relative to ``scale``). Named where it
    explains the error of the model as specified (c = 1; EXPLAINS) and a diffuse scale fitted
    beside it stays at 1. The known slips c matches are listed; where several match (at n = 2
    the Phong normalisation is 2: ks doubled alike) all are. c ~ 0 is no highlight at all;
    for Phong, reflect(l, n) in place of reflect(-l, n) draws exactly that where -r.v <= 0 on
    every lit pixel (its lobe ``s_reflected``, ks S E max(-r.v, 0)^n, is then 0), and nearly
    that where its rim lobe is faint: it is named beside "no specular term" where D + that
    lobe fits the test at least as well as D alone does, within the factor 1 / EXPLAINS
    (``phong_reflect_sign`` needs it to fit better than D alone by EXPLAINS)."""
    ss = float(s @ s)
    if ss == 0 or scale == 0:
        return None
    c = float((tv - d) @ s / ss)
    one = _rms(tv - d - s) / scale
    if abs(c - 1.0) <= FACTOR_MATCH_REL or not declared <= EXPLAINS * one:
        # within 2 % of 1 it is the declared scale (a fit of round-off and pixel-mean geometry)
        return None
    (a, _), *_ = np.linalg.lstsq(np.stack([d, s], axis=1), tv, rcond=None)
    if (d @ d) > 0 and abs(float(a) - 1.0) > FACTOR_MATCH_REL:
        return None  # the diffuse term is off too: a diffuse error, not the highlight's scale
    params: dict[str, float | str] = {"scale": c, "lobe": m.model, "shininess": m.shininess}
    if abs(c) <= NO_LOBE:
        what = ["the specular term not added (ks or the lobe zero)"]
        if s_reflected is not None:
            exact = not (s_reflected != 0).any()
            if exact or _rms(tv - d - s_reflected) / scale <= declared / EXPLAINS:
                what.append("reflect(l, n) in place of reflect(-l, n), or the view vector "
                            "reversed in the lobe (both give the base -r.v, "
                            + ("<= 0 on every lit pixel here: that lobe is 0)" if exact else
                               "whose faint lobe at the rim fits about as well)"))
        params["matches"] = "no highlight: " + "; or ".join(what)
        return Finding("specular_factor", name, params, declared, one,
                       "the test has no highlight: the diffuse term alone fits")
    matches = [k for k, v in _factor_candidates(m).items()
               if abs(c / v - 1.0) <= FACTOR_MATCH_REL]
    named = " or ".join(matches) if matches else "none of the usual slips"
    if len(matches) > 1:
        named += " (these give the same factor here: the image cannot tell them apart)"
    params["matches"] = named
    return Finding("specular_factor", name, params, declared, one,
                   f"the test matches the declared lobe scaled by {c:.4g}")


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


def _lobe_variant_findings(scene: Scene, name: str, test: np.ndarray, good: np.ndarray,
                           g: Geometry, light: LightField) -> list[Finding]:
    """The lobe's base or the view vector computed another way: the model image with it
    against the model as specified, over every judged pixel (the bug's highlight may lie where
    the reference's does not): r = reflect(l, n), the Phong base -r.v (``phong_reflect_sign``);
    h = l + v not normalised, the Blinn base n.l + n.v (``half_vector_not_normalised``, above 1
    so pow grows without bound); v = normalize(-p), the view from the world's origin, not
    the camera (``view_from_origin``). Constant materials, a specular one in view."""
    mats = [scene.material_of(o) for o in scene.objects if (g.ids[good] == o.index + 1).any()]
    if (good.sum() < MIN_PIXELS or any(m.has_maps for m in mats)
            or not any(m.has_specular for m in mats)):
        return []
    right = pass_model(scene, g, light, g.normal)
    lobes = _lobes(g, light)
    cos = np.einsum("...i,...i", g.normal, light.to_light)
    nv = np.einsum("...i,...i", g.normal, g.view)
    lit = ((cos > 0) & (nv > 0))[..., None]  # pass_model's gates
    declared = _ungated_specular(scene, g, light, lobes)
    models = {m.model for m in mats if m.has_specular}
    variants: dict[str, tuple[dict[str, float | str], dict[str, np.ndarray]]] = {}
    if "phong" in models:
        variants["phong_reflect_sign"] = ({"r": "reflect(l, n)"},
                                          {**lobes, "phong": -lobes["phong"]})
    if "blinn-phong" in models:
        variants["half_vector_not_normalised"] = ({"h": "l + v"},
                                                  {**lobes, "blinn-phong": cos + nv})
    with np.errstate(over="ignore", invalid="ignore"):
        wrongs = {bug: right + np.where(lit, _ungated_specular(scene, g, light, lobe) - declared,
                                        0.0)
                  for bug, (_, lobe) in variants.items()}
        origin = np.linalg.norm(g.position, axis=-1, keepdims=True)
        if np.linalg.norm(scene.camera.position) > 0 and (origin[good] > 0).all():
            variants["view_from_origin"] = ({"v": "normalize(-p)"}, lobes)
            wrongs["view_from_origin"] = pass_model(
                scene, replace(g, view=-g.position / np.maximum(origin, 1e-30)), light, g.normal)
    no_lobe = right - np.where(lit, declared, 0.0)
    out = []
    for bug, (params, _) in variants.items():
        # where the variant leaves float32's range the shader's pixel is Inf, not judged here
        sel = good & (np.abs(wrongs[bug]) <= FLOAT32_MAX).all(-1)
        t, wrong = test[sel], wrongs[bug][sel]
        scale = max(_rms(t), _rms(right[sel]))
        # the variant must light the pixels and explain the test better than a black image
        # does (as ``light_reversed``: the view from an origin inside the object is black),
        # and better than the model without its lobe (EXPLAINS each): a variant whose lobe
        # misses the pixels in view "fits" a test whose highlight is too weak or too narrow
        res = _rms(t - wrong)
        if (sel.sum() < MIN_PIXELS or scale == 0 or (wrong.sum(-1) > 0).sum() < MIN_PIXELS
                or res > EXPLAINS * _rms(t) or res > EXPLAINS * _rms(t - no_lobe[sel])):
            continue
        out.append(Finding(bug, name, params, res / scale,
                           _rms(t - right[sel]) / scale,
                           f"the test matches the model with {next(iter(params.values()))}"))
    return out


def _view_reversed_finding(scene: Scene, name: str, test: np.ndarray, good: np.ndarray,
                           g: Geometry, light: LightField | None) -> Finding | None:
    """The view vector reversed (v = p - eye): the model of a delta pass (``light``) or the
    ambient pass (None) with -v for v, over every judged pixel. Its n.v > 0 test then passes
    where the viewer is below the normal: a one-sided back side in view is shaded, a surface
    facing the camera is black, and ``two_sided`` turns n away from the camera. The lobe uses
    -v too (for Phong without the n.v test that is ``phong_reflect_sign``'s -r.v). Where every
    surface in view faces the camera, that model is black, and so is the test: named then
    with the word that nothing written fits alike. Constant materials."""
    if good.sum() < MIN_PIXELS:
        return None
    mats = [scene.material_of(o) for o in scene.objects if (g.ids[good] == o.index + 1).any()]
    if any(m.has_maps for m in mats):
        return None
    # g.normal is turned toward the viewer on two-sided materials already (the model's flip);
    # with v reversed the shader turns it away from the camera
    two = per_object_flag(scene, g.ids, lambda m: m.two_sided)
    n_right = g.normal
    n_wrong = np.where(two[..., None], -g.normal, g.normal)
    reversed_view = replace(g, view=-g.view)
    if light is not None:
        right = pass_model(scene, g, light, n_right)
        wrong = pass_model(scene, reversed_view, light, n_wrong)
    else:
        la = sum((np.asarray(x.radiance, np.float64) for x in scene.lights
                  if x.type == "ambient"), np.zeros(3))
        ka = np.zeros(g.position.shape)
        for obj in scene.objects:
            ka[g.ids == obj.index + 1] = np.asarray(scene.material_of(obj).ka, np.float64)
        right = ka * la * (np.einsum("...i,...i", n_right, g.view) > 0)[..., None]
        wrong = ka * la * (np.einsum("...i,...i", n_wrong, -g.view) > 0)[..., None]
    t, right, wrong = test[good], right[good], wrong[good]
    scale = max(_rms(t), _rms(right))
    if scale == 0 or _rms(right) == 0:
        return None
    # as ``light_reversed``: better than a black image (EXPLAINS); a black test is fitted by a
    # black model only exactly
    if _rms(t - wrong) > EXPLAINS * _rms(t):
        return None
    params: dict[str, float | str] = {"v": "p - eye"}
    if _rms(wrong) == 0:
        params["test"] = ("black, as is that model (it shades nothing in view: every "
                          "surface there faces the camera, or faces away from the light too): "
                          "or nothing is written at all")
    return Finding("view_reversed", name, params, _rms(t - wrong) / scale,
                   _rms(t - right) / scale, "the test matches the model with v = p - eye")


def per_object_flag(scene: Scene, ids: np.ndarray, value: Callable[[Material], bool]
                    ) -> np.ndarray:
    """(H, W) bool: ``value(material)`` of each pixel's object (False on the background)."""
    out = np.zeros(ids.shape, bool)
    for obj in scene.objects:
        if value(scene.material_of(obj)):
            out |= ids == obj.index + 1
    return out
