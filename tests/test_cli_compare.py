"""``validate compare``: every exit code, --json without NaN/Infinity, --heatmap, --mask."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from validate.cli import main as cli
from validate.errors import ImageError
from validate.scene import imageio

REF = np.full((16, 16, 3), 0.5, np.float32)


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    out = {}

    def exr(name: str, rgb: np.ndarray, **extra: np.ndarray) -> None:
        out[name] = tmp_path / f"{name}.exr"
        imageio.write_exr(out[name], rgb, extra or None)

    exr("ref", REF)
    exr("same", REF)
    small = REF.copy()
    small[3, 4, 1] += 0.01  # one pixel of 256 off by 0.01
    exr("small", small)
    big = REF.copy()
    big[:8] += 0.25  # half the image off by 0.25
    exr("big", big)
    exr("wide", np.zeros((16, 20, 3), np.float32))
    interior = np.ones((16, 16), np.float32)
    interior[:8] = 0.0  # hides exactly the bad half of "big"
    exr("big_masked", big, interior=interior)
    out["grey"] = tmp_path / "grey.png"
    imageio.write_png(out["grey"], np.full((16, 16), 128, np.uint8))
    out["png"] = tmp_path / "ref.png"
    imageio.write_png(out["png"], imageio.to_srgb8(REF))
    out["junk"] = tmp_path / "junk.exr"
    out["junk"].write_bytes(b"garbage")
    out["mask"] = tmp_path / "mask.png"
    imageio.write_png(out["mask"], (interior * 255).astype(np.uint8))
    return out


def run(*args: object) -> int:
    return cli.main(["compare", *map(str, args)])


def test_exit_0_pass(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert run(files["ref"], files["same"]) == 0
    out = capsys.readouterr().out
    assert "PASS (exit 0)" in out and "FLIP (HDR)" in out and "not requested (--flip)" in out


def test_flip_only_when_asked_and_the_other_metrics_unchanged(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    def doc(*extra: str) -> dict:  # type: ignore[type-arg]
        assert run(files["ref"], files["small"], "--json", *extra) == 2
        return json.loads(capsys.readouterr().out)

    plain, flipped = doc(), doc("--flip")
    assert plain["metrics"]["flip_ldr"] is None and plain["metrics"]["flip_hdr"] is None
    assert plain["not_computed"]["flip_ldr"] == plain["not_computed"]["flip_hdr"] == \
        "not requested"
    assert flipped["metrics"]["flip_ldr"] is not None and flipped["metrics"]["flip_hdr"] is not None
    for key, value in plain["metrics"].items():
        if not key.startswith("flip"):
            assert flipped["metrics"][key] == value, key
    for key in ("verdict", "exit_code", "pixels_failing", "pixels_warning", "reasons"):
        assert flipped[key] == plain[key], key
    # a FLIP heatmap asks for FLIP; --flip and --no-flip exclude each other
    assert run(files["ref"], files["small"], "--flip", "--no-flip") == 4


def test_exit_1_warn(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    # one pixel (0.39 %) over 1e-3: allowed by --fail-percent 1, not by the warn default
    assert run(files["ref"], files["small"], "--fail", "1e-3", "--fail-percent", "1") == 1
    assert "WARN" in capsys.readouterr().out
    assert run(files["ref"], files["small"], "--fail", "1", "--hard-warn", "0.005") == 1


def test_exit_2_fail(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert run(files["ref"], files["big"]) == 2
    out = capsys.readouterr().out
    assert "FAIL (exit 2)" in out and "128 pixels (50%) over the fail threshold" in out
    assert run(files["ref"], files["small"], "--fail", "1", "--hard-fail", "0.005") == 2
    # relative variant: 0.01 / 0.5 = 2 % relative
    assert run(files["ref"], files["small"], "--fail", "0", "--fail-relative", "0.019") == 2
    assert run(files["ref"], files["small"], "--fail", "0", "--fail-relative", "0.021",
               "--warn", "0", "--warn-relative", "0.021") == 0


def test_exit_3_size_or_channel_mismatch(files: dict[str, Path],
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert run(files["ref"], files["wide"]) == 3
    assert "sizes differ" in capsys.readouterr().err
    assert run(files["ref"], files["grey"]) == 3
    assert "channel counts differ" in capsys.readouterr().err
    assert run(files["ref"], files["ref"], "--mask", files["wide"]) == 3


def test_exit_4_unreadable_input(files: dict[str, Path], tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert run(files["ref"], tmp_path / "missing.exr") == 4
    assert "missing.exr: file not found" in capsys.readouterr().err
    assert run(files["junk"], files["ref"]) == 4
    assert "junk.exr: not a readable EXR" in capsys.readouterr().err
    assert run(files["ref"], files["ref"], "--mask", tmp_path / "nomask.png") == 4
    # bad arguments are not a failed comparison either: 4, not argparse's 2
    assert run(files["ref"], files["ref"], "--fail-percent", "150") == 4
    assert "--fail-percent" in capsys.readouterr().err
    assert run(files["ref"]) == 4
    assert cli.main(["compare", str(files["ref"]), str(files["ref"]), "--bogus"]) == 4


def test_damaged_exr_keeps_json_valid(files: dict[str, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    # a truncated EXR (a renderer killed mid-write): OpenEXR's binding prints a "Warning: ..."
    # on stdout, which must not come before the --json document; it goes into the message
    truncated = tmp_path / "truncated.exr"
    truncated.write_bytes(files["ref"].read_bytes()[:-20])
    for args in ((files["ref"], truncated), (files["ref"], files["ref"], "--mask", truncated)):
        assert run(*args, "--json") == 4
        doc = json.loads(capsys.readouterr().out)
        assert doc["verdict"] == "error" and "truncated.exr" in doc["reasons"][0]


def _exr_with_subsampled_channel(path: Path, rgb: np.ndarray, name: str) -> None:
    """An uncompressed scanline EXR (written byte by byte: the Python binding refuses to write
    subsampled channels) whose channel ``name`` has x / y sampling 2."""
    import struct

    h, w = rgb.shape[:2]
    planes = {c: rgb[..., i].astype("<f4") for i, c in enumerate("RGB")}
    planes[name] = np.ascontiguousarray(planes.get(name, rgb[..., 0])[::2, ::2], "<f4")
    sampling = {c: (2 if c == name else 1) for c in planes}
    order = sorted(planes)

    def attr(key: str, kind: str, data: bytes) -> bytes:
        return key.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(data)) + data

    chlist = b"".join(c.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, sampling[c], sampling[c])
                      for c in order) + b"\0"
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    header = (b"\x76\x2f\x31\x01" + struct.pack("<I", 2) + attr("channels", "chlist", chlist)
              + attr("compression", "compression", b"\0") + attr("dataWindow", "box2i", box)
              + attr("displayWindow", "box2i", box) + attr("lineOrder", "lineOrder", b"\0")
              + attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0))
              + attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    lines = [b"".join(planes[c][y // sampling[c]].tobytes() for c in order
                      if y % sampling[c] == 0) for y in range(h)]
    blocks = [struct.pack("<ii", y, len(data)) + data for y, data in enumerate(lines)]
    offsets, at = [], len(header) + 8 * h
    for block in blocks:
        offsets.append(at)
        at += len(block)
    path.write_bytes(header + b"".join(struct.pack("<Q", o) for o in offsets) + b"".join(blocks))


def test_subsampled_channels_are_refused(files: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    # a channel with x / y sampling 2 has a quarter of the pixels: refused by name (exit 4),
    # never a traceback (which exited 1, "warn") nor a mask size mismatch
    for name in ("B", "interior"):
        sub = tmp_path / f"sub_{name}.exr"
        _exr_with_subsampled_channel(sub, REF, name)
        assert run(files["ref"], sub) == 4
        assert f"sub_{name}.exr: EXR has subsampled channels, {name} (2 x 2)" in \
            capsys.readouterr().err
        assert run(files["ref"], sub, "--json") == 4
        assert json.loads(capsys.readouterr().out)["verdict"] == "error"


def test_luminance_chroma_exr_is_refused(files: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    # Y, RY, BY: two images of the same luminance and opposite colour must not pass as grey
    y = np.full((16, 16), 0.5, np.float32)
    for name, sign in (("yc_a", 1.0), ("yc_b", -1.0)):
        imageio.write_exr_channels(tmp_path / f"{name}.exr",
                                   {"Y": y, "RY": sign * 0.2 + 0 * y, "BY": -sign * 0.1 + 0 * y})
    assert run(tmp_path / "yc_a.exr", tmp_path / "yc_b.exr") == 4
    assert "yc_a.exr: EXR is luminance / chroma (Y, BY, RY)" in capsys.readouterr().err
    imageio.write_exr_channels(tmp_path / "grey.exr", {"Y": y})  # a plain grey Y still reads
    assert run(tmp_path / "grey.exr", tmp_path / "grey.exr") == 0


def test_other_formats_named_png_are_refused(files: dict[str, Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    # Pillow opens a TIFF / JPEG by its content whatever the name: a float TIFF named .png was
    # compared as 16-bit codes (0.5 read as 0.5 / 65535)
    from PIL import Image

    fake = tmp_path / "float_tiff.png"
    Image.fromarray(np.full((16, 16), 0.5, np.float32), "F").save(fake, format="TIFF")
    for args in ((files["grey"], fake), (files["ref"], files["ref"], "--mask", fake)):
        assert run(*args) == 4
        assert "float_tiff.png: not a PNG file (it is a TIFF image named .png)" in \
            capsys.readouterr().err


def test_mask_options(files: dict[str, Path]) -> None:
    # the interior channel stored in the test EXR hides the bad half
    assert run(files["ref"], files["big_masked"]) == 0
    assert run(files["ref"], files["big_masked"], "--no-mask") == 2
    assert run(files["ref"], files["big"], "--mask", files["mask"]) == 0


def test_png_against_exr(files: dict[str, Path]) -> None:
    # to_srgb8 rounds to 8 bits: at linear 0.5 (sRGB 0.735) half a code step, 0.5 / 255, is
    # 0.5 / 255 * d(linear)/d(srgb) = 0.5 / 255 * 1.52 = 2.98e-3 in linear units
    quantization = 0.5 / 255 * 2.4 / 1.055 * ((0.7354 + 0.055) / 1.055) ** 1.4
    assert run(files["ref"], files["png"]) == 2
    assert run(files["ref"], files["png"], "--fail", quantization, "--warn", quantization) == 0
    assert run(files["ref"], files["png"], "--fail", quantization) == 1


def test_json_is_strict_and_complete(files: dict[str, Path],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    def strict(text: str) -> dict:  # type: ignore[type-arg]
        def refuse(name: str) -> None:
            raise AssertionError(f"non-standard JSON constant {name}")
        return json.loads(text, parse_constant=refuse)

    assert run(files["ref"], files["same"], "--json", "--flip") == 0
    doc = strict(capsys.readouterr().out)
    assert doc["verdict"] == "pass" and doc["exit_code"] == 0
    assert doc["metrics"]["psnr"] is None and doc["metrics"]["psnr_nonfinite"] == "+Infinity"
    for key in ("rmse", "rel_mae", "max_rel", "rel_mse", "max_abs", "mean_luminance_diff_pct",
                "ssim", "flip_ldr", "flip_hdr"):
        assert key in doc["metrics"]
    assert set(doc["timings_s"]) >= {"ssim", "flip_ldr", "flip_hdr", "rel_mse"}
    assert run(files["ref"], files["big"], "--json") == 2
    doc = strict(capsys.readouterr().out)
    assert doc["metrics"]["max_abs"]["value"] == pytest.approx(0.25)
    assert doc["pixels_failing"] == 128
    assert run(files["ref"], files["big"], "--json", "--flip", "--no-hdr-flip") == 2
    doc = strict(capsys.readouterr().out)
    assert doc["metrics"]["flip_hdr"] is None and doc["metrics"]["flip_ldr"] is not None
    assert doc["not_computed"]["flip_hdr"] == "not requested"
    assert run(files["ref"], files["wide"], "--json") == 3
    assert strict(capsys.readouterr().out)["verdict"] == "mismatch"
    assert run(files["ref"], files["junk"], "--json") == 4
    assert strict(capsys.readouterr().out)["verdict"] == "error"


@pytest.mark.parametrize("metric", ["relative", "absolute", "flip"])
def test_heatmap_is_written(files: dict[str, Path], tmp_path: Path, metric: str) -> None:
    out = tmp_path / f"heat_{metric}.png"
    assert run(files["ref"], files["big"], "--heatmap", out, "--heatmap-metric", metric) == 2
    img = imageio.read_png(out)
    assert img.shape[0] > 256 and img.shape[1] >= 256  # enlarged image + legend


def test_heatmap_flip_needs_flip(files: dict[str, Path], tmp_path: Path) -> None:
    assert run(files["ref"], files["big"], "--no-flip", "--heatmap", tmp_path / "h.png",
               "--heatmap-metric", "flip") == 4
    with pytest.raises(ImageError):
        imageio.read_png(tmp_path / "h.png")


def test_console_script_exit_status(files: dict[str, Path]) -> None:
    """The installed entry point returns the same codes to the shell."""
    exe = Path(sys.executable).with_name("validate")
    cases = [((files["ref"], files["same"]), 0), ((files["ref"], files["big"]), 2),
             ((files["ref"], files["wide"]), 3), ((files["ref"], files["junk"]), 4)]
    for (a, b), code in cases:
        proc = subprocess.run([str(exe), "compare", str(a), str(b), "--no-flip"],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == code, proc.stderr


def _json(capsys: pytest.CaptureFixture[str], *args: object) -> dict:  # type: ignore[type-arg]
    run(*args, "--json", "--no-flip")
    return json.loads(capsys.readouterr().out)


def test_psnr_peak_and_png_values_are_stated_and_idiff_mode_takes_idiffs_side(
        tmp_path: Path, files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """Two PNGs whose code values differ by 10 in one channel of one pixel of 16 x 16.
    Default: linear light, peak = the reference's maximum. --idiff: code values / 255, peak 1,
    so RMS = 10 / 255 / sqrt(768) and PSNR = 20 log10(1 / RMS), as idiff computes them."""
    codes = np.full((16, 16, 3), 128, np.uint8)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    imageio.write_png(a, codes)
    codes[2, 3, 0] = 138
    imageio.write_png(b, codes)
    n = 16 * 16 * 3
    capsys.readouterr()
    run(a, b, "--no-flip")
    out = capsys.readouterr().out
    assert "values compared: linear light (PNG sRGB-decoded)" in out
    lin128 = float(imageio.srgb_to_linear(np.array(128 / 255)))
    assert f"PSNR (dB, peak {lin128:.6g}: reference max)" in out
    doc = _json(capsys, a, b)
    lin138 = float(imageio.srgb_to_linear(np.array(138 / 255)))
    assert doc["metrics"]["max_abs"]["value"] == pytest.approx(lin138 - lin128, rel=1e-6)
    assert doc["metrics"]["psnr_peak_source"] == "reference maximum"

    idiff = _json(capsys, a, b, "--idiff")
    # the code values are held as float32: 128/255 and 138/255 are each off by at most half an
    # ulp (2^-25 in [0.5, 1)), so their difference 10/255 is off by a relative 2^-24 * 25.5
    # (1.5e-6), and PSNR by 20 log10(e) times that (1.3e-5 dB)
    rel = 2.0**-24 * 25.5
    rms = (10 / 255) / np.sqrt(n)
    assert idiff["metrics"]["rmse"] == pytest.approx(rms, rel=rel)
    assert idiff["metrics"]["psnr"] == pytest.approx(20 * np.log10(1 / rms),
                                                     abs=20 * np.log10(np.e) * rel)
    assert idiff["metrics"]["psnr_peak"] == 1.0
    assert idiff["metrics"]["psnr_peak_source"] == "idiff"  # not "given": no --peak was
    assert idiff["metrics"]["max_abs"]["value"] == pytest.approx(10 / 255, rel=rel)
    assert idiff["metrics"]["mean_abs"] == pytest.approx(10 / 255 / n, rel=rel)
    assert idiff["reference"]["values"] == "png code values"
    run(a, b, "--idiff", "--no-flip")
    said = capsys.readouterr().out
    assert "values compared: PNG code values / max code (idiff's)" in said
    assert "peak 1: --idiff's 1)" in said and "--peak" not in said


def test_peak_option_and_idiff_mode_ignore_the_stored_mask(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    doc = _json(capsys, files["ref"], files["big"], "--peak", "2")
    rmse = doc["metrics"]["rmse"]
    assert rmse == pytest.approx(0.25 / np.sqrt(2), rel=1e-6)  # half the pixels off by 0.25
    assert doc["metrics"]["psnr"] == pytest.approx(20 * np.log10(2 / rmse), rel=1e-9)
    assert doc["metrics"]["psnr_peak"] == 2.0 and doc["metrics"]["psnr_peak_source"] == "given"
    # the stored interior mask hides the bad half; idiff knows no mask: every pixel counts
    assert _json(capsys, files["ref"], files["big_masked"])["mask"]["pixels"] == 128
    assert _json(capsys, files["ref"], files["big_masked"], "--idiff")["mask"]["pixels"] == 256
    assert run(files["ref"], files["big"], "--peak", "0") == 4


def test_a_comparison_imports_only_what_it_uses(files: dict[str, Path]) -> None:
    """``validate compare`` on two EXRs leaves out what it does not use (whole-process time is
    its cost; benchmarks/bench_compare.py): scikit-image and scipy (SSIM is numpy), rich
    (plain text when stdout is no terminal), logging (nothing it imports logs), the scene
    model, the other commands, PIL (no PNG), matplotlib and FLIP (not asked for)."""
    script = (
        "import sys\n"
        "from validate.cli.main import main\n"
        f"code = main(['compare', {str(files['ref'])!r}, {str(files['small'])!r}])\n"
        "modules = sorted(sys.modules)\n"
        "import json\n"
        "print(json.dumps(modules), file=sys.stderr)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert "FAIL (exit 2)" in proc.stdout, proc.stderr
    modules = set(json.loads(proc.stderr.strip().splitlines()[-1]))
    unwanted = {"scipy", "skimage", "rich", "logging", "validate.scene.classes",
                "validate.scene.model", "validate.cli.run", "validate.cli.baseline",
                "validate.reference", "PIL", "matplotlib", "flip_evaluator", "json"}
    assert not unwanted & modules, sorted(unwanted & modules)


@pytest.mark.parametrize("args", [("ref", "small"), ("ref", "same"), ("ref", "big", "--warn",
                                                                       "0.001", "--fail", "1"),
                                  ("ref", "big_masked"), ("png", "ref"), ("png", "png", "--idiff")])
def test_plain_report_is_what_rich_prints(files: dict[str, Path],
                                          capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch,
                                          args: tuple[str, ...]) -> None:
    """With no terminal, the report is printed without rich: the same text as rich's (the
    rich path taken on a terminal, here forced onto the captured, non-terminal stdout)."""
    from validate.cli import compare

    argv = [str(files[a]) if a in files else a for a in args]
    code = run(*argv)
    plain = capsys.readouterr().out
    monkeypatch.setattr(compare, "_rich_would_style", lambda stream: True)
    assert run(*argv) == code
    assert capsys.readouterr().out == plain
    assert "SSIM (sRGB display)" in plain and f"(exit {code})" in plain


def test_markup_and_emoji_like_paths_go_through_rich(tmp_path: Path,
                                                     files: dict[str, Path],
                                                     capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A path that rich would not print as it is (``:name:``, a backslash, a control
    character) makes the report go through rich, as before, even without a terminal."""
    from validate.cli import compare

    odd = tmp_path / "a:smile:b[red]\\x.exr"
    odd.write_bytes(files["small"].read_bytes())
    calls: list[bool] = []
    real = compare._report_lines
    monkeypatch.setattr(compare, "_report_lines",
                        lambda *a, **k: calls.append(k["esc"] is not str) or real(*a, **k))
    run(files["ref"], odd)
    assert calls == [False, True]  # the plain lines were refused, rich printed
    assert "FAIL (exit 2)" in capsys.readouterr().out


def test_whole_process_exit_codes_and_output(files: dict[str, Path]) -> None:
    """``python -m validate.cli compare`` (which ends its process at once after a comparison)
    prints everything and returns each code; --json and --heatmap too."""
    cases = [((files["ref"], files["same"]), 0, "PASS (exit 0)"),
             ((files["ref"], files["big"]), 2, "FAIL (exit 2)"),
             ((files["ref"], files["wide"]), 3, ""), ((files["ref"], files["junk"]), 4, ""),
             ((files["ref"], files["big"], "--json"), 2, '"exit_code": 2')]
    for args, code, text in cases:
        proc = subprocess.run([sys.executable, "-m", "validate.cli", "compare",
                               *map(str, args)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == code, proc.stderr
        assert text in proc.stdout and proc.stdout.endswith("\n" if text else "")
    heat = files["ref"].with_name("heat.png")
    proc = subprocess.run([sys.executable, "-m", "validate.cli", "compare", str(files["ref"]),
                           str(files["big"]), "--heatmap", str(heat)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and heat.is_file() and "wrote" in proc.stderr


def _exr_at(path: Path, rgb: np.ndarray, origin: tuple[int, int]) -> Path:
    """An EXR whose data window (the stored pixels) starts at ``origin`` = (x, y) of a display
    window large enough to hold it."""
    import OpenEXR

    h, w = rgb.shape[:2]
    x, y = origin
    box = lambda x0, y0, x1, y1: (np.array([x0, y0], np.int32),  # noqa: E731
                                  np.array([x1, y1], np.int32))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "dataWindow": box(x, y, x + w - 1, y + h - 1),
              "displayWindow": box(0, 0, x + w + 3, y + h + 3)}
    with OpenEXR.File(header, {c: np.ascontiguousarray(rgb[..., i], np.float32)
                               for i, c in enumerate("RGB")}) as f:
        f.write(str(path))
    return path


def test_data_windows_place_the_pixels(files: dict[str, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    # the same stored pixels at different places of the image are not the same picture: they
    # compared as identical (exit 0), the offset ignored
    moved = _exr_at(tmp_path / "moved.exr", REF, (10, 5))
    assert run(files["ref"], moved) == 3
    err = capsys.readouterr().err
    assert "data windows differ" in err and "(10, 5) to (25, 20)" in err
    assert run(files["ref"], moved, "--json") == 3
    assert json.loads(capsys.readouterr().out)["verdict"] == "mismatch"
    # a mask must cover the same pixels too
    assert run(moved, moved, "--mask", files["mask"]) == 3
    assert "data windows differ" in capsys.readouterr().err
    # equal windows are compared, and positions are stated in the image's pixel space
    small = REF.copy()
    small[3, 4, 1] += 0.25  # stored row 3, column 4: pixel (10 + 4, 5 + 3)
    moved_small = _exr_at(tmp_path / "moved_small.exr", small, (10, 5))
    doc = _json(capsys, moved, moved_small)
    assert doc["exit_code"] == 2
    assert doc["metrics"]["max_abs"]["pixel"] == [14, 8]
    assert doc["metrics"]["max_rel_pixel"] == [14, 8]
    assert doc["reference"]["data_window_origin"] == [10, 5]
    assert doc["metrics"]["max_abs"]["value"] == 0.25 and doc["pixels_failing"] == 1


def test_a_directory_is_named_as_one(files: dict[str, Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "folder.exr").mkdir()
    (tmp_path / "folder.png").mkdir()
    for name in ("folder.exr", "folder.png"):
        assert run(files["ref"], tmp_path / name) == 4
        assert f"{name}: is a directory, not an image file" in capsys.readouterr().err


def test_json_document_for_bad_arguments_too(files: dict[str, Path],
                                             capsys: pytest.CaptureFixture[str]) -> None:
    # docs/compare.md: --json prints one JSON document on stdout also for exit 4, which bad
    # arguments are; stdout was empty
    for args in ((files["ref"], files["ref"], "--json", "--fail", "-1"),
                 (files["ref"], "--js"),  # an abbreviation argparse accepts
                 (files["ref"], files["ref"], "--json", "--bogus")):
        assert run(*args) == 4
        captured = capsys.readouterr()
        doc = json.loads(captured.out)
        assert doc["verdict"] == "error" and doc["exit_code"] == 4
        assert doc["reasons"] and doc["reasons"][0] in captured.err
    assert run(files["ref"], files["ref"], "--fail", "-1") == 4
    assert capsys.readouterr().out == ""  # no --json: no document


def test_a_mask_selecting_no_pixel_is_an_error_not_a_pass(files: dict[str, Path], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    # found by a probe: an all-black (inverted, empty) mask compared nothing and passed
    empty = tmp_path / "empty.png"
    imageio.write_png(empty, np.zeros((16, 16), np.uint8))
    capsys.readouterr()
    assert run(files["ref"], files["big"], "--mask", empty) == 4
    assert "selects no pixel" in capsys.readouterr().err.replace("\n", "")
    nothing_inside = tmp_path / "nothing_inside.exr"
    imageio.write_exr(nothing_inside, REF, {"interior": np.zeros((16, 16), np.float32)})
    assert run(files["ref"], nothing_inside) == 4
    assert run(files["ref"], nothing_inside, "--no-mask") == 0


def test_heatmap_path_must_be_a_png_and_a_failed_comparison_keeps_its_code(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # found by a probe: --heatmap x.exr wrote PNG bytes into a file named .exr
    assert run(files["ref"], files["big"], "--heatmap", tmp_path / "h.exr") == 4
    assert not (tmp_path / "h.exr").exists()
    # NaN in the test image: the comparison fails (exit 2); no FLIP map can be drawn, which is
    # a warning beside that verdict, not an exit 4 in its place
    nan = REF.copy()
    nan[0, 0, 0] = np.nan
    bad = tmp_path / "nan.exr"
    imageio.write_exr(bad, nan)
    capsys.readouterr()
    assert run(files["ref"], bad, "--heatmap", tmp_path / "f.png", "--heatmap-metric", "flip") == 2
    assert "no heatmap written" in capsys.readouterr().err.replace("\n", "")


def _write_parts(path: Path, parts: list[tuple[str, dict[str, np.ndarray]]]) -> Path:
    import OpenEXR

    with OpenEXR.File([OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION,
                                     "type": OpenEXR.scanlineimage}, channels, name)
                       for name, channels in parts]) as f:
        f.write(str(path))
    return path


def test_a_multi_part_exr_is_refused_not_read_as_its_first_part(
        files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the binding's channels() are part 0's: a file whose first part is an AOV ("diffuse")
    # and whose second is the picture was compared as the AOV, without a word; one whose first
    # part holds no colour was "an EXR with no R, G, B" though it has them
    rgb = {c: REF[..., i].copy() for i, c in enumerate("RGB")}
    aov = {c: np.full((16, 16), 0.1, np.float32) for c in "RGB"}
    both = _write_parts(tmp_path / "parts.exr", [("diffuse", aov), ("beauty", rgb)])
    depth = _write_parts(tmp_path / "depth_first.exr",
                         [("depth", {"Z": np.ones((16, 16), np.float32)}), ("beauty", rgb)])
    for path, listed in ((both, "'diffuse' (B, G, R); 'beauty' (B, G, R)"),
                         (depth, "'depth' (Z); 'beauty' (B, G, R)")):
        for args in ((files["ref"], path), (path, files["ref"]),
                     (files["ref"], files["ref"], "--mask", path)):
            assert run(*args, "--json") == 4
            captured = capsys.readouterr()
            doc = json.loads(captured.out)
            assert doc["verdict"] == "error"
            assert f"{path.name}: multi-part EXR (2 parts: {listed})" in captured.err
            assert "Traceback" not in captured.err


def test_uint_colour_channels_are_refused(files: dict[str, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    # UINT codes above 2^24 differ by 1 where float32 holds them equal: compared as float32
    # the two files passed with zero error
    import OpenEXR

    codes = np.full((16, 16), 2**24, np.uint32)  # (write_exr_channels writes float32 only)

    for name, bump in (("ua", 0), ("ub", 1)):
        ch = {c: codes.copy() for c in "RGB"}
        ch["R"][0, 0] += bump
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION,
                           "type": OpenEXR.scanlineimage}, ch) as f:
            f.write(str(tmp_path / f"{name}.exr"))
    assert run(tmp_path / "ua.exr", tmp_path / "ub.exr") == 4
    assert "ua.exr: EXR channels R, G, B are UINT" in capsys.readouterr().err
    # a UINT channel beside float colour (an object id) is ignored, as any other channel
    imageio.write_exr(tmp_path / "rgb.exr", REF)
    with OpenEXR.File(str(tmp_path / "rgb.exr"), separate_channels=True) as f:
        ch = {n: np.asarray(c.pixels) for n, c in f.channels().items()}
    ch["objectid"] = codes
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION,
                       "type": OpenEXR.scanlineimage}, ch) as f:
        f.write(str(tmp_path / "rgb_id.exr"))
    assert run(files["ref"], tmp_path / "rgb_id.exr") == 0


def _png_with_chunks(path: Path, codes: np.ndarray, chunks: list[tuple[bytes, bytes]]) -> Path:
    """An 8-bit RGB PNG of ``codes`` with ``chunks`` (tag, data) before its IDAT."""
    import struct
    import zlib

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    h, w, _ = codes.shape
    raw = b"".join(b"\x00" + codes[y].astype(np.uint8).tobytes() for y in range(h))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0,
                                                                       0, 0))
                     + b"".join(chunk(t, d) for t, d in chunks)
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
    return path


def test_a_png_declaring_another_transfer_than_srgb_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # gAMA 1.0 (linear codes) or a cICP PQ transfer was decoded as sRGB all the same: other
    # linear values than the file states, and a pass against the sRGB file of the same codes
    import struct

    codes = np.arange(16 * 16 * 3).reshape(16, 16, 3) % 256
    plain = _png_with_chunks(tmp_path / "plain.png", codes, [])
    srgb = _png_with_chunks(tmp_path / "srgb.png", codes,
                            [(b"sRGB", b"\x00"), (b"gAMA", struct.pack(">I", 45455))])
    g22 = _png_with_chunks(tmp_path / "g22.png", codes, [(b"gAMA", struct.pack(">I", 45455))])
    cicp_srgb = _png_with_chunks(tmp_path / "cicp_srgb.png", codes, [(b"cICP", bytes([1, 13, 0, 1]))])
    # 0.45: what older writers store for the same sRGB-like content (imageio.SRGB_LIKE_GAMA)
    g045 = _png_with_chunks(tmp_path / "g045.png", codes, [(b"gAMA", struct.pack(">I", 45000))])
    for ok in (srgb, g22, cicp_srgb, g045):
        assert run(plain, ok) == 0, ok
    capsys.readouterr()
    linear = _png_with_chunks(tmp_path / "linear.png", codes, [(b"gAMA", struct.pack(">I", 100000))])
    pq = _png_with_chunks(tmp_path / "pq.png", codes, [(b"cICP", bytes([9, 16, 0, 1]))])
    for bad, why in ((linear, "its gAMA chunk declares gamma 1 "),
                     (pq, "its cICP chunk declares transfer characteristics 16")):
        assert run(plain, bad, "--json") == 4
        captured = capsys.readouterr()
        assert json.loads(captured.out)["verdict"] == "error"
        assert f"{bad.name}: PNG is not sRGB-encoded: {why}" in captured.err
        # code values (idiff's) do not depend on the transfer; nor does a mask
        assert run(plain, bad, "--idiff") == 0
        assert run(plain, plain, "--mask", bad) == 0
        capsys.readouterr()


def test_the_report_names_the_channels_read_and_those_left_out(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a layered file (R, G, B beside an AOV layer): which layer was compared is said in the
    # text report too, not only under --json's ignored_channels
    aov = {f"diffuse.{c}": np.full((16, 16), 0.1, np.float32) for c in "RGB"}
    imageio.write_exr(tmp_path / "layered.exr", REF, aov)
    imageio.write_exr(tmp_path / "ref.exr", REF)
    assert run(tmp_path / "ref.exr", tmp_path / "layered.exr") == 0
    out = capsys.readouterr().out
    assert "  reference channels: R, G, B\n" in out
    assert "  test channels: R, G, B (ignored: diffuse.B, diffuse.G, diffuse.R)\n" in out


def _pfm(path: Path, top_first: np.ndarray, little_endian: bool = True,
         rows_bottom_up: bool = True) -> Path:
    h, w = top_first.shape[:2]
    rows = top_first[::-1] if rows_bottom_up else top_first
    path.write_bytes(b"PF\n%d %d\n%s\n" % (w, h, b"-1" if little_endian else b"1")
                     + np.ascontiguousarray(rows, "<f4" if little_endian else ">f4").tobytes())
    return path


def test_pfm_inputs(files: dict[str, Path], tmp_path: Path,
                    capsys: pytest.CaptureFixture[str]) -> None:
    # a renderer's PFM against the EXR of the same floats: zero error, exit 0, in both byte
    # orders; the same PFM written top row first fails; a truncated one is exit 4, named
    picture = np.linspace(0.0, 2.0, 16 * 16 * 3, dtype=np.float32).reshape(16, 16, 3)
    exr = tmp_path / "picture.exr"
    imageio.write_exr(exr, picture)
    for little in (True, False):
        pfm = _pfm(tmp_path / f"picture_{little}.pfm", picture, little)
        assert run(exr, pfm, "--json") == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["test"]["format"] == "pfm" and doc["metrics"]["max_abs"]["value"] == 0
        assert run(pfm, exr) == 0
        out = capsys.readouterr().out
        assert "PASS (exit 0)" in out and "FLIP (HDR)" in out  # a PFM is HDR, as an EXR
    flipped = _pfm(tmp_path / "flipped.pfm", picture, rows_bottom_up=False)
    assert run(exr, flipped) == 2
    truncated = tmp_path / "truncated.pfm"
    truncated.write_bytes(_pfm(tmp_path / "whole.pfm", picture).read_bytes()[:-20])
    assert run(exr, truncated) == 4
    assert (f"{truncated}: PFM pixel data is 3052 bytes, a 16 x 16 RGB PFM holds 3072"
            in capsys.readouterr().err)
    top = np.zeros((16, 16, 3), np.float32)
    top[:8] = 1.0  # a PFM mask's rows are bottom-up too: this selects the top half
    assert run(files["ref"], files["big"], "--mask", _pfm(tmp_path / "top.pfm", top)) == 2
    bottom = _pfm(tmp_path / "bottom.pfm", top[::-1])
    assert run(files["ref"], files["big"], "--mask", bottom) == 0  # the top half differs
