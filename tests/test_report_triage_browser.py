"""The report's triage and readability fixes (issue 15) in headless Chromium: one test per
defect, on a synthetic run folder (``tests/runfolder.py``) whose values are known.

Scenes of the run:
- ``exact_pass``: an exact scene, raster = reference (1 + 2e-7): passes;
- ``approx_fail``: an approximation whose raster is 1.5 x the reference (relative error 0.5
  everywhere), a reflection pass erring by 2.66 (rel_mae) / 8.09 (max_rel) like
  env_chrome_sphere's, a tolerance whose reason is its [expect] note, a deviation with a
  noise record, and an energy warning: fails;
- ``regressing``: passes, but the baseline comparison calls it regressed.
The run also lists a scene file that did not load.
"""

from __future__ import annotations

import json
import math
import shlex
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests import runfolder
from tests.conftest import ARTIFACTS
from tests.test_report_browser import Page, assert_offline_and_clean, open_report

pytestmark = pytest.mark.browser

NOTE = "Gouraud interpolation of a coarse sphere: bounds measured by the sweeps"
WARNING = ("/scenes/approx_fail.toml: materials.m.kd = [1.8, 1.6, 1.2]: reflectance above 1 "
           "(the material reflects more light than it receives)")


def _record(name: str, exact: bool, value: float) -> dict[str, Any]:
    return {"file": f"/scenes/{name}.toml", "status": "pass", "exact": exact,
            "metrics": {k: {"value": value, "sd": 0.0, "fp": 1e-7}
                        for k in ("rel_mae", "max_rel")}}


def _scenes() -> list[runfolder.Synthetic]:
    big = {"rel_mae": 2.66, "max_rel": 8.09, "rmse": 0.5, "psnr": 10.0, "pixels": 100}
    return [
        runfolder.Synthetic("exact_pass", lambda r: (r * np.float32(1 + 2e-7)).astype(np.float32),
                            True, ["point"],
                            extra={"baseline_record": _record("exact_pass", True, 1e-7)}),
        runfolder.Synthetic(
            "approx_fail", lambda r: (r * np.float32(1.5)).astype(np.float32), False,
            ["gouraud"],
            extra={"baseline_record": _record("approx_fail", False, 0.5),
                   "tolerance": {"rel_mae": 0.01, "max_rel": 0.1, "why": NOTE,
                                 "source": "scene"},
                   "expect_note": NOTE,
                   "warnings": [WARNING],
                   "passes": {"reflection": {"kind": "reflection", "metrics": big,
                                             "reference_s": 0.1, "cached": False, "spp": 4,
                                             "seed": 0, "stochastic": False}},
                   "deviations": {"shadow[0]": {
                       "model_pass": "light[0]", "expectation": "absent",
                       "fraction_over_1pct": 0.0, "mean_signed_rel": 0.0, "ok": True,
                       "status": "pass", "reason": "", "metrics": big,
                       "noise": {"status": "pass", "z_max": 3.1, "sidak": {"alpha": 0.01}}}}}),
        runfolder.Synthetic("regressing", lambda r: r, True, ["spot"],
                            extra={"baseline_record": _record("regressing", True, 0.0)}),
    ]


REGRESSION = {
    "found": True, "baseline": "/scenes/baseline.json", "updated": "2026-01-01",
    "summary": {"regressed": 1, "improved": 0, "unchanged": 1, "new": 1, "removed": 0,
                "not_run": 0},
    "scenes": [{"name": "regressing", "status": "regressed", "baseline_status": "pass",
                "current_status": "pass"},
               {"name": "exact_pass", "status": "unchanged"},
               {"name": "approx_fail", "status": "new"}],
}
SCENE_ERRORS = [{"file": "/scenes/broken.toml", "key": "camera.position",
                 "message": "must be a list of 3 numbers, got [0, 0]"}]


@pytest.fixture(scope="module")
def triage_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return runfolder.make_run(tmp_path_factory.mktemp("triage") / "run", _scenes(),
                              {"regression": REGRESSION, "scene_errors": SCENE_ERRORS})


@pytest.fixture
def page(browser: Any, triage_run: Path) -> Iterator[Page]:
    yield from open_report(browser, triage_run)


def article(p: Page, name: str) -> Any:
    return p.page.locator("article.scene").filter(
        has=p.page.locator(".scene-name", has_text=name))


def view_id(p: Page, name: str) -> str:
    return article(p, name).locator(".viewer").get_attribute("data-view-id")


def test_headline_verdict_order_and_class(page: Page) -> None:
    """The run's verdict in the headline (derived: the run has no summary.verdict; a scene
    file that did not load makes it an error), failures then regressions first, a class
    column, and the scene file that did not load."""
    p = page
    assert p.page.locator("#run-verdict strong").inner_text() == "ERROR"
    names = p.page.locator("#overview-table tbody td.name").all_inner_texts()
    assert names == ["approx_fail", "regressing", "exact_pass"]
    classes = p.page.locator("#overview-table tbody td.class").all_inner_texts()
    assert classes == ["approximation", "exact", "exact"]
    assert p.page.locator("#overview-table tbody tr").nth(1).get_attribute(
        "data-state") == "regressed"
    errors = p.page.locator("#scene-errors li").all_inner_texts()
    assert errors == ["/scenes/broken.toml: camera.position: must be a list of 3 numbers, "
                      "got [0, 0]"]
    assert_offline_and_clean(p)


def test_headline_shows_the_runs_stated_verdict(browser: Any, tmp_path: Path) -> None:
    run = runfolder.make_run(tmp_path / "run", _scenes()[:1],
                             {"summary": {"scenes": 1, "passed": 1, "failed": 0,
                                          "verdict": "regressed"}})
    for p in open_report(browser, run):
        assert p.page.locator("#run-verdict strong").inner_text() == "REGRESSED"
        assert "derived" not in p.page.locator("#run-verdict").inner_text()


def test_triage_command_accepts_exactly_the_reviewed_results(page: Page, triage_run: Path,
                                                             tmp_path: Path) -> None:
    """Each failing or regressed scene offers the command that accepts it; run as shown, it
    writes exactly that scene's record from results.json into the baseline."""
    from validate.cli import main as cli

    p = page
    results_path = (triage_run / "results.json").resolve()
    commands = {}
    for name in ("approx_fail", "regressing"):
        code = article(p, name).locator("code.accept-command")
        commands[name] = code.inner_text()
        assert commands[name] == (f"validate baseline --update --from "
                                  f"{shlex.quote(str(results_path))} {name}")
        button = article(p, name).locator("button.copy")
        assert button.get_attribute("data-copy") == commands[name]
    assert article(p, "exact_pass").locator("code.accept-command").count() == 0
    assert_offline_and_clean(p)
    baseline = tmp_path / "baseline.json"
    argv = [*shlex.split(commands["approx_fail"])[1:], "--baseline", str(baseline)]
    assert cli.main(argv) == 0
    stored = json.loads(baseline.read_text())["scenes"]
    assert list(stored) == ["approx_fail"]
    reviewed = next(s for s in json.loads(results_path.read_text())["scenes"]
                    if s["name"] == "approx_fail")["baseline_record"]
    assert stored["approx_fail"]["metrics"] == reviewed["metrics"]


def test_relative_error_scale_follows_the_scene_and_marks_its_ends(page: Page) -> None:
    """An exact scene keeps 1e-7 .. 1e-1; the approximation (error 0.5) gets 1e-7 .. 1e0,
    so its map is not one saturated colour; both legends mark their open ends."""
    from validate.judge import falsecolor

    p = page
    exact, approx = view_id(p, "exact_pass"), view_id(p, "approx_fail")
    v = p.viewer(approx)
    assert v.get_attribute("data-error-range") == "-7.0,0.0"
    assert p.viewer(exact).get_attribute("data-error-range") == "-7.0,-1.0"
    t = (math.log10(0.5) + 7.0) / 7.0
    want = tuple(int(c) for c in falsecolor.lut("viridis")[round(t * 255)])
    assert p.pixel(approx, "difference", 60, 80) == want
    assert want != tuple(int(c) for c in falsecolor.lut("viridis")[-1])
    ticks = v.locator("svg.legend").first.locator("text").all_text_contents()
    assert ticks[0] == "\u22641e-7" and ticks[-1] == "\u22651e0"
    exact_ticks = article(p, "exact_pass").locator(
        ".viewer svg.legend").first.locator("text").all_text_contents()
    assert exact_ticks[-1] == "\u22651e-1"
    assert_offline_and_clean(p)


def test_error_by_pass_axis_reaches_the_largest_value(page: Page) -> None:
    """reflection 2.66 / 8.09 (env_chrome_sphere's): the axis ends at 1e1, no bar is cut."""
    p = page
    bars = article(p, "approx_fail").locator("svg.bars")
    assert bars.get_attribute("data-axis") == "-8.0,1.0"
    ticks = bars.locator("text.tick").all_text_contents()
    assert ticks[0] == "1e-8" and ticks[-1] == "1e1"
    widths = [float(w) for w in bars.locator("rect.bar-max").evaluate_all(
        "rs => rs.map(r => r.getAttribute('width'))")]
    # 8.09 on -8 .. 1: (log10(8.09) + 8) / 9 of the 320 px bar, short of the end
    assert widths[0] == pytest.approx(320 * (math.log10(8.09) + 8) / 9, abs=0.01)
    assert widths[0] < 320
    values = bars.locator("text.bar-value").all_text_contents()
    assert "2.66" in values and "8.09" in values
    # a scene whose errors stay below 1 keeps the axis 1e-8 .. 1e0
    assert article(p, "exact_pass").locator("svg.bars").get_attribute(
        "data-axis") == "-8.0,0.0"
    assert_offline_and_clean(p)


def test_metrics_line_has_a_space_before_edge_pixels(page: Page) -> None:
    text = article(page, "exact_pass").locator("p.metrics").inner_text()
    assert "float32 budget: 0. Edge pixels" in text
    assert ".Edge" not in text


def test_tolerance_reason_and_expectation_are_not_repeated(page: Page) -> None:
    """A scene stating its bounds: its note appears once, beside the tolerance; the
    deviation's noise record is laid out, not dumped as JSON."""
    a = article(page, "approx_fail")
    assert a.inner_text().count(NOTE) == 1
    assert "stated by the scene's [expect]: " + NOTE in a.locator("p.tolerance").inner_text()
    assert a.locator("p.expectation").count() == 0
    # an exact scene with a different note keeps both lines
    e = article(page, "exact_pass")
    assert e.locator("p.tolerance").count() == 1
    other = a.locator("table.deviations td.other").inner_text()
    assert other.startswith("noise: pass") and "{" not in other
    a.locator("details.noise summary").click()
    assert "z_max" in a.locator("details.noise").inner_text()
    assert_offline_and_clean(page)


def test_key_f_flips_ab_under_the_pointer_without_a_click(page: Page) -> None:
    p = page
    vid = view_id(p, "approx_fail")
    v = p.viewer(vid)
    canvas = v.locator('canvas[data-panel="compare"]')
    box = canvas.bounding_box()
    before = v.locator(".ab-a").input_value()
    p.page.mouse.move(box["x"] + 20, box["y"] + 20)  # hover only: no click, no focus
    assert p.page.evaluate("() => document.activeElement === document.body")
    p.page.keyboard.press("f")
    assert v.locator(".ab-a").input_value() != before
    assert v.locator(".ab-b").input_value() == before
    # typing an "f" into the overview's filter flips nothing
    p.page.locator("#filter").click()
    p.page.keyboard.type("f")
    assert v.locator(".ab-b").input_value() == before
    assert_offline_and_clean(p)


def test_panels_can_be_shown_larger(page: Page) -> None:
    """48 x 32 images: 5 canvas px per image px at 256, 10 at 512, 21 at 1024."""
    p = page
    vid = view_id(p, "exact_pass")
    v = p.viewer(vid)
    raster = v.locator('canvas[data-panel="raster"]')
    assert raster.evaluate("c => [c.width, c.height]") == [240, 160]
    for size, zoom in (("512", 10), ("1024", 21)):
        v.locator(".panel-size").select_option(size)
        assert raster.evaluate("c => [c.width, c.height]") == [48 * zoom, 32 * zoom]
        assert raster.bounding_box()["width"] == pytest.approx(48 * zoom, abs=1)
        assert float(v.get_attribute("data-zoom")) == zoom
    # the pixels follow: image pixel (36, 16) at the new zoom
    from tests.test_report_browser import close_to, encoded

    ref = runfolder.reference_image()
    want = encoded(ref[16, 36] * np.float32(1 + 2e-7))
    assert close_to(p.pixel(vid, "raster", 36 * 21 + 10, 16 * 21 + 10), want)
    assert_offline_and_clean(p)


def test_energy_warning_in_the_scene(page: Page) -> None:
    assert article(page, "approx_fail").locator("ul.warnings li").all_inner_texts() == [
        "warning: " + WARNING]
    assert article(page, "exact_pass").locator("ul.warnings").count() == 0


def test_screenshot_of_the_triage_page(page: Page) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    page.viewer(view_id(page, "approx_fail"))
    path = ARTIFACTS / "report-triage.png"
    page.page.screenshot(path=str(path), full_page=True)
    assert path.stat().st_size > 10_000
    assert_offline_and_clean(page)


def test_the_overview_fits_the_window_with_its_why_column(browser: Any, tmp_path: Path) -> None:
    """Found by a probe: with every reference scene the overview was 1551 px wide in a 1400 px
    window (a shader run's 1458 px), its "why" column (what failed, the likely bug) out of
    sight: each cell of two parts ("warn regressed", "0.206 (cached)", a bound-use bar and
    "47397x") kept them on one line. Rows like those of that run, in the tests' 1400 px window."""
    why = ("interior: rel_mae 0.948 > 2e-05 (and 1 more); max_rel uses 86% of its bound (over "
           "80%: little margin); judged 92.3% of covered pixels")
    common = {"class": "approximation", "cached": True, "reference_render_s": 0.206,
              "judged_fraction": {"value": 0.923}, "verdict_why": why,
              "metrics": {"rel_mae": 0.0589, "max_rel": 25.8, "psnr": 39.77, "rmse": 0.1,
                          "pixels": 100}, "flip": {"mean": 0.0238}}
    tags = ["texture", "bump-map", "point", "sphere", "phong"]
    scenes = [
        runfolder.Synthetic("bumpmap_finite_difference_sphere", lambda r: r, True, tags, 14.0,
                            0.0, extra={**common, "verdict": "warn",
                                        "bound_use": {"use": 0.86, "loose": []}}),
        runfolder.Synthetic("checker_horizon_minification", lambda r: 2 * r, False, tags, 17.5,
                            0.0, extra={**common, "bound_use": {"use": 47397.0, "loose": []}}),
        runfolder.Synthetic("normalmap_vertex_tangents_sphere", lambda r: r, True, tags, 5.77,
                            0.0, extra={**common, "verdict": "warn",
                                        "bound_use": {"use": 0.61, "loose": ["max_rel"]}}),
    ]
    regression = {"found": True, "baseline": "/b.json", "updated": "-", "summary": {},
                  "scenes": [{"name": "bumpmap_finite_difference_sphere",
                              "status": "regressed"}]}
    run = runfolder.make_run(tmp_path / "run", scenes, {"regression": regression})
    for p in open_report(browser, run):
        width = p.page.evaluate("() => [document.documentElement.scrollWidth, innerWidth]")
        assert width[0] <= width[1], width
        right = p.page.evaluate("() => document.querySelector('#overview-table td.why')"
                                ".getBoundingClientRect().right")
        assert right <= width[1]
        # a snake_case name wraps at its underscores, not inside a word
        name = p.page.locator("#overview-table td.name a").first
        assert name.evaluate("a => a.innerHTML") == "checker_<wbr>horizon_<wbr>minification"
        assert_offline_and_clean(p)
