"""SSIM in numpy alone: scikit-image's ``structural_similarity`` (7 x 7 uniform window, sample
covariance, K1 = 0.01, K2 = 0.03) without importing scikit-image or scipy.ndimage.

Why: ``validate compare`` computes SSIM on every call, and importing scipy.ndimage (which
scikit-image's SSIM imports for its ``uniform_filter``) costs more than the whole comparison
(benchmarks/bench_compare.py). The port follows both libraries' order of operations, so its
values are the same to the last bit on IEEE machines (tests/test_ssim.py checks them against
scikit-image to a relative 1e-12, not exactly, so that no test rests on round-off):

- ``uniform_filter1d`` is scipy's running mean (ni_filters.c, NI_UniformFilter1D): the line
  extended by "reflect" (d c b a | a b c d | d c b a), a running sum (the first ``size``
  values added in order, then ``+= next - leaving`` per step), each output that sum divided
  by ``size``. The running sum is ``np.cumsum``, which adds strictly in order (numpy sums
  pairwise only in reductions, never in accumulations).
- ``uniform_filter`` applies it along axis 0, then axis 1, each pass writing float64.
- ``structural_similarity`` evaluates scikit-image's expressions in its order, per channel,
  and averages the channel means of the map cropped by (window - 1) / 2.
"""

from __future__ import annotations

import numpy as np


def uniform_filter1d(x: np.ndarray, size: int, axis: int) -> np.ndarray:
    """scipy.ndimage.uniform_filter1d(x, size, axis, mode="reflect") for float64 ``x``."""
    x = np.moveaxis(np.asarray(x, np.float64), axis, 0)
    n = x.shape[0]
    before = size // 2
    after = size - before - 1
    if before > n or after > n:
        raise ValueError(f"uniform_filter1d: window {size} wider than twice the line ({n})")
    padded = np.concatenate([x[:before][::-1], x, x[n - after:][::-1]], axis=0)
    first = np.zeros(x.shape[1:], np.float64)
    for k in range(size):
        first = first + padded[k]
    steps = np.empty_like(x)
    steps[0] = first
    steps[1:] = padded[size:size + n - 1] - padded[:n - 1]
    return np.moveaxis(np.cumsum(steps, axis=0) / float(size), 0, axis)


def uniform_filter(x: np.ndarray, size: int, axes: tuple[int, ...] = (0, 1)) -> np.ndarray:
    """scipy.ndimage.uniform_filter over ``axes`` (in that order), mode "reflect"."""
    out = np.asarray(x, np.float64)
    for axis in axes:
        out = uniform_filter1d(out, size, axis)
    return out


def structural_similarity(im1: np.ndarray, im2: np.ndarray, *, win_size: int = 7,
                          data_range: float = 1.0) -> tuple[float, np.ndarray]:
    """(mean SSIM, SSIM map) of two (H, W, C) float images, channels on the last axis: what
    ``skimage.metrics.structural_similarity(im1, im2, win_size=win_size,
    data_range=data_range, channel_axis=-1, full=True)`` returns for float64 input."""
    im1 = np.asarray(im1, np.float64)
    im2 = np.asarray(im2, np.float64)
    if im1.shape != im2.shape or im1.ndim != 3:
        raise ValueError(f"SSIM: shapes differ or are not (H, W, C): {im1.shape}, {im2.shape}")
    if win_size % 2 != 1 or min(im1.shape[:2]) < win_size:
        raise ValueError(f"SSIM: window {win_size} must be odd and fit in {im1.shape[:2]}")
    # The filters act on the spatial axes only, so all channels go through at once; every
    # later step is elementwise, hence the same per channel as scikit-image's loop
    ux = uniform_filter(im1, win_size)
    uy = uniform_filter(im2, win_size)
    uxx = uniform_filter(im1 * im1, win_size)
    uyy = uniform_filter(im2 * im2, win_size)
    uxy = uniform_filter(im1 * im2, win_size)
    np_ = win_size ** 2
    cov_norm = np_ / (np_ - 1)
    vx = cov_norm * (uxx - ux * ux)
    vy = cov_norm * (uyy - uy * uy)
    vxy = cov_norm * (uxy - ux * uy)
    c1 = (0.01 * data_range) ** 2
    c2 = (0.03 * data_range) ** 2
    a1 = 2 * ux * uy + c1
    a2 = 2 * vxy + c2
    b1 = ux ** 2 + uy ** 2 + c1
    b2 = vx + vy + c2
    s = np.ascontiguousarray((a1 * a2) / (b1 * b2))
    pad = (win_size - 1) // 2
    h, w = s.shape[:2]
    # scikit-image's mean per channel: over a C-contiguous (H, W) map, cropped (the same
    # pairwise summation order), then the mean of the channel means
    means = np.empty(s.shape[2], np.float64)
    for ch in range(s.shape[2]):
        means[ch] = np.ascontiguousarray(s[..., ch])[pad:h - pad, pad:w - pad].mean(
            dtype=np.float64)
    return float(means.mean()), s
