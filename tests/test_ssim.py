"""validate.judge.ssim: the numpy port of scikit-image's SSIM and scipy's uniform filter.

The port follows both libraries' order of operations (same values on IEEE machines); these
tests compare to a relative 1e-12 so that none rests on round-off."""

from __future__ import annotations

import numpy as np
import pytest

from validate.judge import ssim


@pytest.mark.parametrize("shape", [(64, 64, 3), (9, 23, 3), (7, 7, 1)])
def test_uniform_filter_matches_scipy(shape: tuple[int, ...]) -> None:
    from scipy.ndimage import uniform_filter

    x = np.random.default_rng(3).random(shape)
    for ch in range(shape[2]):
        np.testing.assert_allclose(ssim.uniform_filter(x[..., ch], 7),
                                   uniform_filter(x[..., ch], size=7), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("shape", [(64, 48, 3), (7, 9, 3), (31, 31, 1)])
def test_structural_similarity_matches_scikit_image(shape: tuple[int, ...]) -> None:
    from skimage.metrics import structural_similarity

    rng = np.random.default_rng(5)
    a = rng.random(shape)
    b = np.clip(a + 0.1 * rng.standard_normal(shape), 0.0, 1.0)
    mean, smap = ssim.structural_similarity(a, b)
    expected_mean, expected_map = structural_similarity(a, b, win_size=7, data_range=1.0,
                                                        channel_axis=-1, full=True)
    assert mean == pytest.approx(float(expected_mean), rel=1e-12)
    np.testing.assert_allclose(smap, expected_map, rtol=1e-12, atol=1e-15)


def test_uniform_filter_of_a_linear_ramp_is_the_ramp_inside() -> None:
    """The mean of a linear function over a symmetric window is its centre value."""
    x = np.tile(np.arange(20.0), (5, 1))
    out = ssim.uniform_filter1d(x, 7, axis=1)
    np.testing.assert_allclose(out[:, 3:-3], x[:, 3:-3], rtol=1e-14)
    # "reflect": the first output averages (2, 1, 0, 0, 1, 2, 3)
    np.testing.assert_allclose(out[:, 0], 9.0 / 7.0, rtol=1e-14)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match="shapes"):
        ssim.structural_similarity(np.zeros((8, 8, 3)), np.zeros((8, 9, 3)))
    with pytest.raises(ValueError, match="window"):
        ssim.structural_similarity(np.zeros((6, 8, 3)), np.zeros((6, 8, 3)))
