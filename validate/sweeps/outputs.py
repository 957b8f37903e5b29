"""A sweep's files and summary: DIR/sweeps/<name>/sweep.json, sweep.csv, sweep.svg (error against
cost with the Pareto front) and convergence.svg (error against the swept quantity with log-log
fits); the figures are drawn by ``validate.sweeps.plots``.

The contract with the report (docs/architecture.md): ``results.json``'s ``"sweeps"`` list holds,
per sweep, ``name``, ``path`` (of sweep.json), ``csv``, ``plots`` (name -> SVG), relative to
the run folder; sweep.json holds the points, the analysis and the provenance.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from validate.devices import package_versions
from validate.jsonio import dumps
from validate.sweeps.analysis import ERROR_METRIC, floor_values
from validate.sweeps.plots import plot_convergence, plot_error_vs_cost
from validate.sweeps.results import SweepResult
from validate.sweeps.run import HIGHLIGHT_FRACTION
from validate.sweeps.spec import SCHEMA_VERSION, fmt_value

PLOT_FILES = {"error_vs_cost": "sweep.svg", "convergence": "convergence.svg"}


def safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip("._") or "sweep"


def sweep_document(result: SweepResult, plots: dict[str, str]) -> dict[str, Any]:
    spec = result.spec

    return {
        "schema": SCHEMA_VERSION,
        "name": spec.name,
        "description": spec.description,
        "definition": {
            "file": spec.file,
            "scene": str(spec.scene_path),
            "target": spec.target,
            "axes": [{"name": a.name, "keys": list(a.keys), "with": list(a.with_names),
                      "steps": [list(s) for s in a.steps]} for a in spec.axes],
            "set": spec.set_values,
            "converged": spec.converged,
            "floor": spec.floor,
            "regions": list(spec.regions),
            "frames": spec.frames,
            "warmup": spec.warmup,
            "highlight_fraction": _highlight_fraction(),
        },
        "provenance": {**result.provenance, "versions": package_versions()},
        "wall_s": result.wall_s,
        "device": result.provenance.get("line", ""),
        "references": result.references,
        "points": [_point_entry(result, i) for i in range(len(result.points))],
        "analysis": result.analysis,
        "plots": list(plots.values()),
    }


def _point_entry(result: SweepResult, i: int) -> dict[str, Any]:
    """A point of sweep.json: the full record plus flat scalars for tables (interior metrics,
    each region's rel_mae and max_rel, the Pareto flag, the floor's rel_mae)."""
    p = result.points[i]
    entry = p.to_dict()
    interior = p.metrics["interior"]
    flat: dict[str, Any] = {"rel_mae": interior.rel_mae, "max_rel": interior.max_rel,
                            "rmse": interior.rmse, "psnr": interior.psnr}
    for region, mm in p.metrics.items():
        if region != "interior":
            flat[f"rel_mae_{region}"] = mm.rel_mae
            flat[f"max_rel_{region}"] = mm.max_rel
    flat["pareto"] = i in set(result.analysis.get("pareto", []))
    if p.floor is not None:
        flat["reference_floor_rel_mae"] = p.floor.rel_mae
    return {**entry, **flat}


def _highlight_fraction() -> float:
    return HIGHLIGHT_FRACTION


def csv_text(result: SweepResult) -> str:
    """One row per point: axis values, costs, and each region's metrics."""
    axis_names = [a.name for a in result.spec.axes]
    extra_keys = sorted({k for p in result.points for k in p.point.assignments} - set(axis_names))
    regions = list(result.spec.regions)
    pareto = set(result.analysis.get("pareto", []))
    header = ["index", *axis_names, *extra_keys, "triangles", "raster_ms", "gpu_ms_median",
              "first_frame_ms", "compile_ms", "gpu_bytes", "measured_s", "measured_spp",
              "reference_s", "reference_reused", "reference_spp", "peak_rss_mb", "pareto",
              "floor_rel_mae"]
    for r in regions:
        header += [f"{name}_{r}" for name in ("pixels", "rel_mae", "max_rel", "rmse", "psnr")]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for i, p in enumerate(result.points):
        gpu = p.raster.get("gpu_bytes") or {}
        row: list[Any] = [p.point.index]
        row += [p.point.values[a] for a in axis_names]
        row += [p.point.assignments.get(k, "") for k in extra_keys]
        row += [p.triangles, _num(p.raster_ms), _num(p.raster.get("gpu_ms_median")),
                _num(p.raster.get("first_frame_ms")), _num(p.raster.get("compile_ms")),
                sum(gpu.values()) if gpu else "", _num(p.measured_s), _num(p.measured_spp),
                _num(p.reference_s), p.reference_reused,
                p.reference_spp,
                _num(p.peak_rss_bytes / 2**20 if p.peak_rss_bytes is not None else None),
                i in pareto, _num(p.floor.rel_mae) if p.floor is not None else ""]
        for r in regions:
            mm = p.metrics.get(r)
            row += ([mm.pixels, _num(mm.rel_mae), _num(mm.max_rel), _num(mm.rmse), _num(mm.psnr)]
                    if mm is not None else [""] * 5)
        w.writerow(row)
    return buf.getvalue()


def _num(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    return v


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; report files are for reading
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_sweep(result: SweepResult, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Write DIR/sweeps/<name>/{sweep.json, sweep.csv, sweep.svg[, convergence.svg]}; return the
    ``results.json`` entry (paths relative to DIR)."""

    out_dir = Path(out_dir)
    rel = Path("sweeps") / safe_name(result.spec.name)
    folder = out_dir / rel
    folder.mkdir(parents=True, exist_ok=True)
    plots = {"error_vs_cost": PLOT_FILES["error_vs_cost"]}
    _write_atomic(folder / plots["error_vs_cost"], plot_error_vs_cost(result))
    if result.spec.analysis.x is not None:
        plots["convergence"] = PLOT_FILES["convergence"]
        _write_atomic(folder / plots["convergence"], plot_convergence(result))
    doc = sweep_document(result, plots)
    _write_atomic(folder / "sweep.json", dumps(doc).encode("utf-8"))
    _write_atomic(folder / "sweep.csv", csv_text(result).encode("utf-8"))
    return {
        "name": result.spec.name,
        "description": result.spec.description,
        "target": result.spec.target,
        "points": len(result.points),
        "path": str(rel / "sweep.json"),
        "csv": str(rel / "sweep.csv"),
        "plots": {k: str(rel / v) for k, v in plots.items()},
        "provenance": result.provenance.get("line", ""),
        "wall_s": result.wall_s,
        "analysis": result.analysis,
        "error": None,
    }


def summary_lines(result: SweepResult) -> list[str]:
    """The analysis in words: fitted slopes and the cost of the error target, per series."""
    a = result.analysis
    lines: list[str] = []
    for label, fits in a.get("fits", {}).items():
        for region, per_metric in fits.items():
            for metric, fit in per_metric.items():
                if not fit.get("all"):
                    continue
                text = (f"{label} {region}: {metric} ~ {a['x']}^{fit['all']['slope']:.2f} "
                        f"(r2 {fit['all']['r2']:.3f}, {fit['all']['n']} points)")
                if fit.get("asymptotic"):
                    f = fit["asymptotic"]
                    text += f"; ^{f['slope']:.2f} for {a['x']} >= {f['x_min']:g}"
                lines.append(text)
    floors = floor_values(result)
    if floors:
        what = ", ".join(f"{k}={fmt_value(v)}" for k, v in result.spec.floor.items())
        lines.append(f"reference floor: the {what} reference differs from the converged one by "
                     f"{ERROR_METRIC} {max(floors):.3g}")
    cost = a.get("cost", "cost")
    for label, targets in a.get("targets", {}).items():
        for region, t in targets.items():
            head = f"{label} {region}: {ERROR_METRIC} <= {a['error_target']:g}"
            if t.get("reached"):
                first = ", ".join(f"{k} {v:g}" for k, v in t["first"].items())
                text = f"{head} first at {first}"
                if t.get("interpolated"):
                    interp = ", ".join(f"{k} {v:.3g}" for k, v in t["interpolated"].items())
                    text += f" (log-log interpolated: {interp})"
            else:
                text = f"{head} not reached (best {t.get('best_error', float('nan')):.3g})"
                if t.get("extrapolated_x"):
                    text += (f"; the {t['extrapolated_from']} extrapolates to {a['x']} "
                             f"{t['extrapolated_x']:.3g}")
            if t.get("below_reference_floor"):
                text += " - but the target is below the reference floor, so not measurable here"
            lines.append(text)
    del cost
    return lines
