"""Noise-aware comparison of a deterministic image with a stochastic reference.

A stochastic reference pass (``ReferenceImage.stochastic``) is an estimate ``r`` of the truth with
a per-pixel variance ``v`` of its mean (``validate.reference.mitsuba.moments``). The deterministic side
``e`` is the raster (for a model pass) or Mitsuba's deterministic model pass (for a deviation).
One epsilon cannot judge such a pair; ``check`` runs three tests and reports what it used:

1. Per-pixel z-test, for outliers (what Mitsuba's own render tests do, MITSUBA_NOTES.md sec. 7):
   z_i = max(|r_i - e_i| - a_i, 0) / sqrt(v_i) for every (pixel, channel) of the mask, where a_i
   is the float32 allowance below; p_i from Student's t with spp - 1 degrees of freedom (the
   variance is estimated from the same samples); Sidak-corrected level
   alpha_px = 1 - (1 - ALPHA)^(1 / N). Like Mitsuba's tests, up to OUTLIER_FRACTION of the
   (pixel, channel) pairs may fall below alpha_px: a variance estimated from the samples
   themselves is too small in pixels where rare, large samples were missed. Below MIN_SPP
   samples the per-pixel variances are too unreliable to judge with; outliers are then only
   reported.
   Rare-event floor: a pixel whose spp samples all missed an event of probability q (whose
   samples differ from the others by at most d_i) is off by q * d_i while its estimated variance
   is 0. The standard error is floored at d_i * ln(1 / OUTLIER_FRACTION) / (z_px * spp), which
   flags such a pixel only if q * spp > ln(1 / OUTLIER_FRACTION), i.e. with probability
   (1 - q)^spp < exp(-q * spp) < OUTLIER_FRACTION.
   The variance of each pixel is raised to the mean variance of its 3x3 neighbourhood inside
   the mask when that is larger, for the same reason (a pixel whose spp samples all missed a rare
   event reports zero variance; its neighbours usually did not miss it). This only makes the
   test more conservative.
2. Pooled test, for small global bias (which the per-pixel test cannot see at practical spp):
   per channel, b = mean_i (r_i - e_i) / d_i with standard error sqrt(sum_i v_i / d_i^2) / N
   (pixels are independent); it rejects when |b| - A > z * se, z two-sided at ALPHA with a
   Sidak correction over the 3 channels. It uses the RAW variance estimates, without the floors
   of the per-pixel test: their sum is an unbiased estimate of the variance of the sum, even
   where single pixels missed a rare event (the pixels that caught it carry its variance). Denominators d_i = max(|e_i|, tau * P_e) come from the
   DETERMINISTIC side: dividing by the noisy r would bias the mean by about the squared relative
   standard error (Jensen: E[1/r] > 1/E[r]), which at 256 spp is larger than the effects sought.
2b. Excess mean error, for errors of both signs (which cancel in the pooled bias of test 2: a
   blur is too bright in some pixels and too dark in others): the excess rel_mae below (the
   metric minus what the reference's own noise scores) must not exceed A by more than
   z * 2 * sd(rel_mae), z one-sided at ALPHA; 2 sd bounds the sd of the difference of the two
   noisy metrics (Cauchy-Schwarz). Needs the independent noise draw; skipped without it.
3. Convergence of the reference: the pooled test must detect a global relative bias of
   ``detect_bias`` (beyond the allowance) with probability POWER, i.e.
   se <= detect_bias / (z_alpha + z_power). When it is larger and neither test rejects, the
   verdict is "too noisy": neither pass nor fail. (A rejection stands even with a noisy
   reference: the tests account for the noise, which can hide a difference but not make one.)

Float32 allowances: a_i = (max_rel_tol + accum) * d_i and A = rel_mae_tol + accum, with the
scene's tolerance (for an exact scene that is the float32 bound of ``validate.judge.tolerances``) and
accum = (spp - 1) * eps32, the worst-case relative error of the film's float32 sum of spp samples.

Excess error: metric(e, r) minus the metric between the reference and an independent draw of its
own noise, metric(r - noise_sample, r) (with two equal halves A and B, r - noise_sample = B). The
latter is what a perfect raster would score against this reference, so the difference is the
part of the error that the reference's noise does not explain.

Modes: ``"equal"`` (the deterministic side should equal the truth within tolerance: model
passes, deviations expected absent) fails when a test rejects; ``"differ"`` (deviations expected
present) passes when one rejects.

Images are (H, W, 3) float arrays, linear RGB; masks (H, W) bool.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np

from validate.judge import metrics as m
from validate.scene.lights import EPS32

ALPHA = 0.01  # family-wise false-alarm probability of each test
POWER = 0.99  # probability with which a converged reference detects a bias of detect_bias
OUTLIER_FRACTION = 0.0025  # share of (pixel, channel) outliers tolerated, as in Mitsuba's tests
MIN_SPP = 16  # below this the per-pixel variance estimate is too unreliable to test with
DEFAULT_DETECT_BIAS = 0.01  # the suite's default for expect.detect_bias (docs/scene-format.md)
# The advice of a "too noisy" reason: what sets the sample count of the pass. An independent-
# sampler pass (ambient occlusion) takes [reference] spp; a supersampled pass takes
# (render.ssaa * reference.supersample)^2 jittered strata, which [reference] spp does not change.
SPP_REMEDY = "raise [reference] spp"
SUPERSAMPLE_REMEDY = "raise [reference] supersample; [reference] spp does not set its samples"

Status = Literal["pass", "fail", "too_noisy"]
Mode = Literal["equal", "differ"]


@dataclass(frozen=True)
class NoiseCheck:
    """What the noise-aware comparison used and found (``to_dict`` goes into results.json)."""

    name: str
    mode: Mode
    status: Status
    reason: str
    spp: int
    # per-pixel test
    tested: int = 0  # (pixel, channel) pairs
    alpha_pixel: float = 0.0  # Sidak level
    outliers: int = 0
    outliers_allowed: int = 0
    worst_z: float = 0.0
    worst_pixel: tuple[int, int] | None = None  # (x, y), row 0 = top
    # pooled test, per channel R, G, B
    bias: tuple[float, ...] = ()  # mean signed relative difference (r - e) / d
    bias_se: tuple[float, ...] = ()
    bias_p: tuple[float, ...] = ()
    # convergence
    detect_bias: float = DEFAULT_DETECT_BIAS
    se_required: float = 0.0
    converged: bool = False
    median_rel_se: float = 0.0  # median per-pixel standard error / d
    allowance_pixel: float = 0.0  # relative, per pixel (max_rel tolerance + accumulation)
    allowance_pooled: float = 0.0  # relative, pooled (rel_mae tolerance + accumulation)
    # excess error
    metrics: dict[str, float] = field(default_factory=dict)  # metric(e, r)
    noise_floor: dict[str, float] = field(default_factory=dict)  # metric(r - noise, r)
    excess: dict[str, float] = field(default_factory=dict)
    metric_sd: dict[str, float] = field(default_factory=dict)  # noise sd of metric(e, r)
    excess_mae_z: float = 0.0  # (excess rel_mae - allowance) / (2 sd), test 2b (0: not run)

    @property
    def rejected(self) -> bool:
        """Did a test find a difference beyond noise and allowance?"""
        return (self.outliers > self.outliers_allowed
                or any(p < _sidak(ALPHA, 3) for p in self.bias_p)
                or self.excess_mae_z > _one_sided_z(ALPHA))

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["worst_pixel"] = list(self.worst_pixel) if self.worst_pixel else None
        d["rejected"] = self.rejected
        for key in ("bias", "bias_se", "bias_p"):
            d[key] = list(d[key])
        return d


def _sidak(alpha: float, n: int) -> float:
    """Per-test level keeping the family-wise false-alarm probability at alpha over n tests."""
    return -math.expm1(math.log1p(-alpha) / max(n, 1))


def _two_sided_z(level: float) -> float:
    from scipy.special import ndtri

    return float(-ndtri(level / 2.0))


def _one_sided_z(level: float) -> float:
    from scipy.special import ndtri

    return float(-ndtri(level))


def se_required(detect_bias: float) -> float:
    """Largest pooled standard error with which a relative bias of ``detect_bias`` is detected
    with probability POWER by the pooled test (two-sided, Sidak over 3 channels)."""
    from scipy.special import ndtri

    z_alpha = _two_sided_z(_sidak(ALPHA, 3))
    z_power = float(ndtri(POWER))
    return detect_bias / (z_alpha + z_power)


def _neighbourhood_variance(variance: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """max(v, mean of v over the 3x3 neighbourhood inside the mask), per channel."""
    from scipy.ndimage import uniform_filter

    w = mask.astype(np.float64)
    vw = variance * w[..., None]
    num = np.stack([uniform_filter(vw[..., c], size=3, mode="constant") for c in range(3)], -1)
    den = uniform_filter(w, size=3, mode="constant")[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        local = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)
    return np.maximum(variance, local)


def _metric_dict(metrics: m.Metrics) -> dict[str, float]:
    return {"rel_mae": metrics.rel_mae, "max_rel": metrics.max_rel, "rmse": metrics.rmse}


def check(
    name: str,
    expected: np.ndarray,
    reference: np.ndarray,
    variance: np.ndarray | None,
    mask: np.ndarray,
    *,
    spp: int,
    rel_mae_tol: float,
    max_rel_tol: float,
    detect_bias: float = DEFAULT_DETECT_BIAS,
    noise_sample: np.ndarray | None = None,
    mode: Mode = "equal",
    remedy: str = SPP_REMEDY,
) -> NoiseCheck:
    """Judge the deterministic ``expected`` against the stochastic ``reference`` (see module doc).

    expected, reference, variance, noise_sample : (H, W, 3) float, linear RGB; ``variance`` is
        that of each pixel's mean, ``noise_sample`` an independent draw of reference - truth
    mask : (H, W) bool, the pixels to judge (interior)
    rel_mae_tol, max_rel_tol : the scene's tolerances (float32 allowances for exact scenes)
    remedy : the advice a "too noisy" reason ends with: the key that sets this reference's
        sample count (``SPP_REMEDY``, or ``SUPERSAMPLE_REMEDY`` for a supersampled pass, whose
        count ``[reference] spp`` does not change)
    """
    e = np.asarray(expected, np.float64)
    r = np.asarray(reference, np.float64)
    if e.shape != r.shape or e.ndim != 3 or e.shape[2] != 3:
        from validate.errors import ComparisonError

        raise ComparisonError(f"{name}: image sizes differ: reference {r.shape}, "
                              f"expected {e.shape}")
    required = se_required(detect_bias)
    base = {"name": name, "mode": mode, "spp": spp, "detect_bias": detect_bias,
            "se_required": required}
    observed = m.compute(e, r, mask)
    metrics = _metric_dict(observed)
    floor: dict[str, float] = {}
    excess: dict[str, float] = {}
    if noise_sample is not None:
        floor = _metric_dict(m.compute(r - np.asarray(noise_sample, np.float64), r, mask))
        excess = {k: metrics[k] - floor[k] for k in metrics}
    base.update(metrics=metrics, noise_floor=floor, excess=excess)

    finite = np.all(np.isfinite(e) & np.isfinite(r), axis=-1)
    sel = mask & finite
    if variance is None:
        return NoiseCheck(status="too_noisy", reason=(
            f"{name}: the reference has no variance estimate ({spp} sample(s) per pixel); "
            f"{remedy}"), **base)  # type: ignore[arg-type]
    if not sel.any():
        return NoiseCheck(status="fail", reason=f"{name}: no interior pixels to compare",
                          **base)  # type: ignore[arg-type]

    accum = max(spp - 1, 0) * EPS32
    allow_px = max_rel_tol + accum
    allow_pool = rel_mae_tol + accum
    peak = float(np.max(np.abs(e[sel])))
    d = np.maximum(np.abs(e), m.TAU * peak if peak > 0 else 1.0)
    v_raw = np.maximum(np.asarray(variance, np.float64), 0.0)
    v = _neighbourhood_variance(v_raw, sel)
    diff = r - e

    # 1. per-pixel z-test with the Sidak correction
    n_tests = 3 * int(np.count_nonzero(sel))
    alpha_px = _sidak(ALPHA, n_tests)
    z_px = _two_sided_z(alpha_px)
    # rare-event floor (module doc): a pixel whose samples all missed an event of probability q
    # is off by q * d; with this floor it is an outlier only if q * spp > ln(1 / OUTLIER_FRACTION)
    se_floor = d * (math.log(1.0 / OUTLIER_FRACTION) / (z_px * max(spp, 1)))
    se = np.maximum(np.sqrt(v), se_floor)
    excess_px = np.maximum(np.abs(diff) - allow_px * d, 0.0)
    z = excess_px / se
    z_sel = z[sel]  # (n, 3)
    from scipy.special import stdtr

    dof = max(spp - 1, 1)
    p = 2.0 * stdtr(dof, -z_sel)
    outliers = int(np.count_nonzero(p < alpha_px))
    allowed = math.floor(OUTLIER_FRACTION * n_tests)
    z_in_mask = np.where(sel[..., None], z, -1.0)
    flat = int(np.argmax(z_in_mask))
    yy, xx, _c = np.unravel_index(flat, z.shape)
    worst_pixel = (int(xx), int(yy)) if z_in_mask.flat[flat] > 0 else None

    # 2. pooled test per channel
    rel = diff / d
    count = int(np.count_nonzero(sel))
    bias = rel[sel].mean(axis=0)
    bias_se = np.sqrt((v_raw / d**2)[sel].sum(axis=0)) / count
    z_pool = np.maximum(np.abs(bias) - allow_pool, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        zp = np.where(z_pool > 0, z_pool / bias_se, 0.0)
    zp = np.where(np.isnan(zp), np.inf, zp)
    from scipy.special import ndtr

    bias_p = 2.0 * ndtr(-zp)

    # noise sd of rel_mae (sd of |N(0, s)| is s sqrt(1 - 2/pi)) and of max_rel (se at the max)
    rel_se = se / d
    raw_rel_var = v_raw / d**2
    metric_sd = {"rel_mae": float(math.sqrt((1.0 - 2.0 / math.pi) * raw_rel_var[sel].sum())
                                  / (3 * count)),
                 "max_rel": float(rel_se[sel].max())}
    converged = bool(np.max(bias_se) <= required) and spp >= MIN_SPP
    # 2b. excess mean error beyond the allowance (errors of both signs cancel in test 2)
    excess_mae_z = 0.0
    if excess and spp >= MIN_SPP:
        over = excess["rel_mae"] - allow_pool
        sd2 = 2.0 * metric_sd["rel_mae"]
        excess_mae_z = (math.inf if over > 0 else 0.0) if sd2 <= 0 else max(over / sd2, 0.0)
    if spp < MIN_SPP:
        allowed = n_tests  # too few samples to trust per-pixel variances: report, do not judge
    partial = NoiseCheck(
        status="pass", reason="", tested=n_tests, alpha_pixel=alpha_px, outliers=outliers,
        outliers_allowed=allowed, worst_z=float(np.max(z_sel)) if n_tests else 0.0,
        worst_pixel=worst_pixel, bias=tuple(float(b) for b in bias),
        bias_se=tuple(float(s) for s in bias_se), bias_p=tuple(float(q) for q in bias_p),
        converged=converged, median_rel_se=float(np.median(rel_se[sel])),
        allowance_pixel=allow_px, allowance_pooled=allow_pool, metric_sd=metric_sd,
        excess_mae_z=excess_mae_z, **base,  # type: ignore[arg-type]
    )
    return _decide(partial, remedy)


def _decide(c: NoiseCheck, remedy: str = "") -> NoiseCheck:
    from dataclasses import replace

    worst_bias = max(range(3), key=lambda i: abs(c.bias[i]))
    found = []
    if c.outliers > c.outliers_allowed:
        found.append(f"{c.outliers} of {c.tested} (pixel, channel) values differ beyond noise "
                     f"(Sidak level {c.alpha_pixel:.2g}; {c.outliers_allowed} tolerated), worst "
                     f"z {c.worst_z:.3g} at pixel {c.worst_pixel}")
    if any(p < _sidak(ALPHA, 3) for p in c.bias_p):
        found.append(f"global relative bias {c.bias[worst_bias]:+.3g} in channel "
                     f"{'RGB'[worst_bias]} (standard error {c.bias_se[worst_bias]:.2g}, "
                     f"p = {c.bias_p[worst_bias]:.2g})")
    if c.excess_mae_z > _one_sided_z(ALPHA):
        found.append(f"rel_mae beyond noise {c.excess.get('rel_mae', 0.0):.3g} > "
                     f"{c.allowance_pooled:.3g} (z {c.excess_mae_z:.3g}; errors of both signs, "
                     "which the pooled bias does not see)")
    why = []
    if c.spp < MIN_SPP:
        why.append(f"{c.spp} samples per pixel are too few to estimate its variance (at least "
                   f"{MIN_SPP})")
    if max(c.bias_se) > c.se_required:
        why.append(f"pooled standard error {max(c.bias_se):.2g} > {c.se_required:.2g}, needed "
                   f"to detect a {100 * c.detect_bias:.3g}% bias")
    noisy = "the reference is too noisy: " + "; ".join(why)
    more = f" ({remedy or SPP_REMEDY})"
    if c.mode == "equal":
        if found:
            return replace(c, status="fail", reason=f"{c.name}: " + "; ".join(found))
        if not c.converged:
            return replace(c, status="too_noisy", reason=f"{c.name}: {noisy}{more}")
        return replace(c, status="pass", reason="")
    if found:
        return replace(c, status="pass", reason="")
    if not c.converged:
        return replace(c, status="too_noisy", reason=f"{c.name}: expected present, but {noisy}"
                                                     f"{more}")
    return replace(c, status="fail", reason=(
        f"{c.name} was expected present but is indistinguishable from the model within noise "
        f"(pooled bias {c.bias[worst_bias]:+.3g} +- {c.bias_se[worst_bias]:.2g}, "
        f"{c.outliers} per-pixel outliers)"))
