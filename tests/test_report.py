"""The HTML report as files: built from the run folder alone, escaped, self-contained, generic
about data it does not know (new passes, deviations, scene and run keys, sweeps)."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests import runfolder
from validate.cli import main as cli
from validate.errors import ReportError
from validate.report import page as report
from validate.scene import imageio


@pytest.fixture
def run(tmp_path: Path) -> Path:
    return runfolder.make_run(tmp_path / "run", extra_run_keys={
        "regression": runfolder.regression(tmp_path / "baseline"),
        "cache": {"dir": "/cache/<dir>", "hits": 3, "rendered": 1, "corrupt": 0,
                  "messages": ["re-rendered <entry>"]},
        "future_key": {"note": "baselines/main.json"}})


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.scripts: list[dict[str, str | None]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        d = dict(attrs)
        for key in ("src", "href"):
            if d.get(key):
                self.links.append(str(d[key]))
        if tag == "script":
            self.scripts.append(d)


def _html(run: Path) -> str:
    return (run / "index.html").read_text(encoding="utf-8")


def test_every_link_is_a_file_inside_the_folder(run: Path) -> None:
    parser = _Links()
    parser.feed(_html(run))
    assert parser.links
    for link in parser.links:
        if link.startswith("#"):
            continue
        assert not re.match(r"^[a-z]+:", link) and not link.startswith("/"), link
        target = (run / link).resolve()
        assert run.resolve() in target.parents and target.is_file(), link
    # scripts: the JSON config block (not executed) and our own file, nothing inline
    for attrs in parser.scripts:
        assert attrs.get("src") == "assets/report.js" or attrs.get("type") == "application/json"
    for match in re.finditer(r'data-view-src="([^"]+)"', _html(run)):
        assert (run / match.group(1)).is_file()


def test_content_security_policy_forbids_the_network(run: Path) -> None:
    csp = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', _html(run))
    assert csp is not None
    directives = dict(d.strip().split(" ", 1) for d in csp.group(1).split(";"))
    assert directives["default-src"] == "'none'"  # no connect-src: fetch / XHR are refused
    assert directives["script-src"] == "'self'" and "unsafe" not in csp.group(1)


def test_strings_from_scene_files_are_escaped(run: Path) -> None:
    html = _html(run)
    assert runfolder.XSS_NAME not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<b>bold</b>" not in html and "&lt;b&gt;bold&lt;/b&gt;" in html
    assert "<i>scene</i>" not in html  # the description
    # the TOML text is shown (escaped), taken from results.json
    assert 'name = &#34;&lt;script&gt;alert(1)&lt;/script&gt;&#34;' in html
    config = re.search(r'<script type="application/json" id="report-config">(.*?)</script>',
                       html, re.S)
    assert config is not None and "<" not in config.group(1)
    json.loads(config.group(1))


def test_report_reads_only_the_run_folder(run: Path) -> None:
    """results.json carries the scene text; re-rendering needs nothing but the folder."""
    data = json.loads((run / "results.json").read_text())
    assert all("source_text" in s for s in data["scenes"])
    before = _html(run)
    (run / "index.html").unlink()
    assert cli.main(["report", str(run)]) == 0
    assert _html(run) == before


def test_unknown_passes_deviations_and_keys_are_shown(run: Path) -> None:
    html = _html(run)
    assert "cube_reflection" in html and "cube_size=128" in html  # a new pass kind
    assert "variance_model=none" in html  # a deviation's new key
    assert "regression" in html and "unchanged" in html  # a new scene key
    assert "float32 budget: 0" in html and "Pixels: interior 1504, silhouette 32" in html
    assert "baselines/main.json" in html and "future_key" in html  # a new run key


def test_regression_cache_and_noise_records_are_shown(run: Path) -> None:
    html = _html(run)
    section = html[html.index('<section id="regression">'):html.index('<section id="overview">')]
    assert "1 regressed" in section and "1 unchanged" in section and "1 removed" in section
    assert '<td class="name">alpha</td><td class="fail">regressed</td>' in section
    assert "pass &rarr; fail" in section
    assert "Reference cache /cache/&lt;dir&gt;: 3 hits, 1 rendered, 0 corrupt" in html
    assert "re-rendered &lt;entry&gt;" in html
    assert '<span class="noisy">too noisy</span>' in html  # gamma's verdict
    assert "the reference is too noisy &lt;spp&gt;" in html


def test_failures_come_first(run: Path) -> None:
    names = re.findall(r'<td class="name" data-value="([^"]*)"', _html(run))
    assert names[:2] == ["alpha", "gamma"]  # the failed (and the undecided) scenes, by name
    assert set(names[2:]) == {"beta", "&lt;script&gt;alert(1)&lt;/script&gt;"}


def test_view_data_holds_the_floats_rounded_to_half(run: Path) -> None:
    """view.js: a meta line, then every image as the float32 values rounded to the nearest half
    float (scaled by a power of two, which rounds nothing), the mask exact."""
    from validate.report import viewdata

    path = run / "scenes" / "s0" / "view.js"
    lines = path.read_text().split("\n")
    assert lines[0].startswith("// {") and lines[1].startswith(
        "(window.RT_VIEW_DATA = window.RT_VIEW_DATA || {})[document.currentScript.dataset.viewId]")
    meta = viewdata.read_meta(path)
    assert meta is not None and (meta["width"], meta["height"]) == (runfolder.W, runfolder.H)
    assert [x["name"] for x in meta["layers"]][:2] == ["reference", "raster"]
    assert "shadow[0]" in [x["name"] for x in meta["layers"]]
    assert meta["encoding"] == viewdata.ENCODING and meta["has_flip"] and meta["has_reference"]
    view = viewdata.read_view(path)
    raster = imageio.read_exr_rgb(run / "scenes" / "s0" / "raster.exr")
    np.testing.assert_array_equal(view["layers"]["raster"],
                                  raster.astype(np.float16).astype(np.float32))
    np.testing.assert_array_equal(view["layers"]["reference"],
                                  runfolder.reference_image().astype(np.float16)
                                  .astype(np.float32))
    np.testing.assert_array_equal(view["interior"], runfolder.interior_mask())
    # B is 0.75 against 0.25: relative error 2 in every interior pixel (2 is a half exactly)
    np.testing.assert_array_equal(view["relerr"][runfolder.interior_mask()], 2.0)
    assert view["flip"] is not None and np.all((view["flip"] >= 0) & (view["flip"] <= 1))


def test_half_packing_keeps_11_bits_over_any_range() -> None:
    """pack/unpack: the relative rounding error is at most 2^-11 for values within 2^-29 of the
    array's largest, whatever its magnitude (no overflow to inf, no flush to 0); NaN and inf
    stay what they are."""
    from validate.report import viewdata

    rng = np.random.default_rng(3)
    for top in (1e-9, 1e-3, 1.0, 7e4, 3e9):
        a = (top * 10.0 ** rng.uniform(-8, 0, (16, 16, 3))).astype(np.float32)
        a[0, 0, 0] = top
        back = viewdata.unpack(*viewdata.pack(a), a.shape)
        assert np.all(np.isfinite(back))
        rel = np.abs(back.astype(np.float64) - a) / a
        assert rel.max() <= 2.0**-11
    odd = np.array([[np.nan, np.inf, -np.inf, 0.0, -2.5]], np.float32)
    back = viewdata.unpack(*viewdata.pack(odd), odd.shape)
    assert np.isnan(back[0, 0]) and back[0, 1] == np.inf and back[0, 2] == -np.inf
    assert back[0, 3] == 0.0 and back[0, 4] == -2.5


def test_results_json_records_flip(run: Path) -> None:
    data = json.loads((run / "results.json").read_text())
    by_name = {s["name"]: s for s in data["scenes"]}
    flip = by_name["alpha"]["flip"]
    assert flip["dynamic_range"] == "LDR" and 0 < flip["mean"] < 1
    assert flip["masked_pixels"] == int(runfolder.interior_mask().sum())
    assert by_name["gamma"]["flip"] is None  # no reference, no FLIP


def test_scatter_plots_place_one_point_per_timed_scene(run: Path) -> None:
    data = json.loads((run / "results.json").read_text())
    plot = report.scatter(data["scenes"], "raster_ms", "rel_mae", "t", "x", "y")
    # gamma has no metrics; the others have raster_ms and rel_mae > 0
    assert {p["name"] for p in plot.points} == {"alpha", "beta", runfolder.XSS_NAME}
    assert "1 scene(s)" in plot.note
    xs = {p["name"]: p["x"] for p in plot.points}
    assert xs["beta"] < xs[runfolder.XSS_NAME] < xs["alpha"]  # 0.5 < 1 < 2 ms, log axis
    html = _html(run)
    assert html.count('class="pt pt-') == 2 * 3  # two plots, three points each


def test_sweeps_are_discovered_and_rendered(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    sweep = folder / "sweeps" / "sphere_segments"
    sweep.mkdir(parents=True)
    imageio.write_png(sweep / "plot.png", np.zeros((4, 4, 3), np.uint8))
    (sweep / "sweep.json").write_text(json.dumps({
        "name": "Sphere <segments>", "description": "flat vs phong", "plots": ["plot.png"],
        "device": "llvmpipe", "points": [
            {"values": {"objects[0].segments": 8, "shading": "flat"}, "rel_mae": 0.1,
             "raster_ms": 0.2, "pareto": True},
            {"values": {"objects[0].segments": 64, "shading": "flat"}, "rel_mae": None,
             "rel_mae_nonfinite": "NaN", "raster_ms": 0.9, "pareto": False}]}))
    bad = folder / "sweeps" / "broken"
    bad.mkdir()
    (bad / "sweep.json").write_text("{not json")
    unlisted = folder / "sweeps" / "unlisted"  # no "plots": every SVG and PNG of the folder
    unlisted.mkdir()
    (unlisted / "sweep.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
    imageio.write_png(unlisted / "old.png", np.zeros((4, 4, 3), np.uint8))
    (unlisted / "notes.txt").write_text("not a plot")
    (unlisted / "sweep.json").write_text(json.dumps({"name": "unlisted", "points": []}))
    evil = folder / "sweeps" / "evil"
    evil.mkdir()
    (evil / "sweep.json").write_text(json.dumps({"plots": ["../../outside.png"], "points": []}))
    runfolder.make_run(folder)
    html = _html(folder)
    assert "Sphere &lt;segments&gt;" in html
    assert 'src="sweeps/sphere_segments/plot.png"' in html
    assert "objects[0].segments" in html and ">NaN<" in html and "llvmpipe" in html
    assert "sweeps/broken/sweep.json:" in html  # shown as an error, the page still renders
    assert "outside.png" in html and "is not a file in sweeps/evil" in html
    assert 'src="sweeps/evil' not in html
    assert 'src="sweeps/unlisted/old.png"' in html and 'src="sweeps/unlisted/sweep.svg"' in html
    assert "notes.txt" not in html


def test_missing_results_json_is_a_clear_error(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ReportError, match=r"no results\.json"):
        report.write_report(tmp_path)
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no results.json" in capsys.readouterr().err
    (tmp_path / "results.json").write_text("[1, 2]")
    with pytest.raises(ReportError, match="scenes: expected a list"):
        report.write_report(tmp_path)


def test_a_scene_that_never_rendered_still_reports(tmp_path: Path) -> None:
    scenes = [*runfolder.default_scenes(),
              runfolder.Synthetic("delta", lambda r: r, False, [], None, None,
                                  with_reference=False, with_raster=False)]
    folder = runfolder.make_run(tmp_path / "run", scenes)
    html = _html(folder)
    assert html.count('class="viewer"') == 4  # no viewer for "delta"
    assert "RuntimeError: &lt;no reference&gt;" in html
    assert '<td class="name" data-value="delta">' in html


def test_sweeps_listed_in_results_json(tmp_path: Path) -> None:
    """validate run's sweeps (results.json "sweeps", validate.sweeps.outputs.write_sweep's
    entries): plots, links, the error-target table, the points; a failed sweep's error."""
    folder = tmp_path / "run"
    sweep = folder / "sweeps" / "sphere_shading"
    sweep.mkdir(parents=True)
    (sweep / "sweep.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
    (sweep / "sweep.csv").write_text("segments,rel_mae\n8,0.1\n")
    (sweep / "sweep.json").write_text(json.dumps({
        "name": "sphere_shading", "plots": ["sweep.svg"], "device": "llvmpipe <dev>",
        "points": [{"values": {"segments": 8, "shading": "flat"}, "rel_mae": 0.1,
                    "raster_ms": 0.3, "metrics": {"interior": {}}}]}))
    entries = [
        {"name": "sphere_shading", "description": "flat, gouraud <and> phong", "target": "raster",
         "points": 1, "path": "sweeps/sphere_shading/sweep.json",
         "csv": "sweeps/sphere_shading/sweep.csv",
         "plots": {"error_vs_cost": "sweeps/sphere_shading/sweep.svg"},
         "provenance": "llvmpipe (LLVM 15) on <cpu>", "wall_s": 12.5,
         "analysis": {"error_target": 0.01, "targets": {
             "flat": {"interior": {"reached": True, "first": {"segments": 64, "raster_ms": 0.9}}},
             "phong": {"interior": {"reached": False, "best_error": 0.02}}}},
         "error": None},
        {"name": "broken_sweep", "file": "sweeps/x.toml", "error": "SweepError: <bad key>",
         "plots": {}},
    ]
    runfolder.make_run(folder, extra_run_keys={"sweeps": entries})
    html = _html(folder)
    section = html[html.index('<section id="sweeps">'):html.index('<section id="provenance">')]
    assert "flat, gouraud &lt;and&gt; phong" in section
    assert 'src="sweeps/sphere_shading/sweep.svg"' in section and "error_vs_cost" in section
    assert 'href="sweeps/sphere_shading/sweep.csv"' in section
    assert "1 points; 12.5 s; timings: llvmpipe (LLVM 15) on &lt;cpu&gt;" in section
    assert "first reached at" in section and "segments 64, raster_ms 0.9" in section
    assert "not reached (best 0.02)" in section
    assert "SweepError: &lt;bad key&gt;" in section
    # listed once: the folder scan skips a sweep results.json already lists
    assert section.count("<h3>sphere_shading") == 1
    assert '<td data-value="flat">flat</td>' in section


def test_the_worker_pool_writes_the_same_folder(run: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The viewer data and the page written by several threads are byte for byte those one
    thread writes (each scene writes its own files; results come back in order)."""
    from validate.report import workers

    def written() -> dict[str, bytes]:
        report.write_report(run)
        return {p.relative_to(run).as_posix(): p.read_bytes()
                for p in sorted(run.rglob("*")) if p.is_file() and p.suffix in (".js", ".html")}

    monkeypatch.setattr(workers, "WRITE_WORKERS", 1)
    one = written()
    monkeypatch.setattr(workers, "WRITE_WORKERS", 4)
    four = written()
    assert sum(k.endswith("view.js") for k in one) >= 2
    assert one == four


def test_in_pool_keeps_the_order_and_raises() -> None:
    from validate.report import workers

    assert workers.in_pool(lambda x: x * x, list(range(20))) == [x * x for x in range(20)]

    def boom(x: int) -> int:
        if x == 7:
            raise ValueError("item 7")
        return x

    with pytest.raises(ValueError, match="item 7"):
        workers.in_pool(boom, list(range(20)))


def test_exr_sets_and_a_folder_without_view_data(tmp_path: Path) -> None:
    """exrs="none" writes no EXR and the viewer still has every layer; exrs="all" adds the
    deviations and the FLIP map; a folder whose view.js is gone gets it again from its EXRs,
    with the same meta."""
    from validate.errors import ReportError
    from validate.report import results as run_folder
    from validate.report import viewdata

    ref = runfolder.reference_image()
    interior = runfolder.interior_mask()
    dev = {"shadow[0]": ref * np.float32(0.5)}
    raster = ref * np.float32(1.01)
    sets = {}
    for exrs in ("none", "main", "all"):
        images, _ = run_folder.write_image_set(tmp_path / exrs, raster, interior, ref, dev, exrs)
        sets[exrs] = {k for k in images if k.endswith("_exr")}
        assert images["view_js"].endswith("/view.js")
    assert sets == {"none": set(), "main": {"raster_exr", "reference_exr"},
                    "all": {"raster_exr", "reference_exr", "shadow[0]_exr", "flip_exr"}}
    assert not list((tmp_path / "none").glob("*.exr"))
    meta = viewdata.read_meta(tmp_path / "none" / "view.js")
    assert meta is not None and [x["name"] for x in meta["layers"]] == [
        "reference", "raster", "shadow[0]"] and meta["has_flip"]
    folder = tmp_path / "all"
    images, _ = run_folder.write_image_set(folder / "scenes" / "a", raster, interior, ref, dev,
                                           "all")
    (folder / "scenes" / "a" / "view.js").unlink()
    view = report.write_view_data(folder, {"images": images}, "v1")
    assert view is not None and [x["name"] for x in view["layers"]] == [
        "reference", "raster", "shadow[0]"] and view["has_flip"]
    assert viewdata.read_meta(folder / "scenes" / "a" / "view.js") == meta
    with pytest.raises(ReportError, match="exrs"):
        run_folder.write_image_set(tmp_path / "x", raster, interior, exrs="some")


def test_scene_files_that_did_not_load_are_in_the_title_and_the_summary(tmp_path: Path) -> None:
    """A --keep-going run whose scenes all passed but whose scene files did not all load: the
    title and the summary line say so (they read "2/2 passed", in green, and nothing else)."""
    errors = [{"file": "/scenes/broken.toml", "key": "render.width", "message": "<bad>"},
              {"file": "/scenes/other.toml", "key": None, "message": "TOML syntax error"}]
    scenes = [runfolder.Synthetic("ok", lambda r: r, True)]
    folder = runfolder.make_run(tmp_path / "run", scenes, {
        "scene_errors": errors, "summary": {"scenes": 1, "passed": 1, "failed": 0,
                                            "verdict": "error", "exit_code": 2}})
    html = _html(folder)
    title = html[html.index("<title>"):html.index("</title>")]
    assert "ERROR: 1/1 passed, 2 scene file(s) did not load" in title
    summary = html[html.index('<p class="summary">'):]
    summary = summary[:summary.index("</p>")]
    assert '<a class="fail" href="#scene-errors">2 scene file(s) did not load</a>' in summary
    assert 'id="scene-errors"' in html


def test_a_cached_reference_is_plotted_at_the_time_it_took_to_render(tmp_path: Path) -> None:
    # a warm run reads every reference from the cache (reference_s 0): the reference-time plot
    # places each at the render time cached with it; a folder written before that key existed
    # falls back to reference_s
    warm = {"reference_s": 0.0, "cached": True, "reference_render_s": 1.5}
    scenes = [runfolder.Synthetic("warm", lambda r: (r * np.float32(1.001)).astype(np.float32),
                                  True, [], 1.0, 0.0, extra=warm),
              runfolder.Synthetic("old", lambda r: (r * np.float32(1.002)).astype(np.float32),
                                  True, [], 1.0, 3.0)]
    run = runfolder.make_run(tmp_path / "run", scenes)
    data = json.loads((run / "results.json").read_text())
    plot = report.scatter(data["scenes"], "reference_render_s", "rel_mae", "t", "x", "y",
                          x_fallback="reference_s")
    assert {p["name"]: p["x"] for p in plot.points}.keys() == {"warm", "old"}
    assert not plot.note
    without = report.scatter(data["scenes"], "reference_s", "rel_mae", "t", "x", "y")
    assert {p["name"] for p in without.points} == {"old"}  # time 0: not on a log axis
    html = _html(run)
    assert html.count('class="pt pt-') == 2 * 2  # both plots place both scenes
    assert "1.5 (cached)" in html  # the overview states the cached reference's render time


def test_the_overview_names_the_likeliest_bug(tmp_path: Path) -> None:
    finding = {"bug": "missing_inv_pi", "pass": "light[0]", "looks_like": "ratio constant at pi",
               "likely_bug": "missing 1/pi in the <diffuse> term", "parameters": {"ratio": 3.14},
               "residual": 0.01, "baseline_residual": 1.1, "score": 0.01, "detail": "",
               "summary": "light[0]: ..."}
    scenes = [runfolder.Synthetic("bad", lambda r: (r * np.float32(3.14)).astype(np.float32),
                                  False, [], 1.0, 1.0,
                                  extra={"diagnosis": [finding, {**finding, "pass": "light[1]"}]})]
    html = _html(runfolder.make_run(tmp_path / "run", scenes))
    overview = html.split('id="overview-table"', 1)[1].split("</table>", 1)[0]
    assert "likely: missing 1/pi in the &lt;diffuse&gt; term (light[0]); 1 more" in overview


def _overview_rows(html: str) -> dict[str, str]:
    """Scene name -> its overview row's HTML."""
    body = html.split('id="overview-table"', 1)[1].split("<tbody>", 1)[1].split("</tbody>", 1)[0]
    rows = {}
    for row in body.split("<tr ")[1:]:
        name = re.search(r'<td class="name" data-value="([^"]*)"', row)
        assert name is not None
        rows[name.group(1)] = row
    return rows


def test_the_filter_finds_warn_and_the_verdict_column_sorts_worst_first(tmp_path: Path) -> None:
    """Found by a probe: the filter "warn" found none of the 12 scenes the overview shows as
    warn (their search text said only "pass"), and sorting by verdict kept warn, regressed and
    plain passes in one group (all 1) and too-noisy scenes among the failures (0)."""
    def same(r: np.ndarray) -> np.ndarray:
        return (r * np.float32(1 + 2e-7)).astype(np.float32)

    scenes = [runfolder.Synthetic("ok", same, True),
              runfolder.Synthetic("close", same, True, extra={"verdict": "warn"}),
              runfolder.Synthetic("bad", lambda r: 2 * r, False),
              runfolder.Synthetic("noisy", same, False, extra={"status": "too_noisy"}),
              runfolder.Synthetic("worse", same, True),
              runfolder.Synthetic("na", same, False, extra={"status": "not_applicable",
                                                            "not_applicable": "no maps"})]
    regression = {"found": True, "baseline": "/b.json", "updated": "-", "summary": {},
                  "scenes": [{"name": "worse", "status": "regressed"}]}
    html = _html(runfolder.make_run(tmp_path / "run", scenes, {"regression": regression}))
    rows = _overview_rows(html)
    search = {n: re.search(r'data-search="([^"]*)"', r).group(1).split() for n, r in rows.items()}
    assert "warn" in search["close"] and "pass" in search["close"]
    assert "warn" not in search["ok"]
    rank = {n: int(re.search(r'<td class="verdict" data-value="(\d+)"', r).group(1))
            for n, r in rows.items()}
    assert sorted(rank, key=rank.__getitem__) == ["bad", "worse", "noisy", "close", "ok", "na"]
    # a passing scene's "why" is not in the failures' colour
    assert '<td class="why why-ok">' in rows["ok"] and '<td class="why why-warn">' in rows["close"]
    assert '<td class="why">' in rows["bad"]


def test_a_regression_shows_values_that_differ(tmp_path: Path) -> None:
    """Found by a probe: a regressed max_rel_excess read "25.7 -> 25.7 (margin 7.2e-06)": the
    two values at 3 digits were the same, the change that broke the margin not shown."""
    from validate.judge import baselines

    def rec(value: float) -> dict[str, Any]:
        return {"file": str(tmp_path / "s.toml"), "status": "pass", "exact": False,
                "metrics": {k: {"value": value, "sd": 0.0, "fp": 7.2e-6, "spread": None,
                                "margin": 7.2e-6, "use": None} for k in baselines.METRICS}}

    path = tmp_path / "baseline.json"
    (tmp_path / "s.toml").write_text("")
    base = baselines.build({"s": rec(25.716439)}, path, {})
    regression = baselines.compare(base, path, {"s": rec(25.716460)})
    assert regression["scenes"][0]["status"] == "regressed"
    scenes = [runfolder.Synthetic("s", lambda r: r, True)]
    html = _html(runfolder.make_run(tmp_path / "run", scenes, {"regression": regression}))
    section = html.split('id="regression"', 1)[1].split("</section>", 1)[0]
    assert "25.7 &rarr; 25.7" not in section and "25.7 → 25.7 " not in section
    assert "25.7164 → 25.7165 (+2.1e-05, margin 7.2e-06: regressed)" in section
    assert '<td class="fail">25.7164 ' in section  # the metric that regressed, marked


def test_the_raster_time_says_what_it_measured(tmp_path: Path) -> None:
    """Found by a probe: the pytest plugin's report (no frame timed after warm-up) and a
    --renderer-cmd run (the command's wall time over its passes, process start included) both
    read "Raster: median frame ... ms" and were plotted as "raster ms per frame (median)"."""
    def same(r: np.ndarray) -> np.ndarray:
        return (r * np.float32(1.001)).astype(np.float32)

    first = {"raster": {"frame_ms": [], "first_frame_ms": 14.4, "compile_ms": 5.5,
                        "readback_ms": 2.0, "resolution": [48, 32], "ssaa": 1,
                        "triangles": 2, "gl_renderer": "llvmpipe (synthetic)"}}
    html = _html(runfolder.make_run(tmp_path / "plugin", [
        runfolder.Synthetic("p", same, True, raster_ms=14.4, extra=first)]))
    assert "median frame" not in html
    assert "Raster: first frame 14.4 ms (no frame timed after warm-up" in html
    assert "raster ms (the first frame: not timed after warm-up)" in html
    assert "(first frame)</span>" in _overview_rows(html)["p"]
    html = _html(runfolder.make_run(tmp_path / "cmd", [
        runfolder.Synthetic("c", same, True, raster_ms=640.0, extra=first)],
        {"renderer": {"kind": "command", "command": "python r.py {scene} {out}"}}))
    assert "median frame" not in html and "Raster: first frame" not in html
    assert "The renderer under test: 640 ms for its passes (the command's wall time" in html
    assert "the command&#39;s ms for all passes" in html
    # a run that timed its frames keeps its wording
    html = _html(runfolder.make_run(tmp_path / "run", [runfolder.Synthetic("r", same, True)]))
    assert "Raster: median frame 1 ms" in html and "raster ms per frame (median)" in html


def test_speed_plot_points_are_coloured_by_the_three_way_verdict(tmp_path: Path) -> None:
    # a warn scene passed (exit 0) but is not a plain pass: drawn apart from the passes
    scenes = [runfolder.Synthetic("warned", lambda r: (r * np.float32(1.001)).astype(np.float32),
                                  True, [], 1.0, 1.0, extra={"verdict": "warn"}),
              runfolder.Synthetic("plain", lambda r: (r * np.float32(1.002)).astype(np.float32),
                                  True, [], 2.0, 2.0, extra={"verdict": "pass"})]
    data = json.loads((runfolder.make_run(tmp_path / "run", scenes) / "results.json").read_text())
    plot = report.scatter(data["scenes"], "raster_ms", "rel_mae", "t", "x", "y")
    assert {p["name"]: p["verdict"] for p in plot.points} == {"warned": "warn", "plain": "pass"}
    html = _html(tmp_path / "run")
    assert html.count('class="pt pt-warn"') == 2 and html.count('class="pt pt-pass"') == 2


def test_a_deviation_layer_says_which_pass_it_departs_from() -> None:
    from validate.report import viewdata

    label = viewdata.layer_label("shadow[2]")
    assert "light[2] alone" in label and "not the sum" in label
    assert "ambient term alone" in viewdata.layer_label("ambient_occlusion")
    assert viewdata.layer_label("reference") == "Mitsuba (sum of passes)"
    assert viewdata.layer_label("something_new") == "something_new"
def test_a_run_naming_shader_reports_links_each_with_its_verdict(tmp_path: Path) -> None:
    """The pytest plugin's rt_shading report names the reports of the users' shaders checked in
    the same session (results.json ``shader_reports``): each linked, with its verdict and
    counts, said apart from this report's own verdict; a malformed entry is left out."""
    def same(r: np.ndarray) -> np.ndarray:
        return (r * np.float32(1.001)).astype(np.float32)

    entries = [{"kind": "shader", "fragment": "/x/<mine>.frag", "vertex": "/x/skin.vert",
                "name": "_mine_+skin", "report": "shaders/_mine_+skin/index.html",
                "verdict": "fail", "scenes": 2, "passed": 1, "failed": 1, "too_noisy": 0,
                "not_applicable": 0},
               {"kind": "shader", "fragment": "/x/lambert.frag", "vertex": None,
                "name": "lambert", "report": "shaders/lambert/index.html", "verdict": "pass",
                "scenes": 3, "passed": 2, "failed": 0, "too_noisy": 0, "not_applicable": 1},
               {"report": 5}, "not a dict"]
    html = _html(runfolder.make_run(tmp_path / "run", [runfolder.Synthetic("r", same, True)],
                                    {"shader_reports": entries}))
    section = html.split('<p id="shader-reports"', 1)[1].split("</p>", 1)[0]
    assert "This verdict is of rt_shading's own checks" in section.replace("&#39;", "'")
    assert "2 shaders of your own" in section
    assert ('<a href="shaders/_mine_+skin/index.html">shader &lt;mine&gt;.frag + skin.vert</a>: '
            '<strong class="fail">FAIL</strong>, 1 of 2 scenes passed, 1 failed') in section
    assert ('<a href="shaders/lambert/index.html">shader lambert.frag</a>: <strong class="pass">'
            'PASS</strong>, 2 of 3 scenes passed, 1 not applicable') in section
    assert "future_key" not in html and "shader_reports" not in html.split("<main>", 1)[1]
    # without the key, no such paragraph
    plain = _html(runfolder.make_run(tmp_path / "plain", [runfolder.Synthetic("r", same, True)]))
    assert 'id="shader-reports"' not in plain


def test_a_folder_of_shader_reports_alone_is_replaceable(tmp_path: Path) -> None:
    """What the plugin's --rt-report leaves after a session of shader checks alone
    (DIR/shaders/<name>/, run folders only) is replaced as a run folder; anything else in it,
    or a shaders/ entry that is not a run folder, keeps it from being replaced."""
    from validate.errors import ValidateError
    from validate.report.results import SHADER_REPORTS, check_replaceable, replace_folder

    out = tmp_path / "rep"
    for name in ("phong", "lambert"):
        (out / SHADER_REPORTS / name).mkdir(parents=True)
        (out / SHADER_REPORTS / name / "results.json").write_text("{}")
    check_replaceable(out)

    def fill(staging: Path) -> None:
        (staging / SHADER_REPORTS / "new").mkdir(parents=True)
        (staging / SHADER_REPORTS / "new" / "results.json").write_text("{}")

    replace_folder(out, fill)
    assert [p.name for p in (out / SHADER_REPORTS).iterdir()] == ["new"]
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]  # no staging folder left

    for spoil in ("beside", "inside"):
        bad = tmp_path / spoil
        (bad / SHADER_REPORTS / "phong").mkdir(parents=True)
        (bad / SHADER_REPORTS / "phong" / "results.json").write_text("{}")
        precious = (bad / "thesis.tex") if spoil == "beside" else (
            bad / SHADER_REPORTS / "notes")
        precious.mkdir() if spoil == "inside" else precious.write_text("precious")
        with pytest.raises(ValidateError, match="not a run folder"):
            check_replaceable(bad)
        with pytest.raises(ValidateError, match="not a run folder"):
            replace_folder(bad, lambda staging: None)
        assert precious.exists()

    def broken(staging: Path) -> None:  # an error while building: nothing changes
        (staging / "half.txt").write_text("x")
        raise ReportError("stopped")

    with pytest.raises(ReportError, match="stopped"):
        replace_folder(out, broken)
    assert [p.name for p in (out / SHADER_REPORTS).iterdir()] == ["new"]
    assert not (out / "half.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["beside", "inside", "rep"]
