"""Tests of the tester: the noise-aware comparison (validate.judge.noise) on synthetic references with
known noise, then on real Mitsuba ambient-occlusion renders against a closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from validate.judge import noise

EXACT = {"rel_mae_tol": 2e-5, "max_rel_tol": 1e-4}  # the suite's exact-scene tolerance


def smooth_image(shape: tuple[int, int] = (48, 48)) -> np.ndarray:
    """(H, W, 3) float64, positive, slowly varying: a stand-in for a truth image."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    base = 0.3 + 0.5 * np.exp(-((x - 0.4) ** 2 + (y - 0.6) ** 2) * 4.0)
    return np.stack([base, 0.7 * base, 0.4 * base + 0.05], axis=-1)


def synthetic_reference(truth: np.ndarray, spp: int, seed: int, rel_sd: float = 0.5
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reference, estimated variance of the mean, noise sample) for Gaussian samples of
    per-sample standard deviation rel_sd * truth; the variance estimate has spp - 1 dof."""
    rng = np.random.default_rng(seed)
    var_mean = (rel_sd * truth) ** 2 / spp
    ref = truth + rng.normal(size=truth.shape) * np.sqrt(var_mean)
    var_est = var_mean * rng.chisquare(spp - 1, truth.shape) / (spp - 1)
    sample = rng.normal(size=truth.shape) * np.sqrt(var_mean)
    return ref, var_est, sample


MASK = np.ones((48, 48), bool)


def test_unbiased_noisy_image_passes() -> None:
    truth = smooth_image()
    for seed in range(5):
        ref, var, sample = synthetic_reference(truth, 256, seed)
        c = noise.check("synthetic", truth, ref, var, MASK, spp=256, noise_sample=sample, **EXACT)
        assert c.status == "pass", c.reason
        assert c.converged and c.outliers <= c.outliers_allowed


def test_false_alarm_rate_is_at_most_the_design_level() -> None:
    """Under the null hypothesis each of the two tests rejects with probability <= ALPHA."""
    truth = smooth_image((24, 24))
    mask = np.ones((24, 24), bool)
    trials, alarms = 200, 0
    for seed in range(trials):
        ref, var, _ = synthetic_reference(truth, 256, 1000 + seed)
        alarms += noise.check("null", truth, ref, var, mask, spp=256, **EXACT).status == "fail"
    # binomial(200, 2 * ALPHA): mean 4; P(X > 12) < 1e-3
    assert alarms <= 12, f"{alarms} false alarms in {trials} unbiased trials"


def test_one_percent_global_bias_is_caught() -> None:
    truth = smooth_image()
    ref, var, sample = synthetic_reference(truth, 256, 7)
    c = noise.check("biased", truth * 1.01, ref, var, MASK, spp=256, noise_sample=sample, **EXACT)
    assert c.status == "fail"
    assert "global relative bias" in c.reason
    # the per-pixel test alone cannot see it at this spp: that is why the pooled test exists
    assert c.outliers <= c.outliers_allowed
    assert np.allclose(c.bias, 1 / 1.01 - 1, atol=5 * max(c.bias_se))


def test_pooled_test_has_the_designed_power_at_the_required_standard_error() -> None:
    """At se == se_required, a bias of detect_bias (beyond the allowance) is detected with
    probability POWER: check the derivation by simulation."""
    detect = 0.01
    n = 32 * 32
    mask = np.ones((32, 32), bool)
    truth = np.full((32, 32, 3), 0.5)
    # per-pixel sd of the mean / truth, so that the pooled se is just below se_required
    rel_sd_mean = 0.98 * noise.se_required(detect) * math.sqrt(n)
    spp = 1024
    rel_sd = rel_sd_mean * math.sqrt(spp)
    detected, trials = 0, 200
    for seed in range(trials):
        ref, var, _ = synthetic_reference(truth, spp, 5000 + seed, rel_sd=rel_sd)
        expected = truth / (1 + detect + 2e-5 + (spp - 1) * noise.EPS32)
        c = noise.check("power", expected, ref, var, mask, spp=spp, detect_bias=detect, **EXACT)
        detected += any(p < noise._sidak(noise.ALPHA, 3) for p in c.bias_p)
    # binomial(200, 0.99): P(X < 192) < 1e-3
    assert detected >= 192, f"detected {detected} of {trials}"


def test_local_outlier_is_caught_by_the_per_pixel_test() -> None:
    truth = smooth_image()
    ref, var, _ = synthetic_reference(truth, 256, 3)
    wrong = truth.copy()
    wrong[10:14, 30:34] *= 1.5  # 16 pixels 50 % too bright
    c = noise.check("local", wrong, ref, var, MASK, spp=256, **EXACT)
    assert c.status == "fail"
    assert c.outliers > c.outliers_allowed
    assert "differ beyond noise" in c.reason
    x, y = c.worst_pixel
    assert 30 <= x < 34 and 10 <= y < 14


def test_too_few_samples_is_reported_as_such() -> None:
    truth = smooth_image()
    ref, var, _ = synthetic_reference(truth, 4, 11)
    c = noise.check("few", truth, ref, var, MASK, spp=4, **EXACT)
    assert c.status == "too_noisy"
    assert "too few" in c.reason and "raise [reference] spp" in c.reason


def test_too_large_pooled_error_is_reported_as_too_noisy() -> None:
    truth = smooth_image((8, 8))
    ref, var, _ = synthetic_reference(truth, 64, 2, rel_sd=1.0)
    c = noise.check("noisy", truth, ref, var, np.ones((8, 8), bool), spp=64, **EXACT)
    assert max(c.bias_se) > c.se_required
    assert c.status == "too_noisy"
    assert "pooled standard error" in c.reason


def test_a_clear_difference_fails_even_with_a_noisy_reference() -> None:
    truth = smooth_image((8, 8))
    ref, var, _ = synthetic_reference(truth, 64, 2, rel_sd=1.0)
    c = noise.check("noisy", truth * 1.5, ref, var, np.ones((8, 8), bool), spp=64, **EXACT)
    assert c.status == "fail"


def test_no_variance_is_too_noisy() -> None:
    truth = smooth_image()
    c = noise.check("single", truth, truth, None, MASK, spp=1, **EXACT)
    assert c.status == "too_noisy" and "no variance estimate" in c.reason


def test_differ_mode_passes_only_when_a_difference_is_found() -> None:
    truth = smooth_image()
    ref, var, _ = synthetic_reference(truth, 256, 5)
    same = noise.check("present", truth, ref, var, MASK, spp=256, mode="differ", **EXACT)
    assert same.status == "fail" and "indistinguishable" in same.reason
    darker = noise.check("present", truth / 0.9, ref, var, MASK, spp=256, mode="differ", **EXACT)
    assert darker.status == "pass"


def test_zero_variance_reference_is_judged_at_float32_precision() -> None:
    """A stochastic pass whose samples are all equal (an unoccluded ambient pass) has zero
    variance: round-off within the allowance passes, anything more fails."""
    truth = smooth_image().astype(np.float32)
    zero = np.zeros_like(truth)
    ulp = np.spacing(truth)
    ok = noise.check("exact", truth + 4 * ulp, truth, zero, MASK, spp=256, **EXACT)
    assert ok.status == "pass", ok.reason
    off = noise.check("exact", truth * (1 + 1e-3), truth, zero, MASK, spp=256, **EXACT)
    assert off.status == "fail"


def test_excess_error_removes_the_noise_floor() -> None:
    truth = smooth_image()
    ref, var, sample = synthetic_reference(truth, 256, 9)
    c = noise.check("excess", truth, ref, var, MASK, spp=256, noise_sample=sample, **EXACT)
    # a perfect image scores what the noise alone scores: the excess is small against the floor
    assert abs(c.excess["rel_mae"]) < 0.05 * c.noise_floor["rel_mae"]
    biased = noise.check("excess", truth * 1.05, ref, var, MASK, spp=256, noise_sample=sample,
                         **EXACT)
    assert biased.excess["rel_mae"] > 0.5 * 0.05


def test_size_mismatch_has_its_own_message() -> None:
    from validate.errors import ComparisonError

    with pytest.raises(ComparisonError, match="sizes differ"):
        noise.check("size", np.zeros((4, 4, 3)), np.zeros((4, 5, 3)), np.zeros((4, 5, 3)),
                    np.ones((4, 4), bool), spp=16, **EXACT)


def test_detect_bias_key_is_validated(make_scene) -> None:  # type: ignore[no-untyped-def]
    from validate.errors import SceneError

    text = """
        [camera]
        position = [0, 1, 2]
        target = [0, 0, 0]
        [materials.m]
        [[objects]]
        shape = "plane"
        material = "m"
        [expect]
        detect_bias = {}
        """
    assert make_scene(text.format("0.05")).expect.detect_bias == 0.05
    with pytest.raises(SceneError, match=r"expect.detect_bias: must be in \(0, 1\), got 2"):
        make_scene(text.format("2.0"))


def test_errors_of_both_signs_beyond_the_rel_mae_bound_fail() -> None:
    """A blur-like error, +-30 % in a checkerboard, has no global bias: the pooled test cannot
    see it, but its rel_mae (beyond the reference's noise) is 3x the stated bound of 0.1."""
    truth = smooth_image()
    y, x = np.mgrid[0:48, 0:48]
    sign = np.where((x + y) % 2 == 0, 1.0, -1.0)[..., None]
    raster = truth * (1.0 + 0.3 * sign)
    ref, var, sample = synthetic_reference(truth, 256, 7)
    c = noise.check("blur", raster, ref, var, MASK, spp=256, noise_sample=sample,
                    rel_mae_tol=0.1, max_rel_tol=1.0)
    assert max(abs(b) for b in c.bias) < 0.1 and c.outliers <= c.outliers_allowed
    assert c.status == "fail" and "rel_mae beyond noise" in c.reason, c.reason


def test_excess_rel_mae_test_has_no_false_alarms_on_a_perfect_image() -> None:
    truth = smooth_image((24, 24))
    mask = np.ones((24, 24), bool)
    alarms = 0
    for seed in range(100):
        ref, var, sample = synthetic_reference(truth, 256, 3000 + seed)
        c = noise.check("null", truth, ref, var, mask, spp=256, noise_sample=sample, **EXACT)
        alarms += c.excess_mae_z > 0 and c.status == "fail" and "rel_mae beyond" in c.reason
    assert alarms <= 4, f"{alarms} false alarms of the excess rel_mae test in 100 trials"


def test_too_noisy_advice_names_the_key_that_sets_the_samples() -> None:
    truth = smooth_image()
    ref, var, _ = synthetic_reference(truth, 4, 11)
    c = noise.check("few", truth, ref, var, MASK, spp=4, remedy=noise.SUPERSAMPLE_REMEDY,
                    **EXACT)
    assert c.status == "too_noisy" and "raise [reference] supersample" in c.reason
    assert "raise [reference] spp" not in c.reason
    c = noise.check("single", truth, truth, None, MASK, spp=1,
                    remedy=noise.SUPERSAMPLE_REMEDY, **EXACT)
    assert c.status == "too_noisy" and "raise [reference] supersample" in c.reason


def test_a_supersampled_scene_too_noisy_is_told_to_raise_supersample(
        make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A supersampled reference takes (ssaa * supersample)^2 jittered strata whatever
    [reference] spp says: its too-noisy advice must name supersample (it said spp, which
    changes nothing: the same reasons at spp = 4096). The ambient-occlusion pass is sampled
    with spp and keeps that advice."""
    from validate.runner import RunSettings, run_scene

    scene = make_scene("""
        [render]
        width = 24
        height = 16
        [camera]
        position = [0.0, 1.0, 1.2]
        target = [0.0, 0.0, 0.0]
        [[lights]]
        type = "directional"
        direction = [0.3, -1.0, -0.4]
        irradiance = 3.0
        [materials.m]
        kd = 0.9
        [[objects]]
        shape = "plane"
        material = "m"
        scale = 4.0
        [reference]
        supersample = 2
        spp = 4096
        [expect]
        shadow = "absent"
        rel_mae = 0.5
        max_rel = 5.0
        [expect.measured]
        rel_mae = 0.1
        date = "2027-01-01"
        provenance = "test"
    """)
    result = run_scene(scene, RunSettings(timing_frames=0))
    assert result.status == "too_noisy", result.verdict.reasons
    assert result.verdict.too_noisy
    for reason in result.verdict.too_noisy:
        assert "raise [reference] supersample" in reason, reason
        assert "raise [reference] spp" not in reason, reason


# -- mutation-tested (round 2): the tests' levels and allowances from their closed forms --------
# Synthetic, noise-free stand-ins whose statistics are set exactly: the deterministic side is 1
# everywhere (d = 1), the reference's per-pixel variance of the mean is s^2 (s chosen), so the
# pooled standard error is s / sqrt(N) and every per-pixel z is |r - e| beyond its allowance / s.
ZERO_TOL = {"rel_mae_tol": 0.0, "max_rel_tol": 0.0}
SPP = 64
ACCUM = (SPP - 1) * 2.0**-24  # the film's float32 accumulation allowance, relative


def _stand_in(n: int, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(expected 1, reference 1, variance s^2), each (n, n, 3)."""
    ones = np.ones((n, n, 3))
    return ones, ones.copy(), np.full((n, n, 3), s * s)


def _sidak(alpha: float, n: int) -> float:
    return 1.0 - (1.0 - alpha) ** (1.0 / n)


def _alternate(mask: np.ndarray) -> np.ndarray:
    """(H, W, 1) +1 and -1 in turn over the pixels of ``mask`` (an even count: their pooled
    mean is 0), 0 elsewhere."""
    signs = np.zeros(mask.shape)
    signs[mask] = np.where(np.arange(int(mask.sum())) % 2 == 0, 1.0, -1.0)
    return signs[..., None]


@pytest.mark.parametrize(("z", "status"), [(3.5, "fail"), (2.5, "pass")])
def test_the_pooled_test_rejects_at_the_two_sided_level_alpha_over_three_channels(
        z: float, status: str) -> None:
    """The pooled test is two-sided at ALPHA = 0.01 Sidak-corrected over the 3 channels: it
    rejects a bias of z standard errors beyond its allowance where z > Phi^-1(1 - a / 2),
    a = 1 - 0.99^(1/3) (2.94). 30 x 30 pixels of s = 0.05: se = 0.05 / 30, converged (the
    required se for a 1 % bias is 0.01 / (2.94 + 2.33) = 0.0019)."""
    from scipy.special import ndtri

    critical = float(-ndtri(_sidak(0.01, 3) / 2.0))
    assert 2.5 < critical < 3.5
    required = 0.01 / (critical + float(ndtri(0.99)))
    n, s = 30, 0.05
    se = s / n
    assert se < required
    e, r, v = _stand_in(n, s)
    r = r + ACCUM + z * se  # every pixel: a bias of z pooled standard errors beyond ACCUM
    c = noise.check("pooled", e, r, v, np.ones((n, n), bool), spp=SPP, **ZERO_TOL)
    assert c.bias_se == pytest.approx((se,) * 3, rel=1e-9)
    assert c.se_required == pytest.approx(required, rel=1e-9)
    assert c.outliers == 0  # each pixel is 0.06 s to 0.09 s off: no per-pixel outlier
    assert c.status == status, c.reason


def test_the_per_pixel_test_is_two_sided() -> None:
    """Per (pixel, channel) p = 2 P(T > z) with Student's t of spp - 1 degrees of freedom,
    against the Sidak level over all 3 N values: z between the one-sided and the two-sided
    critical values is not an outlier. 60 such pixels of 900 (180 values, 6 tolerated)."""
    from scipy.stats import t as student

    n, s = 30, 0.05
    alpha_px = _sidak(0.01, 3 * n * n)
    one, two = (float(student.isf(a, SPP - 1)) for a in (alpha_px, alpha_px / 2.0))
    z = 0.5 * (one + two)
    assert two - one > 0.15
    e, r, v = _stand_in(n, s)
    chosen = np.zeros((n, n), bool)
    chosen.flat[::15] = True  # 60 pixels
    r = r + _alternate(chosen) * (ACCUM + z * s)
    c = noise.check("per-pixel", e, r, v, np.ones((n, n), bool), spp=SPP, **ZERO_TOL)
    assert c.alpha_pixel == pytest.approx(alpha_px, rel=1e-9)
    assert c.worst_z == pytest.approx(z, rel=1e-6)
    assert c.outliers == 0 and c.status == "pass", c.reason
    # beyond the two-sided value they are outliers
    r2 = np.ones((n, n, 3)) + _alternate(chosen) * (ACCUM + (two + 0.1) * s)
    c2 = noise.check("per-pixel", e, r2, v, np.ones((n, n), bool), spp=SPP, **ZERO_TOL)
    assert c2.outliers == 3 * 60 and c2.status == "fail"


def test_a_pixel_without_variance_borrows_its_neighbours() -> None:
    """A pixel whose samples all missed a rare event reports variance 0; its variance is raised
    to the mean over its 3 x 3 neighbourhood (8 s^2 / 9 beside 8 neighbours of s^2). 64
    isolated such pixels 3 s off pass; judged on their own variance (the rare-event floor
    alone, ln(400) / (z_px spp) = 0.02 < s / 2) they would be outliers."""
    n, s = 33, 0.05
    e, r, v = _stand_in(n, s)
    empty = np.zeros((n, n), bool)
    empty[1::4, 1::4] = True  # 8 x 8 pixels, none beside another nor on the image's border
    v[empty] = 0.0
    r = r + _alternate(empty) * 3.0 * s
    c = noise.check("rare", e, r, v, np.ones((n, n), bool), spp=SPP, **ZERO_TOL)
    assert c.worst_z == pytest.approx((3.0 * s - ACCUM) / (s * math.sqrt(8.0 / 9.0)), rel=1e-6)
    assert c.outliers == 0 and c.status == "pass", c.reason


def test_the_per_pixel_allowance_is_the_max_rel_bound_plus_accumulation() -> None:
    """a_i = (max_rel_tol + (spp - 1) eps32) d_i: with max_rel_tol = 0.01 and a reference of
    negligible noise, 60 pixels 0.9 % off pass and 60 pixels 5 % off fail (z beyond a_i)."""
    n, s, spp = 30, 2e-3, 1024
    accum = (spp - 1) * 2.0**-24
    e, _, v = _stand_in(n, s)
    chosen = np.zeros((n, n), bool)
    chosen.flat[::15] = True
    tol = {"rel_mae_tol": 0.0, "max_rel_tol": 0.01}
    inside = noise.check("allow", e, e + _alternate(chosen) * 0.009, v, np.ones((n, n), bool),
                         spp=spp, **tol)
    assert inside.allowance_pixel == pytest.approx(0.01 + accum, rel=1e-12)
    assert inside.outliers == 0 and inside.status == "pass", inside.reason
    beyond = noise.check("allow", e, e + _alternate(chosen) * 0.05, v, np.ones((n, n), bool),
                         spp=spp, **tol)
    assert beyond.worst_z == pytest.approx((0.05 - 0.01 - accum) / s, rel=1e-6)
    assert beyond.status == "fail" and beyond.outliers == 3 * 60


def test_differ_mode_takes_a_rejection_by_a_noisy_reference() -> None:
    """A rejection stands even with a reference too noisy to converge (the tests account for
    its noise, which can hide a difference but not make one): in "differ" mode that is the
    expected difference, found: pass. 10 x 10 pixels of s = 0.1 (se 0.01 > 0.0019), 50 % off."""
    e, r, v = _stand_in(10, 0.1)
    r = 1.5 * r
    mask = np.ones((10, 10), bool)
    present = noise.check("present", e, r, v, mask, spp=SPP, mode="differ", **ZERO_TOL)
    assert not present.converged and present.rejected
    assert present.status == "pass", present.reason
    absent = noise.check("absent", e, r, v, mask, spp=SPP, mode="equal", **ZERO_TOL)
    assert absent.status == "fail"
