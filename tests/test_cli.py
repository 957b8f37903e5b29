"""The `validate` command line: exit codes, outputs, and no partial output on bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from validate.cli.main import main
from validate.scene import imageio

SMALL = """
name = "{name}"
description = "a small plane under a point light"
tags = ["test"]
[render]
width = 32
height = 24
ssaa = 2
[camera]
position = [0.0, 2.0, 2.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [0.2, 1.0, 0.3]
intensity = 2.0
[materials.m]
kd = 0.7
[[objects]]
shape = "plane"
material = "m"
scale = 3.0
{extra}
"""


def scene_dir(tmp_path: Path, **scenes: str) -> Path:
    folder = tmp_path / "scenes"
    folder.mkdir(exist_ok=True)
    for name, extra in scenes.items():
        (folder / f"{name}.toml").write_text(textwrap.dedent(SMALL.format(name=name, extra=extra)))
    return folder


def test_run_writes_the_contract(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    folder = scene_dir(tmp_path, small_plane="")
    out = tmp_path / "report"
    assert main(["run", str(folder), "--out", str(out), "--frames", "2", "-q", "--exrs",
                 "main"]) == 0
    data = json.loads((out / "results.json").read_text())
    entry = data["scenes"][0]
    for key in ("name", "passed", "metrics", "raster_ms", "reference_s"):
        assert key in entry
    for key in ("rel_mae", "max_rel", "rmse", "psnr"):
        assert key in entry["metrics"]
    assert entry["passed"] is True and entry["name"] == "small_plane"
    assert set(entry["passes"]) == {"light[0]"}
    prov = data["provenance"]
    assert prov["mitsuba"]["variant"] == mitsuba_variant
    assert "llvmpipe" in prov["gl"]["gl_renderer"].lower() or prov["gl"]["gl_renderer"]
    assert prov["versions"]["mitsuba"] and prov["versions"]["drjit"]
    for image in ("raster_exr", "reference_exr", "raster_png", "reference_png"):
        assert (out / entry["images"][image]).is_file()
    raster = imageio.read_exr(out / entry["images"]["raster_exr"])
    assert set(raster) >= {"R", "G", "B", "interior"}
    assert (out / "index.html").is_file()
    assert "small_plane" in (out / "index.html").read_text()
    # strict JSON: no NaN / Infinity literals (non-finite numbers are null + a reason)
    def reject(constant: str) -> None:
        raise AssertionError(f"non-standard JSON constant {constant}")

    json.loads((out / "results.json").read_text(), parse_constant=reject)


def test_run_exits_1_when_a_scene_fails(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # An impossible bound (float32 round-off alone exceeds it) makes the scene fail
    folder = scene_dir(tmp_path, ok="", strict="[expect]\nrel_mae = 1e-15\nmax_rel = 1e-15\n")
    out = tmp_path / "report"
    assert main(["run", str(folder), "--out", str(out), "--frames", "0", "-q"]) == 1
    data = json.loads((out / "results.json").read_text())
    verdicts = {s["name"]: s["passed"] for s in data["scenes"]}
    assert verdicts == {"ok": True, "strict": False}
    assert data["scenes"][0]["name"] == "ok"


def test_bad_scenes_are_all_named_and_the_others_still_run(tmp_path: Path, gl_context,
                                                           mitsuba_variant, capsys) -> None:  # type: ignore[no-untyped-def]
    """Six broken files beside a good one: each is named with its key and nothing is written;
    with --keep-going the good scene is rendered and reported, results.json lists the broken
    files, and the run exits 2."""
    folder = scene_dir(tmp_path, good="")
    broken = {f"broken{i}.toml": f"[camera]\nposition = [0, {i}]\n" for i in range(6)}
    for name, text in broken.items():
        (folder / name).write_text(text)
    out = tmp_path / "report"
    assert main(["run", str(folder), "--out", str(out), "--frames", "0", "-q"]) == 2
    err = capsys.readouterr().err
    assert "6 scene file(s) do not load:" in err
    for i, name in enumerate(broken):
        assert f"{name}: camera.position: must be a list of 3 numbers, got [0, {i}]" in err
    assert not out.exists()
    assert main(["run", str(folder), "--out", str(out), "--frames", "0", "-q",
                 "--no-baseline", "--keep-going"]) == 2
    err = capsys.readouterr().err
    for i, name in enumerate(broken):
        assert f"{name}: camera.position: must be a list of 3 numbers, got [0, {i}]" in err
    assert "1/1 scenes passed, 6 scene file(s) did not load" in err
    data = json.loads((out / "results.json").read_text())
    assert [s["name"] for s in data["scenes"]] == ["good"]
    assert sorted(Path(e["file"]).name for e in data["scene_errors"]) == sorted(broken)
    assert {e["key"] for e in data["scene_errors"]} == {"camera.position"}
    assert not any(p.name.startswith(".report.") for p in tmp_path.iterdir())
    # `validate scenes` lists the good one and names every broken one, exit 2
    assert main(["scenes", str(folder)]) == 2
    captured = capsys.readouterr()
    assert captured.out.splitlines() == ["good\ttest\ta small plane under a point light"]
    assert all(f"{name}: camera.position" in captured.err for name in broken)


def test_bad_scene_creates_no_output(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    out = tmp_path / "never"
    assert main(["run", str(bad), "--out", str(out), "-q"]) == 2
    assert not out.exists()


def test_render_writes_the_format_its_extension_names(tmp_path: Path, gl_context) -> None:  # type: ignore[no-untyped-def]
    from PIL import Image

    scene = scene_dir(tmp_path, one="") / "one.toml"
    png = tmp_path / "one.png"
    assert main(["render", str(scene), "--renderer", "raster", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(png) as im:
        assert (im.size, im.mode) == ((32, 24), "RGB")
    # the PNG is the EXR's display encoding (sRGB at exposure 0)
    exr = tmp_path / "one.exr"
    assert main(["render", str(scene), "--renderer", "raster", "--out", str(exr)]) == 0
    np.testing.assert_array_equal(np.asarray(Image.open(png)),
                                  imageio.to_srgb8(imageio.read_exr_rgb(exr)))
    tif = tmp_path / "one.tif"
    assert main(["render", str(scene), "--renderer", "raster", "--out", str(tif)]) == 2
    assert not tif.exists()


def test_render_refuses_an_out_that_cannot_be_an_image_file(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    # an existing folder, a name ending in a separator and a path below a file were rendered
    # and then ended in IsADirectoryError / FileExistsError tracebacks; now exit 2, before
    # anything renders, naming what is wrong
    scene = scene_dir(tmp_path, one="") / "one.toml"
    folder = tmp_path / "img.exr"
    folder.mkdir()
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for out, why in ((str(folder), "is a folder"), (f"{tmp_path / 'new.exr'}/", "is a folder"),
                     (str(a_file / "x.exr"), "is a file, not a folder"),
                     (str(a_file / "deeper" / "x.png"), "is a file, not a folder")):
        assert main(["render", str(scene), "--renderer", "raster", "--out", out]) == 2, out
        err = capsys.readouterr().err
        assert "--out: " in err and why in err, err
    assert list(folder.iterdir()) == [] and not (tmp_path / "new.exr").exists()
    assert a_file.read_text() == ""
    with pytest.raises(SystemExit) as info:  # a negative frame count is a usage error
        main(["render", str(scene), "--renderer", "raster", "--out", str(tmp_path / "f.exr"),
              "--frames", "-3"])
    assert info.value.code == 2 and "must be >= 0" in capsys.readouterr().err


def test_version(capsys) -> None:  # type: ignore[no-untyped-def]
    from importlib.metadata import version

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"validate {version('rt-shading-validate')}"


def test_scenes_piped_writes_one_line_per_scene(tmp_path: Path) -> None:
    """Piped (not a terminal): name, tags, description tab-separated, never wrapped."""
    folder = scene_dir(tmp_path, listed="", other="")
    result = subprocess.run([sys.executable, "-m", "validate.cli", "scenes", str(folder)],
                            capture_output=True, text=True, check=False,
                            env={**os.environ, "COLUMNS": "40"})
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [
        "listed\ttest\ta small plane under a point light",
        "other\ttest\ta small plane under a point light"]


def test_render_both_renderers(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    folder = scene_dir(tmp_path, one="")
    scene = folder / "one.toml"
    for renderer in ("raster", "mitsuba"):
        out = tmp_path / f"{renderer}.exr"
        assert main(["render", str(scene), "--renderer", renderer, "--out", str(out)]) == 0
        assert imageio.read_exr_rgb(out).shape == (24, 32, 3)
    a = imageio.read_exr_rgb(tmp_path / "raster.exr")
    b = imageio.read_exr_rgb(tmp_path / "mitsuba.exr")
    assert abs(a.mean() - b.mean()) < 1e-3 * b.mean()


def test_scenes_lists_names_and_tags(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    folder = scene_dir(tmp_path, listed="")
    assert main(["scenes", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "listed" in out and "test" in out


def test_duplicate_scene_names_are_an_error(tmp_path: Path) -> None:
    folder = scene_dir(tmp_path, a="")
    (folder / "b.toml").write_text((folder / "a.toml").read_text())
    assert main(["scenes", str(folder)]) == 2


def test_help_and_console_script() -> None:
    # python -m validate (what a user tries first, found by probes) and python -m validate.cli
    for module in ("validate", "validate.cli"):
        result = subprocess.run([sys.executable, "-m", module, "--help"],
                                capture_output=True, text=True, check=False)
        assert result.returncode == 0, result.stderr
        for command in ("run", "render", "scenes"):
            assert command in result.stdout
    with pytest.raises(SystemExit) as info:
        main(["frobnicate"])
    assert info.value.code == 2


def test_run_keeps_the_exrs_of_scenes_that_did_not_pass_only(tmp_path: Path, gl_context,  # type: ignore[no-untyped-def]
                                                           mitsuba_variant) -> None:
    # default --exrs failed: a passing scene keeps its PNGs and view data, no float32 EXR;
    # a failing one (a bound it cannot meet) keeps raster.exr and reference.exr
    folder = scene_dir(tmp_path, good="", bad="[expect]\nrel_mae = 1e-30\nmax_rel = 1e-30\n")
    out = tmp_path / "report"
    assert main(["run", str(folder), "--out", str(out), "--frames", "0", "-q"]) == 1
    entries = {e["name"]: e for e in json.loads((out / "results.json").read_text())["scenes"]}
    assert entries["good"]["passed"] and not entries["bad"]["passed"]
    assert not any(k.endswith("_exr") for k in entries["good"]["images"])
    assert not list((out / "scenes" / "good").glob("*.exr"))
    for key in ("raster_exr", "reference_exr"):
        assert (out / entries["bad"]["images"][key]).is_file()


def test_run_refuses_an_out_folder_that_is_or_holds_the_scenes(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: `validate run scenes --out scenes` passed and replaced the scene folder
    by the run folder, deleting the user's scene files; so did an --out above a scene file."""
    from validate.cli.main import main as cli_main

    scenes = tmp_path / "scenes"
    scenes.mkdir()
    scene = scenes / "a.toml"
    scene.write_text("not even TOML: refused before anything is read")
    for given, out in ((scenes, scenes), (scene, tmp_path), (scene, scenes)):
        assert cli_main(["run", str(given), "--out", str(out), "--no-sweeps", "-q"]) == 2
        err = capsys.readouterr().err.replace("\n", "")
        assert f"--out {out}:" in err and "would delete them" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenes"]
    assert [p.name for p in scenes.iterdir()] == ["a.toml"]


def test_run_and_merge_refuse_an_out_that_is_not_a_run_folder(tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: `validate run scenes --out mydocs` replaced a folder of the user's own
    files by the run folder (deleting them), `--out notes.txt` a file, and `--out .` rendered
    everything, then stopped with a ValueError traceback (exit 1)."""
    from validate.cli.main import main as cli_main
    from validate.report.results import check_replaceable

    scene = tmp_path / "scenes" / "a.toml"
    scene.parent.mkdir()
    scene.write_text("not even TOML: refused before anything is read")
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "thesis.tex").write_text("precious")
    notes = tmp_path / "notes.txt"
    notes.write_text("precious")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for out, why in ((docs, "not a run folder"), (notes, "not a folder"),
                     (Path("."), "working directory")):
        for argv in (["run", str(scene), "--out", str(out), "--no-sweeps", "-q"],
                     ["merge", str(tmp_path / "s1"), str(tmp_path / "s2"), "--out", str(out)]):
            assert cli_main(argv) == 2
            err = capsys.readouterr().err.replace("\n", "")
            if argv[0] == "run":
                assert f"--out {out}:" in err and why in err, err
    assert (docs / "thesis.tex").read_text() == "precious" and notes.read_text() == "precious"
    # a new, an empty and a previous run's folder are replaceable
    (tmp_path / "empty").mkdir()
    (tmp_path / "previous").mkdir()
    (tmp_path / "previous" / "results.json").write_text("{}")
    for ok in ("new", "empty", "previous"):
        check_replaceable(tmp_path / ok)


@pytest.mark.parametrize("command", ["refs", "run"])
@pytest.mark.parametrize("value", ["0", "-5", "65537"])
def test_reference_spp_out_of_range_is_a_usage_error(command, value, tmp_path: Path,
                                                     capsys) -> None:  # type: ignore[no-untyped-def]
    # 0 was silently the scene's own spp (recorded as an override of 0, cached under its own
    # key); a negative count failed in Mitsuba after the other passes had rendered
    scene = scene_dir(tmp_path, one="") / "one.toml"
    cache = tmp_path / "cache"
    argv = [command, str(scene), "--cache-dir", str(cache), "--reference-spp", value]
    if command == "run":
        argv += ["--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "--reference-spp: must be in [1, 65536]" in capsys.readouterr().err
    assert not cache.exists() and not (tmp_path / "out").exists()


def test_ctrl_c_inside_an_extension_module_is_reported_as_interrupted(monkeypatch, capsys
                                                                     ) -> None:  # type: ignore[no-untyped-def]
    # SIGINT while mi.set_variant imported Mitsuba's integrators reached the user as a
    # "SystemError: <built-in function __import__> returned a result with an exception set"
    # traceback (exit 1) instead of "interrupted" (130)
    from validate.cli import scenes

    def interrupted(args):  # type: ignore[no-untyped-def]
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as err:
            raise SystemError("<built-in function __import__> returned a result with an "
                              "exception set") from err

    monkeypatch.setattr(scenes, "cmd_scenes", interrupted)
    assert main(["scenes"]) == 130
    assert "interrupted" in capsys.readouterr().err


def test_scenes_names_each_bad_file_once_and_lists_a_file_given_twice_once(
        tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    folder = scene_dir(tmp_path, a="")
    # every file bad: each error was printed twice (one by one, then in the summary)
    assert main(["scenes", str(tmp_path / "missing.toml")]) == 2
    assert capsys.readouterr().err.count("missing.toml: scene file not found") == 1
    # the same file through its folder and by name: listed once, not "'a' is also the name
    # of .../a.toml" (exit 2)
    assert main(["scenes", str(folder), str(folder / "a.toml")]) == 0
    captured = capsys.readouterr()
    assert captured.out.count("a\t") == 1 and "error" not in captured.err, captured


def test_run_prints_a_warning_verdict_as_warn(tmp_path: Path, gl_context, mitsuba_variant,
                                              capsys) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a scene whose verdict is warn (results.json, the report) was printed
    as a green "pass" line with no word of the warning (an approximation passing only under its
    relaxed bounds; a reference black everywhere)."""
    folder = scene_dir(tmp_path, ok="",
                       flat='shading = "flat"\n[expect]\nrel_mae = 1.0\nmax_rel = 100.0\n')
    out = tmp_path / "report"
    assert main(["run", str(folder), "--out", str(out), "--frames", "0", "--no-sweeps",
                 "--jobs", "1"]) == 0
    captured = capsys.readouterr()
    lines = (captured.out + captured.err).splitlines()
    data = json.loads((out / "results.json").read_text())
    assert {s["name"]: s["verdict"] for s in data["scenes"]} == {"flat": "warn", "ok": "pass"}
    flat = next(i for i, line in enumerate(lines) if " flat " in f" {line} ")
    assert lines[flat].split()[:2] == ["warn", "flat"], lines
    assert "relaxed bounds" in lines[flat + 1], lines
    assert any(line.split()[:2] == ["pass", "ok"] for line in lines), lines


def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path: Path) -> None:
    """SIGTERM (a cancelled CI job, `timeout`) ended `validate run` at once, as SIGKILL does:
    exit -15 without a word and its staging folder `.out.HOST-PID.*` left beside --out (until a
    later run into the same folder). It is now handled as Ctrl-C: the staging folder is removed,
    exit 143, "terminated" said; the reference cache stays whole."""
    import signal
    import time

    from tests.conftest import REFERENCE_SCENES

    out, cache = tmp_path / "out", tmp_path / "cache"
    scenes = [str(REFERENCE_SCENES / n) for n in (
        "point_plane_red.toml", "spot_plane_cone.toml", "directional_plane_tilted.toml",
        "lecture_materials.toml", "sphere_highlight.toml", "cube_point_phong.toml")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "validate", "run", *scenes, "--out", str(out), "--cache-dir",
         str(cache), "--no-sweeps", "--no-baseline", "--jobs", "1", "--frames", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    deadline = time.monotonic() + 120
    # signalled once the first scene's files are in the staging folder (rendering under way)
    while not list(tmp_path.glob(".out.*/scenes/*/*")) and proc.poll() is None:
        assert time.monotonic() < deadline, "the run never wrote a scene into its staging folder"
        time.sleep(0.02)
    if proc.poll() is not None:
        pytest.skip("the run ended before it could be signalled")
    proc.send_signal(signal.SIGTERM)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 143, output
    assert "terminated" in output
    assert not list(tmp_path.glob(".out.*")), output  # no staging folder left
    assert not out.exists()
    assert main(["refs", "--verify", "--cache-dir", str(cache)]) == 0
    assert not list(cache.rglob("*.tmp"))
