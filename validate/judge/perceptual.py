"""Perceptual image metrics: NVIDIA's FLIP (through ``flip-evaluator``) and SSIM (numpy).

FLIP
----
``flip_evaluator.evaluate`` trusts its caller, and its C++ core ends the whole process on some
inputs. Measured with flip-evaluator 1.7 (``tests/test_perceptual.py`` keeps the cases):

- uint8 arrays are converted to float WITHOUT dividing by 255, and an (H, W, 4) array is read
  as if it were (H, W, 3) (the first 3/4 of the buffer): both give a wrong mean, silently;
- NaN or Inf inputs give a finite, meaningless mean (NaN compares false everywhere);
- HDR-FLIP derives its exposure range from the reference's luminance Y (Rec. 709 weights):
  start = log2(x_max / Y_max), stop = log2(x_max / max(Y_median, FLT_EPSILON)). A reference
  whose peak luminance is below FLT_EPSILON = 2^-23 (an all-black image) gives start > stop and
  the library prints "Start exposure must be smaller than stop exposure!" and calls exit();
  negative values give a NaN start exposure and a meaningless mean;
- ``ppd <= 0``, a bad tone mapper name or a bad ``dynamicRangeString`` call sys.exit().

So the wrapper accepts only what it can vouch for: float (H, W, 3) arrays (any float dtype,
made float32 and C-contiguous here), finite; LDR values are sRGB-encoded in [0, 1]; HDR
values are linear and >= 0, with a reference peak luminance of at least
``HDR_MIN_PEAK_LUMINANCE``. Anything else raises ``ComparisonError`` naming the problem.

SSIM
----
SSIM on the sRGB display encoding (values in [0, 1], ``data_range = 1``), 7 x 7 uniform
window, per channel then averaged: the classic definition of Wang et al. 2004 for 8-bit-like
display images. Linear HDR data has no fixed data range, so SSIM is computed on what a viewer
sees at exposure 0 (values above 1 clip). ``ssim`` computes exactly what scikit-image's
``structural_similarity(ref, test, win_size=7, data_range=1, channel_axis=-1, full=True)``
does, in numpy (its derivation is in ``ssim``'s docstring); scikit-image stays the tests'
oracle (``tests/test_perceptual.py``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from validate.errors import ComparisonError

FLT_EPSILON = 2.0**-23  # float32 machine epsilon: flip-evaluator's floor on the median luminance
# HDR-FLIP needs max luminance >= FLT_EPSILON (else start > stop exposure and exit()); twice
# that leaves room for the float32 rounding of Y = 0.2126 R + 0.7152 G + 0.0722 B.
HDR_MIN_PEAK_LUMINANCE = 2.0 * FLT_EPSILON
LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)  # Rec. 709 / sRGB primaries, linear RGB -> Y
SSIM_WINDOW = 7  # scikit-image's default window (uniform 7 x 7)
SSIM_K1, SSIM_K2 = 0.01, 0.03  # Wang et al. 2004 (and scikit-image's defaults)
SSIM_DATA_RANGE = 1.0  # sRGB display values in [0, 1]
# SSIM works in bands of rows whose float64 arrays stay near this size (at least
# SSIM_BAND_MIN_ROWS output rows). Whole-image temporaries are fresh memory each time (glibc
# maps large blocks anew and gives them back on free): on a 256 x 256 pair their page faults
# cost more than the arithmetic. Bands of 128 - 384 KiB reuse the memory the last band freed,
# and stay in cache: measured equally fast, 3x faster than whole images in a fresh process.
SSIM_BAND_BYTES = 256 * 1024
SSIM_BAND_MIN_ROWS = 8

DynamicRange = Literal["LDR", "HDR"]


def luminance(linear_rgb: np.ndarray) -> np.ndarray:
    """(H, W) float64 relative luminance Y of (H, W, 3) linear RGB (Rec. 709 weights)."""
    rgb = np.asarray(linear_rgb, dtype=np.float64)
    return rgb @ np.asarray(LUMINANCE_WEIGHTS)


@dataclass(frozen=True)
class FlipResult:
    """FLIP of one image pair, and what it used.

    map        : (H, W) float32 per-pixel FLIP error in [0, 1] (0 = indistinguishable)
    mean       : mean of ``map`` over the mask (flip-evaluator's own mean when no mask)
    parameters : as flip-evaluator resolved them (ppd; for HDR the exposure range, the number
                 of exposures and the tone mapper)
    """

    dynamic_range: DynamicRange
    map: np.ndarray = field(repr=False)
    mean: float
    parameters: dict[str, Any]
    masked_pixels: int | None = None  # None: the whole image

    def to_dict(self) -> dict[str, Any]:
        return {"dynamic_range": self.dynamic_range, "mean": self.mean,
                "parameters": dict(self.parameters), "masked_pixels": self.masked_pixels}


def _prepare(image: Any, what: str) -> np.ndarray:
    """A float32, C-contiguous (H, W, 3) copy of ``image``, or ComparisonError."""
    arr = np.asarray(image)
    if not np.issubdtype(arr.dtype, np.floating):
        raise ComparisonError(
            f"FLIP: {what} has dtype {arr.dtype}; give float values (8-bit data must be divided "
            "by 255 first: flip-evaluator would read the raw codes)")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ComparisonError(
            f"FLIP: {what} must be an (H, W, 3) RGB array, got shape {arr.shape}"
            + (" (drop the alpha channel first)" if arr.ndim == 3 and arr.shape[2] == 4 else ""))
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ComparisonError(f"FLIP: {what} is empty ({arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise ComparisonError(f"FLIP: {what} has {int(np.count_nonzero(~np.isfinite(arr)))} "
                              "non-finite values")
    return np.ascontiguousarray(arr, dtype=np.float32)


def _evaluate(ref: np.ndarray, tst: np.ndarray, dynamic_range: DynamicRange,
              parameters: dict[str, Any]) -> tuple[np.ndarray, float, dict[str, Any]]:
    """(map, flip-evaluator's mean, the parameters it resolved) of two prepared images."""
    import flip_evaluator

    error_map, mean, used = flip_evaluator.evaluate(
        ref, tst, dynamic_range, inputsRGB=dynamic_range == "LDR", applyMagma=False,
        computeMeanError=True, parameters=parameters)
    fmap = np.ascontiguousarray(np.asarray(error_map, dtype=np.float32)[..., 0])
    kept = {k: used[k] for k in ("ppd", "startExposure", "stopExposure", "numExposures",
                                 "tonemapper") if k in used}
    if dynamic_range == "LDR":  # exposure settings are meaningless (inf / -1) for LDR-FLIP
        kept = {"ppd": kept["ppd"]} if "ppd" in kept else {}
    return fmap, float(mean), kept


def _ldr_memoised(ref: np.ndarray, tst: np.ndarray, parameters: dict[str, Any]
                  ) -> tuple[np.ndarray, float, dict[str, Any]]:
    """``_evaluate`` of an LDR pair, read from the error-model cache when the same two images
    were compared before (``validate.judge.modelcache``: keyed by both arrays' bytes, the ppd,
    flip-evaluator's version and this module's source). A warm ``validate run`` draws and reads
    byte-identical images, and FLIP was a sixth of its time. The map is one entry, the mean
    and ppd (float64, as flip-evaluator returned them) another, so a hit gives exactly what a
    computation gives."""
    from importlib.metadata import version

    from validate.judge import modelcache

    inputs: dict[str, modelcache.Input] = {
        "reference": ref, "test": tst, "ppd": repr(parameters.get("ppd")),
        "flip_evaluator": version("flip-evaluator")}
    code = ("validate.judge.perceptual",)
    computed: list[tuple[np.ndarray, float, dict[str, Any]]] = []

    def compute() -> tuple[np.ndarray, float, dict[str, Any]]:
        if not computed:
            computed.append(_evaluate(ref, tst, "LDR", parameters))
        return computed[0]

    fmap, _ = modelcache.load_or_build("flip-ldr-map", inputs, code, lambda: compute()[0])
    scalars, _ = modelcache.load_or_build(
        "flip-ldr-mean-ppd", inputs, code,
        lambda: np.array([compute()[1], compute()[2].get("ppd", np.nan)], np.float64))
    ppd = float(scalars[1])
    return fmap, float(scalars[0]), ({"ppd": ppd} if np.isfinite(ppd) else {})


def flip(reference: Any, test: Any, dynamic_range: DynamicRange, *,
         mask: np.ndarray | None = None, ppd: float | None = None,
         memoise: bool = False) -> FlipResult:
    """FLIP of ``test`` against ``reference``.

    reference, test : (H, W, 3) float; LDR: sRGB-encoded in [0, 1]; HDR: linear, >= 0
    mask            : optional (H, W) bool; the mean is taken over it
    ppd             : pixels per degree of visual angle (flip-evaluator's default, 67, if None)
    memoise         : LDR only: read the map and mean from the error-model cache where the
                      same pair was compared before (``_ldr_memoised``)
    """
    if dynamic_range not in ("LDR", "HDR"):
        raise ComparisonError(f"FLIP: dynamic range must be 'LDR' or 'HDR', got {dynamic_range!r}")
    ref = _prepare(reference, "reference")
    tst = _prepare(test, "test image")
    if ref.shape != tst.shape:
        raise ComparisonError(f"FLIP: image sizes differ: reference {ref.shape}, test {tst.shape}")
    if mask is not None and np.asarray(mask).shape != ref.shape[:2]:
        raise ComparisonError(f"FLIP: mask shape {np.asarray(mask).shape} is not the image's "
                              f"{ref.shape[:2]}")
    parameters: dict[str, Any] = {}
    if ppd is not None:
        if not (np.isfinite(ppd) and ppd > 0):
            raise ComparisonError(f"FLIP: pixels per degree must be > 0, got {ppd}")
        parameters["ppd"] = float(ppd)
    if dynamic_range == "LDR":
        for arr, what in ((ref, "reference"), (tst, "test image")):
            lo, hi = float(arr.min()), float(arr.max())
            if lo < 0.0 or hi > 1.0:
                raise ComparisonError(
                    f"FLIP: LDR {what} must be sRGB-encoded in [0, 1], has values in "
                    f"[{lo:.4g}, {hi:.4g}] (linear HDR data needs dynamic range 'HDR')")
    else:
        for arr, what in ((ref, "reference"), (tst, "test image")):
            if float(arr.min()) < 0.0:
                raise ComparisonError(
                    f"FLIP: HDR {what} has {int(np.count_nonzero(arr < 0))} negative values; "
                    "HDR-FLIP needs linear radiance >= 0")
        peak = float(luminance(ref).max())
        if peak < HDR_MIN_PEAK_LUMINANCE:
            raise ComparisonError(
                f"FLIP: HDR-FLIP is undefined for this reference: its peak luminance {peak:.3g} is "
                f"below {HDR_MIN_PEAK_LUMINANCE:.3g} (2 x FLT_EPSILON), so flip-evaluator's "
                "automatic exposure range is empty")

    if memoise and dynamic_range == "LDR":
        fmap, mean, kept = _ldr_memoised(ref, tst, parameters)
    else:
        fmap, mean, kept = _evaluate(ref, tst, dynamic_range, parameters)
    masked: int | None = None
    value = float(mean)
    if mask is not None and not np.all(mask):
        sel = np.asarray(mask, bool)
        masked = int(np.count_nonzero(sel))
        value = float(fmap[sel].mean(dtype=np.float64)) if masked else float("nan")
    return FlipResult(dynamic_range, fmap, value, kept, masked)


@dataclass(frozen=True)
class SsimResult:
    """mean: SSIM averaged over channels and over the mask (each channel's mean, then their
    mean, when no mask), excluding the (window - 1) / 2 pixel border where the window leaves
    the image."""

    mean: float
    window: int
    data_range: float
    masked_pixels: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "window": self.window, "data_range": self.data_range,
                "space": "sRGB display encoding at exposure 0", "masked_pixels": self.masked_pixels}


def _window_sums(a: np.ndarray, axis: int) -> np.ndarray:
    """Sums of ``SSIM_WINDOW`` consecutive entries of ``a`` along ``axis`` ('valid': the
    axis shrinks by ``SSIM_WINDOW - 1``), as pairs, then quadruples, then the rest: each
    output is a sum of 7 values in 3 rounding steps deep, with no running-sum drift."""
    assert SSIM_WINDOW == 7  # the adds below spell out 7 = 4 + 2 + 1
    n = a.shape[axis]

    def part(x: np.ndarray, start: int, length: int) -> np.ndarray:
        index = [slice(None)] * x.ndim
        index[axis] = slice(start, start + length)
        return x[tuple(index)]

    pairs = part(a, 0, n - 1) + part(a, 1, n - 1)  # a[i] + a[i+1]
    sums = part(pairs, 0, n - 6) + part(pairs, 2, n - 6)  # a[i .. i+3]
    sums += part(pairs, 4, n - 6)  # + a[i+4] + a[i+5]
    sums += part(a, 6, n - 6)  # + a[i+6]
    return sums


def _window_map(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(h - 6, w - 6, C) float64 SSIM of each 7 x 7 window inside (h, w, C) float64 ``x``
    (reference) and ``y`` (test): ``ssim``'s formula. ``x x + y y`` is filtered as one field
    (only var_x + var_y enters): four box filters, not five."""
    window = SSIM_WINDOW * SSIM_WINDOW

    def local_mean(field: np.ndarray) -> np.ndarray:
        means = _window_sums(_window_sums(field, 1), 0)
        means *= 1.0 / window
        return means

    mu_x, mu_y = local_mean(x), local_mean(y)
    cov_norm = window / (window - 1)  # sample covariance (use_sample_covariance=True)
    mu_xy = mu_x * mu_y
    mu_sq = mu_x * mu_x
    mu_sq += mu_y * mu_y  # mu_x^2 + mu_y^2
    var_sum = cov_norm * (local_mean(x * x + y * y) - mu_sq)  # var_x + var_y
    cov_xy = cov_norm * (local_mean(x * y) - mu_xy)
    c1, c2 = (SSIM_K1 * SSIM_DATA_RANGE) ** 2, (SSIM_K2 * SSIM_DATA_RANGE) ** 2
    numerator = (2.0 * mu_xy + c1) * (2.0 * cov_xy + c2)
    denominator = (mu_sq + c1) * (var_sum + c2)
    return numerator / denominator


def _map_bands(x: np.ndarray, y: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """``(first row, rows of the SSIM map)``, band by band, of (H, W, C) float arrays: each band
    reads its output rows plus the window's 6 more, made float64 there; its arrays are about
    ``SSIM_BAND_BYTES`` each."""
    h, w, channels = x.shape
    edge = SSIM_WINDOW - 1
    rows = max(SSIM_BAND_MIN_ROWS, SSIM_BAND_BYTES // (8 * w * channels) - edge)
    for top in range(0, h - edge, rows):
        band = slice(top, min(top + rows, h - edge) + edge)
        yield top, _window_map(x[band].astype(np.float64), y[band].astype(np.float64))


def ssim_map(reference_srgb: np.ndarray, test_srgb: np.ndarray) -> np.ndarray:
    """(H - 6, W - 6, C) float64: the SSIM of each 7 x 7 window that lies inside the image,
    per channel; entry [i, j] belongs to pixel (row i + 3, column j + 3). Inputs: (H, W, C)
    float, finite, H and W >= 7 (``ssim`` checks all of that, and takes its means band by
    band instead)."""
    h, w, channels = np.shape(reference_srgb)
    edge = SSIM_WINDOW - 1
    out = np.empty((h - edge, w - edge, channels))
    for top, band in _map_bands(reference_srgb, test_srgb):
        out[top:top + len(band)] = band
    return out


def ssim(reference_srgb: np.ndarray, test_srgb: np.ndarray,
         mask: np.ndarray | None = None) -> SsimResult:
    """SSIM of two (H, W, 3) sRGB-encoded images with values in [0, 1].

    What scikit-image's ``structural_similarity(ref, test, win_size=7, data_range=1.0,
    channel_axis=-1, full=True)`` computes (as scikit-image 0.26 reads), per channel: with
    ``mean_7(f)`` the mean of f over the 7 x 7 window around a pixel,
    ``mu_x = mean_7(x)``, ``var_x = n / (n - 1) (mean_7(x x) - mu_x^2)`` (sample covariance,
    ``n = 49``; likewise ``var_y``, ``cov_xy`` with ``mean_7(x y) - mu_x mu_y``),
    ``C1 = (K1 R)^2``, ``C2 = (K2 R)^2`` with ``R = 1``, ``K1 = 0.01``, ``K2 = 0.03``, the map is
    ``(2 mu_x mu_y + C1)(2 cov_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(var_x + var_y + C2))``; the
    result is the map's mean over the image less its ``(7 - 1) / 2``-pixel border, per channel,
    then the mean of the channels. With a mask, the mean is taken over the mask within that
    interior.

    scikit-image filters the whole image (``scipy.ndimage.uniform_filter``, 'reflect' at the
    edges) and then crops the border; every pixel of the interior has its whole window inside
    the image, so the boundary mode never reaches it and a 'valid' box filter (``ssim_map``)
    gives the same interior, and the border is never read (the mask path reads only the
    interior too). The values agree to float64 round-off, not to the bit: scipy's filter is a
    running sum (each mean drifts by about one rounding per step along a line), these are
    direct sums of 7 + 7 values, ``x x + y y`` is filtered as one field, and the means are
    summed band by band (``SSIM_BAND_BYTES``); the tests hold map and mean within an absolute
    1e-9 of scikit-image's (measured: about 1e-12).

    Why not scikit-image itself: importing ``skimage.metrics`` imports ``scipy.ndimage``, which
    alone takes about twice as long as OpenImageIO's whole ``idiff`` run on a 256 x 256 pair
    (``benchmarks/bench_compare.py``), and the box filter is a few lines of numpy.
    """
    ref, tst = np.asarray(reference_srgb), np.asarray(test_srgb)
    if not (np.issubdtype(ref.dtype, np.floating) and np.issubdtype(tst.dtype, np.floating)):
        ref, tst = ref.astype(np.float64), tst.astype(np.float64)
    if ref.shape != tst.shape or ref.ndim != 3:
        raise ComparisonError(f"SSIM: image shapes differ or are not (H, W, C): {ref.shape}, "
                              f"{tst.shape}")
    if min(ref.shape[:2]) < SSIM_WINDOW:
        raise ComparisonError(f"SSIM: needs at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, image is "
                              f"{ref.shape[1]}x{ref.shape[0]}")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(tst))):
        raise ComparisonError("SSIM: images contain non-finite values")
    pad = (SSIM_WINDOW - 1) // 2
    h, w, channels = ref.shape
    sel = None  # the mask within the interior, if it leaves something out
    if mask is not None and not np.all(mask):
        sel = np.asarray(mask, bool)[pad:h - pad, pad:w - pad]
    channel_sums = np.zeros(channels)
    masked_sum = 0.0
    for top, band in _map_bands(ref, tst):
        if sel is None:
            channel_sums += band.sum(axis=(0, 1))
        else:
            masked_sum += float(band[sel[top:top + len(band)]].sum())
    masked: int | None = None
    if sel is None:  # as scikit-image: each channel's mean, then the mean of those
        value = float(np.mean(channel_sums / ((h - 2 * pad) * (w - 2 * pad))))
    else:
        masked = int(np.count_nonzero(sel))
        value = masked_sum / (masked * channels) if masked else float("nan")
    return SsimResult(value, SSIM_WINDOW, SSIM_DATA_RANGE, masked)
