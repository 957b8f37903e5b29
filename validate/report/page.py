"""The HTML report of a run folder: ``index.html`` + ``assets/`` + per-scene ``view.js``.

The report is a function of the run folder alone: ``results.json`` (validate.report.results), the
images it names, and any sweep outputs in ``sweeps/<name>/sweep.json`` (docs/architecture.md
has that contract). ``validate report DIR`` re-renders it.

Self-contained and offline: the page loads only files inside the folder (a Content Security
Policy forbids everything else, fetch/XHR included), works from ``file://`` without a server,
and keeps every string from a scene file as text (jinja2 autoescaping; JSON for the scripts
goes through ``tojson``, which escapes ``<``, ``>``, ``&`` and ``'``).

HDR data for the interactive viewer: ``scenes/<name>/view.js``, written with the scene's images
(``validate.report.viewdata``: half floats, the relative error map, the FLIP map, the mask, and
a first line with what the template needs, read here without decoding the images). It is a script
(pages opened from ``file://`` may not read files with fetch, nor read back pixels of <img>
elements), loaded when its scene scrolls into view. A folder without view.js files (written before
they were) gets them from its EXRs.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, PackageLoader, select_autoescape
from markupsafe import Markup, escape

from validate.errors import ImageError, ReportError
from validate.judge import falsecolor
from validate.report import triage, viewdata
from validate.report.formatting import _change, _fmt, _metric, _scalar_items, _sortval
from validate.report.sweeps import sweep_views
from validate.report.workers import in_pool
from validate.scene import imageio

ERROR_LOG10_RANGE = falsecolor.ERROR_LOG10_RANGE  # colour scale of the error maps
ASSETS = ("report.js", "report.css")
VIEW_DATA_FILE = viewdata.VIEW_DATA_FILE
RESULTS_FILE = "results.json"

# Scene keys the page lays out itself; any other key (added by later work: cache,
# regression, ...) is listed generically under "more data".
KNOWN_SCENE_KEYS = frozenset({
    "name", "file", "description", "tags", "passed", "reasons", "error", "tolerance",
    "metrics", "silhouette", "passes", "deviations", "raster_ms", "reference_s", "cached",
    "reference_render_s",
    "images", "expect_note", "raster", "reference", "source_text", "flip", "max_rel_excess",
    "rel_mae_excess", "pixel_counts", "status", "too_noisy", "noise", "warnings",
    "not_applicable", "diagnosis",
})
KNOWN_RUN_KEYS = frozenset({"schema", "summary", "provenance", "scenes", "regression", "cache",
                            "sweeps", "scene_errors", "renderer", "shader_reports"})
PASS_METRIC_COLUMNS = ("rel_mae", "max_rel", "rmse", "psnr")
KNOWN_PASS_KEYS = frozenset({"kind", "metrics", "reference_s", "reference_render_s", "cached",
                             "spp", "seed", "stochastic", "noise"})
KNOWN_DEVIATION_KEYS = frozenset({"model_pass", "expectation", "fraction_over_1pct",
                                  "mean_signed_rel", "ok", "reason", "metrics", "status",
                                  "noise"})
LAYER_LABELS = viewdata.LAYER_LABELS
BAR_LOG10_RANGE = (-8.0, 0.0)  # the error-by-pass axis at least spans these decades
LEGEND_MAX_TICKS = 7  # a 240 px colour bar holds about this many labels
ERROR_LOG10_MAX = viewdata.ERROR_LOG10_MAX
error_log10_range = viewdata.error_log10_range


# -- plots (SVG drawn by the template from these numbers) ---------------------------------
@dataclass
class Plot:
    """A log-log scatter plot in SVG pixel coordinates."""

    title: str
    x_label: str
    y_label: str
    width: int = 420
    height: int = 300
    left: int = 64
    right: int = 16
    top: int = 28
    bottom: int = 44
    x_ticks: list[tuple[float, str]] = field(default_factory=list)
    y_ticks: list[tuple[float, str]] = field(default_factory=list)
    points: list[dict[str, Any]] = field(default_factory=list)
    note: str = ""


def _log_axis(values: list[float]) -> tuple[float, float]:
    lo = math.floor(math.log10(min(values)))
    hi = math.ceil(math.log10(max(values)))
    return (float(lo), float(hi if hi > lo else lo + 1))


def scatter(scenes: list[dict[str, Any]], x_key: str, y_key: str, title: str, x_label: str,
            y_label: str, x_fallback: str | None = None) -> Plot:
    """Per-scene ``x_key`` (a top-level time) against ``metrics[y_key]``, log-log;
    ``x_fallback``: the key read where a scene has no ``x_key`` (a run folder written before
    that key existed)."""
    plot = Plot(title, x_label, y_label)
    rows = []
    skipped = 0
    for index, s in enumerate(scenes):
        x = s.get(x_key, s.get(x_fallback) if x_fallback else None)
        y = (s.get("metrics") or {}).get(y_key)
        if (isinstance(x, int | float) and isinstance(y, int | float) and x > 0 and y > 0
                and math.isfinite(x) and math.isfinite(y)):
            rows.append((float(x), float(y), s, index))
        else:
            skipped += 1
    if skipped:
        plot.note = (f"{skipped} scene(s) without a positive, finite {x_key} and {y_key} "
                     "are not shown (an exact match has error 0; a scene not applicable to "
                     "the renderer under test, or that did not render, has neither)")
    if not rows:
        return plot
    x_lo, x_hi = _log_axis([r[0] for r in rows])
    y_lo, y_hi = _log_axis([r[1] for r in rows])
    w = plot.width - plot.left - plot.right
    h = plot.height - plot.top - plot.bottom

    def px(v: float) -> float:
        return plot.left + (math.log10(v) - x_lo) / (x_hi - x_lo) * w

    def py(v: float) -> float:
        return plot.top + h - (math.log10(v) - y_lo) / (y_hi - y_lo) * h

    plot.x_ticks = [(plot.left + (e - x_lo) / (x_hi - x_lo) * w, f"1e{int(e)}")
                    for e in np.arange(x_lo, x_hi + 1)]
    plot.y_ticks = [(plot.top + h - (e - y_lo) / (y_hi - y_lo) * h, f"1e{int(e)}")
                    for e in np.arange(y_lo, y_hi + 1)]
    for x, y, s, index in rows:
        plot.points.append({"x": round(px(x), 2), "y": round(py(y), 2), "name": s["name"],
                            "passed": bool(s.get("passed")), "anchor": f"scene-{index + 1}",
                            # pass, warn or fail (results.json's three-way verdict; an older
                            # folder without it: passed or not)
                            "verdict": (s.get("verdict") if s.get("verdict") in
                                        ("pass", "warn", "fail") else
                                        "pass" if s.get("passed") else "fail"),
                            "text": f"{s['name']}: {x_key} {x:.3g}, {y_key} {y:.3g}"})
    return plot


def error_bars(scene: dict[str, Any]) -> dict[str, Any]:
    """Per pass and deviation: rel_mae and max_rel as bar lengths in [0, 1] on a log axis.

    The axis runs from 10^BAR_LOG10_RANGE[0] to the larger of 10^BAR_LOG10_RANGE[1] and the
    decade above the largest value, so no bar is clipped (a mirror's reflection of a nearby
    object errs by several times its value). A value below the axis (0 included) is a bar of
    length 0 labelled with its value. Returns ``{"rows", "ticks": [(t, label)], "lo", "hi"}``.
    """
    lo, hi = BAR_LOG10_RANGE
    rows = []
    values: list[float] = []
    groups = (("pass", scene.get("passes") or {}), ("deviation", scene.get("deviations") or {}))
    for group, items in groups:
        for name, item in items.items():
            metrics = item.get("metrics") if isinstance(item, dict) else None
            if not isinstance(metrics, dict):
                continue
            row: dict[str, Any] = {"name": name, "group": group}
            for key in ("rel_mae", "max_rel"):
                v = metrics.get(key)
                if isinstance(v, int | float) and math.isfinite(v):
                    row[key] = {"value": float(v)}
                    values.append(float(v))
            rows.append(row)
    positive = [v for v in values if v > 0]
    if positive:
        hi = max(hi, float(math.ceil(math.log10(max(positive)))))
    for row in rows:
        for key in ("rel_mae", "max_rel"):
            if key in row:
                v = row[key]["value"]
                t = 0.0 if v <= 0 else (math.log10(v) - lo) / (hi - lo)
                row[key]["t"] = min(max(t, 0.0), 1.0)
    ticks = [((e - lo) / (hi - lo), f"1e{int(e)}") for e in np.arange(lo, hi + 1)]
    return {"rows": rows, "ticks": ticks, "lo": lo, "hi": hi}


def legend(scale: falsecolor.Scale, stops: int = 17, open_ends: bool = False
           ) -> dict[str, Any]:
    """What the template needs to draw ``scale`` as an SVG gradient with ticks. With
    ``open_ends`` the end ticks read "<= lo" and ">= hi": values beyond the scale take its
    end colours."""
    table = falsecolor.lut(scale.cmap)
    colours = []
    for i in range(stops):
        t = i / (stops - 1)
        r, g, b = (int(c) for c in table[round(t * (len(table) - 1))])
        colours.append((round(100 * t, 2), f"#{r:02x}{g:02x}{b:02x}"))
    ticks = [(round(100 * p, 2), text) for p, text in scale.ticks()]
    if len(ticks) > LEGEND_MAX_TICKS:  # every other decade (and the top): labels stay apart
        ticks = [t for i, t in enumerate(ticks) if i % 2 == 0 or i == len(ticks) - 1]
    if open_ends and ticks:
        if ticks[0][0] == 0.0:
            ticks[0] = (ticks[0][0], "\u2264" + ticks[0][1])
        if ticks[-1][0] == 100.0:
            ticks[-1] = (ticks[-1][0], "\u2265" + ticks[-1][1])
    return {"scale": scale.to_dict(), "stops": colours, "ticks": ticks}


# -- view data (HDR values for the page; validate.report.viewdata) -----------------------------
def _rgb(channels: dict[str, np.ndarray], path: Path) -> np.ndarray:
    if not all(c in channels for c in "RGB"):
        raise ImageError(str(path), f"expected R, G, B channels, has {sorted(channels)}")
    return np.stack([channels[c] for c in "RGB"], axis=-1)


def _view_from_exrs(folder: Path, images: dict[str, str], raster_path: Path) -> dict[str, Any]:
    """Write view.js from a scene's EXRs (a run folder written before view.js was written with
    the images, or whose view.js is missing); returns its meta."""
    raster_ch = imageio.read_exr(raster_path)
    raster = _rgb(raster_ch, raster_path)
    h, w = raster.shape[:2]
    interior = (raster_ch["interior"] > 0.5) if "interior" in raster_ch else np.ones((h, w), bool)
    reference = None
    others: dict[str, np.ndarray] = {}
    for key, rel in images.items():
        if not key.endswith("_exr") or key in ("raster_exr", "flip_exr") or not rel:
            continue
        path = folder / rel
        rgb = _rgb(imageio.read_exr(path), path)
        if key == "reference_exr":
            reference = rgb if rgb.shape[:2] == (h, w) else None
        else:
            others[key[: -len("_exr")]] = rgb
    flip = None
    if images.get("flip_exr"):
        ch = imageio.read_exr(folder / images["flip_exr"])
        flip = ch.get("Y")
    return viewdata.write_view(raster_path.parent, raster, interior, reference, others, flip)


def write_view_data(folder: Path, scene: dict[str, Any], view_id: str) -> dict[str, Any] | None:
    """What the template needs of one scene's viewer, from its ``scenes/<name>/view.js`` (the
    meta line; written with its images); a folder without one gets it from the EXRs. None when
    the scene has no raster image (e.g. a scene that failed to render)."""
    images = scene.get("images") or {}
    rel = images.get("view_js") or images.get("raster_exr")
    if not rel:
        return None
    target = (folder / rel).parent / VIEW_DATA_FILE
    meta = viewdata.read_meta(target)
    if meta is None:
        if not images.get("raster_exr"):
            raise ImageError(str(target), "missing, and no raster.exr to rebuild it from")
        meta = _view_from_exrs(folder, images, folder / images["raster_exr"])
    error_range = [float(x) for x in meta.get("error_range") or ERROR_LOG10_RANGE]
    return {"id": view_id, "src": target.relative_to(folder).as_posix(),
            "width": int(meta["width"]), "height": int(meta["height"]),
            "layers": [{"name": str(x["name"]), "label": str(x["label"])}
                       for x in meta.get("layers") or []],
            "has_reference": bool(meta.get("has_reference")),
            "has_flip": bool(meta.get("has_flip")), "error_range": error_range,
            "legend": legend(falsecolor.relative_scale(tuple(error_range)), open_ends=True)}


# -- sweeps ---------------------------------------------------------------------------------
def _wbr(text: Any) -> Markup:
    """``text`` escaped, with a line-break opportunity after each ``_``: a long snake_case
    name wraps at its words (a word that may break anywhere broke mid-word)."""
    return Markup(str(escape(str(text))).replace("_", "_<wbr>"))


# The overview's verdict column sorts worst first (ascending): what fails the run, then what
# makes it undecided, then the quality warnings, then the passes; never-judged scenes last.
VERDICT_RANK = {"fail": 0, "regressed": 1, "too_noisy": 2, "warn": 3, "pass": 4,
                "not_applicable": 5}


def verdict_rank(scene: dict[str, Any], state: str) -> int:
    """The sort key of a scene's verdict cell (``state``: triage.scene_state)."""
    if state == "pass" and scene.get("verdict") == "warn":
        return VERDICT_RANK["warn"]
    return VERDICT_RANK[state]


def _environment() -> Environment:
    env = Environment(loader=PackageLoader("validate.report", "templates"),
                      autoescape=select_autoescape(default=True, default_for_string=True),
                      trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = _fmt
    env.filters["wbr"] = _wbr
    env.filters["pct"] = lambda v: "-" if v is None else f"{100 * v:.3g}%"
    env.globals["metric"] = _metric
    env.globals["sortval"] = _sortval
    env.globals["change"] = _change
    return env


def _tolerance_note(scene: dict[str, Any]) -> dict[str, str]:
    """The tolerance's "why" and the [expect] note, each shown once: a scene that states its
    bounds gives its note as the tolerance's reason (validate.judge.tolerances.scene_tolerance),
    and the page then shows the note only beside the tolerance."""
    tol = scene.get("tolerance")
    why = str(tol.get("why") or "") if isinstance(tol, dict) else ""
    note = str(scene.get("expect_note") or "")
    if note and why.strip() == note.strip():
        return {"why": "stated by the scene's [expect]: " + note, "note": ""}
    return {"why": why, "note": note}


def tested_name(data: dict[str, Any]) -> str:
    """What the page calls the renderer under test: rt_shading, or a run's ``--shader`` (its
    file name) or ``--renderer-cmd`` (results.json ``renderer``)."""
    renderer = data.get("renderer")
    if not isinstance(renderer, dict):
        return "rt_shading"
    if renderer.get("kind") == "shader" and renderer.get("fragment"):
        return f"shader {Path(str(renderer['fragment'])).name}"
    return "the renderer under test"


def timing_kind(data: dict[str, Any], scene: dict[str, Any]) -> str:
    """What a scene's ``raster_ms`` measured: ``median`` (frames timed after warm-up, as
    results.json's contract says), ``first`` (no frame timed after the first: the pytest
    plugin's checks, ``--frames 0``; compile and first-use costs included) or ``command``
    (a ``--renderer-cmd`` run: the command's wall time over the scene's passes, one process
    per pass)."""
    renderer = data.get("renderer")
    if isinstance(renderer, dict) and renderer.get("kind") == "command":
        return "command"
    raster = scene.get("raster")
    if isinstance(raster, dict) and "frame_ms" in raster and not raster.get("frame_ms"):
        return "first"
    return "median"


TIMING_AXIS = {"median": "raster ms per frame (median)",
               "first": "raster ms (the first frame: not timed after warm-up)",
               "command": "the command's ms for all passes (process start included)",
               "mixed": "raster ms (median, or the first frame where not timed after warm-up)"}


def load_run(folder: Path) -> dict[str, Any]:
    path = folder / RESULTS_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{path}: no results.json in this folder (run `validate run` first)") from None
    except (OSError, ValueError) as err:
        raise ReportError(f"{path}: not a readable results.json ({err})") from None
    if not isinstance(data, dict) or not isinstance(data.get("scenes"), list):
        raise ReportError(f"{path}: scenes: expected a list of scene records")
    return data


def gl_renderers(data: dict[str, Any], scenes: list[dict[str, Any]]) -> list[tuple[str, int]]:
    """(GL renderer, how many scenes ran on it), most scenes first: one entry for a run on one
    machine; a merge of shards run on several (``validate merge``) names each, since its
    provenance is the first shard's. Without per-scene records: the run's provenance."""
    counts: dict[str, int] = {}
    for s in scenes:
        raster = s.get("raster")
        name = raster.get("gl_renderer") if isinstance(raster, dict) else None
        if isinstance(name, str) and name:
            counts[name] = counts.get(name, 0) + 1
    if not counts:
        gl = (data.get("provenance") or {}).get("gl")
        name = gl.get("gl_renderer") if isinstance(gl, dict) else None
        return [(str(name), 0)] if name else []
    return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))


def shader_reports(data: dict[str, Any]) -> list[dict[str, Any]]:
    """The reports of users' shaders checked in the same pytest session as this report's
    scenes (results.json ``shader_reports``, written by the pytest plugin: each in a run
    folder of its own, ``shaders/<name>/``, relative to this one): label, link, verdict, counts."""
    out = []
    for entry in data.get("shader_reports") or []:
        if not isinstance(entry, dict) or not isinstance(entry.get("report"), str):
            continue
        label = f"shader {Path(str(entry.get('fragment') or '?')).name}"
        if entry.get("vertex"):
            label += f" + {Path(str(entry['vertex'])).name}"
        verdict = entry.get("verdict")
        out.append({"label": label, "href": entry["report"],
                    "verdict": verdict if verdict in triage.VERDICT_TEXT else "error",
                    "scenes": entry.get("scenes", "?"), "passed": entry.get("passed", "?"),
                    "failed": entry.get("failed") or 0, "too_noisy": entry.get("too_noisy") or 0,
                    "not_applicable": entry.get("not_applicable") or 0})
    return out


def write_report(folder: str | Path, results_path: str | Path | None = None) -> Path:
    """Render ``folder/index.html`` (and its assets and view data) from the folder's files.

    ``results_path``: where results.json will be read from by the commands the page offers
    (``validate baseline --update --from RESULTS SCENE``); default ``folder/results.json``
    (``validate run`` passes the final folder, since it renders the page in a staging one).
    """
    folder = Path(folder)
    results_path = Path(results_path or folder / RESULTS_FILE).resolve()
    data = load_run(folder)
    scenes = [s for s in data["scenes"] if isinstance(s, dict)]
    regressed = triage.regressed_names(data)
    files = triage.baseline_files(data)  # where each scene's accept command writes
    order = triage.overview_order(scenes, regressed)
    # a run of a renderer under test (--shader, --renderer-cmd): the baseline holds
    # rt_shading's accepted metrics, so the page offers no command accepting these into it
    test_renderer = isinstance(data.get("renderer"), dict)
    tested = tested_name(data)
    views: dict[int, dict[str, Any] | None] = {}
    problems: dict[int, str] = {}

    def view(i: int) -> tuple[dict[str, Any] | None, str]:
        try:
            return write_view_data(folder, scenes[i], f"v{i + 1}"), ""
        except ImageError as err:
            return None, f"the interactive viewer is unavailable: {err}"

    for i, (v, problem) in zip(order, in_pool(view, order), strict=True):  # threads
        if v is not None and test_renderer:  # view.js labels the image under test rt_shading
            for layer in v["layers"]:
                if layer["name"] == "raster":
                    layer["label"] = tested
        views[i] = v
        if problem:
            problems[i] = problem
    timings = {i: timing_kind(data, s) for i, s in enumerate(scenes)}
    kinds = set(timings.values())
    page = {
        "data": data,
        "summary": data.get("summary") or {},
        "provenance": data.get("provenance") or {},
        "scenes": [{"index": i + 1, "s": scenes[i], "view": views[i],
                    "view_problem": problems.get(i, ""),
                    "bars": error_bars(scenes[i]),
                    "state": triage.scene_state(scenes[i], regressed),
                    "verdict_rank": verdict_rank(scenes[i],
                                                 triage.scene_state(scenes[i], regressed)),
                    "class": triage.scene_class(scenes[i]),
                    "accept": (triage.accept_command(results_path, str(scenes[i].get("name")),
                                                     files.get(str(scenes[i].get("name"))))
                               if not test_renderer and triage.scene_state(scenes[i], regressed)
                               in ("fail", "regressed") else ""),
                    "tolerance_note": _tolerance_note(scenes[i]),
                    "timing": timings[i],
                    "extras": _scalar_items(scenes[i], KNOWN_SCENE_KEYS),
                    "pass_extras": {n: _scalar_items(p, KNOWN_PASS_KEYS)
                                    for n, p in (scenes[i].get("passes") or {}).items()
                                    if isinstance(p, dict)},
                    "deviation_extras": {n: _scalar_items(d, KNOWN_DEVIATION_KEYS)
                                         for n, d in (scenes[i].get("deviations") or {}).items()
                                         if isinstance(d, dict)}}
                   for i in order],
        "tested": tested,
        "gl_renderers": gl_renderers(data, scenes),
        "run_extras": _scalar_items(data, KNOWN_RUN_KEYS),
        "run_verdict": triage.run_verdict(data),
        "shader_reports": shader_reports(data),
        "verdict_text": triage.VERDICT_TEXT,
        "results_path": str(results_path),
        "scene_errors": [e for e in data.get("scene_errors") or [] if isinstance(e, dict)],
        "plots": [scatter(scenes, "raster_ms", "rel_mae", "raster time against error",
                          TIMING_AXIS[kinds.pop() if len(kinds) == 1 else "mixed"],
                          "rel_mae (interior)"),
                  scatter(scenes, "reference_render_s", "rel_mae", "reference time against error",
                          "reference s (all passes, as timed when rendered)",
                          "rel_mae (interior)", x_fallback="reference_s")],
        "sweeps": sweep_views(folder, data),
        "legends": {"flip": legend(falsecolor.flip_scale())},  # relative: per scene (view)
        "config": {
            "luts": {name: falsecolor.lut(name).tolist() for name in ("viridis", "magma")},
            "error_log10_range": list(ERROR_LOG10_RANGE),
            "outside_mask_rgb": list(falsecolor.OUTSIDE_MASK_RGB),
            "nonfinite_rgb": list(falsecolor.NONFINITE_RGB),
        },
    }
    html = _environment().get_template("index.html.j2").render(**page)
    assets = folder / "assets"
    assets.mkdir(exist_ok=True)
    for name in ASSETS:
        source = resources.files("validate.report").joinpath("templates", name)
        with resources.as_file(source) as src:
            shutil.copyfile(src, assets / name)
    path = folder / "index.html"
    imageio.write_bytes_atomic(path, html.encode("utf-8"))
    return path
