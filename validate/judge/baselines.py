"""The regression workflow: accepted metrics per scene, stored in the repository, and the check
of a run against them.

The baseline (default ``reference_scenes/baseline.json``) is a small JSON file written only by
``validate baseline --update`` (or the pytest plugin's ``--rt-accept``); no run and no test rewrites it. Which file: ``default_path``
for ``validate run`` and ``validate baseline`` (beside the scenes given), ``assign`` for the
pytest plugin (each scene's nearest ``baseline.json``, whatever else a session checks). Per scene it holds the quantities
the verdict judges, each with the margin its regression check allows:

- ``rel_mae``: the interior's mean relative error;
- ``max_rel_excess``: the largest relative error BEYOND each pixel's float32 precision budget
  (``validate.judge.tolerances.excess_error``; raw max_rel where a scene has no budget), which is
  what an exact scene's max_rel bound judges; raw max_rel near terminators is round-off whose
  size changes with any reordering and is not compared;
- ``use``: each value over its bound (how much of the tolerance it uses), for the report.

Each metric stores ``value``, ``sd`` (its standard deviation due to reference noise, 0 when every
pass is deterministic; ``validate.judge.noise``), ``spread`` (how far it moved between the numeric
targets ``validate baseline --update`` rendered under, e.g. the portable target and this CPU at
the other vector width: a measured sample of machine-to-machine round-off) and ``margin``:

    margin = max(SPREAD_FACTOR * spread, fp)

``fp`` is how far float32 round-off alone can move the metric: FP_ULPS ulps per pixel channel
times the shininess amplification (a highlight of shininess n loses about n eps) times
(1 + value) (a relative error e moves by k ulps times 1 + e: ``fp_margin``), and in an exact
scene the value itself (every bit of its error IS round-off, so it may double without anything
being wrong). SPREAD_FACTOR = 3: the two targets exercise one source of machine-to-machine
difference (Dr.Jit's code generation); Embree's ISA and the GL driver are two more of the same
kind (last-bit hit points and shading arithmetic) that one host cannot vary, and three sources
each as large as the measured one move the metric at most three times as far.

A metric regressed when current - baseline > Z_REGRESSION * sqrt(sd_b^2 + sd_c^2) + margin,
improved when baseline - current exceeds the same. A scene also regressed when its verdict got
worse (pass -> fail or too noisy) and improved when it got better.

Every entry carries a provenance fingerprint (``FINGERPRINT_FIELDS``: GL renderer, Mitsuba and
Dr.Jit versions, reference target) and the hash of the code that makes and judges its images
(``code``). A run whose fingerprint differs is "not_comparable" (the differing fields are named);
it counts as a regression only under ``--strict``. An entry whose code hash differs and whose
metrics moved is named "stale" (``stale: true``): it was accepted for other code and needs
re-accepting (a worse one still counts as regressed). Scenes of the run that the baseline lacks
are "new"; baseline scenes whose file is gone (or was run under another name) are "removed";
those merely not selected for this run are "not_run".
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import math
import os
import re
from pathlib import Path
from typing import Any

from validate.errors import ValidateError
from validate.scene.lights import EPS32

BASELINE_FORMAT = 2
BASELINE_NAME = "baseline.json"
METRICS = ("rel_mae", "max_rel_excess")
Z_REGRESSION = 4.0  # two-sided false alarm ~6e-5 per metric under Gaussian noise
FP_ULPS = 4  # round-off a reordering may add per pixel channel: 2 ulps on each side
SPREAD_FACTOR = 3.0  # see the module docstring
FINGERPRINT_FIELDS = ("gl_renderer", "mitsuba", "drjit", "reference_target")
# The packages whose source makes or judges a scene's images (the entry's ``code`` hash)
CODE_PACKAGES = ("rt_shading", "validate.scene", "validate.reference", "validate.judge")
_STATUS_RANK = {"pass": 0, "warn": 0, "too_noisy": 1, "fail": 2}


class BaselineError(ValidateError):
    """A baseline file is unreadable or malformed (``file: key: message``)."""

    def __init__(self, file: str, key: str, message: str) -> None:
        where = f"{file}: {key}" if key else file
        super().__init__(f"{where}: {message}")


def default_path(scene_files: list[Path]) -> Path:
    """``baseline.json`` in the deepest folder holding all the scene files (``validate run``'s
    and ``validate baseline``'s rule: the scenes are those given on the command line)."""
    if not scene_files:
        return Path("reference_scenes") / BASELINE_NAME
    folders = [str(Path(f).resolve().parent) for f in scene_files]
    return Path(os.path.commonpath(folders)) / BASELINE_NAME


def _within(path: Path, top: Path) -> bool:
    return path == top or top in path.parents


def nearest_path(scene_file: Path, top: Path) -> Path | None:
    """The nearest existing ``baseline.json`` in the scene file's folder or a folder above it,
    up to ``top`` (pytest's rootdir) included; a scene outside ``top``: its own folder only.
    None when there is none. It depends on the scene file alone, never on which other scenes
    are checked with it."""
    folder, top = Path(scene_file).resolve().parent, Path(top).resolve()
    chain = [folder, *folder.parents] if _within(folder, top) else [folder]
    for candidate in chain:
        if (candidate / BASELINE_NAME).exists():
            return candidate / BASELINE_NAME
        if candidate == top:
            break
    return None


def assign(scene_files: list[Path], top: Path) -> dict[Path, list[Path]]:
    """The pytest plugin's rule: baseline path -> the scene files it holds. Each scene goes
    to its ``nearest_path``; the scenes that have none, to the one file that accepting them
    writes and that ``nearest_path`` then finds for each: ``default_path`` of those inside
    ``top``, and ``baseline.json`` in its own folder for a scene outside ``top``."""
    groups: dict[Path, list[Path]] = {}
    homeless: list[Path] = []
    top = Path(top).resolve()
    for file in scene_files:
        found = nearest_path(file, top)
        if found is not None:
            groups.setdefault(found, []).append(file)
        elif _within(Path(file).resolve().parent, top):
            homeless.append(file)
        else:
            groups.setdefault(Path(file).resolve().parent / BASELINE_NAME, []).append(file)
    if homeless:
        groups.setdefault(default_path(homeless), []).extend(homeless)
    return dict(sorted(groups.items()))


def fp_margin(value: float | None, exact: bool, shininess: float) -> float:
    """How far float32 round-off alone can move a relative-error metric of ``value``.

    A pixel channel's relative error is e = |t - r| / d, d = max(|r|, tau P). Round-off of k
    ulps (relative k u, u = EPS32) in t and in r moves it by about
    k u (|t| + |r|) / d + e k u <= k u (2 + 2e) (t = r (1 +- e), d = |r|), i.e. k u (1 + e)
    per side: FP_ULPS = 2 ulps on each side, times (1 + value). The factor (1 + value) matters
    only for large errors: an approximation's max_rel of 25 (a finite-difference bump's worst
    pixel, whose reference lies near the tau P floor) moves by 25 x as much as a max_rel near
    0 when the reference's last bits change (the camera's look_at, 2026-12-24: 25.716439 ->
    25.716460, beyond the former margin of 7.2e-6). The mean rel_mae likewise. A highlight of
    shininess n amplifies the shading's round-off by about n."""
    ulps = FP_ULPS * EPS32 * max(1.0, shininess)
    if value is None or not math.isfinite(value):
        return ulps
    fp = ulps * (1.0 + abs(value))
    return max(fp, value) if exact else fp


@functools.cache
def code_digest() -> str:
    """SHA-256 of the source of CODE_PACKAGES (their .py files and shaders)."""
    import importlib.util

    h = hashlib.sha256()
    for name in CODE_PACKAGES:
        spec = importlib.util.find_spec(name)
        folders = list(spec.submodule_search_locations or []) if spec else []
        for folder in folders:
            for path in sorted(Path(folder).rglob("*")):
                if path.suffix in (".py", ".glsl", ".vert", ".frag") and path.is_file():
                    h.update(path.relative_to(folder).as_posix().encode() + b"\0")
                    h.update(path.read_bytes())
    return h.hexdigest()


def fingerprint(result: Any) -> dict[str, str]:
    """The provenance fields a baseline entry is comparable under, for one scene's result."""
    from validate.devices import package_versions

    versions = package_versions(("mitsuba", "drjit"), with_python=False)
    raster = result.raster.meta if getattr(result, "raster", None) is not None else {}
    return {"gl_renderer": str(raster.get("gl_renderer", "")),
            "mitsuba": versions["mitsuba"], "drjit": versions["drjit"],
            "reference_target": str(result.reference_meta.get("reference_target", "")),
            "code": code_digest()}


def record(result: Any) -> dict[str, Any]:
    """What a scene's result contributes to a baseline (``validate.runner.SceneResult``)."""
    from validate.judge import tolerances as compare

    scene = result.scene
    exact = not compare.approximations(scene)
    shininess = scene.max_shininess
    mm = result.metrics
    excess = result.max_rel_excess if result.max_rel_excess is not None else (
        mm.max_rel if mm is not None else None)
    values = {"rel_mae": mm.rel_mae if mm is not None else None, "max_rel_excess": excess}
    noise_sd = {"rel_mae": "rel_mae", "max_rel_excess": "max_rel"}
    tol = result.tolerance
    bounds = {"rel_mae": tol.rel_mae if tol else None, "max_rel_excess": tol.max_rel if tol else None}
    metrics: dict[str, Any] = {}
    for name in METRICS:
        value = values[name]
        sd = 0.0
        if result.noise is not None:
            sd = float(result.noise.metric_sd.get(noise_sd[name], 0.0))
        fp = fp_margin(value, exact, shininess)
        bound = bounds[name]
        use = (value / bound if value is not None and bound and math.isfinite(value)
               else None)
        metrics[name] = {"value": value, "sd": sd, "fp": fp, "spread": None, "margin": fp,
                         "use": use}
    return {"file": scene.file, "status": result.status, "exact": exact,
            "fingerprint": fingerprint(result), "metrics": metrics}


def with_spread(record: dict[str, Any], others: list[dict[str, Any]]) -> dict[str, Any]:
    """``record`` with each metric's spread (the largest difference to the same scene's record
    under another numeric target) and the margin it sets."""
    out = json.loads(json.dumps(record))
    for name, m in out["metrics"].items():
        value = m["value"]
        diffs = [abs(o["metrics"][name]["value"] - value) for o in others
                 if value is not None and o["metrics"].get(name, {}).get("value") is not None]
        if diffs:
            m["spread"] = max(diffs)
            m["margin"] = max(SPREAD_FACTOR * m["spread"], m["fp"])
    out["targets"] = [record.get("fingerprint", {}).get("reference_target", "")] + [
        o.get("fingerprint", {}).get("reference_target", "") for o in others]
    return out


# -- the file ------------------------------------------------------------------------------
def load(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The baseline at ``path`` (None when there is none); ``BaselineError`` when malformed."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as err:
        raise BaselineError(str(path), "", f"cannot read: {err.strerror or err}") from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except ValueError as err:  # UnicodeDecodeError included
        raise BaselineError(str(path), "", f"not valid JSON ({err})") from None
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        got = data.get("format") if isinstance(data, dict) else data
        raise BaselineError(str(path), "format", f"must be {BASELINE_FORMAT}, got {got!r} (an "
                            "older baseline: accept the current results again with `validate "
                            "baseline --update --from RESULTS.json`)")
    scenes = data.get("scenes")
    if not isinstance(scenes, dict):
        raise BaselineError(str(path), "scenes", "must be a table of scene name -> record")
    for name, rec in scenes.items():
        if not isinstance(rec, dict) or not isinstance(rec.get("metrics"), dict):
            raise BaselineError(str(path), f"scenes.{name}.metrics", "missing")
        for metric in METRICS:
            m = rec["metrics"].get(metric)
            if not isinstance(m, dict) or not all(k in m for k in ("value", "sd", "margin")):
                raise BaselineError(str(path), f"scenes.{name}.metrics.{metric}",
                                    "must have value, sd and margin")
            for k in ("value", "sd", "margin"):  # a hand edit must not crash the comparison
                if m[k] is not None and (isinstance(m[k], bool)
                                         or not isinstance(m[k], (int, float))):
                    raise BaselineError(str(path), f"scenes.{name}.metrics.{metric}.{k}",
                                        f"must be a number or null, got {m[k]!r}")
        for key, kind in (("fingerprint", dict), ("file", str), ("status", str)):
            if key in rec and not isinstance(rec[key], kind):
                raise BaselineError(str(path), f"scenes.{name}.{key}",
                                    f"must be a {'table' if kind is dict else 'string'}, "
                                    f"got {rec[key]!r}")
    return data


def older_format(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a readable baseline of an older format (which ``--update`` replaces
    whole: its entries hold other quantities)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (isinstance(data, dict) and isinstance(data.get("format"), int)
            and data["format"] < BASELINE_FORMAT)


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
        "about": "Accepted metrics per scene; written only by `validate baseline --update` "
                 "(or the pytest plugin's `--rt-accept`). "
                 "See validate/judge/baselines.py for the regression margins and fingerprints.",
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
    # the float32 and spread part is the baseline's (measured when it was accepted)
    accepted = base.get("margin")
    accepted = float(cur.get("margin") or 0.0) if accepted is None else float(accepted)
    margin = (Z_REGRESSION * math.hypot(float(base.get("sd") or 0.0), float(cur.get("sd") or 0.0))
              + accepted)
    out: dict[str, Any] = {"baseline": b, "current": c, "margin": margin,
                           "use": cur.get("use"), "baseline_use": base.get("use")}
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


_LLVMPIPE_WIDTH = re.compile(r"(llvmpipe \(LLVM [^,)]*), \d+ bits\)")


def comparable_value(field: str, value: Any) -> str:
    """A fingerprint field as compared: llvmpipe's vector width is left out of the GL renderer
    (its images are bit-identical at 128 and 256 bits: DESIGN.md, measured), so a machine whose
    llvmpipe runs narrower is not set apart for it."""
    text = str(value or "")
    return _LLVMPIPE_WIDTH.sub(r"\1)", text) if field == "gl_renderer" else text


def _differing(base: dict[str, Any], cur: dict[str, Any]) -> list[str]:
    """The fingerprint fields (``FINGERPRINT_FIELDS``) in which two records differ."""
    a, b = base.get("fingerprint") or {}, cur.get("fingerprint") or {}
    return [f for f in FINGERPRINT_FIELDS
            if comparable_value(f, a.get(f)) != comparable_value(f, b.get(f))]


STATUSES = ("regressed", "improved", "unchanged", "stale", "not_comparable", "new", "removed",
            "not_run")


def compare(baseline: dict[str, Any] | None, baseline_path: Path,
            records: dict[str, dict[str, Any]], *, strict: bool = False) -> dict[str, Any]:
    """Compare this run's records (scene name -> ``record``) with the baseline; the result goes
    into results.json under ``regression``. ``strict``: a run whose fingerprint differs from an
    entry's is judged anyway (and may regress) instead of being "not_comparable"."""
    counts = {k: 0 for k in STATUSES}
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
        differing = _differing(base, rec)
        code_changed = ((base.get("fingerprint") or {}).get("code")
                        != (rec.get("fingerprint") or {}).get("code"))
        moved = worse or better or bool(states - {"unchanged"})
        if differing and not strict:
            status = "not_comparable"
        elif worse or "regressed" in states:
            status = "regressed"
        elif moved and code_changed:
            status = "stale"
        elif better or "improved" in states:
            status = "improved"
        else:
            status = "unchanged"
        counts[status] += 1
        entry = {"name": name, "status": status, "baseline_status": base.get("status"),
                 "current_status": rec["status"], "metrics": metrics,
                 "stale": bool(moved and code_changed)}
        if differing:
            entry["differing"] = {f: {"baseline": (base.get("fingerprint") or {}).get(f),
                                      "current": (rec.get("fingerprint") or {}).get(f)}
                                  for f in differing}
        out["scenes"].append(entry)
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


def merge_comparisons(parts: list[tuple[dict[str, Any], dict[str, dict[str, Any]]]]
                      ) -> dict[str, Any]:
    """One ``regression`` block (results.json) for several baselines: ``parts`` holds, per
    baseline, ``compare``'s result and the records it compared (the pytest plugin's groups,
    ``assign``). ``summary`` adds up the counts, ``scenes`` is the merged list, each entry
    naming its ``baseline`` file, and ``baselines`` has each file's ``baseline``, ``found``,
    ``updated``, ``summary`` (and ``note``). ``baseline``, ``updated`` and
    ``baseline_provenance`` are the file's where there is one file, else null; ``found``:
    whether any was. A baseline not found lists its scenes as ``new`` (so that every scene
    names the file accepting it writes)."""
    counts = {k: 0 for k in STATUSES}
    files: list[dict[str, Any]] = []
    scenes: list[dict[str, Any]] = []
    for comp, records in parts:
        entries = [dict(e, baseline=comp["baseline"]) for e in comp["scenes"]]
        summary = dict(comp["summary"])
        if not comp["found"]:
            entries = [{"name": name, "status": "new", "current_status": rec.get("status"),
                        "baseline": comp["baseline"]} for name, rec in records.items()]
            summary["new"] = len(entries)
        for k in STATUSES:
            counts[k] += int(summary.get(k, 0))
        block = {"baseline": comp["baseline"], "found": comp["found"],
                 "updated": comp.get("updated"), "summary": summary}
        if comp.get("note"):
            block["note"] = comp["note"]
        files.append(block)
        scenes.extend(entries)
    comparisons = [comp for comp, _ in parts]
    one = comparisons[0] if len(comparisons) == 1 else {}
    out: dict[str, Any] = {"baseline": one.get("baseline"),
                           "found": any(c["found"] for c in comparisons),
                           "summary": counts, "scenes": scenes, "baselines": files,
                           "updated": one.get("updated"),
                           "baseline_provenance": one.get("baseline_provenance")}
    notes = [b["note"] for b in files if b.get("note")]
    if notes:
        out["note"] = "; ".join(notes)
    return out
