"""The diagnosis's findings about the light and the diffuse term (``validate.judge.diagnosis``
has the table of findings): log(T/R) fitted as a constant (``missing_inv_pi``,
``constant_factor``), against log r (``no_falloff``, ``light_not_normalised``, and with the
exponent free, ``falloff_exponent``), as
r^2 / (kc + kl r + kq r^2) (``attenuation_polynomial``) and against log(n.l) (``missing_cosine``);
the error below the light's horizon (``missing_clamp``); the spot's transition and its ramp
(``spot_ramp``; ``spot_angle_units``, Mitsuba's ramp with an angle in degrees); the model lit
from the opposite direction (``light_reversed``).

Arrays as in ``validate.judge.diagnosis``.
"""

from __future__ import annotations

import math

import numpy as np

from validate.judge.diagnosis_common import (
    EXPLAINS,
    EXPONENT_MATCH,
    MIN_PIXELS,
    REGION_SHARE,
    Finding,
    _linear_fit,
    _rms,
)
from validate.judge.pixel_geometry import Geometry, LightField, pass_model
from validate.scene.classes import EXACT_MAX_REL
from validate.scene.model import Scene

# The ratio's variation beyond a constant (RMS of log(T/R) about its mean) below which a
# fitted falloff exponent is not told from a constant ratio: ten times the largest relative
# error an exact pass may have (EXACT_MAX_REL, 1e-4). A constant ratio of two float32 images
# varies by round-off (~1e-7); the ratio of an exponent's pixel means against r at the pixel's
# mean point errs by the footprint's second-order term (~7e-5 on the probes' 64-pixel scenes)
EXPONENT_RESOLVED = 10 * EXACT_MAX_REL
# A falloff exponent within this of the inverse square's is a slip in it (2.05, 1.9, 2.2),
# the band ``falloff_exponent`` names; halfway to 1 / r (``light_not_normalised``) and to
# 1 / r^2.5 it is another law, or another error that a power of r resembles
SLIP_EXPONENT = 0.5


def _ratio_findings(name: str, lq: np.ndarray, light: LightField, cos: np.ndarray) -> list[Finding]:
    out: list[Finding] = []
    base = _rms(lq)
    c = float(np.mean(lq))
    res = _rms(lq - c)
    exponent = _falloff_exponent_finding(name, lq, light.r, base, res)
    if abs(math.exp(c) / math.pi - 1.0) < 0.02:
        out.append(Finding("missing_inv_pi", name, {"ratio": math.exp(c), "expected": math.pi},
                           res, base))
    elif abs(c) > 0.01 and exponent is None:
        # a ratio varying with r, which the exponent explains, is not a constant one
        out.append(_constant_finding(name, lq, light.r, c, res, base))
    out.extend([exponent] if exponent else [])
    unnormalised = False
    if light.r is not None and np.ptp(np.log(light.r)) > 0.05:
        p, a, res_r = _linear_fit(np.log(light.r), lq)
        if abs(p - 2.0) < EXPONENT_MATCH:
            params: dict[str, float | str] = {"exponent_of_r": p, "expected": 2.0,
                                              "factor": math.exp(a)}
            detail = ""
            if abs(a - math.log(math.pi)) < FACTOR_MATCH:
                # two bugs at once: no 1 / r^2 and, at the factor pi, no 1/pi either
                params["and_missing_inv_pi"] = True
                detail = ("no inverse-square falloff, and the factor is pi: the 1/pi is "
                          "missing too")
            out.append(Finding("no_falloff", name, params, res_r, base, detail))
        # l = light - p not normalised: n.l is r cos, the ratio r itself (in metres, factor 1).
        # On a plane under a point light r = h / cos: the missing cosine's fit is as good, at
        # the factor h, which that bug (factor 1) does not have
        if abs(p - 1.0) < EXPONENT_MATCH and abs(a) < FACTOR_MATCH:
            unnormalised = True
            out.append(Finding("light_not_normalised", name, {
                "exponent_of_r": p, "expected": 1.0, "factor": math.exp(a)}, res_r, base))
        f = _attenuation_finding(name, lq, light.r, base, res)
        out.extend([f] if f else [])
    ok = cos > 0.05
    if ok.sum() >= MIN_PIXELS and np.ptp(np.log(cos[ok])) > 0.05:
        p, a, res_c = _linear_fit(np.log(cos[ok]), lq[ok])
        if abs(p + 1.0) < EXPONENT_MATCH and not (unnormalised and abs(a) >= FACTOR_MATCH):
            cosine = Finding("missing_cosine", name, {"exponent_of_cos": p, "expected": -1.0,
                                                      "factor": math.exp(a)},
                             res_c, _rms(lq[ok]))
            if unnormalised:
                # both at the factor 1: a plane with the light h = 1 m above it (r = h / cos),
                # where the ratio alone does not tell the two apart; each finding says so
                cosine.parameters["fits_alike"] = "light_not_normalised"
                for f in out:
                    if f.bug == "light_not_normalised":
                        f.parameters["fits_alike"] = "missing_cosine"
            out.append(cosine)
    return out


# Where the declared highlight (ks S E lobe, n.l > 0) is below this over the fitted pixels
# (RMS, relative to the test's RMS), the two models of a missing 1/pi (the whole light term
# times pi; the diffuse term alone) differ by (pi - 1) times that and the image does not tell
# them apart: ten times the largest relative error an exact pass may have (EXACT_MAX_REL), as
# ``EXPONENT_RESOLVED``. A diffuse-only material's highlight is 0
LOBE_RESOLVED = 10 * EXACT_MAX_REL


def _inv_pi_term(finding: Finding, test: np.ndarray, ref: np.ndarray, diffuse: np.ndarray,
                 specular: np.ndarray, mask: np.ndarray) -> None:
    """Which term of ``missing_inv_pi`` lacks its 1/pi: T = pi R (the whole light term, the
    light's irradiance times pi, the highlight scaled too) against T = R + (pi - 1) D (the
    diffuse term D = kd/pi E max(n.l, 0) alone, the specular as declared), each as RMS of
    T minus the model relative to the RMS of T over the ``mask`` pixels. The one whose
    residual is at most EXPLAINS of the other's is named (``term``: "whole light" or
    "diffuse"); where the declared highlight ``specular`` (ks S E lobe where n.l > 0) is
    under ``LOBE_RESOLVED`` of T (no highlight in view: a diffuse-only material, or its lobe
    negligible there), or neither fits clearly better,
    ``term`` is "cannot tell"."""
    t, r, d = test[mask], ref[mask], diffuse[mask]
    scale = _rms(t)
    if scale <= 0:
        return
    if _rms(specular[mask]) / scale <= LOBE_RESOLVED:
        finding.parameters["term"] = "cannot tell"
        finding.detail = ("the ratio is pi; no highlight is in view here, so the diffuse term "
                          "without 1/pi and the whole light term times pi give the same "
                          "image: cannot tell which")
        return
    res_whole = _rms(t - math.pi * r) / scale
    res_diffuse = _rms(t - r - (math.pi - 1.0) * d) / scale
    finding.parameters["residual_whole_light"] = res_whole
    finding.parameters["residual_diffuse_only"] = res_diffuse
    if res_whole <= EXPLAINS * res_diffuse:
        term, detail = "whole light", (
            "the whole light term is pi times too bright (the highlight too): the light's "
            "irradiance multiplied by pi, not the diffuse term alone")
    elif res_diffuse <= EXPLAINS * res_whole:
        term, detail = "diffuse", (
            "the diffuse term lacks 1/pi (kd n.l E); the highlight is as declared")
    else:
        term, detail = "cannot tell", (
            "the ratio is pi; neither the diffuse term alone nor the whole light term times "
            "pi fits clearly better here: cannot tell which")
    finding.parameters["term"] = term
    finding.detail = detail


def _falloff_exponent_finding(name: str, lq: np.ndarray, r: np.ndarray | None, base: float,
                              res_constant: float) -> Finding | None:
    """``falloff_exponent``: log(T/R) = a + p log r with p free, the falloff 1 / r^(2 - p)
    (a slightly wrong exponent: pow(r2, -1.025), r^-1.9). Named where p is not 0, within
    ``SLIP_EXPONENT`` of it (the other laws' p are ``no_falloff``'s 2 and
    ``light_not_normalised``'s 1, or a missing cosine on a plane, where r = h / cos; a power
    law far from the inverse square is what other errors resemble: a gamma-encoded plane's
    ratio is r^1.64), at the bug's factor 1 (the light's own intensity: r in metres), where
    the ratio varies beyond a constant by more than ``EXPONENT_RESOLVED`` (else r varies too
    little over the pixels to tell an exponent from a constant: ``constant_factor`` says so),
    and the exponent explains at least half of what the constant ratio leaves (EXPLAINS, as
    ``attenuation_polynomial``)."""
    if r is None or res_constant <= EXPONENT_RESOLVED or np.ptp(np.log(r)) <= 0.05:
        return None
    p, a, res_r = _linear_fit(np.log(r), lq)
    if res_r > EXPLAINS * res_constant or abs(p) > SLIP_EXPONENT or abs(a) >= FACTOR_MATCH:
        return None
    return Finding("falloff_exponent", name, {
        "exponent_of_r": p, "falloff": f"1 / r^{2.0 - p:.4g}", "factor": math.exp(a)},
        res_r, base, f"the test matches the falloff 1 / r^{2.0 - p:.4g} in place of 1 / r^2")


def _constant_finding(name: str, lq: np.ndarray, r: np.ndarray | None, c: float, res: float,
                      base: float) -> Finding:
    """``constant_factor`` at log ratio ``c`` (residual ``res``). Where the pixels' distances
    r to the light vary too little to resolve an exponent (``EXPONENT_RESOLVED``), the same
    ratio is the falloff 1 / r^(2 - p) with p = c / mean(log r) and the light's own intensity
    (factor 1), within what the constant leaves: the finding says that the image cannot tell
    them apart (for a slip, p within ``SLIP_EXPONENT``)."""
    params: dict[str, float | str] = {"ratio": math.exp(c)}
    detail = ""
    if r is not None:
        log_r = np.log(r)
        mean = float(np.mean(log_r))
        p = c / mean if abs(mean) > 0 else math.inf
        unresolved = res <= EXPONENT_RESOLVED or float(np.ptp(log_r)) <= 0.05
        if (unresolved and abs(p) <= SLIP_EXPONENT
                and _rms(lq - p * log_r) <= max(EXPONENT_RESOLVED, res / EXPLAINS)):
            params["or_falloff"] = (f"1 / r^{2.0 - p:.4g} (r varies too little over these "
                                    f"pixels, {float(np.min(r)):.3g} to {float(np.max(r)):.3g}, "
                                    "to tell a constant from a falloff exponent)")
            detail = ("the ratio is constant, or the falloff exponent is off: r varies too "
                      "little here to tell them apart")
    return Finding("constant_factor", name, params, res, base, detail)


def _constant_ratio_finding(name: str, lq: np.ndarray) -> Finding | None:
    """``constant_factor`` for a pass with no light to fit against (the ambient term, the
    reflection): log(T/R) = c, c != 0 (ka La added twice, or divided by pi as if diffuse)."""
    if _rms(lq) == 0:
        return None
    c = float(np.mean(lq))
    if abs(c) <= 0.01:
        return None
    return _constant_finding(name, lq, None, c, _rms(lq - c), _rms(lq))


FACTOR_MATCH = 0.05  # |log factor| within which a fit's free factor is the bug's own 1


def _attenuation_finding(name: str, lq: np.ndarray, r: np.ndarray, base: float,
                         res_constant: float = math.inf) -> Finding | None:
    """The engine's attenuation 1 / (kc + kl r + kq r^2) in place of 1 / r^2 (a tutorial's
    constants, or 1 / (1 + r^2)): R / T = kc / r^2 + kl / r + kq, linear in (kc, kl, kq). Named
    only where the constant term and a distance term both matter over the pixels' r: kc alone
    is ``no_falloff``, kq alone ``constant_factor``, kl alone (R / T = kl / r) a missing cosine
    or an unnormalised l on a plane. Its three free constants include a constant ratio
    (kc = kl = 0): named only where it explains at least half of what the constant fit
    (``res_constant``) leaves, not a constant ratio (no 1/pi) fitted a little closer."""
    inv = np.exp(-lq)
    a = np.stack([1.0 / r**2, 1.0 / r, np.ones_like(r)], axis=1)
    (kc, kl, kq), *_ = np.linalg.lstsq(a, inv, rcond=None)
    poly = kc + kl * r + kq * r**2
    if not np.all(poly > 0):
        return None
    res = _rms(lq - np.log(r**2 / poly))
    if res > 0.5 * res_constant:
        return None
    median = float(np.median(poly))
    rm = float(np.median(r))
    # each term's share of the polynomial at the median distance: a term under 5 % of it is
    # not resolved by the pixels' range of r (a sphere's spans a factor ~1.6)
    if (kc < 0.05 * median or kl * rm + kq * rm**2 < 0.05 * median
            or min(kl * rm, kq * rm**2) < -0.05 * median):
        return None
    return Finding("attenuation_polynomial", name, {"kc": float(kc), "kl": float(kl),
                                                    "kq": float(kq)}, res, base)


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
    # Mitsuba's ramp, unclamped, with one side of (cutoff - angle) in degrees: 1 inside the
    # beam, 0 beyond the cutoff, strongly negative between (``spot_angle_units``)
    "the angle in degrees (degrees(acos))": lambda th, c: _ramp_in_units(th, c, 1.0,
                                                                         180.0 / math.pi),
    "the cutoff read as degrees (radians(cutoff))": lambda th, c: _ramp_in_units(
        th, c, math.pi / 180.0, 1.0),
}
_UNIT_RAMPS = ("the angle in degrees (degrees(acos))",
               "the cutoff read as degrees (radians(cutoff))")


def _ramp_in_units(th: np.ndarray, c: dict[str, float], cutoff_scale: float,
                   angle_scale: float) -> np.ndarray:
    """(cutoff_scale cutoff - angle_scale theta) / (cutoff - beam) between the beam and the
    cutoff (the branches themselves compare cosines, as in radians)."""
    between = (c["cutoff_rad"] * cutoff_scale - th * angle_scale) * c["inv_transition_rad"]
    return np.where(np.cos(th) >= c["cos_beam"], 1.0,
                    np.where(np.cos(th) > c["cos_cutoff"], between, 0.0))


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
    return Finding("spot_angle_units" if best in _UNIT_RAMPS else "spot_ramp", name,
                   {"error_share_in_transition": share,
                                       "best_ramp": best},
                   fits[best], base, "ramp residuals: " + ", ".join(
                       f"{k} {v:.3g}" for k, v in fits.items()))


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
        if (g.ids[good] == obj.index + 1).any() and m.has_maps:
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
    # "lit where the reference is dark": the reversed model must explain the test better than
    # a black image does (EXPLAINS, as against the no-bug model). A black test (a zero normal,
    # nothing written) is otherwise "fitted" by whatever little the reversed light reaches in
    # view, its score only how dim that is
    if _rms(t - wrong) > EXPLAINS * _rms(t):
        return None
    return Finding("light_reversed", name, {"direction_to_light": "negated"},
                   _rms(t - wrong) / scale, _rms(t - right) / scale,
                   "the test matches the model lit from the opposite direction")


def _spot_axis_finding(scene: Scene, name: str, test: np.ndarray, good: np.ndarray,
                       g: Geometry, light: LightField) -> Finding | None:
    """The spot's axis negated in the cone test (cos theta = dot(l, axis) for dot(-l, axis)):
    the model with the ramp taken at pi - theta, the cone pointing back from the light,
    against the model as specified, over every judged pixel (the two light different
    pixels). Where that cone reaches nothing in view the model is black, and so is the test:
    named then with the word that a spot pass drawn black (the light not added) fits alike."""
    c, th = light.spot, light.spot_theta
    if c is None or th is None or good.sum() < MIN_PIXELS:
        return None
    for obj in scene.objects:
        m = scene.material_of(obj)
        if (g.ids[good] == obj.index + 1).any() and m.has_maps:
            return None
    f = np.clip((c["cutoff_rad"] - (math.pi - th)) * c["inv_transition_rad"], 0.0, 1.0)
    flipped = LightField(light.to_light, light.r, light.e_unramped * f[..., None],
                         light.e_unramped, math.pi - th, c)
    wrong = pass_model(scene, g, flipped, g.normal)[good]
    right = pass_model(scene, g, light, g.normal)[good]
    t = test[good]
    scale = max(_rms(t), _rms(right))
    if scale == 0 or _rms(right) == 0:
        return None
    # as ``light_reversed``: the reversed cone must explain the test better than a black image
    # does (EXPLAINS); a black test is fitted by a black model only exactly
    if _rms(t - wrong) > EXPLAINS * _rms(t):
        return None
    params: dict[str, float | str] = {"cone_test": "dot(l, axis)"}
    if _rms(wrong) == 0:
        params["test"] = ("black, as is that model (its cone points away from everything in "
                          "view): or the spot's light is not added at all")
    return Finding("spot_axis_reversed", name, params, _rms(t - wrong) / scale,
                   _rms(t - right) / scale,
                   "the test matches the model with the spot's cone pointing backward")
