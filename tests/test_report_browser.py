"""The report in a real browser (headless Chromium through Playwright): it loads offline with no
console errors and no network requests, and its controls change what is displayed.

Pixel checks read the canvases back and compare with the display encoding computed here from
the known linear values of ``tests/runfolder.py``: sRGB(clamp(v * 2^EV)) as an 8-bit code.
JavaScript's Math.pow and numpy's ** may round differently in the last bit, so codes are
compared to +-1.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests import runfolder
from tests.conftest import ARTIFACTS

pytestmark = pytest.mark.browser

REF = runfolder.reference_image()
RASTER_ALPHA = REF.copy()
RASTER_ALPHA[..., 2] = 0.75  # scene "alpha" (view v1): blue differs everywhere
ZOOM = 5  # panels show 48 x 32 images at floor(256 / 48) = 5 canvas pixels per image pixel


def srgb8(linear: float, ev: float = 0.0) -> int:
    c = min(max(float(linear) * 2.0**ev, 0.0), 1.0)
    s = 12.92 * c if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055
    return round(s * 255)


def encoded(rgb: np.ndarray, ev: float = 0.0) -> tuple[int, int, int]:
    return srgb8(rgb[0], ev), srgb8(rgb[1], ev), srgb8(rgb[2], ev)


def to_precision(v: float, digits: int = 6) -> str:
    """JavaScript's Number.prototype.toPrecision for values in [1e-6, 1e21)."""
    decimals = max(digits - 1 - math.floor(math.log10(abs(v))), 0)
    return f"{v:.{decimals}f}"


@dataclass
class Page:
    page: Any
    folder: Path
    console_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    dialogs: list[str] = field(default_factory=list)

    def viewer(self, view_id: str) -> Any:
        loc = self.page.locator(f'.viewer[data-view-id="{view_id}"]')
        loc.scroll_into_view_if_needed()
        self.page.evaluate("id => window.rtReport.load(id).then(() => true)", view_id)
        assert loc.get_attribute("data-state") == "ready"
        return loc

    def pixel(self, view_id: str, panel: str, x: int, y: int) -> tuple[int, int, int]:
        rgba = self.page.evaluate(
            """([id, panel, x, y]) => {
                 const c = document.querySelector(
                   `.viewer[data-view-id="${id}"] canvas[data-panel="${panel}"]`);
                 return Array.from(c.getContext("2d").getImageData(x, y, 1, 1).data);
               }""", [view_id, panel, x, y])
        return rgba[0], rgba[1], rgba[2]

    def view_state(self, view_id: str) -> tuple[float, float, float]:
        loc = self.page.locator(f'.viewer[data-view-id="{view_id}"]')
        return (float(loc.get_attribute("data-zoom")), float(loc.get_attribute("data-cx")),
                float(loc.get_attribute("data-cy")))


def close_to(got: tuple[int, ...], want: tuple[int, ...]) -> bool:
    return all(abs(a - b) <= 1 for a, b in zip(got, want, strict=True))


def open_report(browser: Any, folder: Path) -> Iterator[Page]:
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    p = Page(page, folder)
    page.on("console", lambda m: p.console_errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: p.console_errors.append(f"page error: {e}"))
    page.on("request", lambda r: p.requests.append(r.url))
    page.on("requestfailed", lambda r: p.failed.append(r.url))

    def on_dialog(dialog: Any) -> None:
        p.dialogs.append(dialog.message)
        dialog.dismiss()

    page.on("dialog", on_dialog)
    page.goto((folder / "index.html").resolve().as_uri())
    page.locator("html[data-report-ready='1']").wait_for(state="attached")
    try:
        yield p
    finally:
        context.close()


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return runfolder.make_run(tmp_path_factory.mktemp("report") / "run")


@pytest.fixture
def report_page(browser: Any, synthetic_run: Path) -> Iterator[Page]:
    yield from open_report(browser, synthetic_run)


def assert_offline_and_clean(p: Page) -> None:
    root = p.folder.resolve().as_uri() + "/"
    outside = [u for u in p.requests if not u.startswith(root)]
    assert outside == [], f"requests outside the run folder: {outside}"
    assert p.failed == [], f"failed requests: {p.failed}"
    assert p.console_errors == [], p.console_errors
    assert p.dialogs == []


def test_page_loads_offline_without_errors(report_page: Page) -> None:
    p = report_page
    for view_id in ("v1", "v2", "v3", "v4"):
        p.viewer(view_id)
    p.page.wait_for_timeout(100)
    assert any(u.endswith("/scenes/s0/view.js") for u in p.requests)
    assert any(u.endswith("/assets/report.js") for u in p.requests)
    assert_offline_and_clean(p)
    # the page could not reach the network even if it tried: the CSP refuses fetch
    blocked = p.page.evaluate(
        "() => fetch('https://example.com/').then(() => 'fetched', () => 'refused')")
    assert blocked == "refused"
    p.console_errors.clear()  # the refusal itself is logged as a console error
    ARTIFACTS.mkdir(exist_ok=True)
    p.page.screenshot(path=str(ARTIFACTS / "report.png"), full_page=True)
    assert (ARTIFACTS / "report.png").stat().st_size > 10_000


def test_exposure_changes_displayed_pixels(report_page: Page) -> None:
    p = report_page
    viewer = p.viewer("v1")
    sx, sy = 60, 80  # canvas pixel -> image pixel (12, 16)
    x, y = sx // ZOOM, sy // ZOOM
    before = p.pixel("v1", "raster", sx, sy)
    assert close_to(before, encoded(RASTER_ALPHA[y, x]))
    slider = viewer.locator(".ev")
    for _ in range(10):  # step 0.1 EV: +1 EV doubles the linear values
        slider.press("ArrowRight")
    assert viewer.get_attribute("data-ev") == "1"
    assert viewer.locator(".ev-value").inner_text() == "+1.0 EV"
    after = p.pixel("v1", "raster", sx, sy)
    assert after != before
    assert close_to(after, encoded(RASTER_ALPHA[y, x], ev=1.0))
    assert close_to(p.pixel("v1", "reference", sx, sy), encoded(REF[y, x], ev=1.0))
    slider.press("Home")  # -10 EV, the slider's minimum
    assert viewer.get_attribute("data-ev") == "-10"
    assert close_to(p.pixel("v1", "raster", sx, sy), encoded(RASTER_ALPHA[y, x], ev=-10.0))
    viewer.locator(".ev-reset").click()
    assert close_to(p.pixel("v1", "raster", sx, sy), before)
    assert_offline_and_clean(p)


def test_swipe_slider_and_ab_flip(report_page: Page) -> None:
    p = report_page
    viewer = p.viewer("v1")
    left, right, sy = 60, 180, 80  # image x 12 and 36, y 16
    ref_left, ref_right = encoded(REF[16, 12]), encoded(REF[16, 36])
    ras_left, ras_right = encoded(RASTER_ALPHA[16, 12]), encoded(RASTER_ALPHA[16, 36])
    # swipe at 0.5: A (reference) on the left, B (raster) on the right
    assert close_to(p.pixel("v1", "compare", left, sy), ref_left)
    assert close_to(p.pixel("v1", "compare", right, sy), ras_right)
    swipe = viewer.locator(".swipe")
    swipe.press("End")  # all A
    assert close_to(p.pixel("v1", "compare", right, sy), ref_right)
    swipe.press("Home")  # all B
    assert close_to(p.pixel("v1", "compare", left, sy), ras_left)
    # flip A and B (button, then key F on the canvas)
    viewer.locator(".ab-flip").click()
    assert close_to(p.pixel("v1", "compare", left, sy), ref_left)  # B is now the reference
    assert "A (left): rt_shading" in viewer.locator(".ab-caption").inner_text()
    viewer.locator('canvas[data-panel="compare"]').press("f")
    assert close_to(p.pixel("v1", "compare", left, sy), ras_left)
    # any layer can be A or B: the shadowed pass (half the reference)
    viewer.locator(".ab-b").select_option("shadow[0]")
    assert close_to(p.pixel("v1", "compare", left, sy), encoded(REF[16, 12] * 0.5))
    assert_offline_and_clean(p)


def test_difference_modes(report_page: Page) -> None:
    p = report_page
    viewer = p.viewer("v1")
    from validate.judge import falsecolor

    # relative error: 2 in every interior pixel (B 0.75 against 0.25); the scene's scale
    # reaches the decade above it, 1e-7 .. 1e1, so 2 sits at t = (log10(2) + 7) / 8
    lut = falsecolor.lut("viridis")
    t = (math.log10(2.0) + 7.0) / 8.0
    assert viewer.get_attribute("data-error-range") == "-7.0,1.0"
    assert p.pixel("v1", "difference", 60, 80) == tuple(int(c) for c in lut[round(t * 255)])
    assert p.pixel("v1", "difference", 2, 80) == falsecolor.OUTSIDE_MASK_RGB  # column 0
    viewer.locator(".diff-mode").select_option("absolute")
    assert close_to(p.pixel("v1", "difference", 60, 80), (0, 0, srgb8(0.5)))
    assert "hidden" in (viewer.locator("svg.legend").first.get_attribute("class") or "")


def test_zoom_and_pan_are_synchronised_and_hover_shows_values(report_page: Page) -> None:
    p = report_page
    viewer = p.viewer("v1")
    raster = viewer.locator('canvas[data-panel="raster"]')
    box = raster.bounding_box()
    assert p.view_state("v1") == (ZOOM, 24.0, 16.0)

    def canvas_px(ix: int, iy: int, state: tuple[float, float, float]) -> tuple[int, int]:
        """The canvas pixel whose centre is nearest the centre of image pixel (ix, iy); with
        a zoom >= 5 it lies >= 2 canvas pixels inside that image pixel."""
        z, cx, cy = state
        return (round(120 + (ix + 0.5 - cx) * z - 0.5), round(80 + (iy + 0.5 - cy) * z - 0.5))

    p.page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    p.page.mouse.wheel(0, -240)
    p.page.wait_for_timeout(50)
    state = p.view_state("v1")
    assert state[0] > ZOOM
    p.page.mouse.move(1, 1)  # leave the canvas: no hover outline over the sampled pixels
    # every panel shows the same image pixel at the same canvas pixel
    for ix, iy in ((20, 12), (27, 19), (24, 16)):
        sx, sy = canvas_px(ix, iy, state)
        assert close_to(p.pixel("v1", "raster", sx, sy), encoded(RASTER_ALPHA[iy, ix]))
        assert close_to(p.pixel("v1", "reference", sx, sy), encoded(REF[iy, ix]))
        assert close_to(p.pixel("v1", "compare", sx, sy),
                        encoded((REF if sx < 120 else RASTER_ALPHA)[iy, ix]))
    # drag to pan: the view moves, in every panel
    p.page.mouse.move(box["x"] + 100, box["y"] + 60)
    p.page.mouse.down()
    p.page.mouse.move(box["x"] + 150, box["y"] + 60, steps=3)
    p.page.mouse.up()
    p.page.mouse.move(1, 1)
    panned = p.view_state("v1")
    assert panned[0] == state[0] and panned[1] == pytest.approx(state[1] - 50 / state[0],
                                                                abs=1e-9)
    sx, sy = canvas_px(20, 12, panned)
    assert close_to(p.pixel("v1", "reference", sx, sy), encoded(REF[12, 20]))
    # hover: the readout names that pixel and shows its stored values
    ix, iy = 21, 13
    sx, sy = canvas_px(ix, iy, panned)
    p.page.mouse.move(box["x"] + sx + 0.5, box["y"] + sy + 0.5)
    readout = viewer.locator(".readout")
    assert (readout.get_attribute("data-x"), readout.get_attribute("data-y")) == (str(ix), str(iy))
    text = readout.inner_text()
    # the stored values are half floats, shown with the 4 significant digits they hold
    r, g, b = (float(np.float16(v)) for v in RASTER_ALPHA[iy, ix])
    assert f"rt_shading: {to_precision(r, 4)} {to_precision(g, 4)} {to_precision(b, 4)}" in text
    assert "relative error: 2.000" in text and f"pixel ({ix}, {iy})" in text
    assert "half floats" in text
    # double-click fits again
    raster.dblclick()
    assert p.view_state("v1") == (ZOOM, 24.0, 16.0)
    assert_offline_and_clean(p)


def test_sorting_and_filtering(report_page: Page) -> None:
    p = report_page
    table = p.page.locator("#overview-table")

    def names() -> list[str]:
        return table.locator("tbody tr:not([hidden]) td.name").all_inner_texts()

    xss = runfolder.XSS_NAME
    assert names() == ["alpha", "gamma", "beta", xss] or names() == ["alpha", "gamma", xss, "beta"]
    header = table.locator("th", has_text="rel_mae")
    header.click()
    assert header.get_attribute("aria-sort") == "ascending"
    assert names() == ["beta", xss, "alpha", "gamma"]  # gamma has no metrics: last
    header.click()
    assert header.get_attribute("aria-sort") == "descending"
    assert names() == ["alpha", xss, "beta", "gamma"]
    table.locator("th", has_text="raster ms").click()
    assert names() == ["beta", xss, "alpha", "gamma"]  # 0.5, 1, 2 ms, none
    table.locator("th", has_text="scene").click()
    assert names() == sorted(names(), key=str.lower)
    p.page.locator("#filter").fill("bet")
    assert names() == ["beta"]
    p.page.locator("#filter").fill("")
    p.page.locator("#failures-only").check()
    assert sorted(names()) == ["alpha", "gamma"]
    assert p.page.locator("#shown-count").inner_text() == "2 of 4 scenes shown"
    assert_offline_and_clean(p)


def test_scene_name_with_markup_shows_as_text(report_page: Page) -> None:
    p = report_page
    p.viewer("v3")
    assert runfolder.XSS_NAME in p.page.locator(".scene-name").all_inner_texts()
    assert p.dialogs == []
    scripts = p.page.evaluate(
        "() => Array.from(document.scripts).map(s => s.type === 'application/json' ? 'json' "
        ": (s.getAttribute('src') || 'INLINE'))")
    assert "INLINE" not in scripts
    assert all(s == "json" or s == "assets/report.js" or s.endswith("/view.js") for s in scripts)
    article = p.page.locator("article.scene").filter(
        has=p.page.get_by_text(runfolder.XSS_NAME, exact=True))
    article.locator("details.toml summary").click()
    assert f'name = "{runfolder.XSS_NAME}"' in article.locator("details.toml pre").inner_text()
    assert_offline_and_clean(p)


def test_real_run_report_in_the_browser(browser: Any, gl_context: Any, mitsuba_variant: str,
                                        tmp_path: Path) -> None:
    """`validate run` on one 32x32 scene, then the page it wrote, in the browser."""
    from validate.cli import main as cli

    scene = tmp_path / "tiny.toml"
    scene.write_text(
        'name = "tiny_point_plane"\ndescription = "32x32 plane under a point light"\n'
        '[render]\nwidth = 32\nheight = 32\nssaa = 2\n'
        '[camera]\nposition = [0.0, 2.5, 3.0]\ntarget = [0.0, 0.0, 0.0]\nfov = 50.0\n'
        '[[lights]]\ntype = "point"\nposition = [0.3, 1.2, 0.2]\nintensity = 3.0\n'
        '[materials.red]\nkd = [1.0, 0.0, 0.0]\n'
        '[[objects]]\nshape = "plane"\nmaterial = "red"\nscale = 4.0\n'
        '[expect]\nshadow = "absent"\n')
    out = tmp_path / "run"
    assert cli.main(["run", str(scene), "--out", str(out), "--frames", "2", "-q"]) == 0
    for p in open_report(browser, out):
        viewer = p.viewer("v1")
        assert [o for o in viewer.locator(".ab-b option").all_inner_texts()] == [
            "Mitsuba (sum of passes)", "rt_shading",
            "shadow[0]: Mitsuba, light[0] alone, shadowed (against that pass, not the sum)"]
        before = p.pixel("v1", "raster", 128, 200)
        viewer.locator(".ev").press("End")
        assert p.pixel("v1", "raster", 128, 200) != before
        assert_offline_and_clean(p)
        ARTIFACTS.mkdir(exist_ok=True)
        p.page.screenshot(path=str(ARTIFACTS / "report-run.png"), full_page=True)
