"""The report's sweep sections: each sweep's plots, point table, error targets and links,
from results.json's sweeps and any further DIR/sweeps/*/sweep.json."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from validate.report.formatting import SWEEP_FILE, _fmt, _metric, _scalar_items

# a sweep.json without a "plots" list: every image of its folder is shown (SVG from this
# version on; PNG from older runs, or another tool's)
PLOT_SUFFIXES = frozenset({".svg", ".png"})


def _inside(folder: Path, rel: Any) -> str | None:
    """``rel`` as a posix path relative to ``folder`` if it names a file inside it, else None."""
    if not isinstance(rel, str) or not rel:
        return None
    candidate = (folder / rel).resolve()
    if candidate.is_file() and folder.resolve() in candidate.parents:
        return candidate.relative_to(folder.resolve()).as_posix()
    return None


def _points_table(doc: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Columns and rows of a sweep's points: the varied keys, then every scalar field."""
    points = [p for p in doc.get("points") or [] if isinstance(p, dict)]
    value_keys: list[str] = []
    other_keys: list[str] = []
    for p in points:
        raw_values = p.get("values")
        for k in raw_values if isinstance(raw_values, dict) else {}:
            if k not in value_keys:
                value_keys.append(k)
        for k, v in p.items():
            if (k != "values" and not k.endswith("_nonfinite") and k not in other_keys
                    and not isinstance(v, dict | list)):
                other_keys.append(k)
    rows = []
    for p in points:
        raw = p.get("values")
        values: dict[str, Any] = raw if isinstance(raw, dict) else {}
        rows.append([_fmt(values.get(k), 4) for k in value_keys]
                    + [_metric(p, k, 4) for k in other_keys])
    return value_keys + other_keys, rows


def _targets(analysis: Any) -> tuple[Any, list[tuple[str, str, str]]]:
    """(error target, [(series, region, where the target is first reached)]) of an analysis."""
    if not isinstance(analysis, dict) or not isinstance(analysis.get("targets"), dict):
        return None, []
    rows = []
    for series, regions in analysis["targets"].items():
        for region, t in (regions.items() if isinstance(regions, dict) else []):
            if not isinstance(t, dict):
                continue
            if t.get("reached") and isinstance(t.get("first"), dict):
                text = ", ".join(f"{k} {_fmt(v, 4)}" for k, v in t["first"].items())
            else:
                text = f"not reached (best {_metric(t, 'best_error')})"
            rows.append((str(series), str(region), text))
    return analysis.get("error_target"), rows


def _sweep_doc(folder: Path, rel: str | None) -> tuple[dict[str, Any] | None, str]:
    if rel is None:
        return None, ""
    try:
        doc = json.loads((folder / rel).read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        return None, f"{rel}: {err}"
    if not isinstance(doc, dict):
        return None, f"{rel}: the top level is not an object"
    return doc, ""


def _empty_sweep(name: str) -> dict[str, Any]:
    return {"name": name, "description": "", "error": "", "summary": "", "plots": [],
            "links": [], "columns": [], "rows": [], "extras": [], "error_target": None,
            "targets": []}


def sweep_views(folder: Path, data: dict[str, Any]) -> list[dict[str, Any]]:
    """The sweeps of a run, ready for the template: those results.json lists under ``sweeps``
    (written by ``validate run``), then any other ``sweeps/<name>/sweep.json`` in the folder
    (e.g. ``validate sweep --out DIR/sweeps/NAME`` after the run). docs/architecture.md has
    the contract. A malformed entry is shown as an error, never raised: one bad sweep must not
    hide the rest of a run."""
    folder = Path(folder)
    out = []
    covered: set[str] = set()
    for w in data.get("sweeps") or []:
        if not isinstance(w, dict):
            continue
        view = _empty_sweep(str(w.get("name") or "?"))
        view["description"] = str(w.get("description") or "")
        view["error"] = str(w.get("error") or "")
        raw_plots = w.get("plots") or {}
        if isinstance(raw_plots, dict):
            items = list(raw_plots.items())
        elif isinstance(raw_plots, list):
            items = [(Path(str(p)).stem, p) for p in raw_plots]
        else:
            items = []
        for label, rel in items:
            src = _inside(folder, rel)
            if src:
                view["plots"].append({"label": str(label), "src": src})
            else:
                view["error"] += f" plot {rel!r} is not a file in the run folder."
        doc_rel = _inside(folder, w.get("path"))
        for key in ("path", "csv"):
            rel = _inside(folder, w.get(key))
            if rel:
                view["links"].append((Path(rel).name, rel))
        parts = []
        if w.get("points") is not None:
            parts.append(f"{_fmt(w.get('points'))} points")
        if w.get("wall_s") is not None:
            parts.append(f"{_metric(w, 'wall_s')} s")
        if w.get("provenance"):
            line = w["provenance"]
            parts.append(f"timings: {line if isinstance(line, str) else json.dumps(line)}")
        view["summary"] = "; ".join(parts)
        view["error_target"], view["targets"] = _targets(w.get("analysis"))
        doc, problem = _sweep_doc(folder, doc_rel)
        if problem:
            view["error"] += " " + problem
        if doc is not None:
            view["columns"], view["rows"] = _points_table(doc)
        if doc is not None and doc_rel:
            covered.add(str((folder / doc_rel).resolve().parent))
        out.append(view)
    for path in sorted((folder / "sweeps").glob(f"*/{SWEEP_FILE}")):
        if str(path.resolve().parent) in covered:
            continue
        sweep_dir = path.parent
        rel_dir = sweep_dir.relative_to(folder).as_posix()
        view = _empty_sweep(sweep_dir.name)
        doc, problem = _sweep_doc(folder, f"{rel_dir}/{SWEEP_FILE}")
        if doc is None:
            view["error"] = problem
            out.append(view)
            continue
        view["name"] = str(doc.get("name") or sweep_dir.name)
        view["description"] = str(doc.get("description") or "")
        view["links"].append((SWEEP_FILE, f"{rel_dir}/{SWEEP_FILE}"))
        plots = doc.get("plots")
        names = ([p for p in plots if isinstance(p, str)] if isinstance(plots, list)
                 else sorted(p.name for p in sweep_dir.iterdir()
                             if p.suffix in PLOT_SUFFIXES and p.is_file()))
        for name in names:
            src = _inside(folder, f"{rel_dir}/{name}")
            if src and src.startswith(rel_dir + "/"):
                view["plots"].append({"label": Path(name).stem, "src": src})
            else:
                view["error"] += f"plot {name!r} is not a file in {rel_dir}. "
        if doc.get("device"):
            view["summary"] = f"timings: {doc['device']}"
        view["error_target"], view["targets"] = _targets(doc.get("analysis"))
        view["columns"], view["rows"] = _points_table(doc)
        view["extras"] = [(k, v) for k, v in _scalar_items(doc, frozenset({
            "name", "description", "plots", "points", "analysis", "device"}))
            if not v.startswith(("{", "["))]
        out.append(view)
    return out


# -- the page ---------------------------------------------------------------------------------
