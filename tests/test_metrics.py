"""DESIGN.md's metrics on tiny images with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from validate.errors import ComparisonError
from validate.judge import metrics as m
from validate.judge import tolerances as compare


def _img(values) -> np.ndarray:  # type: ignore[no-untyped-def]
    """A 1 x N grey image."""
    a = np.asarray(values, np.float64)
    return np.repeat(a[None, :, None], 3, axis=-1)


def test_relative_error_with_the_tau_floor() -> None:
    ref = _img([1.0, 0.5, 1e-6, 0.0])
    test = _img([1.1, 0.5, 2e-6, 1e-3])
    mask = np.ones((1, 4), bool)
    rel, peak = m.relative_error(test, ref, mask)
    assert peak == 1.0
    # |t - r| / max(|r|, 1e-3 * P): 0.1/1, 0/0.5, 1e-6/1e-3, 1e-3/1e-3
    np.testing.assert_allclose(rel[0, :, 0], [0.1, 0.0, 1e-3, 1.0], rtol=1e-9)
    metrics = m.compute(test, ref, mask)
    assert metrics.rel_mae == pytest.approx((0.1 + 0 + 1e-3 + 1.0) / 4)
    assert metrics.max_rel == pytest.approx(1.0)
    assert metrics.max_rel_pixel == (3, 0)
    assert metrics.max_rel_values == (0.0, pytest.approx(1e-3))
    assert metrics.rmse == pytest.approx(math.sqrt((0.01 + 0 + 1e-12 + 1e-6) / 4))
    assert metrics.psnr == pytest.approx(20 * math.log10(1.0 / metrics.rmse))


def test_mask_limits_the_relative_metrics_but_not_rmse() -> None:
    ref = _img([1.0, 2.0])
    test = _img([1.0, 3.0])
    masked = m.compute(test, ref, np.array([[True, False]]))
    assert masked.rel_mae == 0.0 and masked.max_rel == 0.0 and masked.pixels == 1
    assert masked.peak == 1.0  # P over the mask only
    assert masked.rmse == pytest.approx(math.sqrt(1.0 / 2))


def test_identical_images() -> None:
    ref = _img([0.2, 0.4])
    metrics = m.compute(ref, ref, None)
    assert metrics.rel_mae == 0.0 and metrics.max_rel == 0.0 and metrics.rmse == 0.0
    assert metrics.psnr == math.inf


def test_nonfinite_values_are_counted() -> None:
    ref = _img([1.0, 1.0, 1.0])
    test = _img([1.0, np.nan, np.inf])
    metrics = m.compute(test, ref, None)
    assert metrics.nonfinite_test == 6 and metrics.nonfinite_reference == 0
    verdict = compare.Verdict()
    tol = compare.Tolerance(1.0, 1.0, "test", "scene")
    compare.check_metrics("interior", metrics, tol, verdict)
    assert not verdict.passed and "non-finite" in verdict.reasons[0]


def test_size_mismatch_is_a_comparison_error() -> None:
    with pytest.raises(ComparisonError, match="sizes differ"):
        m.compute(np.zeros((2, 2, 3)), np.zeros((2, 3, 3)))


def test_all_black_reference_with_a_nonzero_test_is_infinitely_wrong() -> None:
    metrics = m.compute(_img([0.0, 1e-3]), _img([0.0, 0.0]), None)
    assert metrics.max_rel == math.inf


def test_check_metrics_uses_the_excess_beyond_the_budget() -> None:
    metrics = m.compute(_img([1.0, 1.002]), _img([1.0, 1.0]), None)
    tol = compare.Tolerance(1.0, 1e-3, "test", "scene")
    strict = compare.Verdict()
    compare.check_metrics("x", metrics, tol, strict)
    assert not strict.passed
    lenient = compare.Verdict()
    compare.check_metrics("x", metrics, tol, lenient, excess=5e-4)
    assert lenient.passed


def test_float32_budget_scales_with_the_gradient() -> None:
    from validate.scene.model import Camera, RenderSettings, Scene

    scene = Scene(file="x", path=None, name="x", render=RenderSettings("render", 4, 1, 1),
                  camera=Camera("camera", (0, 0, 1), (0, 0, 0), fov=90.0), lights=(),
                  materials={}, objects=())
    ref = _img([0.0, 1.0, 2.0, 2.0])
    mask = np.ones((1, 4), bool)
    budget = compare.float32_budget(scene, ref, mask, displacement_px=0.01)
    # gradient 1 per pixel where the image ramps, 0 on the flat end (max of both sides)
    np.testing.assert_allclose(budget[0, :, 0], [0.01, 0.01, 0.01, 0.0])
    # a masked-out neighbour never widens the budget
    budget = compare.float32_budget(scene, ref, np.array([[False, True, True, True]]), 0.01)
    np.testing.assert_allclose(budget[0, :, 0], [0.0, 0.01, 0.01, 0.0])


def test_spot_floor_formula() -> None:
    from validate.scene.model import SpotLight

    light = SpotLight("lights[0]", (0, 1, 0), (0, 0, 0), (1, 1, 1), 30.0, 20.0)
    expected = 8 * 2.0**-24 / (math.sin(math.radians(30)) * math.radians(10) * 1e-3)
    assert compare.spot_floor(light) == pytest.approx(expected)
    hard = SpotLight("lights[0]", (0, 1, 0), (0, 0, 0), (1, 1, 1), 30.0, 30.0)
    assert compare.spot_floor(hard) == 0.0


def test_spot_scene_keeps_the_exact_max_rel_bound() -> None:
    """A spot's ramp floor is a per-pixel budget (spot_ramps), not a global raise of max_rel:
    raised to spot_plane_cone's floor (6.5e-3), a 3 x 3 block 0.5 % too bright in the beam,
    outside the ramp, passed the exact scene."""
    from pathlib import Path

    from validate.scene.classes import EXACT_MAX_REL, exact_bounds
    from validate.scene.loader import load_scene

    root = Path(__file__).resolve().parents[1] / "reference_scenes"
    for name in ("spot_plane_cone", "hard_spot_edges_on_pixels"):
        bounds = exact_bounds(load_scene(root / f"{name}.toml"))
        assert bounds.max_rel == EXACT_MAX_REL, name
        assert "per-pixel" in bounds.why


def test_tau_is_the_scene_models_tau() -> None:
    """metrics.TAU repeats validate.scene.classes.TAU (so that ``validate compare`` need not
    import the scene model): the two must not drift apart."""
    from validate.scene.classes import TAU

    assert m.TAU == TAU


def test_relative_error_is_the_one_compute_uses() -> None:
    """compute_with_relative_error's array is relative_error's, zero denominators and
    non-finite entries included, and its metrics are compute's."""
    ref = _img([1.0, 0.0, 0.0, np.nan, np.inf, 0.25])
    test = _img([1.5, 0.0, 2e-3, 0.5, np.inf, -0.25])
    for peak in (1.0, 0.0):  # tau P > 0, and P = 0 (every |r| <= 0 floor: 0/0 and d/0)
        r = ref * peak if peak else np.where(np.isfinite(ref), 0.0, ref)
        mask = np.ones((1, 6), bool)
        metrics, rel = m.compute_with_relative_error(test, r, mask)
        want, _ = m.relative_error(test, r, mask)
        np.testing.assert_array_equal(rel, want)
        assert metrics == m.compute(test, r, mask)
        assert np.isnan(rel[0, 3]).all() and np.isnan(rel[0, 4]).all()


def test_no_finite_pair_is_undefined_not_no_error() -> None:
    # a reference with no finite value: nothing was compared, so the errors are undefined
    # (NaN), not 0 as for identical images (validate compare printed rmse 0, psnr inf)
    test = np.ones((4, 4, 3), np.float32)
    ref = np.full((4, 4, 3), np.nan, np.float32)
    got = m.compute(test, ref)
    assert got.nonfinite_reference == 48 and got.pixels == 16
    assert math.isnan(got.rel_mae) and math.isnan(got.max_rel)
    assert math.isnan(got.rmse) and math.isnan(got.psnr)
    # an empty mask compares nothing too, and says so by pixels == 0 (its errors stay 0)
    empty = m.compute(test, test, np.zeros((4, 4), bool))
    assert empty.pixels == 0 and empty.rel_mae == 0.0 and empty.max_rel == 0.0


# -- mutation-tested closed forms (each pins a documented number the suite judges by) ------
def test_nonfinite_values_outside_the_mask_are_counted_too() -> None:
    # DESIGN.md: a non-finite value fails the scene wherever it is, mask or not
    ref = _img([1.0, 1.0, 1.0])
    test = _img([1.0, np.nan, 1.0])
    mask = np.array([[True, False, True]])
    metrics = m.compute(test, ref, mask)
    assert (metrics.nonfinite_test, metrics.nonfinite_reference) == (3, 0)
    assert metrics.rel_mae == 0.0  # the masked pixels agree: only the count can fail it
    verdict = compare.Verdict()
    compare.check_metrics("interior", metrics, compare.Tolerance(1.0, 1.0, "t", "scene"), verdict)
    assert not verdict.passed and "non-finite" in verdict.reasons[0]
    ref_bad = _img([1.0, np.inf, 1.0])
    assert m.compute(ref, ref_bad, mask).nonfinite_reference == 3


def test_psnr_peak_is_the_whole_references_maximum_not_the_masks() -> None:
    # rmse and psnr are whole-image metrics (DESIGN.md); P (the relative floor) is the mask's
    ref = _img([1.0, 4.0])
    test = _img([1.0, 3.0])
    metrics = m.compute(test, ref, np.array([[True, False]]))
    assert metrics.peak == 1.0
    rmse = math.sqrt((0.0 + 1.0) / 2)  # each channel: errors 0 and 1 over 2 pixels
    assert metrics.rmse == pytest.approx(rmse, rel=1e-12)
    assert metrics.psnr == pytest.approx(20 * math.log10(4.0 / rmse), rel=1e-12)


EXACT_SCENE = """
[render]
width = 16
height = 12
framebuffer = "FB"
[camera]
position = [0.0, 2.0, 2.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [0.3, 1.0, 0.4]
intensity = 2.0
[materials.m]
kd = [0.6, 0.4, 0.2]
ks = 0.3
shininess = SHININESS
[[objects]]
shape = "plane"
material = "m"
"""


@pytest.mark.parametrize("shininess, framebuffer, rel_mae, max_rel", [
    (50.0, "f32", 2e-5, 1e-4),  # max(1, 0.5) = 1
    (100.0, "f32", 2e-5, 1e-4),
    (400.0, "f32", 2e-5, 4e-4),  # max(1, 4) = 4
    (50.0, "f16", 2e-5 + 2.0**-10, 1e-4),  # + one half-float ulp on rel_mae
])
def test_exact_bounds_are_the_documented_ones(make_scene, shininess, framebuffer, rel_mae,  # type: ignore[no-untyped-def]
                                              max_rel) -> None:
    """docs/scene-format.md: an exact scene's bounds are rel_mae <= 2e-5 and
    max_rel <= 1e-4 * max(1, n / 100); an f16 framebuffer adds 2^-10 to rel_mae."""
    from validate.scene.classes import exact_bounds, scene_class

    scene = make_scene(EXACT_SCENE.replace("SHININESS", repr(shininess))
                       .replace("FB", framebuffer))
    assert scene_class(scene) == "exact"
    bounds = exact_bounds(scene)
    assert bounds.rel_mae == pytest.approx(rel_mae, rel=1e-12, abs=0)
    assert bounds.max_rel == pytest.approx(max_rel, rel=1e-12, abs=0)
    tol = compare.default_tolerance(scene)
    assert tol is not None and (tol.rel_mae, tol.max_rel) == (bounds.rel_mae, bounds.max_rel)


def test_sample_displacement_is_half_a_snap_step_plus_the_hit_round_off(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Half a step of 1 / 2^bits of a sample (a sample is 1 / ssaa pixels), plus 8 eps32 of
    the distance seen from the camera: 8 * 2^-24 * f_px, f_px = W / (2 tan(fov / 2))."""
    scene = make_scene(EXACT_SCENE.replace("SHININESS", "10.0").replace("FB", "f32")
                       .replace("height = 12", "height = 12\nssaa = 2")
                       .replace("target = [0.0, 0.0, 0.0]", "target = [0.0, 0.0, 0.0]\nfov = 90.0"))
    f_px = 16 / (2 * math.tan(math.radians(45.0)))  # 8 px per radian
    hit = 8 * 2.0**-24 * f_px
    assert compare.sample_displacement_px(scene, None) == pytest.approx(hit, rel=1e-12, abs=0)
    snap = 0.5 * 2.0**-8 / 2  # half of 1/256 of a sample, in pixels at ssaa 2
    assert compare.sample_displacement_px(scene, 8) == pytest.approx(snap + hit, rel=1e-12, abs=0)


def test_framebuffer_budget_is_one_half_float_ulp(make_scene) -> None:  # type: ignore[no-untyped-def]
    """docs/scene-format.md: an f16 pixel's budget is 2^-10 |ref| + 2^-24; f32 adds none."""
    ref = _img([1.0, -3.0, 2.0**-20, 0.0])
    f16 = make_scene(EXACT_SCENE.replace("SHININESS", "10.0").replace("FB", "f16"))
    got = compare.framebuffer_budget(f16, ref)
    want = [2.0**-10 + 2.0**-24, 3 * 2.0**-10 + 2.0**-24, 2.0**-30 + 2.0**-24, 2.0**-24]
    np.testing.assert_allclose(np.asarray(got)[0, :, 0], want, rtol=1e-12, atol=0)
    f32 = make_scene(EXACT_SCENE.replace("SHININESS", "10.0").replace("FB", "f32"))
    assert compare.framebuffer_budget(f32, ref) == 0.0


def test_underflow_matters_only_within_2_24_of_its_budget(make_scene) -> None:  # type: ignore[no-untyped-def]
    """One light: the budget is 4 FLT_MIN_NORMAL = 2^-124 (the light, ambient, reflection and
    background terms); it matters where tau P < 2^-124 * 2^24 = 2^-100."""
    scene = make_scene(EXACT_SCENE.replace("SHININESS", "10.0").replace("FB", "f32"))
    assert compare.underflow_budget(scene) == 2.0**-124
    mask = np.ones((1, 1), bool)
    # tau P = 1e-3 * 2^-92 ~ 2^-102: within 2^24 of the budget
    assert compare.underflow_matters(scene, _img([2.0**-92]), mask)
    # tau P ~ 2^-90: beyond it
    assert not compare.underflow_matters(scene, _img([2.0**-80]), mask)


def test_peak_is_the_relative_errors_p() -> None:
    # P over the mask's finite reference values, all channels; none: 0
    rng = np.random.default_rng(3)
    ref = rng.uniform(-2.0, 1.0, (8, 8, 3))
    ref[0, 0, 1] = np.nan
    ref[1, 1, 2] = 50.0  # outside the mask
    mask = np.ones((8, 8), bool)
    mask[1, 1] = False
    expected = float(np.max(np.abs(np.where(mask[..., None], np.nan_to_num(ref), 0.0))))
    assert m.peak(ref, mask) == expected == m.relative_error(ref, ref, mask)[1]
    assert m.peak(ref, np.zeros((8, 8), bool)) == 0.0
