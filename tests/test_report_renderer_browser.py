"""The report of a run of a renderer under test (``--shader``, ``--renderer-cmd``) in headless
Chromium, on a synthetic run folder (``tests/runfolder.py``):
- ``user_pass``: passes;
- ``user_fail``: fails (the raster is 1.5 x the reference);
- ``needs_spot``: not applicable to the renderer under test (no images, no metrics), recorded
  as ``validate run`` records it: status ``not_applicable``, passed false.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests import runfolder
from tests.test_report_browser import Page, assert_offline_and_clean, open_report

pytestmark = pytest.mark.browser

NA_REASON = "/scenes/needs_spot.toml: lights[0].type needs 'spot' (spot lights)"
RENDERER = {"kind": "shader", "fragment": "shaders/my_phong.frag", "vertex": None}


def _scenes() -> list[runfolder.Synthetic]:
    return [
        runfolder.Synthetic("user_pass", lambda r: r, True, ["point"]),
        runfolder.Synthetic("user_fail", lambda r: (r * np.float32(1.5)).astype(np.float32),
                            False, ["point"]),
        # what results.json holds for a scene the renderer under test cannot render
        runfolder.Synthetic(
            "needs_spot", lambda r: r, False, ["spot"], None, None, with_reference=False,
            with_raster=False,
            extra={"status": "not_applicable", "not_applicable": NA_REASON, "reasons": [],
                   "error": None, "tolerance": None, "raster": None, "verdict": "pass",
                   "verdict_why": "judged by the noise-aware checks", "class": "exact"}),
    ]


@pytest.fixture(scope="module")
def renderer_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return runfolder.make_run(tmp_path_factory.mktemp("renderer") / "run", _scenes(),
                              {"renderer": RENDERER,
                               "summary": {"scenes": 3, "passed": 1, "failed": 1,
                                           "not_applicable": 1, "verdict": "fail",
                                           "exit_code": 1}})


@pytest.fixture
def page(browser: Any, renderer_run: Path) -> Iterator[Page]:
    yield from open_report(browser, renderer_run)


def names(p: Page) -> list[str]:
    return p.page.locator("#overview-table tbody tr:not([hidden]) td.name").all_inner_texts()


def article(p: Page, name: str) -> Any:
    return p.page.locator("article.scene").filter(
        has=p.page.locator(".scene-name", has_text=name))


def test_not_applicable_scenes_are_not_failures(page: Page) -> None:
    """A scene the renderer under test cannot render is neither triaged nor filtered as a
    failure, nor offered for the baseline: it was never judged."""
    p = page
    assert names(p) == ["user_fail", "user_pass", "needs_spot"]  # failures first, n/a last
    row = p.page.locator("#overview-table tbody tr", has_text="needs_spot")
    assert row.locator("td").nth(1).inner_text() == "not applicable"
    assert row.locator("td.why").inner_text() == f"not applicable: {NA_REASON}"
    p.page.locator("#failures-only").check()
    assert names(p) == ["user_fail"]
    p.page.locator("#failures-only").uncheck()
    p.page.locator("#filter").fill("fail")
    assert names(p) == ["user_fail"]
    p.page.locator("#filter").fill("not applicable")
    assert names(p) == ["needs_spot"]
    assert article(p, "needs_spot").locator(".accept").count() == 0
    assert_offline_and_clean(p)


def test_no_baseline_command_for_a_renderer_under_test(page: Page) -> None:
    """The baseline holds rt_shading's metrics: a failing scene of a user's shader offers no
    command accepting its results into it (the command wrote them there)."""
    p = page
    assert article(p, "user_fail").locator(".reasons").count() == 1
    assert p.page.locator(".accept, button.copy").count() == 0
    assert "not compared with the baseline" in p.page.locator("p.summary").inner_text()
    assert_offline_and_clean(p)


def test_colour_scale_labels_are_not_cut_off(page: Page) -> None:
    """Every label of the colour bars (the end ones read "<=1e-7", ">=1e-1") lies inside its
    SVG: nothing of the scale's ends is clipped."""
    p = page
    for name in ("user_pass", "user_fail"):
        p.viewer(article(p, name).locator(".viewer").get_attribute("data-view-id"))
    outside = p.page.evaluate("""() => Array.from(document.querySelectorAll('svg.legend'))
      .flatMap(svg => { const vb = svg.viewBox.baseVal;
        return Array.from(svg.querySelectorAll('text')).map(t => [t.textContent, t.getBBox()])
          .filter(([, b]) => b.x < vb.x || b.x + b.width > vb.x + vb.width)
          .map(([text, b]) => `${text}: ${b.x.toFixed(1)}..${(b.x + b.width).toFixed(1)}`
                              + ` outside 0..${vb.width}`); })""")
    assert outside == []
    labels = p.page.locator("svg.legend text").all_text_contents()
    assert "\u22651e-1" in labels and "\u22641e-7" in labels  # the open ends were checked


def test_the_image_under_test_is_named_after_the_renderer(page: Page) -> None:
    """A user shader's image is not labelled rt_shading (title, heading, viewer)."""
    p = page
    assert p.page.title().startswith("shader my_phong.frag vs Mitsuba - FAIL")
    assert p.page.locator("h1").inner_text() == "shader my_phong.frag against Mitsuba 3"
    viewer = p.viewer(article(p, "user_fail").locator(".viewer").get_attribute("data-view-id"))
    assert "shader my_phong.frag" in viewer.locator(".ab-b option").all_inner_texts()
    assert "rt_shading" not in viewer.inner_text()
    assert_offline_and_clean(p)


def test_long_names_and_reasons_wrap_inside_the_window(browser: Any, tmp_path: Path) -> None:
    """A long scene name and a not-applicable reason naming a long path (no spaces to break
    at) wrap: the page is no wider than the window, so no column of the overview is out of
    sight (it was 1750 px wide at 1400)."""
    long_name = "scene_" + "with_a_long_snake_case_name_" * 4
    reason = "/" + "/".join(["a_deeply_nested_folder_of_scenes"] * 6) + "/s.toml: needs 'spot'"
    scenes = [runfolder.Synthetic(long_name, lambda r: r, True, ["point"]),
              runfolder.Synthetic("na", lambda r: r, False, [], None, None,
                                  with_reference=False, with_raster=False,
                                  extra={"status": "not_applicable", "not_applicable": reason,
                                         "reasons": [], "error": None, "raster": None})]
    folder = runfolder.make_run(tmp_path / "run", scenes, {"renderer": RENDERER})
    for p in open_report(browser, folder):
        widths = p.page.evaluate(
            "() => [document.documentElement.scrollWidth, document.documentElement.clientWidth]")
        assert widths[0] <= widths[1], widths
        assert_offline_and_clean(p)
