"""The comparison library behind ``validate compare``: metrics against hand-computed values on
tiny images, idiff-like thresholds, masks, PNG against EXR of the same picture."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from validate.errors import ComparisonError, ImageError, ImageMismatchError
from validate.judge import imagecompare as ic
from validate.scene import imageio

# A 2 x 2 picture whose every difference is a power of two, so float32 stores all values
# exactly and the expected metrics below are exact decimal arithmetic.
#   (x, y) = (0, 0): grey 1,    R + 1/8      -> abs 0.125,  rel 0.125 / 1
#   (1, 0):          grey 0.5,  G + 1/16     -> abs 0.0625, rel 0.0625 / 0.5
#   (0, 1):          grey 0.25, B - 1/32     -> abs 1/32,   rel (1/32) / 0.25
#   (1, 1):          black,     R + 2^-9     -> abs 2^-9,   rel 2^-9 / (tau P) with P = 1
REF = np.array([[[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]],
                [[0.25, 0.25, 0.25], [0.0, 0.0, 0.0]]], np.float32)
DELTA = np.zeros_like(REF)
DELTA[0, 0, 0] = 0.125
DELTA[0, 1, 1] = 0.0625
DELTA[1, 0, 2] = -0.03125
DELTA[1, 1, 0] = 2.0**-9
TEST = REF + DELTA
TAU = 1e-3


def _exr(path: Path, rgb: np.ndarray, **extra: np.ndarray) -> Path:
    imageio.write_exr(path, rgb, extra or None)
    return path


@pytest.fixture
def pair(tmp_path: Path) -> tuple[ic.InputImage, ic.InputImage]:
    return (ic.load_image(_exr(tmp_path / "ref.exr", REF)),
            ic.load_image(_exr(tmp_path / "test.exr", TEST)))


def test_metrics_equal_hand_computed_values(pair: tuple[ic.InputImage, ic.InputImage]) -> None:
    ref, test = pair
    r = ic.compare_images(ref, test)  # 2x2 is below SSIM's window: SSIM is not computed
    rel = [0.125, 0.125, 0.125, 2.0**-9 / TAU]
    assert r.metrics.rel_mae == pytest.approx(sum(rel) / 12, rel=1e-12)
    assert r.metrics.max_rel == pytest.approx(2.0**-9 / TAU, rel=1e-12)
    assert r.metrics.max_rel_pixel == (1, 1)
    assert r.metrics.max_rel_values == (0.0, 2.0**-9)
    d2 = [0.125**2, 0.0625**2, 0.03125**2, 2.0**-18]
    assert r.metrics.rmse == pytest.approx(math.sqrt(sum(d2) / 12), rel=1e-12)
    assert r.metrics.psnr == pytest.approx(20 * math.log10(1.0 / math.sqrt(sum(d2) / 12)),
                                           rel=1e-12)
    rel_mse = (d2[0] / (1 + 0.01) + d2[1] / (0.25 + 0.01) + d2[2] / (0.0625 + 0.01)
               + d2[3] / (0 + 0.01)) / 12
    assert r.rel_mse == pytest.approx(rel_mse, rel=1e-12)
    assert r.max_abs is not None
    assert (r.max_abs.value, r.max_abs.pixel, r.max_abs.channel) == (0.125, (0, 0), "R")
    assert (r.max_abs.reference, r.max_abs.test) == (1.0, 1.125)
    assert r.mean_abs == pytest.approx((0.125 + 0.0625 + 0.03125 + 2.0**-9) / 12, rel=1e-12)
    y_ref = (1.0 + 0.5 + 0.25 + 0.0) / 4
    y_test = (1.0 + 0.2126 * 0.125 + 0.5 + 0.7152 * 0.0625 + 0.25 - 0.0722 * 0.03125
              + 0.2126 * 2.0**-9) / 4
    assert r.mean_luminance_diff_pct == pytest.approx(100 * (y_test - y_ref) / y_ref, rel=1e-12)
    assert r.ssim is None and "7x7" in r.notes["ssim"]
    assert r.mask_pixels == 4 and r.mask_source.startswith("none")


def test_identical_images_pass_with_zero_error(pair: tuple[ic.InputImage, ic.InputImage]) -> None:
    ref, _ = pair
    r = ic.compare_images(ref, ref)
    assert r.verdict == "pass" and r.reasons == ()
    assert (r.metrics.rel_mae, r.metrics.max_rel, r.metrics.rmse, r.rel_mse) == (0, 0, 0, 0)
    assert r.metrics.psnr == math.inf
    assert r.flip_ldr is not None and r.flip_ldr.mean == 0.0


@pytest.mark.parametrize(("thresholds", "verdict", "failing"), [
    # default: any channel over 1e-6 fails (idiff)
    (ic.Thresholds(), "fail", 4),
    # only (0, 0) is over 0.1: 25 % of the pixels, allowed 25 % -> not a failure; all 4 are
    # over the default warn threshold -> warn
    (ic.Thresholds(fail=0.1, fail_percent=25), "warn", 1),
    (ic.Thresholds(fail=0.1, fail_percent=24.9), "fail", 1),
    (ic.Thresholds(fail=0.1, allow_failures=1), "warn", 1),
    # idiff: a failure differs by MORE than the threshold; (0, 0) is off by exactly 0.125
    (ic.Thresholds(fail=0.125), "warn", 0),
    (ic.Thresholds(fail=0.2, warn=0.2), "pass", 0),
    (ic.Thresholds(fail=0.2, warn=0.2, hard_warn=0.1), "warn", 0),
    (ic.Thresholds(fail=0.2, warn=0.2, hard_fail=0.1), "fail", 0),
    # relative variants: a channel must exceed BOTH the absolute and the relative threshold;
    # only the black pixel's relative error (1.95) is over 1
    (ic.Thresholds(fail=0.0, fail_relative=1.0, warn=0.0, warn_relative=1.0), "fail", 1),
    (ic.Thresholds(fail=0.0, fail_relative=2.0, warn=0.0, warn_relative=1.0), "warn", 0),
    (ic.Thresholds(fail=0.01, fail_relative=1.0, warn=0.01, warn_relative=1.0), "pass", 0),
])
def test_thresholds_follow_idiff(pair: tuple[ic.InputImage, ic.InputImage],
                                 thresholds: ic.Thresholds, verdict: str, failing: int) -> None:
    r = ic.compare_images(*pair, thresholds=thresholds, with_flip=False)
    assert (r.verdict, r.pixels_failing) == (verdict, failing), r.reasons


def test_invalid_thresholds_are_refused() -> None:
    with pytest.raises(ComparisonError, match="fail_percent"):
        ic.Thresholds(fail_percent=120)
    with pytest.raises(ComparisonError, match="warn must be >= 0"):
        ic.Thresholds(warn=-1)


def test_mask_restricts_the_relative_metrics(tmp_path: Path,
                                             pair: tuple[ic.InputImage, ic.InputImage]) -> None:
    mask = np.array([[True, True], [True, False]])  # drop the black pixel
    r = ic.compare_images(*pair, mask=mask, mask_source="test")
    assert r.mask_pixels == 3
    assert r.metrics.rel_mae == pytest.approx(3 * 0.125 / 9, rel=1e-12)
    assert r.metrics.max_rel == pytest.approx(0.125, rel=1e-12)
    assert r.pixels_failing == 3
    # rmse stays a whole-image metric (DESIGN.md)
    assert r.metrics.rmse == pytest.approx(
        math.sqrt((0.125**2 + 0.0625**2 + 0.03125**2 + 2.0**-18) / 12), rel=1e-12)
    # the same mask from a PNG file
    imageio.write_png(tmp_path / "mask.png", (mask * 255).astype(np.uint8))
    assert np.array_equal(ic.load_mask(tmp_path / "mask.png", (2, 2)), mask)
    with pytest.raises(ImageMismatchError, match="mask"):
        ic.load_mask(tmp_path / "mask.png", (3, 2))


def test_interior_mask_stored_with_a_render_is_used(tmp_path: Path) -> None:
    interior = np.array([[1.0, 1.0], [1.0, 0.0]], np.float32)
    ref = ic.load_image(_exr(tmp_path / "ref.exr", REF, interior=interior))
    test = ic.load_image(_exr(tmp_path / "test.exr", TEST))
    r = ic.compare_images(ref, test, with_flip=False)
    assert r.mask_pixels == 3 and "interior channel of" in r.mask_source
    assert r.metrics.max_rel == pytest.approx(0.125, rel=1e-12)
    everything = ic.compare_images(ref, test, use_stored_mask=False, with_flip=False)
    assert everything.mask_pixels == 4
    # both images carry one: the intersection
    other = np.array([[0.0, 1.0], [1.0, 1.0]], np.float32)
    test2 = ic.load_image(_exr(tmp_path / "test2.exr", TEST, interior=other))
    both = ic.compare_images(ref, test2, with_flip=False)
    assert both.mask_pixels == 2 and "interior channels of" in both.mask_source


def test_size_and_channel_mismatch(tmp_path: Path, pair: tuple[ic.InputImage, ic.InputImage]) -> None:
    ref, _ = pair
    big = ic.load_image(_exr(tmp_path / "big.exr", np.zeros((3, 2, 3), np.float32)))
    with pytest.raises(ImageMismatchError, match=r"sizes differ.*2x2.*2x3"):
        ic.compare_images(ref, big)
    imageio.write_png(tmp_path / "grey.png", np.zeros((2, 2), np.uint8))
    grey = ic.load_image(tmp_path / "grey.png")
    assert grey.colour_channels == ("L",)
    with pytest.raises(ImageMismatchError, match=r"channel counts differ: .* R/G/B, .* L"):
        ic.compare_images(ref, grey)


def test_alpha_is_ignored_and_reported(tmp_path: Path) -> None:
    rgba = np.zeros((8, 8, 4), np.uint8)
    rgba[..., :3] = 128
    rgba[..., 3] = 7  # an alpha that must not leak into the colour
    imageio.write_png(tmp_path / "a.png", rgba)
    img = ic.load_image(tmp_path / "a.png")
    assert img.ignored_channels == ("A",)
    assert np.all(img.display_srgb == np.float32(128 / 255))


def test_16_bit_and_grey_pngs(tmp_path: Path) -> None:
    from PIL import Image

    codes = np.full((8, 8), 32768, np.uint16)
    Image.fromarray(codes).save(tmp_path / "g16.png")
    img = ic.load_image(tmp_path / "g16.png")
    assert img.colour_channels == ("L",)
    np.testing.assert_array_equal(img.display_srgb, np.float32(32768 / 65535))
    np.testing.assert_allclose(img.linear, imageio.srgb_to_linear(np.full((8, 8, 3), 32768 / 65535)),
                               rtol=0, atol=0)
    # a grey EXR (channel Y) and a grey PNG are comparable; grey is compared as R = G = B
    imageio.write_exr_channels(tmp_path / "y.exr", {"Y": img.linear[..., 0]})
    y = ic.load_image(tmp_path / "y.exr")
    assert y.colour_channels == ("Y",)
    r = ic.compare_images(y, img, with_flip=False)
    assert r.verdict == "pass" and r.metrics.max_rel == 0.0


def _png16(path: Path, codes: np.ndarray) -> Path:
    """A 16-bit PNG of (H, W, C) uint16 ``codes`` (C = 1..4: grey, grey + alpha, RGB, RGBA),
    each row filtered with a different PNG filter (Pillow cannot write 16-bit colour PNGs)."""
    import struct
    import zlib

    h, w, c = codes.shape
    bpp = 2 * c
    rows = []
    prev = np.zeros(w * bpp, np.int64)
    for y in range(h):
        raw = np.frombuffer(codes[y].astype(">u2").tobytes(), np.uint8).astype(np.int64)
        kind = y % 5  # None, Sub, Up, Average, Paeth
        left = np.concatenate([np.zeros(bpp, np.int64), raw[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int64), prev[:-bpp]])
        if kind == 4:
            p = left + prev - upleft
            pa, pb, pc = np.abs(p - left), np.abs(p - prev), np.abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, upleft))
        else:
            pred = [0 * raw, left, prev, (left + prev) // 2][kind]
        rows.append(bytes([kind]) + ((raw - pred) % 256).astype(np.uint8).tobytes())
        prev = raw

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    colour_type = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    path.write_bytes(b"\x89PNG\r\n\x1a\n"
                     + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"".join(rows))) + chunk(b"IEND", b""))
    return path


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_16_bit_pngs_keep_all_16_bits(tmp_path: Path, channels: int) -> None:
    # Pillow opens 16-bit RGB, RGBA and grey + alpha PNGs as 8-bit (the high bytes): two
    # images that differ only in their low bytes compared as identical
    rng = np.random.default_rng(7)
    codes = rng.integers(0, 65536, (6, 5, channels), dtype=np.uint16)
    np.testing.assert_array_equal(imageio.read_png(_png16(tmp_path / "a.png", codes)), codes)
    other = codes.copy()
    other[2, 3, 0] ^= 1  # the lowest bit of one code of the first colour channel
    _png16(tmp_path / "b.png", other)
    a = ic.load_image(tmp_path / "a.png", "code")
    b = ic.load_image(tmp_path / "b.png", "code")
    assert a.colour_channels == (("L",) if channels <= 2 else ("R", "G", "B"))
    assert a.ignored_channels == (("A",) if channels in (2, 4) else ())
    r = ic.compare_images(a, b, with_flip=False)
    grey = channels <= 2  # grey is compared as R = G = B: the one code differs in 3 channels
    assert r.verdict == "fail" and r.pixels_failing == 1
    assert r.max_abs is not None and r.max_abs.pixel == (3, 2)
    # the values compared are float32(code / 65535): their difference, exactly
    step = abs(float(np.float32(other[2, 3, 0] / 65535)) - float(np.float32(codes[2, 3, 0] / 65535)))
    assert step > 0.5 / 65535  # (an 8-bit reading gives 0)
    assert r.max_abs.value == step
    # a sum of three equal float64 terms and a division: a few roundings of 2^-53
    assert r.mean_abs == pytest.approx((3 if grey else 1) * step / (6 * 5 * 3), rel=1e-15, abs=0)


def test_a_16_bit_colour_png_this_pillow_cannot_read_whole_is_an_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Should a Pillow name its raw modes differently, the low bytes cannot be read: the file
    # must be refused, never compared by its high bytes (two different images as equal)
    path = _png16(tmp_path / "rgb.png", np.full((2, 3, 3), 0x1234, np.uint16))
    monkeypatch.setattr(imageio, "_PNG16_LOW_RAWMODE", {})
    with pytest.raises(ImageError, match=r"rgb\.png: a 16-bit colour PNG that cannot be read"):
        imageio.read_png(path)
    # 16-bit grey (Pillow reads it whole) and 8-bit PNGs are unaffected
    grey = _png16(tmp_path / "grey.png", np.full((2, 3, 1), 0x1234, np.uint16))
    assert int(imageio.read_png(grey).max()) == 0x1234


def test_unreadable_inputs_raise_image_errors(tmp_path: Path) -> None:
    with pytest.raises(ImageError, match="file not found"):
        ic.load_image(tmp_path / "missing.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr")
    with pytest.raises(ImageError, match=r"junk\.exr: not a readable EXR"):
        ic.load_image(tmp_path / "junk.exr")
    (tmp_path / "junk.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(ImageError, match=r"junk\.png"):
        ic.load_image(tmp_path / "junk.png")
    (tmp_path / "x.tif").write_bytes(b"")
    with pytest.raises(ImageError, match="unsupported image type"):
        ic.load_image(tmp_path / "x.tif")


def test_nonfinite_values_fail_and_json_stays_valid(tmp_path: Path) -> None:
    bad = REF.copy()
    bad[0, 1, 2] = np.nan
    bad[1, 0, 0] = np.inf
    ref = ic.load_image(_exr(tmp_path / "ref.exr", REF))
    test = ic.load_image(_exr(tmp_path / "bad.exr", bad))
    r = ic.compare_images(ref, test, thresholds=ic.Thresholds(fail=1, warn=1))
    assert r.verdict == "fail" and r.metrics.nonfinite_test == 2
    assert any("non-finite" in x for x in r.reasons)
    assert "flip_ldr" in r.notes and "non-finite" in r.notes["flip_ldr"]
    from validate.jsonio import dumps

    text = dumps(r.to_dict())

    def no_constants(name: str) -> None:
        raise AssertionError(f"JSON contains {name}")

    doc = json.loads(text, parse_constant=no_constants)
    assert doc["thresholds"]["hard_fail"] is None
    assert doc["thresholds"]["hard_fail_nonfinite"] == "+Infinity"


def test_a_reference_with_no_finite_value_leaves_every_error_undefined(tmp_path: Path) -> None:
    # nothing can be compared: the errors are NaN (null in JSON), never the 0 / inf PSNR of
    # identical images; the verdict fails on the non-finite values
    ref = ic.load_image(_exr(tmp_path / "nan.exr", np.full_like(REF, np.nan)))
    test = ic.load_image(_exr(tmp_path / "test.exr", REF))
    r = ic.compare_images(ref, test, with_flip=False)
    assert r.verdict == "fail" and r.metrics.nonfinite_reference == REF.size
    for value in (r.metrics.rmse, r.metrics.rel_mae, r.metrics.max_rel, r.psnr, r.rel_mse,
                  r.mean_abs):
        assert math.isnan(value)
    assert r.max_abs is None
    from validate.jsonio import dumps

    doc = json.loads(dumps(r.to_dict()))
    assert doc["metrics"]["psnr"] is None and doc["metrics"]["rmse"] is None


def test_png_and_exr_of_the_same_picture_agree(tmp_path: Path) -> None:
    """A PNG and the EXR of its decoded values are the same picture: every metric agrees.

    Bound: the EXR stores the sRGB-decoded value rounded to float32 (relative 2^-24), and the
    display encoding's slope is at most 12.92, so display values differ by < 12.92 * 2^-24
    (about 8e-7) between the two paths; linear values are identical. SSIM and FLIP see only
    that display difference: measured on this picture, SSIM moves by 6e-11 and the FLIP mean
    by 1.5e-8, so they are asserted to 1e-8 and 1e-6 (about 100x what was measured, far below
    any visible difference).
    """
    rng = np.random.default_rng(7)
    codes_a = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    codes_b = np.clip(codes_a.astype(int) + rng.integers(-6, 7, codes_a.shape), 0,
                      255).astype(np.uint8)
    for name, codes in (("a", codes_a), ("b", codes_b)):
        imageio.write_png(tmp_path / f"{name}.png", codes)
        imageio.write_exr(tmp_path / f"{name}.exr", imageio.srgb_to_linear(codes / 255.0))
    png = ic.compare_images(ic.load_image(tmp_path / "a.png"), ic.load_image(tmp_path / "b.png"))
    exr = ic.compare_images(ic.load_image(tmp_path / "a.exr"), ic.load_image(tmp_path / "b.exr"))
    mixed = ic.compare_images(ic.load_image(tmp_path / "a.exr"), ic.load_image(tmp_path / "b.png"))
    display_bound = 12.92 * 2.0**-24
    for other in (exr, mixed):
        assert np.max(np.abs(other.test.display_srgb - png.test.display_srgb)) <= display_bound
        for key in ("rel_mae", "max_rel", "rmse", "psnr"):
            assert getattr(other.metrics, key) == getattr(png.metrics, key), key
        assert other.rel_mse == png.rel_mse and other.max_abs == png.max_abs
        assert other.mean_luminance_diff_pct == png.mean_luminance_diff_pct
        assert other.ssim is not None and png.ssim is not None
        assert other.ssim.mean == pytest.approx(png.ssim.mean, abs=1e-8)
        assert other.flip_ldr is not None and png.flip_ldr is not None
        assert other.flip_ldr.mean == pytest.approx(png.flip_ldr.mean, abs=1e-6)
        assert other.verdict == png.verdict == "fail"
    # HDR-FLIP exists only where an EXR is involved
    assert png.flip_hdr is None and "8-bit PNG" in png.notes["flip_hdr"]
    assert exr.flip_hdr is not None and mixed.flip_hdr is not None
    assert exr.flip_hdr.mean == mixed.flip_hdr.mean  # identical linear data


def test_display_encoding_is_the_formula_bit_for_bit() -> None:
    """imageio.linear_to_srgb (chunked, the power only where it is used), which load_image
    encodes with, gives the float32 bits of the formula evaluated on every value at once in
    float64: around the linear segment's end, at and beyond 0 and 1, non-finite values, and
    more values than one chunk."""
    rng = np.random.default_rng(5)
    knee = imageio.SRGB_LINEAR_MAX
    edges = np.array([0.0, -0.0, -1.0, 1.0, 1.0 + 2**-23, 7.5, np.nan, np.inf, -np.inf, knee,
                      np.nextafter(knee, 0), np.nextafter(knee, 1), np.float32(knee),
                      2.0**-149, 1e-30, 0.5], np.float64)
    values = np.concatenate([edges, rng.random(3 * imageio.SRGB_CHUNK + 7) * 1.2 - 0.1,
                             10.0 ** rng.uniform(-8, 1, 5000)])
    linear = values[: values.size // 3 * 3].astype(np.float32).reshape(-1, 1, 3)
    got = imageio.linear_to_srgb(linear)
    c = np.clip(linear.astype(np.float64), 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        want = np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1.0 / 2.4) - 0.055)
    want = want.astype(np.float32)
    assert got.dtype == np.float32 and got.shape == linear.shape
    np.testing.assert_array_equal(got, want)  # equal bits; NaN where NaN
    assert np.isnan(got.reshape(-1)[6]) and np.isnan(want.reshape(-1)[6])


def test_black_hdr_reference_reports_flip_undefined(tmp_path: Path) -> None:
    black = np.zeros((16, 16, 3), np.float32)
    ref = ic.load_image(_exr(tmp_path / "black.exr", black))
    r = ic.compare_images(ref, ref)
    assert r.verdict == "pass"
    assert r.flip_hdr is None and "HDR-FLIP is undefined" in r.notes["flip_hdr"]
    assert r.mean_luminance_diff_pct is None
    assert r.ssim is not None and r.ssim.mean == pytest.approx(1.0)


@pytest.mark.parametrize("kind", ["relative", "absolute", "flip"])
def test_heatmap_has_image_and_legend(pair: tuple[ic.InputImage, ic.InputImage],
                                      kind: ic.HeatmapKind) -> None:
    from validate.judge import falsecolor

    r = ic.compare_images(*pair)
    img = ic.heatmap(r, kind)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    # 2x2 enlarged to 256x256 on top, legend below: the image part holds the exact colours
    factor = 128
    top = img[:2 * factor]
    x0 = (img.shape[1] - 2 * factor) // 2
    if kind == "relative":
        scale = falsecolor.relative_scale()
        values = falsecolor.worst_relative_error(TEST, REF, np.ones((2, 2), bool))
    elif kind == "absolute":
        scale = falsecolor.absolute_scale(0.125)
        values = np.abs(DELTA).max(axis=-1)
    else:
        scale = falsecolor.flip_scale()
        assert r.flip_ldr is not None
        values = r.flip_ldr.map
    expected = falsecolor.colorize(values, scale)
    for y in range(2):
        for x in range(2):
            got = top[y * factor + factor // 2, x0 + x * factor + factor // 2]
            assert tuple(got) == tuple(expected[y, x]), (kind, x, y)
    assert img.shape[0] > 2 * factor + 60  # the legend


# -- PFM (Portable Float Map): what renderers without an EXR library write ------------------
def _pfm(path: Path, top_first: np.ndarray, scale: str = "-1", magic: bytes | None = None,
         rows_bottom_up: bool = True) -> Path:
    """A PFM written by hand: the rows from the bottom up (unless told otherwise), float32 in
    the byte order of ``scale``'s sign."""
    grey = top_first.ndim == 2
    h, w = top_first.shape[:2]
    rows = top_first[::-1] if rows_bottom_up else top_first
    order = "<f4" if scale.startswith("-") else ">f4"
    path.write_bytes((magic or (b"Pf" if grey else b"PF")) + b"\n%d %d\n" % (w, h)
                     + scale.encode() + b"\n" + np.ascontiguousarray(rows, order).tobytes())
    return path


# a picture whose rows and columns all differ, and values float32 stores exactly
PICTURE = (np.arange(5 * 7 * 3, dtype=np.float32).reshape(5, 7, 3) - 20) / 16


@pytest.mark.parametrize("scale", ["-1", "1", "-1.0", "1e0"])
def test_a_pfm_and_an_exr_of_the_same_floats_are_identical(tmp_path: Path, scale: str) -> None:
    # both byte orders, rows bottom-up: the same pixels as the EXR, bit for bit
    exr = ic.load_image(_exr(tmp_path / "a.exr", PICTURE))
    pfm = ic.load_image(_pfm(tmp_path / "a.pfm", PICTURE, scale))
    assert pfm.format == "pfm" and pfm.hdr and pfm.colour_channels == ("R", "G", "B")
    assert pfm.origin == (0, 0) and pfm.interior is None
    np.testing.assert_array_equal(pfm.linear, exr.linear)
    np.testing.assert_array_equal(pfm.display_srgb, exr.display_srgb)
    for ref, test in ((exr, pfm), (pfm, exr)):
        r = ic.compare_images(ref, test, with_flip=False)
        assert r.verdict == "pass" and r.metrics.rmse == 0 and r.max_abs is not None
        assert r.max_abs.value == 0 and r.metrics.max_rel == 0


def test_a_pfm_written_top_row_first_is_caught(tmp_path: Path) -> None:
    exr = ic.load_image(_exr(tmp_path / "a.exr", PICTURE))
    flipped = ic.load_image(_pfm(tmp_path / "f.pfm", PICTURE, rows_bottom_up=False))
    np.testing.assert_array_equal(flipped.linear, PICTURE[::-1])
    r = ic.compare_images(exr, flipped, with_flip=False)
    assert r.verdict == "fail" and r.max_abs is not None and r.max_abs.value > 1


def test_a_grey_pfm_compares_as_an_exrs_lone_y(tmp_path: Path) -> None:
    grey = PICTURE[..., 1]
    imageio.write_exr_channels(tmp_path / "y.exr", {"Y": grey})
    exr = ic.load_image(tmp_path / "y.exr")
    pfm = ic.load_image(_pfm(tmp_path / "y.pfm", grey))
    assert pfm.colour_channels == exr.colour_channels == ("Y",)
    np.testing.assert_array_equal(pfm.linear, exr.linear)
    assert ic.compare_images(exr, pfm, with_flip=False).verdict == "pass"


def test_a_pfm_scale_multiplies_the_values(tmp_path: Path) -> None:
    # |scale| other than 1: an exposure, applied as pbrt's and Mitsuba's readers apply it
    # (docs/compare.md); its sign stays the byte order
    for scale in ("-4", "0.25"):
        pfm = ic.load_image(_pfm(tmp_path / "s.pfm", PICTURE, scale))
        np.testing.assert_array_equal(pfm.linear, PICTURE * np.float32(abs(float(scale))))


def test_non_finite_pfm_values_fail_as_an_exrs(tmp_path: Path) -> None:
    bad = PICTURE.copy()
    bad[0, 1, 2] = np.nan
    bad[4, 0, 0] = -np.inf
    ref = ic.load_image(_exr(tmp_path / "ref.exr", PICTURE))
    results = [ic.compare_images(ref, ic.load_image(path), with_flip=False,
                                 thresholds=ic.Thresholds(fail=100, warn=100))
               for path in (_pfm(tmp_path / "bad.pfm", bad), _exr(tmp_path / "bad.exr", bad))]
    assert [r.verdict for r in results] == ["fail", "fail"]
    assert results[0].metrics.nonfinite_test == results[1].metrics.nonfinite_test == 2
    assert results[0].reasons == results[1].reasons


@pytest.mark.parametrize(("content", "message"), [
    (b"PF\n7 5", "truncated PFM header: the file ends within it, after 'PF 7 5'"),
    (b"PF\n7 5\n-1\n" + bytes(7 * 4 * 12), "PFM pixel data is 336 bytes, a 7 x 5 RGB PFM holds "
     "420 (7 x 5 x 3 float32): truncated"),
    (b"PF\n7 5\n-1\n" + bytes(7 * 5 * 12 + 4), "PFM pixel data is 424 bytes, a 7 x 5 RGB PFM "
     "holds 420 (7 x 5 x 3 float32): trailing data"),
    (b"PF\n7 -5\n-1\n" + bytes(420), "malformed PFM header: height '-5' is not a positive integer"),
    (b"PF\n7 5\ninf\n" + bytes(420), "malformed PFM header: scale 'inf' is not a finite non-zero"),
    (b"PF\n7 5\n-0.0\n" + bytes(420), "malformed PFM header: scale '-0.0' is not a finite"),
    (b"P6\n7 5\n255\n" + bytes(105), "not a PFM file (it starts with 'P6\\n7 5\\n2'"),
    (b"", "not a PFM file"),
])
def test_malformed_pfms_are_refused_naming_the_file(tmp_path: Path, content: bytes,
                                                   message: str) -> None:
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(ImageError) as err:
        ic.load_image(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_a_pfm_named_exr_is_refused_saying_so(tmp_path: Path) -> None:
    path = _pfm(tmp_path / "named.exr", PICTURE)
    with pytest.raises(ImageError, match=r"named\.exr: not an EXR file \(it is a PFM named "
                                         r"\.exr\): name it \.pfm"):
        ic.load_image(path)


def test_a_pfm_mask(tmp_path: Path) -> None:
    mask = np.zeros((5, 7), np.float32)
    mask[0, :3] = 1.0  # the top row's left three pixels: bottom-up rows read back at the top
    for path in (_pfm(tmp_path / "m.pfm", mask), _pfm(tmp_path / "m3.pfm",
                                                      np.repeat(mask[..., None], 3, -1))):
        np.testing.assert_array_equal(ic.load_mask(path, (7, 5)), mask > 0.5)


def test_a_pfm_header_ending_in_crlf_is_refused_saying_why(tmp_path: Path) -> None:
    # one whitespace byte ends the header: after '\r' the '\n' would be read as pixel data
    path = tmp_path / "crlf.pfm"
    path.write_bytes(b"PF\r\n7 5\r\n-1\r\n" + np.ascontiguousarray(PICTURE[::-1], "<f4").tobytes())
    with pytest.raises(ImageError, match=r"the header ends in '\\r\\n', and one whitespace byte "
                                         r"ends a PFM header"):
        ic.load_image(path)
def test_psnr_peak_is_the_whole_references_maximum_under_a_mask(
        pair: tuple[ic.InputImage, ic.InputImage]) -> None:
    """PSNR is a whole-image metric (DESIGN.md): its peak is the reference's maximum (1.0, at
    the pixel the mask leaves out), not the mask's (0.5)."""
    ref, test = pair
    mask = np.array([[False, True], [True, True]])
    r = ic.compare_images(ref, test, mask=mask, with_flip=False, with_ssim=False)
    rmse = math.sqrt((0.125**2 + 0.0625**2 + 0.03125**2 + 2.0**-18) / 12)
    assert r.psnr_peak == 1.0
    assert r.psnr == pytest.approx(20 * math.log10(1.0 / rmse), rel=1e-12)
