"""The rt_validate pytest plugin (validate.pytest_plugin), run inside pytest with ``pytester``:
a passing and a failing scene, the update and variant options, and pytest-xdist workers sharing
one cache. (The scalar_rgb fallback cannot be used here: the foundation's Python integrator
crashes in scalar variants.)"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

from tests.conftest import REFERENCE_SCENES
from validate.reference import cache as c

pytestmark = pytest.mark.usefixtures("gl_context", "mitsuba_variant")


def small_copy(src: Path, folder: Path, size: int = 32) -> Path:
    """A reference scene at a small resolution (same content otherwise)."""
    text = src.read_text()
    text = re.sub(r"(?m)^width = \d+", f"width = {size}", text)
    text = re.sub(r"(?m)^height = \d+", f"height = {size}", text)
    out = folder / src.name
    out.write_text(text)
    return out


BAD = """
name = "wrong_expectation"
description = "one plane under one light cannot shadow itself, yet the scene expects a shadow"
[render]
width = 32
height = 32
[camera]
position = [0, 2, 2]
target = [0, 0, 0]
[[lights]]
type = "point"
position = [0, 1, 0]
intensity = 1.0
[materials.m]
kd = 0.7
[[objects]]
shape = "plane"
material = "m"
[expect]
shadow = "present"
"""


@pytest.fixture
def scene_files(pytester: pytest.Pytester) -> dict[str, Path]:
    folder = pytester.path / "scenes"
    folder.mkdir()
    (folder / "bad.toml").write_text(BAD)
    return {"good": small_copy(REFERENCE_SCENES / "point_plane_red.toml", folder),
            "spot": small_copy(REFERENCE_SCENES / "spot_plane_cone.toml", folder),
            "bad": folder / "bad.toml"}


def test_fixture_passes_good_scene_and_fails_bad_one_with_metrics_and_images(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    pytester.makepyfile(test_scenes=textwrap.dedent(f"""
        def test_good(rt_validate):
            result = rt_validate(r"{scene_files['good']}")
            assert result.passed and result.metrics.rel_mae < 1e-5

        def test_bad(rt_validate):
            rt_validate(r"{scene_files['bad']}")
        """))
    cache, out = tmp_path / "cache", tmp_path / "images"
    res = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-out", str(out))
    res.assert_outcomes(passed=1, failed=1)
    text = res.stdout.str()
    assert "rt_validate: " in text and "wrong_expectation) FAILED" in text
    assert re.search(r"interior: rel_mae [0-9.e-]+, max_rel [0-9.e-]+ at pixel", text)
    assert "tolerance rel_mae <= 2e-05" in text
    assert "shadow[0] was expected present" in text
    folder = Path(re.search(r"images: (\S+)", text).group(1))
    assert str(out) in str(folder)
    assert all((folder / n).is_file() for n in ("raster.png", "reference.png", "error.png"))
    # two scenes, each a coverage pass (the interior mask), a light pass and a shadow pass
    assert "6 rendered, 0 cached" in text

    again = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-out", str(out))
    again.assert_outcomes(passed=1, failed=1)
    assert "0 rendered, 6 cached" in again.stdout.str()
    entries = {p: p.stat().st_mtime_ns for p in c.ReferenceCache(root=cache).entries()}

    updated = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-update-refs",
                                           "test_scenes.py::test_good")
    updated.assert_outcomes(passed=1)
    assert "3 rendered, 0 cached" in updated.stdout.str()
    changed = [p for p, t in entries.items() if p.stat().st_mtime_ns != t]
    assert len(changed) == 3  # only the good scene's three entries were replaced

    bad_variant = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-variant",
                                               "no_such_variant", "test_scenes.py::test_good")
    bad_variant.assert_outcomes(failed=1)
    assert "'no_such_variant' is not available" in bad_variant.stdout.str()


def test_xdist_workers_share_the_cache_and_the_variant_option(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    pytester.makepyfile(test_parallel=textwrap.dedent(f"""
        import pytest

        @pytest.mark.parametrize("copy", [1, 2])
        @pytest.mark.parametrize("scene", [r"{scene_files['good']}", r"{scene_files['spot']}"])
        def test_scene(rt_validate, scene, copy):
            result = rt_validate(scene)
            assert result.reference_meta["variant"] == "llvm_ad_rgb"
        """))
    cache = tmp_path / "cache"
    res = pytester.runpytest_subprocess("-n", "2", "--rt-cache-dir", str(cache),
                                        "--rt-variant", "llvm_ad_rgb", "-p", "no:cacheprovider")
    res.assert_outcomes(passed=4)
    store = c.ReferenceCache(root=cache)
    assert len(store.entries()) == 6  # 2 scenes x (coverage, light, shadow), each stored once
    assert store.verify() == []
    # the workers' summary reaches the controller's terminal: 4 tests asked for 3 passes each,
    # 6 were rendered (each once), the other 6 requests read from the cache
    out = res.stdout.str()
    assert "rt_validate" in out
    assert f"reference cache {cache / 'references'}: 6 rendered, 6 cached" in out


def test_rt_accept_under_xdist_is_refused_before_any_test_runs(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: ``pytest -n 2 --rt-accept`` passed (exit 0) and left the baseline as it
    was, with nothing said: the workers, which hold the results, only noted that they ignore
    the option, and their notes never reach the controller's terminal."""
    pytester.makepyfile(test_accept=textwrap.dedent(f"""
        def test_good(rt_validate):
            rt_validate(r"{scene_files['good']}")
        """))
    baseline = scene_files["good"].parent / "baseline.json"
    res = pytester.runpytest_subprocess("-n", "2", "--rt-accept", "--rt-cache-dir",
                                        str(tmp_path / "cache"), "-p", "no:cacheprovider")
    assert res.ret == pytest.ExitCode.USAGE_ERROR
    assert "--rt-accept needs a run without pytest-xdist's -n" in res.stderr.str()
    assert not baseline.exists()
    # without workers (-n 0) it accepts
    res = pytester.runpytest_subprocess("-n", "0", "--rt-accept", "--rt-cache-dir",
                                        str(tmp_path / "cache"), "-p", "no:cacheprovider")
    res.assert_outcomes(passed=1)
    assert "accepted 1 scene(s) into" in res.stdout.str() and baseline.is_file()


BROKEN = """
name = "broken"
[render]
widht = 32
"""


def failure_section(text: str, test_name: str) -> list[str]:
    """The lines pytest prints for one failed test, between its header and the next."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines)
                 if re.match(rf"^_+ {re.escape(test_name)} _+$", line))
    end = next(i for i in range(start + 1, len(lines))
               if re.match(r"^(_+ \S+ _+|=+ .* =+)$", lines[i]))
    return [line for line in lines[start + 1:end] if line.strip()]


def test_project_of_ones_own_run_from_its_parent_folder(
        pytester: pytest.Pytester, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A project folder with its tests and scenes side by side, pytest started in the folder
    above it: relative scene paths resolve next to the test file, a broken scene fails in at
    most five lines with no frames of the suite, an energy-violating material is accepted
    with a warning, and --rt-report / --rt-accept write the report and the baseline."""
    project = pytester.path / "myproject"
    scenes = project / "tests" / "scenes"
    scenes.mkdir(parents=True)
    small_copy(REFERENCE_SCENES / "point_plane_red.toml", scenes)
    bright = (scenes / "point_plane_red.toml").read_text()
    bright = bright.replace('name = "point_plane_red"', 'name = "too_bright"').replace(
        "kd = [1.0, 0.0, 0.0]", "kd = [1.8, 1.6, 1.2]")
    (scenes / "too_bright.toml").write_text(bright)
    (scenes / "broken.toml").write_text(BROKEN)
    (scenes / "bad.toml").write_text(BAD)
    (project / "tests" / "test_mine.py").write_text(textwrap.dedent("""
        def test_good(rt_validate):
            assert rt_validate("scenes/point_plane_red.toml").passed

        def test_bright(rt_validate):
            assert rt_validate("scenes/too_bright.toml").passed

        def test_broken(rt_validate):
            rt_validate("scenes/broken.toml")

        def test_bad(rt_validate):
            rt_validate("scenes/bad.toml")
        """))
    report = tmp_path / "report"
    res = pytester.runpytest_inprocess("myproject/tests", "--rt-cache-dir", str(tmp_path / "c"),
                                       "--rt-report", str(report), "--rt-accept",
                                       "-p", "no:cacheprovider")
    res.assert_outcomes(passed=2, failed=2)
    text = res.stdout.str()
    assert "scene file not found" not in text
    broken = failure_section(text, "test_broken")
    assert broken == [f"rt_validate: {scenes / 'broken.toml'}: render.widht: unknown key"]
    bad = failure_section(text, "test_bad")
    assert 1 < len(bad) <= 5 and "wrong_expectation) FAILED" in bad[0], bad
    assert f"report: {report / 'index.html'}" in "\n".join(bad)
    for section in (broken, bad):  # no frames of the suite (or of anything else)
        assert not any(re.search(r"\.py:\d+|validate/|Traceback|^>", line) for line in section)
    assert ("rt_validate: warning: " in text and "too_bright.toml: materials.red.kd = "
            "[1.8, 1.6, 1.2]: reflectance above 1" in text)
    # the report: the three scenes that loaded, with the warning in results.json
    import json

    data = json.loads((report / "results.json").read_text())
    assert sorted(s["name"] for s in data["scenes"]) == ["point_plane_red", "too_bright",
                                                         "wrong_expectation"]
    bright_entry = next(s for s in data["scenes"] if s["name"] == "too_bright")
    assert bright_entry["warnings"] and "reflectance above 1" in bright_entry["warnings"][0]
    assert (report / "index.html").is_file() and "wrong_expectation" in (
        report / "index.html").read_text()
    assert f"report of 3 scene(s): {report / 'index.html'}" in text
    # --rt-accept: the baseline beside the scenes holds exactly the checked scenes
    baseline = json.loads((scenes / "baseline.json").read_text())
    assert sorted(baseline["scenes"]) == ["point_plane_red", "too_bright", "wrong_expectation"]
    assert f"accepted 3 scene(s) into {scenes / 'baseline.json'}" in text


def test_a_baseline_that_does_not_load_is_said_not_a_traceback(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: with a malformed baseline.json beside the scenes, --rt-report and
    --rt-accept raised BaselineError out of pytest_sessionfinish (a traceback, no report), and
    --rt-accept could not replace an older-format baseline as `validate baseline --update`
    does; a regression against the baseline was not mentioned in the terminal at all."""
    pytester.makepyfile(test_one=textwrap.dedent(f"""
        def test_good(rt_validate):
            rt_validate(r"{scene_files['good']}")
        """))
    baseline = scene_files["good"].parent / "baseline.json"
    common = ["--rt-cache-dir", str(tmp_path / "cache"), "-p", "no:cacheprovider"]
    baseline.write_text("{not json")
    res = pytester.runpytest_subprocess("--rt-report", str(tmp_path / "rep"), *common)
    assert res.ret == pytest.ExitCode.TESTS_FAILED
    out = res.stdout.str()
    assert "rt_validate: error:" in out and "not valid JSON" in out, out
    assert "Traceback" not in out + res.stderr.str()
    assert (tmp_path / "rep" / "index.html").is_file()
    # an older format: --rt-accept replaces it, as `validate baseline --update` does
    baseline.write_text('{"format": 1, "scenes": {}}')
    res = pytester.runpytest_subprocess("--rt-accept", *common)
    assert res.ret == pytest.ExitCode.OK and "accepted 1 scene(s)" in res.stdout.str()
    import json

    data = json.loads(baseline.read_text())
    assert data["format"] == 2
    # a regression is named in the summary
    data["scenes"]["point_plane_red"]["metrics"]["rel_mae"].update(value=0.0, margin=0.0)
    baseline.write_text(json.dumps(data))
    res = pytester.runpytest_subprocess("--rt-report", str(tmp_path / "rep"), *common)
    assert "1 scene(s) regressed against" in res.stdout.str()


def _regressed_baseline(baseline: Path) -> None:
    """Make the accepted rel_mae of every scene in ``baseline`` 0 with margin 0: any real
    error regresses."""
    import json

    data = json.loads(baseline.read_text())
    for entry in data["scenes"].values():
        entry["metrics"]["rel_mae"].update(value=0.0, margin=0.0)
    baseline.write_text(json.dumps(data))


def test_a_regression_against_the_accepted_baseline_fails_the_session(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe (a user's project outside the repository): after `--rt-accept`, a
    plain `pytest` never read the baseline, and with `--rt-report` a regressed scene was only
    a note: "4 passed", exit 0, so CI stayed green (`validate run` exits 1). Under xdist a
    baseline that does not load was likewise only a note (exit 0; exit 1 without -n)."""
    pytester.makepyfile(test_one=textwrap.dedent(f"""
        def test_good(rt_validate):
            rt_validate(r"{scene_files['good']}")

        def test_spot(rt_validate):
            rt_validate(r"{scene_files['spot']}")
        """))
    baseline = scene_files["good"].parent / "baseline.json"
    common = ["--rt-cache-dir", str(tmp_path / "cache"), "-p", "no:cacheprovider"]
    res = pytester.runpytest_subprocess("--rt-accept", *common)
    assert res.ret == pytest.ExitCode.OK and "accepted 2 scene(s)" in res.stdout.str()
    for xdist in ([], ["-n", "2"]):  # accepted and unchanged: passes
        res = pytester.runpytest_subprocess(*xdist, *common)
        assert res.ret == pytest.ExitCode.OK, res.stdout.str()
    _regressed_baseline(baseline)
    for xdist in ([], ["-n", "2"]):
        res = pytester.runpytest_subprocess(*xdist, *common)
        out = res.stdout.str()
        assert res.ret == pytest.ExitCode.TESTS_FAILED, out
        assert "regressed against" in out and "Traceback" not in out + res.stderr.str()
    baseline.write_text("{not json")
    res = pytester.runpytest_subprocess("-n", "2", *common)
    assert res.ret == pytest.ExitCode.TESTS_FAILED
    assert "not valid JSON" in res.stdout.str()


def test_a_report_folder_it_must_not_replace_is_said_not_a_traceback(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: `--rt-report DIR` where DIR holds an xdist session's report (DIR/gw0,
    DIR/gw1, no results.json of its own) ended the session in a ValidateError traceback
    out of pytest_sessionfinish."""
    pytester.makepyfile(test_one=textwrap.dedent(f"""
        def test_good(rt_validate):
            rt_validate(r"{scene_files['good']}")
        """))
    report = tmp_path / "rep"
    (report / "gw0").mkdir(parents=True)
    (report / "gw0" / "results.json").write_text("{}")
    res = pytester.runpytest_subprocess("--rt-report", str(report), "--rt-cache-dir",
                                        str(tmp_path / "cache"), "-p", "no:cacheprovider")
    out = res.stdout.str() + res.stderr.str()
    assert res.ret == pytest.ExitCode.TESTS_FAILED, out
    assert "Traceback" not in out
    assert "the report was not written" in out and str(report) in out
    assert (report / "gw0" / "results.json").is_file()  # nothing of the folder was deleted


def _two_folder_project(pytester: pytest.Pytester, scene_files: dict[str, Path]) -> Path:
    """Tests of the scenes in scenes/ (good, spot) and of one in other/ (a red plane under
    another name); returns other/."""
    other = pytester.path / "other"
    other.mkdir()
    text = scene_files["good"].read_text().replace('name = "point_plane_red"',
                                                   'name = "other_red"')
    (other / "other_red.toml").write_text(text)
    pytester.makepyfile(test_two=textwrap.dedent(f"""
        def test_good(rt_validate):
            rt_validate(r"{scene_files['good']}")

        def test_spot(rt_validate):
            rt_validate(r"{scene_files['spot']}")

        def test_other(rt_validate):
            rt_validate(r"{other / 'other_red.toml'}")
        """))
    return other


def test_a_scenes_baseline_does_not_depend_on_the_selection(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: the baseline was baseline.json in the deepest folder holding the
    scenes THIS process checked, so an accepted scenes/baseline.json was checked under
    `-k test_good` and silently skipped by a plain `pytest` (which also checks other/: it
    looked for baseline.json in the folder above, absent), and under -n by the worker split."""
    _two_folder_project(pytester, scene_files)
    baseline = scene_files["good"].parent / "baseline.json"
    common = ["--rt-cache-dir", str(tmp_path / "cache"), "-p", "no:cacheprovider"]
    res = pytester.runpytest_subprocess("-n", "0", "--rt-accept", "-k", "good or spot", *common)
    assert f"accepted 2 scene(s) into {baseline}" in res.stdout.str()
    assert not (pytester.path / "baseline.json").exists()
    _regressed_baseline(baseline)
    for selection in ([], ["-n", "2"], ["-k", "test_good"]):
        res = pytester.runpytest_subprocess(*selection, *common)
        out = res.stdout.str()
        assert res.ret == pytest.ExitCode.TESTS_FAILED, (selection, out)
        assert f"regressed against {baseline}: point_plane_red" in out, (selection, out)
    # other/ has no baseline: it is not compared, and accepting writes one beside it, leaving
    # scenes/baseline.json (updated in place) the one its scenes are held to
    res = pytester.runpytest_subprocess("-n", "0", "--rt-accept", *common)
    out = res.stdout.str()
    assert f"accepted 2 scene(s) into {baseline}" in out
    assert f"accepted 1 scene(s) into {pytester.path / 'other' / 'baseline.json'}" in out
    assert not (pytester.path / "baseline.json").exists()


def test_scenes_in_two_folders_are_each_checked_against_their_own_baseline(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    other = _two_folder_project(pytester, scene_files)
    mine, theirs = scene_files["good"].parent / "baseline.json", other / "baseline.json"
    common = ["--rt-cache-dir", str(tmp_path / "cache"), "-p", "no:cacheprovider"]
    for selection in ("good or spot", "other"):  # each folder accepted on its own
        res = pytester.runpytest_subprocess("-n", "0", "--rt-accept", "-k", selection, *common)
        assert res.ret == pytest.ExitCode.OK, res.stdout.str()
    assert sorted(json.loads(mine.read_text())["scenes"]) == ["point_plane_red",
                                                                "spot_plane_cone"]
    assert sorted(json.loads(theirs.read_text())["scenes"]) == ["other_red"]
    for xdist in ([], ["-n", "2"]):  # accepted and unchanged: passes
        res = pytester.runpytest_subprocess(*xdist, *common)
        assert res.ret == pytest.ExitCode.OK, res.stdout.str()
    _regressed_baseline(theirs)
    report = tmp_path / "rep"
    res = pytester.runpytest_subprocess("-n", "0", "--rt-report", str(report), *common)
    out = res.stdout.str()
    assert res.ret == pytest.ExitCode.TESTS_FAILED, out
    assert f"1 scene(s) regressed against {theirs}: other_red" in out
    assert f"regressed against {mine}" not in out
    regression = json.loads((report / "results.json").read_text())["regression"]
    assert regression["summary"]["regressed"] == 1 and regression["summary"]["unchanged"] == 2
    assert [(b["baseline"], b["summary"]["regressed"]) for b in regression["baselines"]] == [
        (str(theirs), 1), (str(mine), 0)]
    assert {s["name"]: (s["baseline"], s["status"]) for s in regression["scenes"]} == {
        "other_red": (str(theirs), "regressed"), "point_plane_red": (str(mine), "unchanged"),
        "spot_plane_cone": (str(mine), "unchanged")}
    page = (report / "index.html").read_text()
    assert str(mine) in page and str(theirs) in page
    assert f"--baseline {theirs} other_red" in page  # the accept command names its file
