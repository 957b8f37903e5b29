"""FLIP and SSIM wrappers: equal to the libraries called directly on correctly prepared arrays,
and every input that would make flip-evaluator lie or end the process is refused."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import flip_evaluator
import numpy as np
import pytest

from validate.errors import ComparisonError
from validate.judge import imagecompare as ic
from validate.judge import perceptual
from validate.scene import imageio


def _pair(seed: int = 3, shape: tuple[int, int] = (40, 48)) -> tuple[np.ndarray, np.ndarray]:
    """Two linear HDR images (values up to 4) that differ by a few percent plus a blob."""
    rng = np.random.default_rng(seed)
    ref = (rng.random((*shape, 3)) * 4.0).astype(np.float32)
    test = ref * (1.0 + 0.03 * rng.standard_normal(ref.shape)).astype(np.float32)
    test[10:20, 12:30] += 0.5
    return ref, np.maximum(test, 0.0).astype(np.float32)


def test_ldr_flip_equals_flip_evaluator_on_prepared_arrays(tmp_path: Path) -> None:
    ref_lin, test_lin = _pair()
    imageio.write_exr(tmp_path / "ref.exr", ref_lin)
    imageio.write_exr(tmp_path / "test.exr", test_lin)
    r = ic.compare_images(ic.load_image(tmp_path / "ref.exr"), ic.load_image(tmp_path / "test.exr"))
    # prepared by hand: sRGB-encode the clipped linear values, float32, C order, (H, W, 3)
    def prepare(lin: np.ndarray) -> np.ndarray:
        c = np.clip(lin.astype(np.float64), 0.0, 1.0)
        srgb = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
        return np.ascontiguousarray(srgb, dtype=np.float32)

    fmap, mean, params = flip_evaluator.evaluate(prepare(ref_lin), prepare(test_lin), "LDR",
                                                 applyMagma=False)
    assert r.flip_ldr is not None
    assert r.flip_ldr.mean == mean
    np.testing.assert_array_equal(r.flip_ldr.map, fmap[..., 0])
    assert r.flip_ldr.parameters == {"ppd": params["ppd"]}


def test_hdr_flip_equals_flip_evaluator_on_linear_arrays(tmp_path: Path) -> None:
    ref_lin, test_lin = _pair(5)
    imageio.write_exr(tmp_path / "ref.exr", ref_lin)
    imageio.write_exr(tmp_path / "test.exr", test_lin)
    r = ic.compare_images(ic.load_image(tmp_path / "ref.exr"), ic.load_image(tmp_path / "test.exr"))
    fmap, mean, params = flip_evaluator.evaluate(ref_lin, test_lin, "HDR", applyMagma=False)
    assert r.flip_hdr is not None
    assert r.flip_hdr.mean == mean
    np.testing.assert_array_equal(r.flip_hdr.map, fmap[..., 0])
    for key in ("startExposure", "stopExposure", "numExposures", "tonemapper"):
        assert r.flip_hdr.parameters[key] == params[key]


def test_png_flip_equals_flip_evaluator_on_code_values(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    a = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-20, 21, a.shape), 0, 255).astype(np.uint8)
    imageio.write_png(tmp_path / "a.png", a)
    imageio.write_png(tmp_path / "b.png", b)
    r = ic.compare_images(ic.load_image(tmp_path / "a.png"), ic.load_image(tmp_path / "b.png"))
    _, mean, _ = flip_evaluator.evaluate((a / 255.0).astype(np.float32),
                                         (b / 255.0).astype(np.float32), "LDR", applyMagma=False)
    assert r.flip_ldr is not None and r.flip_ldr.mean == mean


def test_masked_flip_mean_is_the_mean_of_the_map_over_the_mask() -> None:
    ref, test = _pair()
    srgb = lambda x: imageio.linear_to_srgb(x)  # noqa: E731
    mask = np.zeros(ref.shape[:2], bool)
    mask[5:25, 5:40] = True
    full = perceptual.flip(srgb(ref), srgb(test), "LDR")
    part = perceptual.flip(srgb(ref), srgb(test), "LDR", mask=mask)
    assert part.masked_pixels == int(mask.sum())
    assert part.mean == pytest.approx(float(full.map[mask].mean(dtype=np.float64)), rel=1e-12)
    assert part.mean != pytest.approx(full.mean, rel=1e-3)


@pytest.mark.parametrize(("make", "message"), [
    (lambda a: (a * 255).astype(np.uint8), "dtype uint8"),
    (lambda a: np.concatenate([a, np.ones_like(a[..., :1])], axis=-1), "drop the alpha"),
    (lambda a: a[..., 0], r"\(H, W, 3\)"),
    (lambda a: np.where(np.arange(a.size).reshape(a.shape) == 5, np.nan, a), "non-finite"),
    (lambda a: a * 3.0, r"sRGB-encoded in \[0, 1\]"),
    (lambda a: a[:0], "empty"),
])
def test_ldr_flip_refuses_inputs_that_would_give_wrong_numbers(make, message: str) -> None:  # type: ignore[no-untyped-def]
    a = np.random.default_rng(1).random((12, 12, 3)).astype(np.float32)
    with pytest.raises(ComparisonError, match=message):
        perceptual.flip(make(a), make(a), "LDR")


def test_flip_refuses_bad_arguments_instead_of_exiting() -> None:
    a = np.full((8, 8, 3), 0.5, np.float32)
    with pytest.raises(ComparisonError, match="pixels per degree"):
        perceptual.flip(a, a, "LDR", ppd=0.0)
    with pytest.raises(ComparisonError, match="dynamic range"):
        perceptual.flip(a, a, "hdr")  # type: ignore[arg-type]
    with pytest.raises(ComparisonError, match="sizes differ"):
        perceptual.flip(a, a[:4], "LDR")
    with pytest.raises(ComparisonError, match="negative"):
        perceptual.flip(-a, a, "HDR")


@pytest.mark.parametrize("peak", [0.0, 1e-7])
def test_hdr_flip_of_a_black_reference_is_refused(peak: float) -> None:
    """flip-evaluator exits the process here (start exposure > stop exposure)."""
    ref = np.zeros((8, 8, 3), np.float32)
    ref[0, 0] = peak
    with pytest.raises(ComparisonError, match="HDR-FLIP is undefined"):
        perceptual.flip(ref, ref, "HDR")


def test_hdr_min_peak_luminance_is_on_the_safe_side_of_the_exit() -> None:
    """The guard's bound sits above the value at which flip-evaluator exits: run the library in
    a subprocess (it calls exit()) just below FLT_EPSILON, and at the guard's bound."""
    script = textwrap.dedent("""
        import sys, numpy as np, flip_evaluator
        v = float(sys.argv[1])
        a = np.zeros((8, 8, 3), np.float32); a[0, 0] = v
        flip_evaluator.evaluate(a, a, "HDR", applyMagma=False)
        print("survived")
    """)
    def run(value: float) -> str:
        return subprocess.run([sys.executable, "-c", script, repr(value)], capture_output=True,
                              text=True, timeout=60).stdout
    assert "survived" not in run(0.5 * perceptual.FLT_EPSILON)
    assert "survived" in run(perceptual.HDR_MIN_PEAK_LUMINANCE)


def test_ssim_of_constant_images_has_its_closed_form() -> None:
    """For constant images the variances vanish and SSIM = (2ab + C1) / (a^2 + b^2 + C1) with
    C1 = (0.01 * data_range)^2 (Wang et al. 2004, as scikit-image implements it)."""
    a, b = 0.3, 0.55
    ref = np.full((16, 16, 3), a)
    test = np.full((16, 16, 3), b)
    c1 = (0.01 * 1.0) ** 2
    expected = (2 * a * b + c1) / (a * a + b * b + c1)
    assert perceptual.ssim(ref, test).mean == pytest.approx(expected, rel=1e-9)
    assert perceptual.ssim(ref, ref).mean == pytest.approx(1.0, rel=1e-12)


def test_ssim_mask_averages_the_map_inside_the_window_border() -> None:
    ref = np.full((16, 16, 3), 0.3)
    test = ref.copy()
    test[:, 8:] = 0.55  # right half differs
    left = np.zeros((16, 16), bool)
    left[:, :4] = True  # far from the edge: windows see only equal values
    assert perceptual.ssim(ref, test, mask=left).mean == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(ComparisonError, match="7x7"):
        perceptual.ssim(ref[:6], test[:6])


# -- SSIM: the numpy implementation against scikit-image, the oracle ---------------------
# perceptual.ssim_map sums each 7 x 7 window directly; scipy.ndimage.uniform_filter (under
# scikit-image) keeps a running sum along each line, which drifts by up to one float64 rounding
# (2^-53 of a value <= 1) per step: at most L * 1.1e-16 after a line of L <= 256 pixels, about
# 3e-14 in a local mean. A variance mean(x x) - mu^2 then carries ~6e-14, and SSIM's terms
# divide it by C2 = 9e-4 (the smallest denominator term): a map entry moves by at most
# ~4 * 6e-14 / 9e-4 ~ 3e-10, and its mean by no more. Measured: ~3e-12. Hence 1e-9 absolute.
SSIM_ORACLE_ABS = 1e-9
CONFORMANCE = Path(__file__).parent / "conformance"
TEXTURES = Path(__file__).parent.parent / "reference_scenes" / "textures"


def _ssim_pairs() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(reference, test) display-encoded (H, W, 3) float pairs in [0, 1]."""
    rng = np.random.default_rng(11)
    noise = rng.random((37, 53, 3))
    ref_hdr, test_hdr = _pair(5, (64, 80))
    pairs = {
        "random": (noise, rng.random((37, 53, 3))),
        "random, correlated": (noise, np.clip(noise + 0.05 * rng.standard_normal(noise.shape),
                                              0.0, 1.0)),
        "constant": (np.full((16, 16, 3), 0.3), np.full((16, 16, 3), 0.55)),
        "constant, equal": (np.full((9, 7, 3), 0.7), np.full((9, 7, 3), 0.7)),
        "constant vs random": (np.full((37, 53, 3), 0.5), noise),
        "black vs white": (np.zeros((8, 8, 3)), np.ones((8, 8, 3))),
        "HDR pair, display encoding": (imageio.linear_to_srgb(ref_hdr),
                                        imageio.linear_to_srgb(test_hdr)),
    }
    # real renders (the conformance cases' expected images) and real textures, 256 x 256
    c1 = ic.load_image(CONFORMANCE / "c1_rotation_order.expected.exr").display_srgb
    c3 = ic.load_image(CONFORMANCE / "c3_defaults_spot_blinn.expected.exr").display_srgb
    pairs["renders c1 vs c3"] = (c1, c3)
    pairs["render c3 vs itself + 1 % noise"] = (
        c3, np.clip(c3 * (1 + 0.01 * rng.standard_normal(c3.shape)), 0.0, 1.0))
    pairs["textures brick vs checker"] = (
        ic.load_image(TEXTURES / "brick_albedo.png").display_srgb,
        ic.load_image(TEXTURES / "checker_marked.png").display_srgb)
    return pairs


@pytest.mark.parametrize("name", list(_ssim_pairs()))
def test_ssim_equals_scikit_image(name: str) -> None:
    """Mean and interior map equal skimage.metrics.structural_similarity's (what ssim
    documents it computes) to float64 round-off; a mask's mean equals the oracle map's."""
    from skimage.metrics import structural_similarity

    ref, test = (np.asarray(a, np.float64) for a in _ssim_pairs()[name])
    want_mean, want_map = structural_similarity(ref, test, win_size=7, data_range=1.0,
                                                channel_axis=-1, full=True)
    pad = (perceptual.SSIM_WINDOW - 1) // 2
    got_map = perceptual.ssim_map(ref, test)
    got = perceptual.ssim(ref, test)
    print(f"{name}: mean {got.mean!r} vs skimage {want_mean!r}, largest map difference "
          f"{np.max(np.abs(got_map - want_map[pad:-pad, pad:-pad])):.3g}")
    np.testing.assert_allclose(got_map, want_map[pad:-pad, pad:-pad], rtol=0,
                               atol=SSIM_ORACLE_ABS)
    assert got.mean == pytest.approx(float(want_mean), rel=0, abs=SSIM_ORACLE_ABS)
    mask = np.zeros(ref.shape[:2], bool)
    mask[1::2, ::3] = True  # reaches into the border too: only the interior counts
    inner = np.zeros_like(mask)
    inner[pad:-pad, pad:-pad] = True
    masked = perceptual.ssim(ref, test, mask=mask)
    assert masked.masked_pixels == np.count_nonzero(mask & inner)
    assert masked.mean == pytest.approx(float(want_map[mask & inner].mean()), rel=0,
                                        abs=SSIM_ORACLE_ABS)


def test_a_memoised_flip_is_what_a_computed_one_is(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """validate run's FLIP is read from the error-model cache for a pair compared before: the
    same map, mean and ppd as flip-evaluator's, and flip-evaluator is not called again."""
    from rt_shading import cubecache

    monkeypatch.setattr(cubecache, "_configured", [tmp_path])
    rng = np.random.default_rng(3)
    ref = rng.random((24, 32, 3)).astype(np.float32)
    test = np.clip(ref + rng.normal(0, 0.05, ref.shape), 0, 1).astype(np.float32)
    direct = perceptual.flip(ref, test, "LDR")
    first = perceptual.flip(ref, test, "LDR", memoise=True)
    calls = []
    evaluate = perceptual._evaluate
    monkeypatch.setattr(perceptual, "_evaluate", lambda *a: calls.append(1) or evaluate(*a))
    again = perceptual.flip(ref, test, "LDR", memoise=True)
    assert calls == []
    for r in (first, again):
        assert r.mean == direct.mean and r.parameters == direct.parameters
        np.testing.assert_array_equal(r.map, direct.map)
    # another pair is computed, not read
    other = perceptual.flip(ref, ref, "LDR", memoise=True)
    assert calls == [1] and other.mean == 0.0
