"""Tolerances, verdicts and deviation checks for one scene's comparison.

Which tolerance applies and why (DESIGN.md: "tolerances follow what float32 can do"):
- an EXACT scene (delta lights, identical geometry, per-pixel shading, exact textures) must
  agree to float32 round-off: interior rel_mae <= 2e-5 and max_rel <= 1e-4 * max(1, n/100),
  because a highlight of shininess n loses about n * 1e-7 relative precision;
- a spot light whose ramp is narrow amplifies the float32 error of cos(theta): the falloff's
  slope is 1 / (cutoff - beam) per radian and d(theta) = d(cos) / sin(theta), so near the cutoff
  (where the metric's floor tau * P is the denominator) max_rel can reach
  8 eps / (sin(cutoff) (cutoff - beam) tau), with 8 eps the cos error of both renderers; the
  same amplification can lift rel_mae over its bound where the ramp fills much of the image,
  so rel_mae is then judged beyond each pixel's ramp budget (``validate.judge.spot_ramps``);
- a half-float framebuffer (``render.framebuffer = "f16"``) rounds every sample to 11
  significant bits: at most one half-float ulp, 2^-10 of the value (llvmpipe rounds toward
  zero; round-to-nearest loses half that), plus 2^-24 absolute below 2^-14 (subnormals). That
  goes into each pixel's budget (``framebuffer_budget``) and onto the rel_mae bound;
- any other scene is an approximation and states its bounds in ``[expect]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from validate.judge import metrics as m
from validate.judge import noise
from validate.scene import lights
from validate.scene.classes import (  # noqa: F401  (re-exported: the judge's vocabulary)
    EXACT_MAX_REL,
    EXACT_REL_MAE,
    F16_REL,
    approximations,
    exact_bounds,
)
from validate.scene.lights import EPS32, SpotLight
from validate.scene.model import UNJUDGED, Scene

PRESENT_THRESHOLD = 1e-2  # a deviation is visible where it exceeds 1 % (relative)
F16_SUBNORMAL = 2.0**-24  # spacing of half-float subnormals (values below 2^-14)


@dataclass(frozen=True)
class Tolerance:
    rel_mae: float
    max_rel: float
    why: str
    source: Literal["scene", "default"]

    def to_dict(self) -> dict[str, object]:
        return {"rel_mae": self.rel_mae, "max_rel": self.max_rel, "why": self.why,
                "source": self.source}


def spot_floor(light: SpotLight, tau: float = m.TAU) -> float:
    """max_rel that float32 round-off in cos(theta) can cause on this spot's ramp
    (``validate.scene.lights.spot_floor``)."""
    return lights.spot_floor(light, tau)


def default_tolerance(scene: Scene) -> Tolerance | None:
    """The suite's bound for an exact scene; None when the scene is an approximation."""
    if approximations(scene):
        return None
    bounds = exact_bounds(scene)
    return Tolerance(bounds.rel_mae, bounds.max_rel, bounds.why, "default")


def _stated(base: Tolerance | None, rel_mae: float | None, max_rel: float | None,
            why: str) -> Tolerance | None:
    """``base`` with the bounds a scene states (None: not stated) in its place; None when a
    bound is neither stated nor in ``base``."""
    if rel_mae is None and max_rel is None:
        return base
    if base is None and (rel_mae is None or max_rel is None):
        return None
    return Tolerance(rel_mae if rel_mae is not None else base.rel_mae,  # type: ignore[union-attr]
                     max_rel if max_rel is not None else base.max_rel,  # type: ignore[union-attr]
                     why, "scene")


def scene_tolerance(scene: Scene) -> Tolerance | None:
    """``[expect]`` bounds where given, else the default; None if neither applies."""
    e = scene.expect
    return _stated(default_tolerance(scene), e.rel_mae, e.max_rel,
                   e.note or "bounds stated by the scene's [expect]")


def background_tolerance(scene: Scene) -> Tolerance | None:
    """Bounds for the background pixels of a scene with an environment: ``[expect]``'s
    background_rel_mae / background_max_rel where given, else the scene's tolerance. (The
    background magnifies the cube map where mirrors mostly minify it, so its resampling error
    is usually the larger one.)"""
    e = scene.expect
    return _stated(scene_tolerance(scene), e.background_rel_mae, e.background_max_rel,
                   e.note or "background bounds stated by the scene's [expect]")


@dataclass
class Verdict:
    """A scene's verdict: pass, fail (``reasons``), or neither because a stochastic reference is
    too noisy to decide (``too_noisy``; ``validate.judge.noise``). Only "pass" has ``passed``."""

    passed: bool = True
    reasons: list[str] = field(default_factory=list)
    too_noisy: list[str] = field(default_factory=list)

    def fail(self, reason: str) -> None:
        self.passed = False
        self.reasons.append(reason)

    def undecided(self, reason: str) -> None:
        """The reference cannot decide: neither pass nor fail."""
        self.passed = False
        self.too_noisy.append(reason)

    @property
    def status(self) -> Literal["pass", "fail", "too_noisy"]:
        if self.reasons:
            return "fail"
        return "too_noisy" if self.too_noisy else "pass"

    def record(self, check: noise.NoiseCheck) -> None:
        """Fold a noise-aware check into the verdict."""
        if check.status == "fail":
            self.fail(check.reason)
        elif check.status == "too_noisy":
            self.undecided(check.reason)


def check_metrics(name: str, metrics: m.Metrics, tol: Tolerance | None, verdict: Verdict,
                  excess: float | None = None, mae_excess: float | None = None,
                  amplifiers: tuple[str, ...] = ("spot ramps", "map lookups"),
                  empty_why: str = "") -> None:
    """Fail ``verdict`` where ``metrics`` break ``tol`` (or contain non-finite values).

    ``excess`` is the max_rel left after each pixel's float32 budget (``excess_error``); when
    given, max_rel fails only if the error beyond that budget also exceeds the bound.
    ``mae_excess`` likewise for rel_mae (``mean_excess`` beyond the spot ramps' budget,
    ``validate.judge.spot_ramps``, and the map lookups', ``validate.judge.texture_budget``);
    ``amplifiers`` names the ones that budget drew, for the message; ``empty_why`` says why
    no pixel is judged, where the caller knows.
    """
    if metrics.nonfinite:
        # counted over the whole image, not only the pixels ``name`` judges (DESIGN.md: a
        # non-finite value fails the scene wherever it is)
        verdict.fail(f"{name}: {metrics.nonfinite_test} non-finite values in the image under test, "
                     f"{metrics.nonfinite_reference} in the reference (anywhere in the image)")
    if tol is None:
        measured = ("" if metrics.pixels == 0 else
                    f" (measured here: rel_mae {metrics.rel_mae:.3g}, max_rel {metrics.max_rel:.3g})")
        verdict.fail(f"{name}: approximate scene without bounds: give expect.rel_mae and "
                     f"expect.max_rel{measured}")
        return
    if metrics.pixels == 0:
        verdict.fail(f"{name}: no interior pixels to compare{empty_why}")
        return
    if not (metrics.rel_mae <= tol.rel_mae
            or (mae_excess is not None and mae_excess <= tol.rel_mae)):
        extra = ("" if mae_excess is None
                 else f" ({mae_excess:.3g} beyond the float32 budget of its "
                      f"{' and '.join(amplifiers)})")
        verdict.fail(f"{name}: rel_mae {metrics.rel_mae:.3g}{extra} > {tol.rel_mae:.3g}")
    beyond = metrics.max_rel if excess is None else excess
    if not (metrics.max_rel <= tol.max_rel or beyond <= tol.max_rel):
        where = f" at pixel {metrics.max_rel_pixel}" if metrics.max_rel_pixel else ""
        extra = "" if excess is None else f" ({excess:.3g} beyond the float32 budget)"
        verdict.fail(f"{name}: max_rel {metrics.max_rel:.3g}{extra} > {tol.max_rel:.3g}{where}")


@dataclass
class Deviation:
    """How Mitsuba's real transport (shadows, occlusion) departs from the raster model.

    fraction: share of interior pixels whose relative deviation exceeds 1 %;
    mean_signed: mean of (deviation - model) / max(|model|, tau P) (negative: darker).
    """

    name: str
    model_pass: str
    expectation: str
    metrics: m.Metrics
    fraction: float
    mean_signed: float
    ok: bool
    reason: str
    noise: noise.NoiseCheck | None = None  # the verdict's basis when the pass is stochastic

    @property
    def status(self) -> Literal["pass", "fail", "too_noisy"]:
        if self.noise is not None and self.expectation not in UNJUDGED:
            return self.noise.status
        return "pass" if self.ok else "fail"

    def to_dict(self) -> dict[str, object]:
        return {
            "model_pass": self.model_pass,
            "expectation": self.expectation,
            "fraction_over_1pct": self.fraction,
            "mean_signed_rel": self.mean_signed,
            "ok": self.ok,
            "status": self.status,
            "reason": self.reason,
            "metrics": self.metrics.to_dict(),
            "noise": self.noise.to_dict() if self.noise is not None else None,
        }


def deviation(name: str, model_pass: str, model: np.ndarray, real: np.ndarray,
              mask: np.ndarray, expectation: str, tol: Tolerance | None,
              reference: Any = None, detect_bias: float = noise.DEFAULT_DETECT_BIAS,
              remedy: str = noise.SPP_REMEDY) -> Deviation:
    """Measure a deviation pass against its model pass and check the scene's expectation.

    ``reference`` is the deviation pass's ``ReferenceImage``; when it is stochastic the
    expectation is judged by the noise-aware tests of ``validate.judge.noise`` (``absent``: the
    model must equal it within noise and tolerance; ``present``: they must differ beyond noise),
    not by one threshold.
    """
    if reference is not None and reference.stochastic:
        return _stochastic_deviation(name, model_pass, model, reference, mask, expectation,
                                     tol, detect_bias, remedy)
    metrics, fraction, mean_signed = _deviation_stats(real, model, mask)
    ok, reason = True, ""
    if expectation == "absent":
        bound = tol.max_rel if tol is not None else PRESENT_THRESHOLD
        if metrics.max_rel > bound:
            ok = False
            reason = (f"{name} was expected absent but deviates by up to {metrics.max_rel:.3g} "
                      f"(> {bound:.3g}) on {100 * fraction:.2f}% of interior pixels over 1%")
    elif expectation == "present" and fraction == 0.0:
        ok = False
        reason = f"{name} was expected present but no interior pixel deviates by more than 1%"
    return Deviation(name, model_pass, expectation, metrics, fraction, mean_signed, ok, reason)


def _deviation_stats(real: np.ndarray, model: np.ndarray, mask: np.ndarray
                     ) -> tuple[m.Metrics, float, float]:
    """(metrics of real against model, share of mask pixels off by more than 1 %, mean signed
    relative difference (negative: darker))."""
    metrics = m.compute(real, model, mask)
    rel, peak = m.relative_error(real, model, mask)
    with np.errstate(invalid="ignore"):  # non-finite pixels: counted in metrics, not used
        signed = (np.asarray(real, np.float64) - model) / np.maximum(
            np.abs(model), m.TAU * peak if peak > 0 else 1.0)
    sel = mask & np.all(np.isfinite(rel), axis=-1)
    over = np.any(rel > PRESENT_THRESHOLD, axis=-1) & sel
    fraction = float(over.sum() / max(sel.sum(), 1))
    mean_signed = float(signed[sel].mean()) if sel.any() else 0.0
    return metrics, fraction, mean_signed


def noise_check(name: str, expected: np.ndarray, reference: Any, mask: np.ndarray,
                tol: Tolerance | None, detect_bias: float,
                mode: noise.Mode = "equal",
                remedy: str = noise.SPP_REMEDY) -> noise.NoiseCheck:
    """``validate.judge.noise.check`` of a deterministic image against a stochastic ReferenceImage,
    with the scene's tolerance as the float32 allowance (0 when the scene has none)."""
    return noise.check(
        name, expected, reference.rgb, reference.variance, mask, spp=reference.spp,
        rel_mae_tol=tol.rel_mae if tol is not None else 0.0,
        max_rel_tol=tol.max_rel if tol is not None else 0.0,
        detect_bias=detect_bias, noise_sample=reference.noise_sample, mode=mode, remedy=remedy)


def _stochastic_deviation(name: str, model_pass: str, model: np.ndarray, reference: Any,
                          mask: np.ndarray, expectation: str, tol: Tolerance | None,
                          detect_bias: float, remedy: str = noise.SPP_REMEDY) -> Deviation:
    real = reference.rgb
    metrics, fraction, mean_signed = _deviation_stats(real, model, mask)
    mode: noise.Mode = "differ" if expectation == "present" else "equal"
    check = noise_check(name, model, reference, mask, tol, detect_bias, mode, remedy)
    if expectation in UNJUDGED:
        return Deviation(name, model_pass, expectation, metrics, fraction, mean_signed, True, "",
                         check)
    ok = check.status == "pass"
    return Deviation(name, model_pass, expectation, metrics, fraction, mean_signed, ok,
                     check.reason, check)


# -- the float32 budget of a pixel -------------------------------------------------------
C_HIT = 8.0  # hit-point round-off of both renderers, in units of eps relative to distance


def focal_length_px(scene: Scene) -> float:
    """Output pixels per radian at the image centre: W / (2 tan(fov_x / 2))."""
    return scene.render.width / (2.0 * math.tan(math.radians(scene.camera.fov) / 2.0))


def sample_displacement_px(scene: Scene, subpixel_bits: int | None) -> float:
    """How far (output pixels) a sample's surface point can sit from where the other renderer
    puts it: the rasterizer snaps vertices to 1 / 2^subpixel_bits of a sample (so the point
    it shades moves by up to half a step), and both renderers' float32 hit points add about
    C_HIT * eps * f_px pixels (relative error of the ray distance / interpolated position, seen
    from the camera: independent of distance and viewing angle)."""
    snap = 0.0 if subpixel_bits is None else 0.5 ** (subpixel_bits + 1) / scene.render.ssaa
    return snap + C_HIT * EPS32 * focal_length_px(scene)


def float32_budget(scene: Scene, reference: np.ndarray, interior: np.ndarray,
                   displacement_px: float) -> np.ndarray:
    """(H, W, 3) float64: the absolute error that precision limits can cause at each pixel:
    ``displacement_px`` (``sample_displacement_px``) times the image gradient there. Large only
    where the image is steep (near a terminator); a few thousandths of a pixel's contrast
    elsewhere. The gradient is taken from the reference between interior pixels only
    (one-sided at silhouettes, so object edges never widen the budget). Samples at grazing
    views, whose shading point is ill-conditioned, are not interior (the raster flags them).
    """
    ref = np.asarray(reference, np.float64)
    grad = np.zeros_like(ref)
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):  # inf - inf: non-finite pixels are counted apart
            diff = np.abs(np.diff(ref, axis=axis))
        both = np.logical_and(
            np.take(interior, np.arange(interior.shape[axis] - 1), axis=axis),
            np.take(interior, np.arange(1, interior.shape[axis]), axis=axis),
        )[..., None]
        diff = np.where(both, diff, 0.0)
        pad_lo = [(0, 0)] * 3
        pad_hi = [(0, 0)] * 3
        pad_lo[axis] = (1, 0)
        pad_hi[axis] = (0, 1)
        g = np.maximum(np.pad(diff, pad_lo), np.pad(diff, pad_hi))
        grad = np.sqrt(grad**2 + g**2)
    return displacement_px * grad


FLT_MIN_NORMAL = 2.0**-126  # smallest normal float32


def underflow_budget(scene: Scene) -> float:
    """The absolute error float32's underflow can cause at a pixel channel: GLSL (4.60,
    section 4.7.1) and LLVM's code for Mitsuba may flush a subnormal result to zero, so a value
    below FLT_MIN_NORMAL may read 0 in one renderer and keep some of its value in the other.
    The raster's frame and the reference are each a sum of at most one term per light plus
    the ambient, reflection and background terms, each of which may be flushed: FLT_MIN_NORMAL
    per term. Negligible wherever the radiance is far above 1e-38 (every shipped scene); where
    a scene's radiance lies there, the relative metric's floor tau P may itself be subnormal
    and a flushed pixel reads a relative error of 80 (a probe: a point light of 1e-36 W/sr,
    both renderers within 1e-3 of the float64 closed form). (A product whose intermediate
    underflows before a large factor, I kd near 1e-38 times 1 / r^2, is not covered: such
    scenes sit outside the float32-safe range of docs/numerical-notes.md.)"""
    return FLT_MIN_NORMAL * (len(scene.lights) + 3)


def underflow_matters(scene: Scene, reference: np.ndarray, mask: np.ndarray) -> bool:
    """Whether ``underflow_budget`` can move a relative error by more than float32's own
    epsilon: the metric's floor tau P lies within 2^24 of it."""
    return m.TAU * m.peak(reference, mask) < underflow_budget(scene) * 2.0**24


def framebuffer_budget(scene: Scene, reference: np.ndarray) -> np.ndarray | float:
    """The absolute error the raster's colour buffer format adds at each pixel: 0 for f32;
    for f16 one half-float ulp of the value, at most 2^-10 |value| + 2^-24 (subnormals), for
    every sample and hence for their mean."""
    if scene.render.framebuffer != "f16":
        return 0.0
    return F16_REL * np.abs(np.asarray(reference, np.float64)) + F16_SUBNORMAL


def _excess(test: np.ndarray, ref: np.ndarray, mask: np.ndarray,
            budget: np.ndarray | float) -> np.ndarray:
    """(H, W, 3) max(0, |test - ref| - budget) / max(|ref|, tau P): the relative error left
    beyond ``budget``, 0 outside the mask and where non-finite (counted apart)."""
    _, peak = m.relative_error(test, ref, mask)
    t = np.asarray(test, np.float64)
    r = np.asarray(ref, np.float64)
    with np.errstate(invalid="ignore"):  # non-finite pixels are counted apart, not here
        excess = np.maximum(np.abs(t - r) - budget, 0.0) / np.maximum(
            np.abs(r), m.TAU * peak if peak > 0 else 1e-30)
    return np.where(mask[..., None] & np.isfinite(excess), excess, 0.0)


def mean_excess(test: np.ndarray, ref: np.ndarray, mask: np.ndarray,
                budget: np.ndarray | float) -> float:
    """rel_mae beyond ``budget``: the mean over the mask's pixels and channels of ``_excess``
    (``metrics.compute``'s rel_mae with each pixel's error reduced by its budget)."""
    if not mask.any():
        return 0.0
    excess = _excess(test, ref, mask, budget)
    return float(excess[mask].mean())


def excess_error(test: np.ndarray, ref: np.ndarray, mask: np.ndarray,
                 budget: np.ndarray) -> tuple[float, tuple[int, int] | None]:
    """max over the mask of max(0, |test - ref| - budget) / max(|ref|, tau P), and where."""
    excess = _excess(test, ref, mask, budget)
    if not mask.any():
        return 0.0, None
    y, x, _ = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return float(excess[y, x].max()), (int(x), int(y))
