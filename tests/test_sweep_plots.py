"""The sweep plots (validate.sweeps.plots) without rendering anything: SweepResults made up from
the default sweep definitions with closed-form errors. The figures are SVG with text as text,
the same bytes for the same sweep, the rc settings local; the fixed layout keeps the title, the
axes with their labels, the legend and the provenance line inside the figure and apart, for the
default sweeps and for long titles, labels and provenance."""

from __future__ import annotations

import dataclasses
import itertools
import xml.etree.ElementTree as ET
from typing import Any

import matplotlib
import pytest

from tests.conftest import REFERENCE_SCENES
from validate import sweeps
from validate.judge.metrics import Metrics
from validate.sweeps import plots

SVG = "{http://www.w3.org/2000/svg}"
PROVENANCE = ("raster: llvmpipe (LLVM 15.0.6, 256 bits) on Intel(R) Xeon(R) Processor @ 2.60GHz "
              "(2 CPUs); reference: Mitsuba llvm_ad_rgb (LLVM 19.1.7) on Intel(R) Xeon(R) "
              "Processor @ 2.60GHz (2 CPUs)")
DEFAULT_SWEEPS = sorted((REFERENCE_SCENES / "sweeps").glob("*.toml"))


def _metrics(error: float) -> Metrics:
    return Metrics(100, error, 4 * error, None, None, 1.5 * error, 30.0, 1.0, 0, 0)


def made_up(spec: sweeps.SweepSpec, values: Any = None) -> sweeps.SweepResult:
    """Every point of ``spec`` with error 0.5 x^-1.5 (x: the analysis' axis), cost 0.01 x;
    ``values(point)`` may rename the points' axis values (the series' labels)."""
    x_key = spec.analysis.x
    out = []
    for n, p in enumerate(sweeps.points(spec)):
        x = float(p.values[x_key]) if x_key else float(n + 1)
        if values is not None:
            p = dataclasses.replace(p, values=values(p))
        error = 0.5 * x ** -1.5 * (1 + 0.1 * (n % 3))
        cost = 0.01 * x
        out.append(sweeps.PointResult(
            point=p, triangles=100, raster_ms=cost if spec.target == "raster" else None,
            raster={}, measured_s=None if spec.target == "raster" else cost, measured_spp=None,
            reference_s=1.0, reference_reused=n > 0, reference_spp=64,
            metrics={r: _metrics(error) for r in spec.regions}, peak_rss_bytes=None,
            floor=_metrics(0.002) if spec.floor else None))
    result = sweeps.SweepResult(spec, out, [], {"line": PROVENANCE}, 1.0)
    result.analysis = sweeps.analyse(result)
    return result


def _long(spec: sweeps.SweepSpec) -> sweeps.SweepResult:
    """The sweep with a long name, long series labels and a three-times-longer provenance."""
    long_key = "materials.a_material_with_a_long_name.some_deeply_nested_parameter"

    def values(p: Any) -> dict[str, Any]:
        return {**{f"{long_key}.{k}": f"{v} and some more words" for k, v in p.values.items()
                   if k != spec.analysis.x},
                **{k: v for k, v in p.values.items() if k == spec.analysis.x}}

    result = made_up(dataclasses.replace(spec, name="a_sweep_with_a_very_long_name_" * 4),
                     values)
    result.provenance = {"line": PROVENANCE * 3}
    return result


def _figures(result: sweeps.SweepResult) -> list[Any]:
    builders = [plots.figure_error_vs_cost]
    if result.spec.analysis.x is not None:
        builders.append(plots.figure_convergence)
    return [b(result) for b in builders]


@pytest.mark.parametrize("variant", ["default", "long"])
@pytest.mark.parametrize("path", DEFAULT_SWEEPS, ids=lambda p: p.stem)
def test_the_fixed_layout_fits(path: Any, variant: str) -> None:
    """Drawn once: title above the axes (with their tick labels, axis labels and point labels),
    the legend below them, the provenance below the legend, all inside the figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    spec = sweeps.load_sweep(path)
    result = made_up(spec) if variant == "default" else _long(spec)
    with matplotlib.rc_context(plots.RC):
        for fig in _figures(result):
            FigureCanvasAgg(fig)
            renderer = fig.canvas.get_renderer()
            title, provenance = fig.texts
            (ax,) = fig.axes
            (legend,) = fig.legends
            boxes = {"title": title.get_window_extent(renderer),
                     "axes": ax.get_tightbbox(renderer),
                     "legend": legend.get_window_extent(renderer),
                     "provenance": provenance.get_window_extent(renderer)}
            width, height = fig.bbox.width, fig.bbox.height
            for name, b in boxes.items():
                assert 0 < b.x0 < b.x1 < width and 0 < b.y0 < b.y1 < height, (name, b, fig)
            order = ["title", "axes", "legend", "provenance"]
            for upper, lower in itertools.pairwise(order):
                assert boxes[upper].y0 > boxes[lower].y1, (upper, lower, boxes)
            if variant == "long":
                assert "\n" in title.get_text() and "\n" in provenance.get_text()


def test_plots_are_svg_with_text_and_the_same_bytes_each_time() -> None:
    result = made_up(sweeps.load_sweep(REFERENCE_SCENES / "sweeps" / "sphere_shading.toml"))
    before = dict(matplotlib.rcParams)
    first = plots.plot_error_vs_cost(result)
    assert plots.plot_error_vs_cost(result) == first
    convergence = plots.plot_convergence(result)
    assert dict(matplotlib.rcParams) == before  # the settings were local
    for data in (first, convergence):
        root = ET.fromstring(data)
        assert root.tag == f"{SVG}svg"
        texts = ["".join(t.itertext()) for t in root.iter(f"{SVG}text")]
        assert any(t.startswith("sphere_shading: ") for t in texts)  # text stays text
        assert any("llvmpipe" in t for t in texts)
        assert b"<dc:date>" not in data
        # log tick labels as plain text (10^-3 with superscripts), not mathtext
        assert "10\u207b\u00b3" in texts and not any("mathdefault" in t for t in texts)


@pytest.mark.parametrize(("label", "plain"), [
    ("$\\mathdefault{10^{-3}}$", "10\u207b\u00b3"),
    ("$\\mathdefault{10^{12}}$", "10\u00b9\u00b2"),
    ("$\\mathdefault{2\\times10^{-1}}$", "2\u00d710\u207b\u00b9"),
    ("$\\mathdefault{0.5}$", "0.5"),
    ("", ""),
    ("plain", "plain"),
])
def test_log_tick_labels_in_plain_text(label: str, plain: str) -> None:
    assert plots.unicode_label(label) == plain


@pytest.mark.parametrize("path", DEFAULT_SWEEPS, ids=lambda p: p.stem)
def test_a_sweep_whose_errors_are_all_zero_plots(path: Any) -> None:
    """Found by a probe: a raster sweep whose raster matches the reference at every point (an
    ambient-only scene, swept over reference.spp) ended, after every point had rendered, in
    matplotlib's "Data cannot be log-scaled": no error had a place on the log axes, so the x
    axis had no data and its default range [0, 1] was log-scaled. Now the plots are written,
    the cost (and x) axis log-scaled over every point's value."""
    spec = sweeps.load_sweep(path)
    result = made_up(spec)
    for p in result.points:
        p.metrics = {r: _metrics(0.0) for r in spec.regions}
        p.floor = None
    result.analysis = sweeps.analyse(result)
    assert plots.plot_error_vs_cost(result).startswith(b"<?xml")
    if spec.analysis.x is not None:
        assert plots.plot_convergence(result).startswith(b"<?xml")
    with matplotlib.rc_context(plots.RC):
        for fig, xs in zip(_figures(result), (result.costs(), [
                float(p.point.values[spec.analysis.x]) for p in result.points]), strict=False):
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            FigureCanvasAgg(fig).draw()
            (ax,) = fig.axes
            lo, hi = ax.get_xlim()
            assert ax.get_xscale() == "log" and lo <= min(xs) and max(xs) <= hi
