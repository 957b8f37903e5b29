"""A sweep's figures as SVG: ``error_vs_cost`` (error against cost with the Pareto front) and
``convergence`` (error against the swept quantity with log-log fits). Every figure carries the
timing provenance line (GL renderer, device, Mitsuba variant) at the bottom.

The layout is fixed and computed from the texts' line counts, not measured: the axes sit at an
explicit rectangle, the legend below them in a box sized from its entries, the title, axis labels,
legend labels and provenance wrapped to widths estimated from the font size. Matplotlib's
constrained layout, ``loc="best"`` and tight bounding boxes each draw the figure again to measure
it; here the figure is drawn once, by the SVG backend, with text kept as text
(``svg.fonttype = "none"``), through a local ``rc_context`` so that no global setting changes.
The SVG carries no date and fixed ids (``svg.hashsalt``), so the same sweep gives the same bytes.
"""

from __future__ import annotations

import io
import math
import textwrap
from typing import Any

from validate.sweeps.analysis import ERROR_METRIC, floor_values, series, x_values
from validate.sweeps.results import SweepResult
from validate.sweeps.spec import fmt_value

REGION_STYLES = {"interior": "-", "highlight": "--", "elsewhere": ":"}
FORMAT = "svg"

# -- the fixed layout (inches, points) ------------------------------------------------------------
WIDTH = 8.0
AXES_HEIGHT = 3.9
LEFT, RIGHT = 0.85, 0.22  # left: the y tick labels (up to 6 characters) and the y label
TITLE_PT, LABEL_PT, LEGEND_PT, PROV_PT = 11.0, 10.0, 8.5, 7.0
LINE = 1.25  # line height in font sizes (DejaVu Sans' ascent + descent is ~1.17)
LEGEND_ROW_EM, LEGEND_LINE_EM = 1.55, 1.45
CHAR_EM = 0.6  # a generous mean advance of DejaVu Sans, in ems: wrap widths err on the short side
RC = {"svg.fonttype": "none", "svg.hashsalt": "rt_shading sweep plot",
      "font.family": "sans-serif", "font.sans-serif": ["DejaVu Sans"], "font.size": LABEL_PT,
      "axes.titlesize": TITLE_PT, "axes.labelsize": LABEL_PT, "legend.fontsize": LEGEND_PT}


def _chars(width_in: float, size_pt: float) -> int:
    """How many characters of size ``size_pt`` fit in ``width_in`` inches (estimate, short)."""
    return max(10, int(width_in * 72.0 / (size_pt * CHAR_EM)))


def _wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(text, width, break_on_hyphens=False)) if text else ""


def _lines(text: str) -> int:
    return text.count("\n") + 1 if text else 0


def _height(lines: int, size_pt: float) -> float:
    return lines * size_pt * LINE / 72.0


class _Layout:
    """The figure's vertical stack, top to bottom: title, axes, x tick labels and x label,
    legend, provenance. ``legend`` holds the wrapped labels and the column count."""

    def __init__(self, title: str, xlabel: str, ylabel: str, provenance: str,
                 labels: list[str]) -> None:
        axes_w = WIDTH - LEFT - RIGHT
        self.title = _wrap(title, _chars(WIDTH - 0.3, TITLE_PT))
        self.xlabel = _wrap(xlabel, _chars(axes_w, LABEL_PT))
        self.ylabel = _wrap(ylabel, _chars(AXES_HEIGHT, LABEL_PT))
        self.provenance = _wrap(provenance, _chars(WIDTH - 0.3, PROV_PT))
        longest = max((len(t) for t in labels), default=0)
        # handle and padding of a legend entry, in characters of the legend font
        entry_extra = 6
        per_col = _chars(WIDTH - 0.5, LEGEND_PT)
        self.ncol = max(1, min(3, len(labels), per_col // (longest + entry_extra + 2) if longest
                               else 1))
        if self.ncol == 1:
            self.labels = [_wrap(t, per_col - entry_extra) for t in labels]
        else:
            self.labels = list(labels)
        rows = math.ceil(len(labels) / self.ncol)
        lines = [_lines(t) for t in self.labels]
        extra = sum(n - 1 for n in lines) if self.ncol == 1 else rows * (max(lines, default=1) - 1)
        # fitted to matplotlib's legend (borderpad 0.4, labelspacing 0.5), a little over: 0.3 em
        # + 1.53 em per row of one-line labels + 1.43 em per further line of a label
        self.legend_h = (0.0 if not labels else
                         (0.35 + LEGEND_ROW_EM * rows + LEGEND_LINE_EM * extra) * LEGEND_PT / 72.0)
        self.gap = 0.1 if labels else 0.0  # between the x label and the legend
        self.top = 0.12 + _height(_lines(self.title), TITLE_PT) + 0.08
        self.below_axes = 0.2 + _height(_lines(self.xlabel), LABEL_PT) + 0.09  # ticks + label
        self.bottom_prov = 0.06 + _height(_lines(self.provenance), PROV_PT) + 0.08
        self.height = (self.top + AXES_HEIGHT + self.below_axes + self.gap + self.legend_h
                       + self.bottom_prov)
        self.left = LEFT + (_height(_lines(self.ylabel) - 1, LABEL_PT) if self.ylabel else 0.0)

    def axes_rect(self) -> tuple[float, float, float, float]:
        h = self.height
        bottom = self.bottom_prov + self.legend_h + self.gap + self.below_axes
        return (self.left / WIDTH, bottom / h, (WIDTH - self.left - RIGHT) / WIDTH,
                AXES_HEIGHT / h)

    def legend_top(self) -> float:
        """The legend's top edge in figure coordinates."""
        return (self.bottom_prov + self.legend_h) / self.height


def _figure(layout: _Layout) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH, layout.height), dpi=96)
    ax = fig.add_axes(layout.axes_rect())
    fig.text(0.5, 1.0 - 0.12 / layout.height, layout.title, ha="center", va="top",
             fontsize=TITLE_PT, linespacing=1.1)
    fig.text(0.5, 0.06 / layout.height, layout.provenance, ha="center", va="bottom",
             fontsize=PROV_PT, color="#444", linespacing=1.1)
    return fig, ax


def _finish(fig: Any, ax: Any, layout: _Layout, handles: list[Any]) -> Any:
    ax.set_xlabel(layout.xlabel, linespacing=1.1)
    ax.set_ylabel(layout.ylabel, linespacing=1.1)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    if handles:
        fig.legend(handles, layout.labels, loc="upper center", ncol=layout.ncol,
                   bbox_to_anchor=(0.5, layout.legend_top()), fontsize=LEGEND_PT,
                   frameon=True, borderaxespad=0.0)
    return fig


def svg(build: Any, result: SweepResult) -> bytes:
    """``build(result)``'s figure as SVG, built and drawn under the plots' local rc settings."""
    import matplotlib
    from matplotlib.backends.backend_svg import FigureCanvasSVG

    with matplotlib.rc_context(RC):
        fig = build(result)
        FigureCanvasSVG(fig)
        buf = io.BytesIO()
        fig.savefig(buf, format=FORMAT, metadata={"Date": None})
    return buf.getvalue()


def _positive(values: list[float]) -> list[float]:
    return [v if (math.isfinite(v) and v > 0) else math.nan for v in values]


def plot_error_vs_cost(result: SweepResult) -> bytes:
    """rel_mae (interior) against the cost, log-log, one line per series, the Pareto front
    marked (black step line, ringed points), the error target as a horizontal line; SVG."""
    return svg(figure_error_vs_cost, result)


def figure_error_vs_cost(result: SweepResult) -> Any:
    """The figure of ``plot_error_vs_cost`` (to be built inside ``rc_context(RC)``)."""
    spec = result.spec
    cost_label = ("raster time per frame [ms] (median after warm-up)" if spec.target == "raster"
                  else f"reference render time [s] of the {spec.target} pass")
    costs = result.costs()
    errors = _positive(result.errors(ERROR_METRIC))
    groups = series(result)
    front = [i for i in result.analysis.get("pareto", []) if math.isfinite(errors[i])]
    floor = _floor_labels(result)
    labels = [*groups, *(["Pareto front"] if front else []),
              f"{ERROR_METRIC} target {spec.analysis.error_target:g}", *floor.values()]
    layout = _Layout(f"{spec.name}: error against cost", cost_label,
                     f"{ERROR_METRIC} over the interior", result.provenance.get("line", ""),
                     labels)
    fig, ax = _figure(layout)
    handles = []
    x_key = spec.analysis.x
    for idx in groups.values():
        xs = [costs[i] for i in idx]
        ys = [errors[i] for i in idx]
        (line,) = ax.plot(xs, ys, "o-", ms=4, lw=1.2)
        handles.append(line)
        if x_key is not None:
            for i in idx:
                if math.isfinite(errors[i]):
                    ax.annotate(fmt_value(result.points[i].point.values[x_key]),
                                (costs[i], errors[i]), textcoords="offset points",
                                xytext=(3, 3), fontsize=8, color=line.get_color())
    if front:
        fx = [costs[i] for i in front]
        fy = [errors[i] for i in front]
        (step,) = ax.step(fx, fy, where="post", color="black", lw=1.0, ls="--")
        handles.append(step)
        ax.plot(fx, fy, "o", ms=9, mfc="none", mec="black", mew=1.0)
    handles.append(ax.axhline(spec.analysis.error_target, color="#999", lw=0.8, ls=":"))
    handles += _floor_lines(ax, result, floor)
    _log_axes(ax, costs, errors)
    return _finish(fig, ax, layout, handles)


def _floor_labels(result: SweepResult,
                  metrics: tuple[str, ...] = (ERROR_METRIC,)) -> dict[str, str]:
    """metric -> legend label, for the metrics with a reference floor."""
    what = ", ".join(f"{k}={fmt_value(v)}" for k, v in result.spec.floor.items())
    return {m: f"reference floor: {m} of the {what} reference" for m in metrics
            if any(v > 0 for v in floor_values(result, m))}


def _floor_lines(ax: Any, result: SweepResult, labels: dict[str, str]) -> list[Any]:
    handles = []
    for n, metric in enumerate(labels):
        values = [v for v in floor_values(result, metric) if v > 0]
        ax.axhspan(min(values), max(values) * 1.0001, color="#c33", alpha=0.15)
        handles.append(ax.axhline(max(values), color="#c33", lw=0.8,
                                  ls=("--", ":", "-.")[n % 3]))
    return handles


def _log_axes(ax: Any, xs: list[float], ys: list[float]) -> None:
    """Log scales where there are positive values, their tick labels in plain text. The x
    range spans every positive x, also those whose error is not drawn (an error of 0 has no
    place on a log axis): with no error drawn at all the axis would have no data, and
    matplotlib refuses to log-scale the default range [0, 1]."""
    pos_x = [v for v in xs if math.isfinite(v) and v > 0]
    if pos_x:
        ax.update_datalim([(v, 1.0) for v in pos_x], updatex=True, updatey=False)
        ax.autoscale_view()
        ax.set_xscale("log")
        _plain_log_labels(ax.xaxis)
    if any(math.isfinite(v) and v > 0 for v in ys):
        ax.set_yscale("log")
        _plain_log_labels(ax.yaxis)


_SUPERSCRIPT = str.maketrans("0123456789-.", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077"
                             "\u2078\u2079\u207b\u00b7")


def unicode_label(label: str) -> str:
    """Matplotlib's log tick label (``$\\mathdefault{2\\times10^{-3}}$``) as plain text
    (``2\u00d710\u207b\u00b3``): mathtext costs a parse per label and draw, and text in the SVG
    stays text."""
    if not (label.startswith("$") and label.endswith("$")):
        return label
    body = label[1:-1]
    if body.startswith("\\mathdefault{") and body.endswith("}"):
        body = body[len("\\mathdefault{"):-1]
    body = body.replace("\\times", "\u00d7")
    if body.startswith("-"):
        body = "\u2212" + body[1:]
    head, sep, tail = body.partition("^{")
    if sep and tail.endswith("}"):
        body = head + tail[:-1].translate(_SUPERSCRIPT)
    return body


def _plain_log_labels(axis: Any) -> None:
    from matplotlib.ticker import LogFormatterSciNotation

    class Plain(LogFormatterSciNotation):
        def __call__(self, x: float, pos: int | None = None) -> str:
            return unicode_label(super().__call__(x, pos))

    axis.set_major_formatter(Plain(base=10.0))
    axis.set_minor_formatter(Plain(base=10.0, labelOnlyBase=False))


def plot_convergence(result: SweepResult) -> bytes:
    """Each fitted metric per region against ``analysis.x``, log-log, with the fitted slopes;
    SVG."""
    return svg(figure_convergence, result)


def figure_convergence(result: SweepResult) -> Any:
    """The figure of ``plot_convergence`` (to be built inside ``rc_context(RC)``)."""
    spec = result.spec
    x_key = spec.analysis.x
    assert x_key is not None
    colors = ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9"]
    markers = {"rel_mae": "o", "rmse": "s", "max_rel": "^"}
    curves = []  # (xs, ys, style, label)
    all_x: list[float] = []
    all_y: list[float] = []
    for n, (label, idx) in enumerate(series(result).items()):
        xs = x_values(result, idx)
        all_x += xs
        for region in spec.regions:
            for metric in spec.analysis.fit_metrics:
                ys = _positive([result.errors(metric, region)[i] for i in idx])
                all_y += ys
                fit = result.analysis["fits"].get(label, {}).get(region, {}).get(metric, {})
                text = f"{label} {region} {metric}"
                if fit.get("all"):
                    text += f" (slope {fit['all']['slope']:.2f}"
                    if fit.get("asymptotic"):
                        text += (f"; {fit['asymptotic']['slope']:.2f} for x >= "
                                 f"{fit['asymptotic']['x_min']:g}")
                    text += ")"
                style = {"ls": REGION_STYLES.get(region, "-"), "marker": markers.get(metric, "o"),
                         "color": colors[n % len(colors)]}
                curves.append((xs, ys, style, text))
    floor = _floor_labels(result, spec.analysis.fit_metrics)
    layout = _Layout(f"{spec.name}: convergence against {x_key}", x_key, "error",
                     result.provenance.get("line", ""),
                     [c[3] for c in curves] + list(floor.values()))
    fig, ax = _figure(layout)
    handles = [ax.plot(xs, ys, ms=3, lw=1.1, **style)[0] for xs, ys, style, _ in curves]
    handles += _floor_lines(ax, result, floor)
    _log_axes(ax, all_x, all_y)
    return _finish(fig, ax, layout, handles)
