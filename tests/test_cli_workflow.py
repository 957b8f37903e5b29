"""The CLI's cache and regression workflow: ``validate refs``, ``validate run`` with the cache and
the baseline, ``validate baseline``; exit codes and results.json keys."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REFERENCE_SCENES
from validate.cli import main as cli
from validate.cli.common import EXIT_TOO_NOISY
from validate.judge import baselines

SCENE = REFERENCE_SCENES / "point_plane_red.toml"
OTHER = REFERENCE_SCENES / "spot_plane_cone.toml"


@pytest.fixture
def scenes(tmp_path: Path) -> Path:
    """A private scene folder with two reference scenes."""
    folder = tmp_path / "scenes"
    folder.mkdir()
    for src in (SCENE, OTHER):
        shutil.copy(src, folder / src.name)
    return folder


def run(*argv: str) -> int:
    return cli.main(list(argv))


def results(out: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((out / "results.json").read_text())


def test_refs_builds_then_reads_and_update_rerenders(scenes, tmp_path, capsys,
                                                    gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    cache = str(tmp_path / "cache")
    scene = str(scenes / SCENE.name)
    assert run("refs", scene, "--cache-dir", cache) == 0
    # coverage (the interior mask), light[0] and shadow[0]
    assert "3 rendered, 0 cached" in capsys.readouterr().err
    assert run("refs", scene, "--cache-dir", cache) == 0
    assert "0 rendered, 3 cached" in capsys.readouterr().err
    assert run("refs", scene, "--cache-dir", cache, "--update") == 0
    assert "3 rendered, 0 cached" in capsys.readouterr().err
    assert run("refs", "--verify", "--cache-dir", cache) == 0
    assert "3 entries" in capsys.readouterr().err

    # a run reads them all, and says the reference came from the cache (not "0.00 s")
    out = tmp_path / "out"
    capsys.readouterr()
    assert run("run", scene, "--cache-dir", cache, "--out", str(out), "--frames", "0",
               "--no-baseline") == 0
    said = capsys.readouterr()
    assert "reference cached" in (said.out + said.err).replace("\n", " ")
    data = results(out)
    entry = data["scenes"][0]
    assert entry["cached"] is True and entry["reference_s"] == 0.0
    # ... and its cost as timed when it was rendered, cached with it (speed against error)
    assert entry["reference_render_s"] > 0.0
    assert all(p["reference_render_s"] > 0.0 for p in entry["passes"].values())
    assert all(p["cached"] for p in entry["passes"].values())
    assert data["cache"]["hits"] == 3 and data["cache"]["rendered"] == 0

    # damage one entry: --verify names it, the next run says so and re-renders it
    victim = sorted(Path(cache).glob("references/*/*.ref"))[0]
    victim.write_bytes(victim.read_bytes()[:-10])
    capsys.readouterr()
    assert run("refs", "--verify", "--cache-dir", cache) == 1
    assert str(victim) in capsys.readouterr().err.replace("\n", "")
    assert run("run", scene, "--cache-dir", cache, "--out", str(out), "--frames", "0",
               "--no-baseline") == 0
    err = capsys.readouterr().err.replace("\n", "")
    assert "warning:" in err and "corrupt" in err and "re-rendering" in err
    assert results(out)["cache"]["corrupt"] == 1
    assert run("refs", "--verify", "--cache-dir", cache) == 0


def test_verify_of_a_missing_cache_is_an_error_and_creates_nothing(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    missing = tmp_path / "no-such-cache"
    assert run("refs", "--verify", "--cache-dir", str(missing)) == 2
    err = capsys.readouterr().err.replace("\n", "")
    assert str(missing) in err and "no reference cache" in err
    assert not missing.exists()


def test_no_cache_neither_reads_nor_writes(scenes, tmp_path, capsys, gl_context,
                                           mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    cache = tmp_path / "cache"
    out = tmp_path / "out"
    assert run("run", str(scenes / SCENE.name), "--no-cache", "--cache-dir", str(cache),
               "--out", str(out), "--frames", "0", "--no-baseline") == 0
    said = capsys.readouterr()
    assert "reference cached" not in said.out + said.err  # rendered: its seconds are printed
    assert not list(cache.glob("references/*/*.ref"))
    data = results(out)
    assert "cache" not in data and data["scenes"][0]["cached"] is False


def test_environment_variable_moves_the_cache(scenes, tmp_path, monkeypatch, gl_context,
                                              mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("VALIDATE_CACHE_DIR", str(tmp_path / "env-cache"))
    assert run("refs", str(scenes / SCENE.name), "-q") == 0
    assert len(list((tmp_path / "env-cache").glob("references/*/*.ref"))) == 3


def test_baseline_update_compare_and_regression_exit(scenes, tmp_path, capsys, gl_context,
                                                     mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    cache = str(tmp_path / "cache")
    common = ["--cache-dir", cache, "--frames", "0"]
    out = tmp_path / "out"
    # no baseline yet: reported, not an error
    assert run("run", str(scenes), "--out", str(out), *common) == 0
    assert results(out)["regression"]["found"] is False
    # accept the current metrics (the default file is baseline.json beside the scenes)
    assert run("baseline", "--from", str(out / "results.json"), "--update",
               "--cache-dir", cache) == 0
    path = scenes / "baseline.json"
    stored = json.loads(path.read_text())
    # the margins were measured: a spread against the second target, the target named
    red_rec = stored["scenes"]["point_plane_red"]
    assert red_rec["metrics"]["rel_mae"]["spread"] is not None and len(red_rec["targets"]) == 2
    assert set(stored["scenes"]) == {"point_plane_red", "spot_plane_cone"}
    assert stored["scenes"]["point_plane_red"]["file"] == "point_plane_red.toml"
    before = path.read_bytes()
    assert run("run", str(scenes), "--out", str(out), *common) == 0
    reg = results(out)["regression"]
    assert reg["found"] and reg["summary"]["unchanged"] == 2 and reg["summary"]["regressed"] == 0
    assert path.read_bytes() == before  # a run never rewrites the baseline
    assert run("baseline", "--from", str(out / "results.json")) == 0
    assert run("baseline", "--from", str(out / "results.json"), "--baseline", str(path)) == 0

    # pretend the accepted error was zero: the current one is a regression, and run exits 1
    stored["scenes"]["point_plane_red"]["metrics"]["rel_mae"] = {"value": 0.0, "sd": 0.0,
                                                                 "fp": 0.0, "margin": 0.0}
    path.write_text(json.dumps(stored))
    capsys.readouterr()
    assert run("run", str(scenes), "--out", str(out), *common) == 1
    err = capsys.readouterr().err
    assert "1 regressed" in err and "regressed" in err
    reg = results(out)["regression"]
    red = next(s for s in reg["scenes"] if s["name"] == "point_plane_red")
    assert red["status"] == "regressed" and red["metrics"]["rel_mae"]["status"] == "regressed"
    html = (out / "index.html").read_text()
    assert 'id="regression"' in html and "1 regressed" in html
    assert "point_plane_red</td><td class=\"fail\">regressed" in html
    assert run("baseline", "--from", str(out / "results.json")) == 1
    # accepting one scene by name (the report's triage command) takes exactly its reviewed
    # record from results.json: nothing is rendered, the other scene's entry is untouched
    reviewed = next(e["baseline_record"] for e in results(out)["scenes"]
                    if e["name"] == "point_plane_red")
    other = json.loads(path.read_text())["scenes"]["spot_plane_cone"]
    capsys.readouterr()
    assert run("baseline", "--update", "--from", str(out / "results.json"),
               "point_plane_red") == 0
    err = capsys.readouterr().err
    assert "metrics of 1 scene(s) from" in err and "rendering" not in err
    now = json.loads(path.read_text())["scenes"]
    assert now["spot_plane_cone"] == other
    # the reviewed values exactly; the margins come from the spread measured beside them
    assert ({k: (v["value"], v["sd"]) for k, v in now["point_plane_red"]["metrics"].items()}
            == {k: (v["value"], v["sd"]) for k, v in reviewed["metrics"].items()})
    assert run("baseline", "--from", str(out / "results.json")) == 0
    assert run("baseline", "--update", "--from", str(out / "results.json"), "no_such") == 2
    assert "no results for no_such" in capsys.readouterr().err
    # --no-baseline skips the comparison
    assert run("run", str(scenes), "--out", str(out), "--no-baseline", *common) == 0
    assert "regression" not in results(out)


def test_baseline_without_from_reads_the_default_run_folder(tmp_path, monkeypatch, capsys
                                                           ) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.chdir(tmp_path)
    assert run("baseline", "--update") == 2
    assert ("reports/latest/results.json: results file not found (run `validate run` first"
            in capsys.readouterr().err)
    assert not (tmp_path / "reference_scenes").exists()


def test_baseline_refuses_to_guess_the_baseline_of_scenes_not_found(tmp_path, monkeypatch,
                                                                    capsys) -> None:  # type: ignore[no-untyped-def]
    # results.json names the scene files as `validate run` was given them, relative to its
    # working directory; from another one the default baseline was looked for (and, with
    # --update, written) in an unrelated folder: "no baseline" and exit 0, or a stray
    # elsewhere/scenes/baseline.json
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    record = {"name": "a", "file": "scenes/a.toml", "status": "pass", "metrics": {}}
    (run_dir / "results.json").write_text(json.dumps(
        {"scenes": [{"name": "a", "baseline_record": record}]}))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    results_json = str(run_dir / "results.json")
    for extra in ([], ["--update", "--spread-target", "none"]):
        assert run("baseline", "--from", results_json, *extra) == 2
        err = capsys.readouterr().err
        assert "scene file(s) are not found from" in err and "--baseline FILE" in err, err
    assert list(elsewhere.iterdir()) == []
    # a run folder for --from: named, with its results.json as the hint (was a traceback)
    assert run("baseline", "--from", str(run_dir)) == 2
    assert f"--from {run_dir / 'results.json'}" in capsys.readouterr().err
    # a run without scenes has nothing to accept (it wrote reference_scenes/baseline.json)
    (run_dir / "results.json").write_text(json.dumps({"scenes": []}))
    assert run("baseline", "--from", results_json, "--update", "--spread-target", "none") == 2
    assert "nothing to accept" in capsys.readouterr().err
    assert list(elsewhere.iterdir()) == []


def test_baseline_refuses_a_run_of_a_renderer_under_test(tmp_path, capsys
                                                         ) -> None:  # type: ignore[no-untyped-def]
    """A --shader / --renderer-cmd run's metrics are not rt_shading's: accepting them would
    write a user shader's failing errors into rt_shading's baseline (its report offered it)."""
    scene = tmp_path / "scenes" / "s.toml"
    scene.parent.mkdir()
    scene.write_text("")
    source = tmp_path / "results.json"
    source.write_text(json.dumps({
        "renderer": {"kind": "shader", "fragment": "bugs/missing_inv_pi.frag"},
        "scenes": [{"name": "s", "file": str(scene),
                    "baseline_record": {"file": str(scene), "status": "fail", "exact": True,
                                        "metrics": {}}}]}))
    for extra in (["--update"], []):
        assert run("baseline", "--from", str(source), *extra, "--spread-target", "none") == 2
        err = capsys.readouterr().err
        assert "a run of a renderer under test (shader bugs/missing_inv_pi.frag)" in err
    assert not (scene.parent / "baseline.json").exists()


def test_too_noisy_reference_exits_3(make_scene, tmp_path, capsys, gl_context,
                                     mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene("""
        name = "too_few_samples"
        [render]
        width = 8
        height = 8
        [camera]
        position = [0, 3, 3]
        target = [0, 0.3, 0]
        fov = 60
        [[lights]]
        type = "ambient"
        radiance = 1.0
        [materials.m]
        ka = 0.5
        [[objects]]
        shape = "plane"
        material = "m"
        scale = 20
        [[objects]]
        shape = "sphere"
        material = "m"
        position = [0, 2, 8]
        radius = 0.5
        [reference]
        spp = 4
        [expect]
        ambient_occlusion = "absent"  # judged (the default, "report", measures it only)
        """)
    out = tmp_path / "out"
    code = run("run", scene.file, "--out", str(out), "--cache-dir", str(tmp_path / "c"),
               "--frames", "0", "--no-baseline")
    assert code == EXIT_TOO_NOISY
    entry = results(out)["scenes"][0]
    assert entry["status"] == "too_noisy" and entry["passed"] is False
    assert entry["too_noisy"] and "too noisy" in entry["too_noisy"][0]
    assert entry["deviations"]["ambient_occlusion"]["noise"]["status"] == "too_noisy"
    assert results(out)["summary"]["too_noisy"] == 1
    assert "too noisy" in capsys.readouterr().err


# -- baselines.compare without rendering ---------------------------------------------------
FP = {"gl_renderer": "llvmpipe", "mitsuba": "3.9.1", "drjit": "1.5.0",
      "reference_target": "x86-64-v3/8", "code": "c0de"}


def _rec(file: str, rel_mae: float, status: str = "pass", sd: float = 0.0,
         margin: float = 1e-7, **fingerprint: str) -> dict:  # type: ignore[type-arg]
    m = {"value": rel_mae, "sd": sd, "fp": margin, "spread": None, "margin": margin, "use": None}
    return {"file": file, "status": status, "exact": False, "fingerprint": {**FP, **fingerprint},
            "metrics": {"rel_mae": m, "max_rel_excess": dict(m)}}


def test_compare_classifies_every_case(tmp_path) -> None:  # type: ignore[no-untyped-def]
    for name in ("a", "b", "c", "d", "e", "f", "g", "h"):
        (tmp_path / f"{name}.toml").write_text("")
    path = tmp_path / "baseline.json"
    base = baselines.build({
        "same": _rec(str(tmp_path / "a.toml"), 1e-3),
        "worse": _rec(str(tmp_path / "b.toml"), 1e-3),
        "better": _rec(str(tmp_path / "c.toml"), 1e-3, status="fail"),
        "noisy": _rec(str(tmp_path / "d.toml"), 1e-3, sd=1e-4),
        "gone": _rec(str(tmp_path / "missing.toml"), 1e-3),
        "skipped": _rec(str(tmp_path / "e.toml"), 1e-3),
        "elsewhere": _rec(str(tmp_path / "g.toml"), 1e-3),
        "old_code": _rec(str(tmp_path / "h.toml"), 1e-3),
    }, path, {})
    baselines.write(path, base)
    loaded = baselines.load(path)
    current = {
        "same": _rec(str(tmp_path / "a.toml"), 1e-3 + 5e-8),  # within the margin
        "worse": _rec(str(tmp_path / "b.toml"), 2e-3),
        "better": _rec(str(tmp_path / "c.toml"), 1e-3),  # verdict fail -> pass
        "noisy": _rec(str(tmp_path / "d.toml"), 1e-3 + 3e-4, sd=1e-4),  # < 4 sqrt(2) sd
        "fresh": _rec(str(tmp_path / "f.toml"), 1e-3),
        # another GL driver: not comparable (a regression only under --strict)
        "elsewhere": _rec(str(tmp_path / "g.toml"), 5e-3, gl_renderer="NVIDIA"),
        # the code changed since acceptance and the metric moved (better): stale
        "old_code": _rec(str(tmp_path / "h.toml"), 1e-4, code="beef"),
    }
    out = baselines.compare(loaded, path, current)
    status = {s["name"]: s["status"] for s in out["scenes"]}
    assert status == {"same": "unchanged", "worse": "regressed", "better": "improved",
                      "noisy": "unchanged", "fresh": "new", "gone": "removed",
                      "skipped": "not_run", "elsewhere": "not_comparable",
                      "old_code": "stale"}
    assert out["summary"] == {"regressed": 1, "improved": 1, "unchanged": 2, "stale": 1,
                              "not_comparable": 1, "new": 1, "removed": 1, "not_run": 1}
    noisy = next(s for s in out["scenes"] if s["name"] == "noisy")
    assert noisy["metrics"]["rel_mae"]["margin"] == pytest.approx(
        4.0 * (2 * 1e-4**2) ** 0.5 + 1e-7)
    elsewhere = next(s for s in out["scenes"] if s["name"] == "elsewhere")
    assert elsewhere["differing"] == {"gl_renderer": {"baseline": "llvmpipe",
                                                      "current": "NVIDIA"}}
    # llvmpipe's vector width is not a difference (its images are bit-identical across it)
    narrow = {"same": _rec(str(tmp_path / "a.toml"), 1e-3,
                           gl_renderer="llvmpipe (LLVM 15.0.6, 128 bits)")}
    wide = baselines.build({"same": _rec(str(tmp_path / "a.toml"), 1e-3,
                                         gl_renderer="llvmpipe (LLVM 15.0.6, 256 bits)")},
                           path, {})
    assert baselines.compare(wide, path, narrow)["scenes"][0]["status"] == "unchanged"
    strict = baselines.compare(loaded, path, current, strict=True)
    assert {s["name"]: s["status"] for s in strict["scenes"]}["elsewhere"] == "regressed"


def test_each_scene_has_its_nearest_baseline_whatever_the_others(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The pytest plugin's rule (baselines.assign): a scene's baseline is the nearest
    baseline.json at or above its folder, up to the rootdir; scenes with none go to the one
    file in the deepest folder holding them (the file the rule then finds for each)."""
    root = tmp_path / "proj"
    files = {n: root / n / "s.toml" for n in ("a", "a/deep", "b", "c/x", "c/y")}
    outside = tmp_path / "elsewhere" / "s.toml"
    for f in [*files.values(), outside]:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("")
    (root / "a" / "baseline.json").write_text("{}")
    (root / "b" / "baseline.json").write_text("{}")
    (tmp_path / "baseline.json").write_text("{}")  # above the rootdir: never used
    a, b = root / "a" / "baseline.json", root / "b" / "baseline.json"
    for f, want in ((files["a"], a), (files["a/deep"], a), (files["b"], b), (files["c/x"], None),
                    (outside, None)):
        assert baselines.nearest_path(f, root) == want, f
    everything = baselines.assign([*files.values(), outside], root)
    assert everything == {a: [files["a"], files["a/deep"]], b: [files["b"]],
                          root / "c" / "baseline.json": [files["c/x"], files["c/y"]],
                          outside.parent / "baseline.json": [outside]}
    # any selection gives each scene with a baseline the same file
    for subset in ([files["a/deep"]], [files["a/deep"], files["b"]],
                   [files["a/deep"], files["c/x"], outside]):
        got = {f: p for p, fs in baselines.assign(subset, root).items() for f in fs}
        assert got[files["a/deep"]] == a
    # accepting c/x alone writes c/x/baseline.json, which then is c/x's
    assert baselines.assign([files["c/x"]], root) == {
        root / "c" / "x" / "baseline.json": [files["c/x"]]}


def test_comparisons_against_several_baselines_merge_into_one_block(tmp_path) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "a.toml").write_text("")
    path = tmp_path / "baseline.json"
    base = baselines.build({"same": _rec(str(tmp_path / "a.toml"), 1e-3)}, path, {})
    worse = {"same": _rec(str(tmp_path / "a.toml"), 2e-3)}
    found = baselines.compare(base, path, worse)
    elsewhere = tmp_path / "other" / "baseline.json"
    fresh = {"fresh": _rec(str(tmp_path / "other" / "f.toml"), 1e-3)}
    missing = baselines.compare(None, elsewhere, fresh)
    merged = baselines.merge_comparisons([(found, worse), (missing, fresh)])
    assert merged["found"] and merged["baseline"] is None
    assert merged["summary"]["regressed"] == 1 and merged["summary"]["new"] == 1
    assert [(s["name"], s["status"], s["baseline"]) for s in merged["scenes"]] == [
        ("same", "regressed", str(path)), ("fresh", "new", str(elsewhere))]
    assert [b["found"] for b in merged["baselines"]] == [True, False]
    assert "no baseline at" in merged["baselines"][1]["note"]
    one = baselines.merge_comparisons([(found, worse)])
    assert one["baseline"] == str(path) and one["updated"] == found["updated"]


def test_margin_comes_from_the_measured_spread() -> None:
    # the spread between two numeric targets sets the margin (SPREAD_FACTOR times it) where it
    # exceeds the float32 derivation; a scene that does not move keeps the derived margin
    rec = _rec("x.toml", 1e-3, margin=2e-7)
    rec["metrics"]["rel_mae"]["fp"] = 2e-7
    moved = _rec("x.toml", 1e-3 + 4e-6)
    out = baselines.with_spread(rec, [moved])
    assert out["metrics"]["rel_mae"]["spread"] == pytest.approx(4e-6)
    assert out["metrics"]["rel_mae"]["margin"] == pytest.approx(baselines.SPREAD_FACTOR * 4e-6)
    still = baselines.with_spread(rec, [_rec("x.toml", 1e-3)])
    assert still["metrics"]["rel_mae"]["spread"] == 0.0
    assert still["metrics"]["rel_mae"]["margin"] == pytest.approx(2e-7)
    assert rec["metrics"]["rel_mae"]["spread"] is None  # the input is not modified


def test_exact_scene_may_double_its_round_off(tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert baselines.fp_margin(3e-6, exact=True, shininess=1.0) == 3e-6
    assert baselines.fp_margin(3e-9, exact=True, shininess=1.0) == pytest.approx(4 * 2**-24)
    assert baselines.fp_margin(3e-2, exact=False, shininess=100.0) == pytest.approx(
        4 * 2**-24 * 100 * 1.03)


def test_round_off_margin_grows_with_the_error_it_is_relative_to() -> None:
    # e = |t - r| / r: k ulps in t and r move it by k u (1 + e) per side, so an approximation's
    # max_rel of 25.7 (bumpmap_finite_difference_sphere) moves 26.7 times as far as one near 0.
    # Measured: a last-ulp change of the reference camera moved it by 2.07e-5
    margin = baselines.fp_margin(25.716439, exact=False, shininess=15.0)
    assert margin == pytest.approx(4 * 2**-24 * 15 * 26.716439)
    assert margin > 25.716460 - 25.716439
    # the round-off of e itself: e computed from t and r each rounded by 2 ulps
    rng = np.random.default_rng(0)
    r = rng.uniform(0.1, 1.0, 10000)
    for e in (1e-3, 0.5, 25.0):
        t = r * (1 + e)
        u = 2 * 2**-24
        moved_t = t * (1 + u * rng.choice([-1, 1], r.size))
        moved_r = r * (1 + u * rng.choice([-1, 1], r.size))
        worst = np.max(np.abs(np.abs(moved_t - moved_r) / moved_r - np.abs(t - r) / r))
        assert worst <= baselines.fp_margin(e, exact=False, shininess=1.0) * 1.01, e


def test_malformed_baseline_names_file_and_key(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "baseline.json"
    path.write_text('{"format": 2, "scenes": {"x": {"metrics": {"rel_mae": {"value": 1}}}}}')
    with pytest.raises(baselines.BaselineError, match=r"baseline.json: scenes.x.metrics.rel_mae"):
        baselines.load(path)
    path.write_text("{not json")
    with pytest.raises(baselines.BaselineError, match="not valid JSON"):
        baselines.load(path)
    path.write_text('{"format": 1, "scenes": {}}')
    with pytest.raises(baselines.BaselineError, match=r"format: must be 2, got 1 .*--update"):
        baselines.load(path)
    assert baselines.load(tmp_path / "absent.json") is None


def test_malformed_baseline_stops_the_run_before_anything_renders(scenes, tmp_path, capsys,
                                                                 monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Bad input before anything ran (exit 2, nothing written): a baseline that does not load
    is read before the scenes render, not after a whole run's rendering is thrown away."""
    import validate.jobs

    (scenes / "baseline.json").write_text("{not json")

    def no_render(*a, **k):  # type: ignore[no-untyped-def]
        raise AssertionError("rendered before the baseline was read")

    monkeypatch.setattr(validate.jobs, "RunJobs", no_render)
    out = tmp_path / "out"
    assert run("run", str(scenes), "--out", str(out), "--cache-dir", str(tmp_path / "c")) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert not out.exists()


def test_an_approximate_scene_without_bounds_is_refused_before_anything_renders(
        scenes, tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A Gouraud scene (an approximation) that states no expected error could only fail after
    rendering ("approximate scene without bounds"): bad input, named by file and key, exit 2,
    nothing written; --keep-going runs the others and lists it."""
    import validate.jobs

    text = SCENE.read_text().replace('name = "point_plane_red"', 'name = "gouraud_plane"')
    text = text.replace('scale = 4.0\n', 'scale = 4.0\nshading = "gouraud"\n', 1)
    assert 'shading = "gouraud"' in text
    bad = scenes / "gouraud_plane.toml"
    bad.write_text(text)
    real = validate.jobs.RunJobs

    def no_render(*a, **k):  # type: ignore[no-untyped-def]
        raise AssertionError("rendered before the scene was refused")

    monkeypatch.setattr(validate.jobs, "RunJobs", no_render)
    out = tmp_path / "out"
    assert run("run", str(scenes), "--out", str(out), "--cache-dir", str(tmp_path / "c"),
               "--no-sweeps") == 2
    err = capsys.readouterr().err.replace("\n", "")
    assert f"{bad}: expect.rel_mae and expect.max_rel:" in err and "gouraud shading" in err
    assert not out.exists()
    # with one bound stated, the other is named
    bad.write_text(text.replace("[expect]\n", "[expect]\nrel_mae = 0.01\n"))
    assert run("run", str(bad), "--out", str(out), "--no-sweeps") == 2
    assert f"{bad}: expect.max_rel:" in capsys.readouterr().err.replace("\n", "")
    monkeypatch.setattr(validate.jobs, "RunJobs", real)
    assert run("run", str(scenes), "--out", str(out), "--cache-dir", str(tmp_path / "c"),
               "--no-sweeps", "--no-baseline", "--keep-going", "--frames", "0") == 2
    errors = results(out)["scene_errors"]
    assert [e["key"] for e in errors] == ["expect.max_rel"]
    assert len(results(out)["scenes"]) == 2


@pytest.mark.parametrize("edit, key", [
    ({"value": "abc"}, r"scenes.x.metrics.rel_mae.value: must be a number"),
    ({"margin": "x"}, r"scenes.x.metrics.rel_mae.margin: must be a number"),
    ({"fingerprint": "oops"}, r"scenes.x.fingerprint: must be a table"),
    ({"file": 5}, r"scenes.x.file: must be a string"),
])
def test_hand_edited_baseline_is_an_error_not_a_crash(tmp_path, edit, key) -> None:  # type: ignore[no-untyped-def]
    """A hand-edited entry of the wrong type is a BaselineError (exit 2, file: key: message),
    not a TypeError from inside the comparison (a traceback, exit 1, after every render)."""
    metric = {"value": 1e-7, "sd": 0.0, "margin": 1e-7}
    rec = {"file": "x.toml", "status": "pass", "fingerprint": {},
           "metrics": {"rel_mae": dict(metric), "max_rel_excess": dict(metric)}}
    if "value" in edit or "margin" in edit:
        rec["metrics"]["rel_mae"].update(edit)
    else:
        rec.update(edit)
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps({"format": 2, "scenes": {"x": rec}}))
    with pytest.raises(baselines.BaselineError, match=key):
        baselines.load(path)


def test_baseline_that_is_not_utf8_is_an_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "baseline.json"
    path.write_bytes(b"\xff\xfe{}")
    with pytest.raises(baselines.BaselineError, match="not valid JSON"):
        baselines.load(path)


def test_cache_dir_holds_the_variant_probe_record(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """--cache-dir is where everything the suite caches goes: the variant probe's verdict too
    (a machine fact, keyed by the LLVM library and versions), not the user's cache folder."""
    import argparse

    from rt_shading import cubecache
    from validate.cli.common import references_for
    from validate.reference.mitsuba import variants

    monkeypatch.setattr(variants, "_record_folder", [])
    monkeypatch.setattr(cubecache, "_configured", [])
    monkeypatch.delenv("VALIDATE_CACHE_DIR", raising=False)
    references_for(argparse.Namespace(cache_dir=str(tmp_path / "c"), variant=None))
    assert variants._probe_cache_file() == tmp_path / "c" / "variant-probe.json"
    assert variants.record_folder() == tmp_path / "c"


def test_the_regression_margin_is_three_spreads_and_is_applied_once() -> None:
    """margin = max(SPREAD_FACTOR * spread, fp), SPREAD_FACTOR = 3 (baselines' docstring); a
    metric regressed when current - baseline exceeds Z sqrt(sd_b^2 + sd_c^2) + margin."""
    def rec(value: float) -> dict:
        return {"metrics": {"m": {"value": value, "sd": 0.0, "fp": 1e-6, "spread": None,
                                  "margin": 1e-6}}}
    here = rec(1.0e-3)
    spread = baselines.with_spread(here, [rec(1.2e-3), rec(0.9e-3)])["metrics"]["m"]
    assert spread["spread"] == pytest.approx(2e-4, rel=1e-9)
    assert spread["margin"] == pytest.approx(3 * 2e-4, rel=1e-9)
    base = {"value": 1.0e-3, "sd": 0.0, "margin": 1e-4}
    for current, status in ((1.15e-3, "regressed"), (1.05e-3, "unchanged"), (0.85e-3, "improved")):
        got = baselines._metric_change(base, {"value": current, "sd": 0.0, "margin": 1e-4})
        assert got["status"] == status and got["margin"] == pytest.approx(1e-4), (current, got)
    # a metric that became NaN (or was not measured) regressed
    assert baselines._metric_change(base, {"value": float("nan"), "sd": 0.0})["status"] == "regressed"
    assert baselines._metric_change(base, {"value": None, "sd": 0.0})["status"] == "regressed"


def test_a_scene_turning_too_noisy_regressed(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A verdict that got worse (pass -> too_noisy) is a regression, metrics unchanged."""
    (tmp_path / "a.toml").write_text("")
    path = tmp_path / "baseline.json"
    base = baselines.build({"s": _rec(str(tmp_path / "a.toml"), 1e-3)}, path, {})
    now = {"s": _rec(str(tmp_path / "a.toml"), 1e-3, status="too_noisy")}
    assert baselines.compare(base, path, now)["scenes"][0]["status"] == "regressed"
