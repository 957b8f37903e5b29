"""Comparing two image files: the library behind ``validate compare REFERENCE TEST``.

Inputs are EXR (linear, float), PFM (linear float32) or PNG (8/16-bit sRGB), in any
combination; the first image is the reference. Each is read into ``InputImage``: linear RGB
for the numeric metrics and the sRGB display encoding (what a viewer shows at exposure 0) for SSIM and LDR-FLIP. A PNG's
display values are its code values / max code exactly, so a PNG and an EXR of the same picture
give the same display-space metrics.

Metrics (``ImageComparison``), over the mask unless said otherwise:
- DESIGN.md's ``rel_mae``, ``max_rel`` (with pixel and both values), ``rmse`` and ``psnr``
  (the last two over the whole image, as DESIGN.md defines them), from ``validate.judge.metrics``;
- ``rel_mse``: mean of (t - r)^2 / (r^2 + 0.01) (the epsilon keeps black pixels finite);
- ``max_abs``: the largest |t - r| with its pixel, channel and both values; ``mean_abs``;
- ``mean_luminance_diff_pct``: 100 (mean Y_test - mean Y_ref) / mean Y_ref, Y from linear
  RGB with Rec. 709 weights (signed: negative = the test is darker);
- ``ssim`` and ``flip_ldr`` on the display encoding; ``flip_hdr`` on linear data when either
  input is an EXR or PFM (``validate.judge.perceptual`` documents both and their guards).

Thresholds follow OpenImageIO's ``idiff``: a pixel counts as a failure when some channel
differs by more than ``fail`` absolutely AND by more than ``fail_relative`` relatively, where
the relative error is DESIGN.md's |t - r| / max(|r|, tau P) (the suite's one definition,
not idiff's symmetric mean). The comparison FAILS when failures exceed both ``allow_failures``
pixels and ``fail_percent`` % of the masked pixels, when any channel differs by more than
``hard_fail``, or when either image has non-finite values (DESIGN.md); otherwise the same with
the warn thresholds gives WARN; otherwise PASS.

The mask: an explicit mask image, else the ``interior`` channel stored in an EXR written by
``validate render`` / ``validate run`` (both images' masks intersected when both have one),
else every pixel.

Two choices differ from idiff's, and the output states both (docs/compare.md, "Conventions"):
PSNR's peak is the reference's maximum (``peak=`` sets it; idiff: 1.0), and a PNG is compared in
linear light (``png_values="code"``: its code values, as idiff). The EXRs' ``interior`` channel
makes idiff report a channel mismatch: docs/compare.md shows how to strip it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from validate.errors import ComparisonError, ImageError, ImageMismatchError
from validate.judge import metrics as m
from validate.judge import perceptual
from validate.scene import imageio

REL_MSE_EPSILON = 0.01  # relMSE = d^2 / (ref^2 + epsilon)
DEFAULT_THRESHOLD = 1e-6  # idiff's default fail / warn threshold
INTERIOR_CHANNEL = "interior"

Verdict = Literal["pass", "warn", "fail"]
ImageFormat = Literal["exr", "pfm", "png"]
PngValues = Literal["linear", "code"]  # a PNG's numeric values: sRGB-decoded, or code / max


# -- inputs --------------------------------------------------------------------------------
@dataclass(frozen=True)
class InputImage:
    """One image file, decoded.

    linear       : (H, W, 3) float32 the values the numeric metrics compare: linear RGB (PNG:
                   sRGB-decoded; grey broadcast to RGB), or for a PNG read with
                   ``png_values="code"`` its code values / max code (``values`` says which)
    display_srgb : (H, W, 3) float32 sRGB encoding in [0, 1] (PNG: code / max code exactly;
                   EXR: encode(clip(linear, 0, 1))); NaN stays NaN
    interior     : (H, W) bool from an EXR ``interior`` channel, else None
    origin       : (x, y) of the first stored pixel: an EXR's data window may start elsewhere
                   than (0, 0); two images are compared only if their windows agree
    """

    path: str
    format: ImageFormat
    linear: np.ndarray = field(repr=False)
    display_srgb: np.ndarray = field(repr=False)
    colour_channels: tuple[str, ...]
    ignored_channels: tuple[str, ...] = ()
    interior: np.ndarray | None = field(default=None, repr=False)
    values: str = "linear"  # "linear", or "png code values" (png_values="code")
    origin: tuple[int, int] = (0, 0)

    @property
    def hdr(self) -> bool:
        return self.format in ("exr", "pfm")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.linear.shape[1]), int(self.linear.shape[0])

    def describe(self) -> dict[str, Any]:
        return {"path": self.path, "format": self.format, "size": list(self.size),
                "channels": list(self.colour_channels),
                "ignored_channels": list(self.ignored_channels),
                "has_interior_mask": self.interior is not None, "values": self.values,
                "data_window_origin": list(self.origin)}


def _read_png_file(path: Path) -> np.ndarray:
    """``imageio.read_png`` of a file that is a PNG: Pillow opens any format it knows whatever
    the name, so a TIFF, JPEG or GIF named .png would be compared as if it were one (a float
    TIFF's values divided by 65535, negative integers wrapped)."""
    data = imageio.read_png(path)  # a missing or unreadable file: its own message first
    if imageio._png_header(path) is None:
        from PIL import Image

        try:
            with Image.open(path) as im:
                kind = f"a {im.format} image"
        except Exception:
            kind = "another format"
        raise ImageError(str(path), f"not a PNG file (it is {kind} named .png)")
    return data


def load_image(path: str | Path, png_values: PngValues = "linear") -> InputImage:
    """Read an EXR, PFM or PNG for comparison; ``ImageError`` if it cannot be read. A PNG's
    numeric values are linear light (``png_values="linear"``) or its code values / max code
    (``"code"``, idiff's). A PFM (``imageio.read_pfm``: rows bottom-up, either byte order,
    values times abs(scale)) is linear like an EXR; a grey ``Pf`` is compared as grey, as an
    EXR's lone ``Y``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".exr":
        if imageio.is_pfm(path):  # as a PNG named so that is another format, refused
            raise ImageError(str(path), "not an EXR file (it is a PFM named .exr): name it "
                                        ".pfm to compare it as a PFM")
        types: dict[str, str] = {}
        channels, origin = imageio.read_exr_window(path, types)
        if all(c in channels for c in "RGB"):
            colour: tuple[str, ...] = ("R", "G", "B")
            linear = np.stack([channels[c] for c in colour], axis=-1)
        elif "Y" in channels:
            chroma = sorted(c for c in ("RY", "BY") if c in channels)
            if chroma:
                # a luminance / chroma image (OpenEXR's YCA: Y, RY, BY): its colour is in the
                # chroma channels; comparing Y alone as grey would pass any change of colour
                raise ImageError(str(path), f"EXR is luminance / chroma (Y, {', '.join(chroma)}):"
                                 " only RGB or a grey Y can be compared; convert it to RGB")
            colour = ("Y",)
            linear = np.repeat(channels["Y"][..., None], 3, axis=-1)
        else:
            raise ImageError(str(path), f"EXR has no R, G, B or Y channels (has {sorted(channels)})")
        integer = [c for c in colour if not types.get(c, "float").startswith("float")]
        if integer:
            # UINT samples are codes (ids, counts), not radiance, and float32 holds them
            # exactly only up to 2^24: two files differing there would compare as equal
            raise ImageError(str(path), f"EXR channels {', '.join(integer)} are UINT (integer "
                             "codes, not linear values): only HALF or FLOAT channels are "
                             "compared")
        interior = None
        if INTERIOR_CHANNEL in channels:
            interior = channels[INTERIOR_CHANNEL] > 0.5
        ignored = tuple(sorted(c for c in channels if c not in colour and c != INTERIOR_CHANNEL))
        linear = np.ascontiguousarray(linear, dtype=np.float32)
        return InputImage(str(path), "exr", linear, imageio.linear_to_srgb(linear), colour, ignored,
                          interior, origin=origin)
    if suffix == ".pfm":
        pfm = imageio.read_pfm(path)
        linear = pfm.pixels if pfm.pixels.shape[2] == 3 else np.repeat(pfm.pixels, 3, axis=-1)
        linear = np.ascontiguousarray(linear, dtype=np.float32)
        return InputImage(str(path), "pfm", linear, imageio.linear_to_srgb(linear),
                          pfm.channels)
    if suffix == ".png":
        data = _read_png_file(path)
        problem = imageio.png_transfer_problem(path) if png_values == "linear" else None
        if problem:
            # decoded as sRGB, its linear values would not be the ones the file declares
            raise ImageError(str(path), f"PNG is not sRGB-encoded: {problem}; the suite "
                             "decodes PNGs as sRGB (convert it to sRGB or EXR, or compare code "
                             "values with --idiff)")
        scale = 255.0 if data.dtype == np.uint8 else 65535.0
        n = data.shape[2]
        if n >= 3:
            colour, ignored = ("R", "G", "B"), (("A",) if n == 4 else ())
            codes = data[..., :3]
        else:
            colour, ignored = ("L",), (("A",) if n == 2 else ())
            codes = np.repeat(data[..., :1], 3, axis=-1)
        encoded = codes.astype(np.float64) / scale  # decoded from the exact code values
        if png_values == "code":
            return InputImage(str(path), "png", encoded.astype(np.float32),
                              encoded.astype(np.float32), colour, ignored,
                              values="png code values")
        return InputImage(str(path), "png", imageio.srgb_to_linear(encoded),
                          encoded.astype(np.float32), colour, ignored)
    raise ImageError(str(path), f"unsupported image type {suffix!r} (use .exr, .pfm or .png)")


def load_mask(path: str | Path, size: tuple[int, int],
              origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """(H, W) bool mask from an image: EXR channel ``interior`` (else Y, R or A) > 0.5, a PFM's
    first channel (R or Y) > 0.5, or a PNG's first channel above half its range. ``size`` is
    the images' (width, height), ``origin`` their first stored pixel
    (``InputImage.origin``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    mask_origin = (0, 0)
    if suffix == ".exr":
        channels, mask_origin = imageio.read_exr_window(path)
        for name in (INTERIOR_CHANNEL, "Y", "R", "A"):
            if name in channels:
                mask = channels[name] > 0.5
                break
        else:
            raise ImageError(str(path), f"mask EXR has none of the channels interior, Y, R, A "
                                        f"(has {sorted(channels)})")
    elif suffix == ".pfm":
        mask = imageio.read_pfm(path).pixels[..., 0] > 0.5
    elif suffix == ".png":
        data = _read_png_file(path)
        half = 127.5 if data.dtype == np.uint8 else 32767.5
        mask = data[..., 0] > half
    else:
        raise ImageError(str(path), f"unsupported mask image type {suffix!r} (use .exr, .pfm or "
                                    ".png)")
    if (mask.shape[1], mask.shape[0]) != tuple(size):
        raise ImageMismatchError(f"mask {path} is {mask.shape[1]}x{mask.shape[0]}, the images are "
                                 f"{size[0]}x{size[1]}")
    if mask_origin != tuple(origin):
        raise ImageMismatchError(f"mask {path} stores pixels from {mask_origin}, the images "
                                 f"from {tuple(origin)} (data windows differ)")
    return mask


def stored_mask(reference: InputImage, test: InputImage) -> tuple[np.ndarray | None, str]:
    """The interior mask stored with the render(s), and where it came from."""
    masks = [(img.interior, img.path) for img in (test, reference) if img.interior is not None]
    if not masks:
        return None, "none (every pixel)"
    if len(masks) == 2 and masks[0][0].shape == masks[1][0].shape:
        return masks[0][0] & masks[1][0], f"interior channels of {masks[0][1]} and {masks[1][1]}"
    return masks[0][0], f"interior channel of {masks[0][1]}"


# -- thresholds and the verdict ----------------------------------------------------------
@dataclass(frozen=True)
class Thresholds:
    """idiff-like thresholds (see the module docstring)."""

    fail: float = DEFAULT_THRESHOLD
    fail_relative: float = 0.0
    fail_percent: float = 0.0
    hard_fail: float = math.inf
    allow_failures: int = 0
    warn: float = DEFAULT_THRESHOLD
    warn_relative: float = 0.0
    warn_percent: float = 0.0
    hard_warn: float = math.inf

    def __post_init__(self) -> None:
        for name in ("fail", "fail_relative", "fail_percent", "hard_fail", "warn",
                     "warn_relative", "warn_percent", "hard_warn"):
            value = getattr(self, name)
            if math.isnan(value) or value < 0:
                raise ComparisonError(f"threshold {name} must be >= 0, got {value}")
        for name in ("fail_percent", "warn_percent"):
            if getattr(self, name) > 100:
                raise ComparisonError(f"threshold {name} is a percentage in [0, 100], got "
                                      f"{getattr(self, name)}")
        if self.allow_failures < 0:
            raise ComparisonError(f"allow_failures must be >= 0, got {self.allow_failures}")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class MaxAbsError:
    value: float
    pixel: tuple[int, int]  # (x, y), row 0 = top; in the EXR's pixel space (+ origin)
    channel: str
    reference: float
    test: float

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "pixel": list(self.pixel), "channel": self.channel,
                "reference": self.reference, "test": self.test}


@dataclass(frozen=True)
class ImageComparison:
    """Everything one comparison measured and decided (``to_dict`` is the --json document)."""

    reference: InputImage
    test: InputImage
    mask_source: str
    mask_pixels: int
    metrics: m.Metrics
    rel_mse: float
    max_abs: MaxAbsError | None
    mean_abs: float
    mean_luminance_diff_pct: float | None
    ssim: perceptual.SsimResult | None
    flip_ldr: perceptual.FlipResult | None
    flip_hdr: perceptual.FlipResult | None
    thresholds: Thresholds
    pixels_failing: int
    pixels_warning: int
    verdict: Verdict
    reasons: tuple[str, ...]
    notes: dict[str, str]  # metric -> why it was not computed
    timings_s: dict[str, float]  # metric -> seconds it took
    mask: np.ndarray | None = field(default=None, repr=False)
    psnr: float = math.nan  # 20 log10(psnr_peak / rmse) over the whole image
    psnr_peak: float = math.nan
    psnr_peak_source: str = "reference maximum"  # or "given" (peak=, --peak), "idiff" (the CLI)

    def to_dict(self) -> dict[str, Any]:
        mt = self.metrics
        w, h = self.reference.size
        return {
            "reference": self.reference.describe(),
            "test": self.test.describe(),
            "mask": {"source": self.mask_source, "pixels": self.mask_pixels, "of": w * h},
            "metrics": {
                "rmse": mt.rmse,
                "psnr": self.psnr,
                "psnr_peak": self.psnr_peak,
                "psnr_peak_source": self.psnr_peak_source,
                "rel_mae": mt.rel_mae,
                "max_rel": mt.max_rel,
                "max_rel_pixel": list(mt.max_rel_pixel) if mt.max_rel_pixel else None,
                "max_rel_values": list(mt.max_rel_values) if mt.max_rel_values else None,
                "peak": mt.peak,
                "rel_mse": self.rel_mse,
                "max_abs": self.max_abs.to_dict() if self.max_abs else None,
                "mean_abs": self.mean_abs,
                "mean_luminance_diff_pct": self.mean_luminance_diff_pct,
                "ssim": self.ssim.to_dict() if self.ssim else None,
                "flip_ldr": self.flip_ldr.to_dict() if self.flip_ldr else None,
                "flip_hdr": self.flip_hdr.to_dict() if self.flip_hdr else None,
                "nonfinite_reference": mt.nonfinite_reference,
                "nonfinite_test": mt.nonfinite_test,
            },
            "not_computed": dict(self.notes),
            "thresholds": self.thresholds.to_dict(),
            "pixels_failing": self.pixels_failing,
            "pixels_warning": self.pixels_warning,
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "timings_s": dict(self.timings_s),
        }


def _count_over(abs_err: np.ndarray, rel: np.ndarray, sel: np.ndarray, absolute: float,
                relative: float) -> int:
    """Masked pixels with a channel over both thresholds (non-finite channels count)."""
    over = (~(abs_err <= absolute)) & (~(rel <= relative))  # NaN compares False: counts
    return int(np.count_nonzero(np.any(over, axis=-1) & sel))


def _judge(t: Thresholds, n_fail: int, n_warn: int, pixels: int, max_abs: float,
           nonfinite: int) -> tuple[Verdict, list[str]]:
    reasons: list[str] = []
    pct = lambda n: 100.0 * n / pixels if pixels else 0.0  # noqa: E731
    if nonfinite:
        reasons.append(f"{nonfinite} non-finite values")
    if n_fail > t.allow_failures and pct(n_fail) > t.fail_percent:
        reasons.append(f"{n_fail} pixels ({pct(n_fail):.3g}%) over the fail threshold "
                       f"(abs > {t.fail:g} and rel > {t.fail_relative:g}); allowed "
                       f"{t.fail_percent:g}% or {t.allow_failures} pixels")
    if not max_abs <= t.hard_fail:
        reasons.append(f"max abs error {max_abs:.6g} > hard fail {t.hard_fail:g}")
    if reasons:
        return "fail", reasons
    if n_warn > t.allow_failures and pct(n_warn) > t.warn_percent:
        reasons.append(f"{n_warn} pixels ({pct(n_warn):.3g}%) over the warn threshold "
                       f"(abs > {t.warn:g} and rel > {t.warn_relative:g}); allowed "
                       f"{t.warn_percent:g}%")
    if not max_abs <= t.hard_warn:
        reasons.append(f"max abs error {max_abs:.6g} > hard warn {t.hard_warn:g}")
    return ("warn" if reasons else "pass"), reasons


def compare_images(reference: InputImage, test: InputImage, *,
                   mask: np.ndarray | None = None, mask_source: str | None = None,
                   use_stored_mask: bool = True, thresholds: Thresholds | None = None,
                   flip_ppd: float | None = None, with_ssim: bool = True,
                   with_flip: bool = True, with_hdr_flip: bool = True,
                   peak: float | None = None) -> ImageComparison:
    """Compare ``test`` against ``reference``; ``ImageMismatchError`` on size/channel mismatch.
    ``peak``: PSNR's peak (default: the reference's largest finite value, DESIGN.md)."""
    thresholds = thresholds or Thresholds()
    if peak is not None and not (math.isfinite(peak) and peak > 0):
        raise ComparisonError(f"PSNR peak must be a finite number > 0, got {peak}")
    if reference.size != test.size:
        raise ImageMismatchError(
            f"image sizes differ: reference {reference.path} is {reference.size[0]}x"
            f"{reference.size[1]}, test {test.path} is {test.size[0]}x{test.size[1]}")
    if reference.origin != test.origin:
        # the same number of pixels, stored for different parts of the image: comparing the
        # arrays would compare pixels at different places
        (w, h), (rx, ry), (tx, ty) = reference.size, reference.origin, test.origin
        raise ImageMismatchError(
            f"data windows differ: reference {reference.path} stores pixels ({rx}, {ry}) to "
            f"({rx + w - 1}, {ry + h - 1}), test {test.path} ({tx}, {ty}) to "
            f"({tx + w - 1}, {ty + h - 1})")
    if len(reference.colour_channels) != len(test.colour_channels):
        raise ImageMismatchError(
            f"channel counts differ: reference {reference.path} has "
            f"{'/'.join(reference.colour_channels)}, test {test.path} has "
            f"{'/'.join(test.colour_channels)}")
    if mask is not None:
        source = mask_source or "mask image"
    elif use_stored_mask:
        mask, source = stored_mask(reference, test)
    else:
        source = "none (every pixel)"
    w, h = reference.size
    if mask is not None and mask.shape != (h, w):
        raise ImageMismatchError(f"mask is {mask.shape[1]}x{mask.shape[0]}, images are {w}x{h}")
    full = np.ones((h, w), bool)
    sel2 = full if mask is None else np.asarray(mask, bool)
    if not sel2.any():
        # zero pixels compared would read as two identical images (no pixel fails): a mask
        # inverted or left empty by mistake must not pass
        raise ComparisonError(f"the mask ({source}) selects no pixel: there is nothing to "
                              "compare (--no-mask compares every pixel)")
    timings: dict[str, float] = {}
    notes: dict[str, str] = {}

    def timed(name: str, fn: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn()
        finally:
            timings[name] = time.perf_counter() - start

    r = reference.linear.astype(np.float64)
    t = test.linear.astype(np.float64)
    finite = np.isfinite(r) & np.isfinite(t)
    sel3 = np.broadcast_to(sel2[..., None], r.shape) & finite

    # -- DESIGN.md's metrics (rel_mae, max_rel over the mask; rmse, psnr over the image), and
    # the relative error they come from (the thresholds count over it)
    design, rel = timed("rel_mae+max_rel+rmse+psnr",
                        lambda: m.compute_with_relative_error(t, r, sel2))
    ox, oy = reference.origin  # positions are stated in the image's pixel space
    if design.max_rel_pixel is not None and (ox, oy) != (0, 0):
        design = replace(design, max_rel_pixel=(design.max_rel_pixel[0] + ox,
                                                design.max_rel_pixel[1] + oy))

    # masked pixels but no pair of finite values in them: the errors are undefined (NaN), not 0
    nothing = math.nan if sel2.any() else 0.0

    # -- relMSE
    def _rel_mse() -> float:
        if not sel3.any():
            return nothing
        # over the selection only: non-finite pixels (counted and failed elsewhere) never
        # enter the arithmetic, nor its warnings
        r_sel = r[sel3]
        d2 = t[sel3]  # (t - r)^2 / (r^2 + epsilon), in place
        d2 -= r_sel
        d2 *= d2
        r_sel *= r_sel
        r_sel += REL_MSE_EPSILON
        d2 /= r_sel
        return float(d2.mean())
    rel_mse = timed("rel_mse", _rel_mse)

    # -- max / mean absolute error
    with np.errstate(invalid="ignore"):  # inf - inf: a non-finite pixel, excluded by sel3
        abs_err = np.subtract(t, r)
        np.abs(abs_err, out=abs_err)
    def _max_abs() -> tuple[MaxAbsError | None, float]:
        if not sel3.any():
            return None, nothing
        masked = np.where(sel3, abs_err, -1.0)
        y, x, c = np.unravel_index(int(np.argmax(masked)), masked.shape)
        names = reference.colour_channels if len(reference.colour_channels) == 3 else ("Y",) * 3
        best = MaxAbsError(float(masked[y, x, c]), (int(x) + ox, int(y) + oy), names[c],
                           float(r[y, x, c]), float(t[y, x, c]))
        return best, float(abs_err[sel3].mean())
    max_abs, mean_abs = timed("max_abs", _max_abs)

    # -- thresholds
    def _counts() -> tuple[int, int]:
        th = thresholds
        n_fail = _count_over(abs_err, rel, sel2, th.fail, th.fail_relative)
        if (th.warn, th.warn_relative) == (th.fail, th.fail_relative):  # (the defaults)
            return n_fail, n_fail
        return n_fail, _count_over(abs_err, rel, sel2, th.warn, th.warn_relative)
    n_fail, n_warn = timed("thresholds", _counts)

    # -- mean luminance difference
    def _lum() -> float | None:
        ok = sel2 & np.all(finite, axis=-1)
        if not ok.any():
            notes["mean_luminance_diff_pct"] = "no finite masked pixels"
            return None
        y_ref = float(perceptual.luminance(r)[ok].mean())
        y_test = float(perceptual.luminance(t)[ok].mean())
        if y_ref == 0.0:
            notes["mean_luminance_diff_pct"] = "the reference's mean luminance is 0"
            return None
        return 100.0 * (y_test - y_ref) / y_ref
    lum = timed("mean_luminance_diff_pct", _lum)

    # -- perceptual metrics (None + a note where undefined)
    def attempt(name: str, fn: Any) -> Any:
        try:
            return timed(name, fn)
        except ComparisonError as err:
            notes[name] = str(err)
            return None

    ssim = (attempt("ssim", lambda: perceptual.ssim(reference.display_srgb, test.display_srgb,
                                                   mask))
            if with_ssim else None)
    if not with_ssim:
        notes["ssim"] = "not requested"
    flip_ldr = flip_hdr = None
    if not with_flip:
        notes["flip_ldr"] = notes["flip_hdr"] = "not requested"
    else:
        flip_ldr = attempt("flip_ldr", lambda: perceptual.flip(
            reference.display_srgb, test.display_srgb, "LDR", mask=mask, ppd=flip_ppd))
        if not with_hdr_flip:
            notes["flip_hdr"] = "not requested"
        elif reference.hdr or test.hdr:
            negative = int(np.count_nonzero(r < 0) + np.count_nonzero(t < 0))
            flip_hdr = attempt("flip_hdr", lambda: perceptual.flip(
                np.maximum(reference.linear, 0.0), np.maximum(test.linear, 0.0), "HDR",
                mask=mask, ppd=flip_ppd))
            if flip_hdr is not None and negative:
                notes["flip_hdr_input"] = f"{negative} negative values clamped to 0 for HDR-FLIP"
        else:
            notes["flip_hdr"] = "both inputs are 8-bit PNG (LDR): HDR-FLIP needs an EXR input"

    # -- PSNR with the stated peak (DESIGN.md's default: the reference's maximum)
    finite_r = np.isfinite(r)
    psnr_peak = float(peak if peak is not None else
                      np.max(r, where=finite_r, initial=-np.inf) if finite_r.any() else 0.0)
    psnr = (math.nan if math.isnan(design.rmse) else math.inf if design.rmse == 0.0
            else -math.inf if psnr_peak <= 0.0 else 20.0 * math.log10(psnr_peak / design.rmse))

    pixels = int(np.count_nonzero(sel2))
    verdict, reasons = _judge(thresholds, n_fail, n_warn, pixels,
                              max_abs.value if max_abs else 0.0, design.nonfinite)
    return ImageComparison(
        reference=reference, test=test, mask_source=source, mask_pixels=pixels, metrics=design,
        rel_mse=rel_mse, max_abs=max_abs, mean_abs=mean_abs, mean_luminance_diff_pct=lum,
        ssim=ssim, flip_ldr=flip_ldr, flip_hdr=flip_hdr, thresholds=thresholds,
        pixels_failing=n_fail, pixels_warning=n_warn, verdict=verdict, reasons=tuple(reasons),
        notes=notes, timings_s=timings, mask=mask, psnr=psnr, psnr_peak=psnr_peak,
        psnr_peak_source="given" if peak is not None else "reference maximum")


# -- heat maps -----------------------------------------------------------------------------
HeatmapKind = Literal["relative", "absolute", "flip"]


def heatmap(result: ImageComparison, kind: HeatmapKind = "relative") -> np.ndarray:
    """(H', W', 3) uint8: the false-colour error of ``result`` above its legend."""
    from validate.judge import falsecolor

    mask = result.mask
    r, t = result.reference.linear, result.test.linear
    if kind == "relative":
        values = falsecolor.worst_relative_error(
            t, r, mask if mask is not None else np.ones(r.shape[:2], bool))
        scale = falsecolor.relative_scale()
    elif kind == "absolute":
        d = np.abs(t.astype(np.float64) - r)
        values = np.max(np.where(np.isfinite(d), d, np.nan), axis=-1)
        scale = falsecolor.absolute_scale(result.max_abs.value if result.max_abs else 1.0)
    elif kind == "flip":
        fl = result.flip_ldr
        if fl is None:
            raise ComparisonError("no FLIP map: " + result.notes.get("flip_ldr", "FLIP disabled"))
        values = fl.map
        scale = falsecolor.flip_scale()
    else:
        raise ComparisonError(f"unknown heatmap kind {kind!r}")
    image = falsecolor.colorize(values, scale, mask)
    title = f"{Path(result.test.path).name} vs {Path(result.reference.path).name}"
    return falsecolor.with_legend(image, scale, title=title, masked=mask is not None)
