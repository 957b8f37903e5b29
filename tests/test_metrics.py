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
