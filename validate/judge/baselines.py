"""The regression workflow: accepted metrics per scene, stored in the repository, and the check
of a run against them.

The baseline (default ``reference_scenes/baseline.json``) is a small JSON file written only by
``validate baseline --update``; no run and no test rewrites it. Per scene it holds the interior
``rel_mae`` and ``max_rel`` with the two numbers the regression margin is derived from:

- ``sd``: the metric's standard deviation due to reference noise (0 when every pass is
  deterministic: the same inputs then give the same bits); from ``validate.judge.noise``;
- ``fp``: how far float32 round-off alone can move the metric (a reordering of float32
  arithmetic, another LLVM or GL driver). In an approximate scene the error is the
  approximation's, which round-off moves by at most FP_ULPS ulps per pixel channel, times the
  shininess amplification DESIGN.md names (a highlight of shininess n loses about n * 1e-7
  relative precision): FP_ULPS * eps32 * max(1, n). In an exact scene every bit of the error
  IS round-off, whose size can change with any reordering: the metric may double (fp = its own
  value, at least the ulp bound) without anything being wrong.

A metric regressed when current - baseline > Z_REGRESSION * sqrt(sd_b^2 + sd_c^2) + fp_b,
improved when baseline - current exceeds the same margin (so an exact scene's round-off never
counts as an improvement either). A scene also regressed
when its verdict got worse (pass -> fail or too noisy) and improved when it got better. Scenes of
the run that the baseline lacks are "new"; baseline scenes whose file is gone (or was run under
another name) are "removed"; those merely not selected for this run are "not_run".
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from pathlib import Path
from typing import Any

from validate.errors import ValidateError
from validate.scene.lights import EPS32

BASELINE_FORMAT = 1
BASELINE_NAME = "baseline.json"
METRICS = ("rel_mae", "max_rel")
Z_REGRESSION = 4.0  # two-sided false alarm ~6e-5 per metric under Gaussian noise
FP_ULPS = 4  # round-off a reordering may add per pixel channel: 2 ulps on each side
_STATUS_RANK = {"pass": 0, "too_noisy": 1, "fail": 2}


class BaselineError(ValidateError):
    """A baseline file is unreadable or malformed (``file: key: message``)."""

    def __init__(self, file: str, key: str, message: str) -> None:
        where = f"{file}: {key}" if key else file
        super().__init__(f"{where}: {message}")


def default_path(scene_files: list[Path]) -> Path:
    """``baseline.json`` in the deepest folder holding all the scene files."""
    if not scene_files:
        return Path("reference_scenes") / BASELINE_NAME
    folders = [str(Path(f).resolve().parent) for f in scene_files]
    return Path(os.path.commonpath(folders)) / BASELINE_NAME


def fp_margin(value: float | None, exact: bool, shininess: float) -> float:
    ulps = FP_ULPS * EPS32 * max(1.0, shininess)
    if exact and value is not None and math.isfinite(value):
        return max(ulps, value)
    return ulps


def record(result: Any) -> dict[str, Any]:
    """What a scene's result contributes to a baseline (``validate.runner.SceneResult``)."""
    from validate.judge import tolerances as compare

    scene = result.scene
    exact = not compare.approximations(scene)
    shininess = scene.max_shininess
    metrics: dict[str, Any] = {}
    for name in METRICS:
        value = getattr(result.metrics, name) if result.metrics is not None else None
        sd = 0.0
        if result.noise is not None:
            sd = float(result.noise.metric_sd.get(name, 0.0))
        metrics[name] = {"value": value, "sd": sd, "fp": fp_margin(value, exact, shininess)}
    return {"file": scene.file, "status": result.status, "exact": exact, "metrics": metrics}


# -- the file ------------------------------------------------------------------------------
def load(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The baseline at ``path`` (None when there is none); ``BaselineError`` when malformed."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as err:
        raise BaselineError(str(path), "", f"cannot read: {err.strerror or err}") from None
    try:
        data = json.loads(text)
    except ValueError as err:
        raise BaselineError(str(path), "", f"not valid JSON ({err})") from None
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        raise BaselineError(str(path), "format", f"must be {BASELINE_FORMAT}, got "
                            f"{data.get('format') if isinstance(data, dict) else data!r}")
    scenes = data.get("scenes")
    if not isinstance(scenes, dict):
        raise BaselineError(str(path), "scenes", "must be a table of scene name -> record")
    for name, rec in scenes.items():
        if not isinstance(rec, dict) or not isinstance(rec.get("metrics"), dict):
            raise BaselineError(str(path), f"scenes.{name}.metrics", "missing")
        for metric in METRICS:
            m = rec["metrics"].get(metric)
            if not isinstance(m, dict) or not all(k in m for k in ("value", "sd", "fp")):
                raise BaselineError(str(path), f"scenes.{name}.metrics.{metric}",
                                    "must have value, sd and fp")
    return data


def build(records: dict[str, dict[str, Any]], path: Path, provenance: dict[str, Any],
          previous: dict[str, Any] | None = None) -> dict[str, Any]:
    """A baseline document: ``previous``'s scenes updated with ``records`` (name -> record);
    scene files are stored relative to the baseline's folder."""
    scenes = dict(previous["scenes"]) if previous else {}
    folder = path.resolve().parent
    for name, rec in records.items():
        rec = dict(rec)
        file = Path(rec["file"]).resolve()
        try:
            rec["file"] = file.relative_to(folder).as_posix()
        except ValueError:
            rec["file"] = file.as_posix()
        scenes[name] = rec
    return {
        "format": BASELINE_FORMAT,
        "about": "Accepted metrics per scene; written only by `validate baseline --update`. "
                 "See validate/judge/baselines.py for the regression margins.",
        "updated": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "provenance": provenance,
        "scenes": dict(sorted(scenes.items())),
    }


def write(path: Path, data: dict[str, Any]) -> None:
    from validate.jsonio import dumps
    from validate.scene.imageio import write_bytes_atomic

    write_bytes_atomic(path, (dumps(data) + "\n").encode())


# -- the comparison ------------------------------------------------------------------------
def _metric_change(base: dict[str, Any], cur: dict[str, Any]) -> dict[str, Any]:
    b, c = base.get("value"), cur.get("value")
    # the float32 part is the baseline's: an exact scene may double its accepted round-off
    fp = base.get("fp")
    fp = float(cur.get("fp") or 0.0) if fp is None else float(fp)
    margin = (Z_REGRESSION * math.hypot(float(base.get("sd") or 0.0), float(cur.get("sd") or 0.0))
              + fp)
    out: dict[str, Any] = {"baseline": b, "current": c, "margin": margin}
    if b is None and c is None:
        out["status"] = "unchanged"
    elif c is None or not math.isfinite(c):
        out["status"] = "regressed"
    elif b is None or not math.isfinite(b):
        out["status"] = "improved"
    elif c - b > margin:
        out["status"] = "regressed"
    elif b - c > margin:
        out["status"] = "improved"
    else:
        out["status"] = "unchanged"
    return out


def compare(baseline: dict[str, Any] | None, baseline_path: Path,
            records: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Compare this run's records (scene name -> ``record``) with the baseline; the result goes
    into results.json under ``regression``."""
    counts = {k: 0 for k in ("regressed", "improved", "unchanged", "new", "removed", "not_run")}
    out: dict[str, Any] = {"baseline": str(baseline_path), "found": baseline is not None,
                           "summary": counts, "scenes": []}
    if baseline is None:
        out["note"] = (f"no baseline at {baseline_path}; write one with "
                       f"`validate baseline --update`")
        return out
    out["updated"] = baseline.get("updated")
    out["baseline_provenance"] = baseline.get("provenance")
    folder = baseline_path.resolve().parent
    base_scenes: dict[str, Any] = baseline["scenes"]
    run_files = {str(Path(r["file"]).resolve()) for r in records.values()}
    for name, rec in records.items():
        if name not in base_scenes:
            out["scenes"].append({"name": name, "status": "new", "current_status": rec["status"]})
            counts["new"] += 1
            continue
        base = base_scenes[name]
        metrics = {m: _metric_change(base["metrics"][m], rec["metrics"][m]) for m in METRICS}
        worse = _STATUS_RANK.get(rec["status"], 2) > _STATUS_RANK.get(base.get("status"), 2)
        better = _STATUS_RANK.get(rec["status"], 2) < _STATUS_RANK.get(base.get("status"), 2)
        states = {v["status"] for v in metrics.values()}
        if worse or "regressed" in states:
            status = "regressed"
        elif better or "improved" in states:
            status = "improved"
        else:
            status = "unchanged"
        counts[status] += 1
        out["scenes"].append({"name": name, "status": status,
                              "baseline_status": base.get("status"),
                              "current_status": rec["status"], "metrics": metrics})
    for name, base in base_scenes.items():
        if name in records:
            continue
        file = (folder / base.get("file", "")).resolve()
        gone = not file.is_file() or str(file) in run_files
        status = "removed" if gone else "not_run"
        counts[status] += 1
        out["scenes"].append({"name": name, "status": status,
                              "baseline_status": base.get("status"), "file": base.get("file")})
    return out
