"""Perceptual image metrics: NVIDIA's FLIP (through ``flip-evaluator``) and SSIM (scikit-image's).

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
scikit-image's ``structural_similarity`` (ported to numpy in ``validate.judge.ssim``: the same
values, without importing scikit-image and scipy.ndimage) on the sRGB display encoding (values
in [0, 1], ``data_range = 1``), 7 x 7 uniform window, per channel then averaged: the classic definition
of Wang et al. 2004 for 8-bit-like display images. Linear HDR data has no fixed data range, so
SSIM is computed on what a viewer sees at exposure 0 (values above 1 clip).
"""

from __future__ import annotations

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


def flip(reference: Any, test: Any, dynamic_range: DynamicRange, *,
         mask: np.ndarray | None = None, ppd: float | None = None) -> FlipResult:
    """FLIP of ``test`` against ``reference``.

    reference, test : (H, W, 3) float; LDR: sRGB-encoded in [0, 1]; HDR: linear, >= 0
    mask            : optional (H, W) bool; the mean is taken over it
    ppd             : pixels per degree of visual angle (flip-evaluator's default, 67, if None)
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

    import flip_evaluator

    error_map, mean, used = flip_evaluator.evaluate(
        ref, tst, dynamic_range, inputsRGB=dynamic_range == "LDR", applyMagma=False,
        computeMeanError=True, parameters=parameters)
    fmap = np.ascontiguousarray(np.asarray(error_map, dtype=np.float32)[..., 0])
    kept = {k: used[k] for k in ("ppd", "startExposure", "stopExposure", "numExposures",
                                 "tonemapper") if k in used}
    if dynamic_range == "LDR":  # exposure settings are meaningless (inf / -1) for LDR-FLIP
        kept = {"ppd": kept["ppd"]} if "ppd" in kept else {}
    masked: int | None = None
    value = float(mean)
    if mask is not None and not np.all(mask):
        sel = np.asarray(mask, bool)
        masked = int(np.count_nonzero(sel))
        value = float(fmap[sel].mean(dtype=np.float64)) if masked else float("nan")
    return FlipResult(dynamic_range, fmap, value, kept, masked)


@dataclass(frozen=True)
class SsimResult:
    """mean: SSIM averaged over channels and over the mask (scikit-image's mean when no mask),
    excluding the (window - 1) / 2 pixel border where the window leaves the image."""

    mean: float
    window: int
    data_range: float
    masked_pixels: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "window": self.window, "data_range": self.data_range,
                "space": "sRGB display encoding at exposure 0", "masked_pixels": self.masked_pixels}


def ssim(reference_srgb: np.ndarray, test_srgb: np.ndarray,
         mask: np.ndarray | None = None) -> SsimResult:
    """SSIM of two (H, W, 3) sRGB-encoded images with values in [0, 1]."""
    from validate.judge.ssim import structural_similarity

    ref = np.asarray(reference_srgb, dtype=np.float64)
    tst = np.asarray(test_srgb, dtype=np.float64)
    if ref.shape != tst.shape or ref.ndim != 3:
        raise ComparisonError(f"SSIM: image shapes differ or are not (H, W, C): {ref.shape}, "
                              f"{tst.shape}")
    if min(ref.shape[:2]) < SSIM_WINDOW:
        raise ComparisonError(f"SSIM: needs at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, image is "
                              f"{ref.shape[1]}x{ref.shape[0]}")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(tst))):
        raise ComparisonError("SSIM: images contain non-finite values")
    mean, smap = structural_similarity(ref, tst, win_size=SSIM_WINDOW, data_range=1.0)
    masked: int | None = None
    value = float(mean)
    if mask is not None and not np.all(mask):
        pad = (SSIM_WINDOW - 1) // 2
        inner = np.zeros(ref.shape[:2], bool)
        inner[pad:ref.shape[0] - pad, pad:ref.shape[1] - pad] = True
        sel = np.asarray(mask, bool) & inner
        masked = int(np.count_nonzero(sel))
        value = float(smap[sel].mean(dtype=np.float64)) if masked else float("nan")
    return SsimResult(value, SSIM_WINDOW, 1.0, masked)
