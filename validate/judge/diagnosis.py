"""What a failing pass's error looks like, and the bug that likely made it (issue 12).

``diagnose(scene, passes, interior, tolerance)`` looks at each failing model pass's image pair
(the renderer under test against the reference) and fits the ratio test / reference, or the test
image itself, against a list of models, each the signature of a classic shading bug:

| finding | model fitted | the bug it points to |
|---|---|---|
| ``missing_inv_pi`` | log(T/R) = c, c = log(pi); where a highlight is in view, T = pi R (``term`` "whole light") against T = R + (pi - 1) kd/pi E max(n.l, 0) (``term`` "diffuse"), the one fitting better by EXPLAINS; else ``term`` "cannot tell" | the diffuse term lacks 1/pi, or the light's irradiance is multiplied by pi |
| ``constant_factor`` | log(T/R) = c, c != 0 (also in the ambient and reflection passes); where r varies too little to resolve an exponent, ``or_falloff`` names the exponent (factor 1) the same ratio gives | a light or material scaled by exp(c) |
| ``no_falloff`` | log(T/R) = a + p log r, p = 2; ``and_missing_inv_pi`` where the factor exp(a) is pi (within 0.05 in log) | no inverse-square falloff (and, at the factor pi, no 1/pi) |
| ``missing_cosine`` | log(T/R) = a + p log(n.l), p = -1 | n.l missing in the diffuse term |
| ``light_not_normalised`` | log(T/R) = a + p log r, p = 1, a = 0 | l = light - p not normalised |
| ``falloff_exponent`` | log(T/R) = a + p log r, p free, 0 < abs(p) <= 0.5, a = 0, the ratio varying beyond a constant by over 1e-3 | the falloff 1 / r^(2 - p) (pow(r2, -1.025), r^-1.9) |
| ``attenuation_polynomial`` | R/T = kc / r^2 + kl / r + kq, kc and (kl, kq) both > 0 | 1 / (kc + kl r + kq r^2) in place of 1 / r^2 |
| ``missing_clamp`` | the error lies where n.l < 0, fitted by the signed diffuse term and the ungated lobe | max(n.l, 0) missing, or the lobe not zeroed there |
| ``phong_blinn_swapped`` | T = D + b S(lobe', n') with the other lobe fitting best | Phong and Blinn swapped |
| ``wrong_exponent`` | the same with n' != shininess | a wrong specular exponent |
| ``specular_factor`` | T = D + c S(declared lobe, declared n), c != 1, a diffuse scale fitted beside it staying 1 (per material where several are in view) | ks or S applied wrongly; c ~ 0: no highlight (the term missing, or reflect(l, n) where -r.v < 0 in view) |
| ``spot_ramp`` | the error lies in the spot's transition; the effective ramp f_T = f T/R fitted by candidate ramps | the ramp |
| ``spot_angle_units`` | the same, Mitsuba's ramp with degrees(theta) or radians(cutoff) fitting best | degrees and radians mixed |
| ``silhouette_growth`` | log abs(log(T/R)) = a + p log(1/(n.v)), p > 0 | normal not renormalised, or not through the inverse transpose |
| ``normal_not_renormalised`` | T = the model shaded with the raw interpolated normal | the normal not renormalised |
| ``normal_not_inverse_transpose`` | T = the model shaded with normalize(M M^T n) | normals through M, not its inverse transpose |
| ``normal_map_green_inverted`` | T = rt_shading's model with the map's green negated | green inverted (normal-map convention) |
| ``normal_map_not_decoded`` | T = rt_shading's model with the map's rgb as the normal | no * 2 - 1 decode |
| ``texture_v_flipped`` | T = rt_shading's model with the maps looked up at (u, 1 - v) | the uv convention |
| ``uv_scale_ignored`` | T = rt_shading's model with the mapped objects' uv_scale 1 (or squared) | texture(map, v_uv): uv_scale not applied (or applied twice) |
| ``diffuse_map_decoded_twice`` | T = rt_shading's model with pow(texel, 2.2) | a linear map decoded again |
| ``diffuse_map_not_decoded`` | T = rt_shading's model with the PNG map's sRGB values as albedo | no sRGB decode of the map |
| ``vertex_normal_not_normalised`` | T = rt_shading's model with the vertex normals not unit | normalised only per pixel |
| ``cube_map_convention`` | T = kr env(A r) for the 48 signed axis permutations A, A != I | a cube-map face or axis convention |
| ``srgb_encoded`` | T = encode(R), sRGB (clipped or not) or gamma 1/2.2 | sRGB / gamma applied to the output |
| ``output_clamped`` | T = min(R, 1) where R exceeds 1, fitting at least as well as the encodings | the output clamped to [0, 1] |
| ``light_reversed`` | T = the model with the direction to the light negated (point, directional) | l reversed |
| ``spot_axis_reversed`` | T = the model with the spot's ramp at pi - theta (black where that cone meets nothing in view: said so) | dot(l, axis) for dot(-l, axis) |
| ``view_reversed`` | T = the model with v = p - eye (its n.v test, its lobe, the two-sided flip; delta and ambient passes; black where every surface faces the camera: said so) | v = p - eye |
| ``back_facing_not_black`` | the error lies where the visible surface has n.v < 0; the near surface shaded without the n.v test fitted there, else what lies behind | a discard where n.v <= 0, or the n.v test missing |
| ``specular_times_cos`` | T = D + b S n.l, the declared lobe times n.l | n.l in the specular term |
| ``phong_reflect_sign`` | T = the model with the Phong base -r.v | reflect(l, n) for reflect(-l, n) |
| ``half_vector_not_normalised`` | T = the model with the Blinn base n.(l + v) | h = l + v |
| ``view_from_origin`` | T = the model with v = normalize(-p) | the view from the world origin |
| ``feature_not_implemented`` | T = rt_shading's model with ``two_sided``, the normal map or the bump map switched off | a declared feature not implemented |
| ``holes`` | T = R j / k^2 on pixels a shared triangle edge crosses (j samples hit), T = R elsewhere, leaving at most 0.2 of the error | rays slipping between triangles |
| ``non_finite`` | where the test's NaN / Inf pixels lie (n.l <= 0, the lobe's base <= 0, n.(l + v)^n > float32's max) | an unguarded pow, division, normalize, sqrt or acos; pow overflowing |

The images decide: geometry per pixel (world position and interpolated normal, rendered by
rt_shading's ``position`` / ``normal`` fill programs over the scene's meshes, the normal turned
toward the viewer on two-sided materials as the model turns it) and the scene's
lights and materials give the models their variables; no shader source is read. A finding
carries its fitted parameter(s), the residual of its fit and the residual of the no-bug model
(``baseline_residual``), both as RMS over the pixels fitted (of log(T/R) for the ratio models,
of T relative to the RMS of T for the image models). Findings are sorted by
residual / baseline_residual, the most likely first; a model that explains less than half of
the error (ratio above ``EXPLAINS``) is not reported.

Arrays: images (H, W, 3) float32 linear radiance, row 0 = top; masks (H, W) bool.

Where the code lies: this module runs the findings over a scene's failing passes
(``diagnose``) and picks the pixels they fit (``NORMAL_AGREEMENT_MIN``); ``Finding``, ``BUGS``,
the thresholds and the fitting helpers are in ``validate.judge.diagnosis_common`` (and
importable from here); the findings are in ``findings_lighting`` (the light and the diffuse
term: ``missing_inv_pi``, ``constant_factor``, ``no_falloff``, ``falloff_exponent``,
``missing_cosine``, ``attenuation_polynomial``,
``missing_clamp``, ``spot_ramp``, ``spot_angle_units``, ``light_reversed``,
``spot_axis_reversed``), ``findings_lobes`` (the specular lobe and the view:
``phong_blinn_swapped``, ``wrong_exponent``, ``specular_factor``, ``specular_times_cos``,
``phong_reflect_sign``, ``half_vector_not_normalised``, ``view_from_origin``,
``view_reversed``), ``findings_geometry`` (the normal and what is looked up with it:
``back_facing_not_black``,
``silhouette_growth``, ``normal_not_renormalised``, ``normal_not_inverse_transpose``,
``normal_map_green_inverted``, ``normal_map_not_decoded``, ``texture_v_flipped``,
``uv_scale_ignored``, ``diffuse_map_decoded_twice``, ``diffuse_map_not_decoded``,
``vertex_normal_not_normalised``,
``feature_not_implemented``, ``cube_map_convention``) and ``findings_output`` (the output
image: ``srgb_encoded``, ``output_clamped``, ``non_finite``, ``holes``), all in ``validate.judge``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from validate.judge.diagnosis_common import (
    BUGS,
    EXPLAINS,
    EXPONENT_GRID,
    EXPONENT_MATCH,
    MIN_PIXELS,
    REGION_SHARE,
    Finding,
    _rms,
)
from validate.judge.findings_geometry import (
    _back_facing_finding,
    _convention_findings,
    _cube_finding,
    _feature_findings,
    _normal_transform_finding,
    _renormalise_finding,
    _silhouette_finding,
)
from validate.judge.findings_lighting import (
    _clamp_finding,
    _constant_ratio_finding,
    _inv_pi_term,
    _ratio_findings,
    _reversed_finding,
    _spot_axis_finding,
    _spot_finding,
)
from validate.judge.findings_lobes import (
    NO_LOBE,
    _lobe_variant_findings,
    _specular_findings,
    _ungated_specular,
    _view_reversed_finding,
)
from validate.judge.findings_output import _encoding_finding, _holes_finding, _nonfinite_finding
from validate.judge.pixel_geometry import geometry, light_field, masked, per_object
from validate.scene.model import Scene

__all__ = [
    "BUGS",
    "EXPLAINS",
    "EXPONENT_GRID",
    "EXPONENT_MATCH",
    "MIN_PIXELS",
    "NORMAL_AGREEMENT_MIN",
    "REGION_SHARE",
    "Finding",
    "diagnose",
]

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


# -- the whole scene --------------------------------------------------------------------------
def diagnose(scene: Scene, passes: dict[str, Any], interior: np.ndarray | None,
             tolerance: Any = None, within: set[str] | frozenset[str] = frozenset(),
             failing: set[str] | frozenset[str] = frozenset()) -> list[dict[str, Any]]:
    """Findings for the failing model passes of a scene (``validate.runner.PassResult`` per
    name), the most likely first (see the module doc). ``within``: passes whose metrics break
    ``tolerance`` only within their float32 budgets (``validate.runner``): not failing.
    ``failing``: passes a check beside the metrics failed (the scene's error model), diagnosed
    although their metrics keep within ``tolerance``."""
    # a failed error model outweighs the float32 budgets (it is judged beyond them already)
    failing_passes = [p for name, p in passes.items()
                      if name in failing or (name not in within and _fails(p, tolerance))]
    if not failing_passes or interior is None:
        return []
    g = geometry(scene)
    findings: list[Finding] = []
    for p in failing_passes:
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
        encoded = _encoding_finding(p.spec.name, test, ref, mask)
        for f in (encoded, _holes_finding(scene, p.spec, test, ref, good)):
            findings.extend([f] if f else [])
        if p.spec.kind in ("delta", "reflection"):
            findings.extend(_convention_findings(scene, p.spec, test, mask))
        if p.spec.kind in ("delta", "ambient", "reflection"):
            findings.extend(_feature_findings(scene, p.spec, test, good))
        if p.spec.kind in ("ambient", "reflection") and mask.sum() >= MIN_PIXELS:
            # no light to fit against: a constant ratio alone (ka La added twice). A uniform
            # ambient colour encoded for display is a constant ratio too (one free constant
            # fits one colour exactly): where the encoding fits within the pass's own
            # tolerance, the constant says nothing more and is left out
            f = _constant_ratio_finding(p.spec.name, np.log(t_sum[mask] / r_sum[mask]))
            encoding_limit = max(f.residual if f else 0.0,
                                 tolerance.rel_mae if tolerance is not None else 1e-3)
            if f is not None and (encoded is None or encoded.residual > encoding_limit):
                findings.append(f)
        if p.spec.kind in ("delta", "ambient"):
            lf = (light_field(scene, p.spec.light_index, g) if p.spec.kind == "delta"
                  else None)
            for f in (_view_reversed_finding(scene, p.spec.name, test, good, g, lf),
                      _back_facing_finding(scene, p.spec.name, test, ref, good, g, lf)):
                findings.extend([f] if f else [])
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
        for f in (_reversed_finding(scene, p.spec.name, test, good, g, light),
                  _spot_axis_finding(scene, p.spec.name, test, good, g, light)):
            findings.extend([f] if f else [])
        findings.extend(_lobe_variant_findings(scene, p.spec.name, test, good, g, light))
        if mask.sum() < MIN_PIXELS:
            continue
        lq = np.log(t_sum[mask] / r_sum[mask])
        nv = np.einsum("...i,...i", g.normal, g.view)[mask]
        if _rms(lq) > 0:
            ratio = _ratio_findings(p.spec.name, lq, masked(light, mask), cos[mask])
            lit = (cos > 0)[..., None]
            for f in ratio:
                if f.bug == "missing_inv_pi":
                    _inv_pi_term(f, test, ref, diffuse_signed * lit,
                                 _ungated_specular(scene, g, light) * lit, mask)
            findings.extend(ratio)
        for f in (_spot_finding(p.spec.name, test, ref, good, light),
                  _silhouette_finding(p.spec.name, lq, nv) if _rms(lq) > 0 else None):
            if f is not None:
                findings.append(f)
        findings.extend(_specular_findings(scene, p.spec.name, test, mask, g, light, cos))
        for f in (_normal_transform_finding(scene, p.spec.name, test, mask, g, light),
                  _renormalise_finding(scene, p.spec.name, test, mask, g, light)):
            findings.extend([f] if f else [])
    findings = [f for f in findings if f.score <= EXPLAINS]
    # a material without a highlight where reflect(l, n) draws the rest of the pass's: the
    # Phong lobe of -r is 0 there (``specular_factor`` at scale 0 names it as one candidate);
    # where that model fits the whole pass, it is the one finding
    reflected = {f.pass_name for f in findings if f.bug == "phong_reflect_sign"}
    findings = [f for f in findings if not (
        f.bug == "specular_factor" and f.pass_name in reflected
        and abs(float(f.parameters["scale"])) <= NO_LOBE)]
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
