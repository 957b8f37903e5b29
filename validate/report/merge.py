"""``validate merge``: the run folders of ``validate run --shard K/N`` put back into one.

Each shard's results.json carries a ``shard`` record (``index``, ``count``, the whole run's
``scenes`` and ``sweeps`` in run order, the ``baseline`` it compared against, or null, and the
``code`` digest, ``validate.judge.baselines.code_digest``). Merging checks that the folders are
the N distinct shards of one run (same count, same scene and sweep lists, the same code, every
shard present once, each scene and sweep delivered by exactly one), then writes a
run folder as ``validate run`` would have written it without ``--shard``:

- ``scenes``: the shards' entries in the whole run's order, their image folders copied
  (renamed where two shards used the same folder name, the entry's paths rewritten);
- ``sweeps``: the entries in the run's order, their ``sweeps/<name>/`` folders copied;
- ``regression``: recomputed from the entries' ``baseline_record`` against the baseline the
  shards used (so no scene is "not run" just because another shard ran it);
- ``cache``: the shards' counts added up; ``provenance``: the first shard's, with ``shards``
  naming every shard's folder, host, platform, command, creation time, GL driver and Mitsuba
  (reference target);
- ``summary``: ``validate.report.results.run_summary``, the same function a whole run uses;
- the report, rendered from the merged folder alone (``validate.report.page``).

The output folder is staged beside its destination and swapped in, as ``validate run`` does.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from validate.jsonio import dumps
from validate.judge import baselines
from validate.report import results as run_folder
from validate.scene import imageio
from validate.shards import ShardError

__all__ = ["merge_runs"]

SHARD_KEY = "shard"
CACHE_COUNTS = ("hits", "rendered", "launches", "corrupt", "waited_s")


@dataclass(frozen=True)
class _Outcome:
    """What ``run_verdict`` reads of a scene, from its results.json entry."""

    status: str
    passed: bool
    error: str | None


def _load(folder: Path) -> dict[str, Any]:
    path = folder / "results.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ShardError(f"{path}: no results.json (not a run folder)") from None
    except (OSError, ValueError) as err:
        raise ShardError(f"{path}: cannot read it: {err}") from None
    if not isinstance(data, dict):
        raise ShardError(f"{path}: not a results.json object")
    shard = data.get(SHARD_KEY)
    if not isinstance(shard, dict) or not all(
            k in shard for k in ("index", "count", "scenes", "sweeps")):
        raise ShardError(f"{path}: {SHARD_KEY}: missing; only the folders of "
                         "`validate run --shard K/N` can be merged")
    for key in ("index", "count"):
        if not isinstance(shard[key], int) or isinstance(shard[key], bool) or shard[key] < 1:
            raise ShardError(f"{path}: {SHARD_KEY}.{key}: must be a positive integer, got "
                             f"{shard[key]!r}")
    for key in ("scenes", "sweeps"):
        if not (isinstance(shard[key], list) and all(isinstance(n, str) for n in shard[key])):
            raise ShardError(f"{path}: {SHARD_KEY}.{key}: must be a list of names")
        entries = data.get(key) or []
        if not (isinstance(entries, list) and all(
                isinstance(e, dict) and isinstance(e.get("name"), str) for e in entries)):
            raise ShardError(f"{path}: {key}: must be a list of records with a name")
    return data


# What every shard of one run was run with: (where in results.json, what differs when it
# does). The shards' scenes are judged with these, so shards that differ in them are not one run
# (the merge would otherwise take the first folder's, and its verdict would depend on the order
# of the folders).
CONFIGURATION = (
    ((SHARD_KEY, "baseline"), "baseline (--baseline, --no-baseline, --strict)"),
    # its kind only: a shader's path may differ between the machines' checkouts
    (("renderer", "kind"), "renderer under test (--shader, --renderer-cmd)"),
    (("provenance", "settings", "variant_requested"), "Mitsuba variant (--variant)"),
    (("provenance", "settings", "reference_spp_override"), "--reference-spp"),
    # another target's references have other round-off: its scenes would be "not comparable"
    # with the baseline in a run that reads as one
    (("provenance", "settings", "reference_target_requested"),
     "reference target (--reference-target)"),
)


def _get(data: dict[str, Any], path: Sequence[str]) -> Any:
    for key in path:
        data = data.get(key) if isinstance(data, dict) else None  # type: ignore[assignment]
    return data


def _check_inputs(path: Path, shard: dict[str, Any], first_path: Path,
                  first: dict[str, Any]) -> None:
    """The shards of one run ran the same scene and sweep files: the same names holding other
    scenes (another checkout, another scene folder) would merge into a run nobody ran."""
    mine, theirs = shard.get("inputs"), first.get("inputs")
    if mine == theirs:
        return
    if not (isinstance(mine, dict) and isinstance(theirs, dict)):
        raise ShardError(f"{path}: {SHARD_KEY}.inputs: {'missing' if mine is None else mine!r}"
                         f", but {first_path} has "
                         f"{'none' if theirs is None else 'the digests of its scene files'}: "
                         "not shards of one run")
    for key in ("scenes", "sweeps"):
        a, b = mine.get(key) or {}, theirs.get(key) or {}
        for name in sorted(set(a) | set(b)):
            if a.get(name) != b.get(name):
                raise ShardError(f"{path}: {SHARD_KEY}.inputs.{key}.{name}: the {key[:-1]} "
                                 f"{name!r} differs from the one {first_path} ran (another "
                                 f"file, or another version of it or of its assets): not "
                                 "shards of one run")
    raise ShardError(f"{path}: {SHARD_KEY}.inputs: differs from {first_path}'s: not shards of "
                     "one run")


def _check_shards(folders: Sequence[Path], runs: Sequence[dict[str, Any]]) -> None:
    first = runs[0][SHARD_KEY]
    count = first["count"]
    seen: dict[int, Path] = {}
    for folder, data in zip(folders, runs, strict=True):
        shard, path = data[SHARD_KEY], folder / "results.json"
        for key in ("count", "scenes", "sweeps", "code"):
            if shard.get(key) != first.get(key):
                raise ShardError(f"{path}: {SHARD_KEY}.{key}: differs from "
                                 f"{folders[0] / 'results.json'}'s: not shards of one run"
                                 + (" (another version of the code)" if key == "code" else ""))
        _check_inputs(path, shard, folders[0] / "results.json", first)
        for where, what in CONFIGURATION:
            mine, theirs = _get(data, where), _get(runs[0], where)
            if mine != theirs:
                raise ShardError(f"{path}: {'.'.join(where)}: {mine!r}, but "
                                 f"{folders[0] / 'results.json'} has {theirs!r}: the shards "
                                 f"of one run use the same {what}")
        if shard["index"] in seen:
            raise ShardError(f"{path}: {SHARD_KEY}.index: shard {shard['index']}/{count} is "
                             f"also {seen[shard['index']] / 'results.json'}")
        seen[shard["index"]] = folder
    missing = sorted(set(range(1, count + 1)) - set(seen))
    if missing:
        raise ShardError(f"{folders[0] / 'results.json'}: {SHARD_KEY}.count: the run has "
                         f"{count} shards; missing "
                         + ", ".join(f"{k}/{count}" for k in missing))


def _collect(folders: Sequence[Path], runs: Sequence[dict[str, Any]], key: str
             ) -> dict[str, tuple[Path, dict[str, Any]]]:
    """name -> (the folder it came from, its entry), every name of the run exactly once."""
    order = runs[0][SHARD_KEY][key]
    found: dict[str, tuple[Path, dict[str, Any]]] = {}
    for folder, data in zip(folders, runs, strict=True):
        for entry in data.get(key) or []:
            name = entry.get("name")
            path = folder / "results.json"
            if name not in order:
                raise ShardError(f"{path}: {key}: {name!r} is not in the run's {key} list")
            if name in found:
                raise ShardError(f"{path}: {key}: {name!r} is also in "
                                 f"{found[name][0] / 'results.json'}")
            found[name] = (folder, entry)
    absent = [n for n in order if n not in found]
    if absent:
        raise ShardError(f"{folders[0] / 'results.json'}: {key}: no shard delivered "
                         + ", ".join(repr(n) for n in absent))
    return found


def _check_out(out_dir: Path, inputs: Sequence[Path]) -> None:
    """Refuse an output folder that is one of the shards' folders or holds one: replacing it
    would delete the shards being merged (``--out out`` for ``out/shard-1 out/shard-2``)."""
    target = out_dir.resolve()
    for folder in inputs:
        src = folder.resolve()
        if src == target or target in src.parents:
            raise ShardError(f"--out {out_dir}: " + (
                f"is the shard folder {folder}" if src == target else f"holds the shard folder "
                f"{folder}") + "; the merged folder replaces --out, which would delete the "
                "shards: write it elsewhere")


def _scene_errors(folders: Sequence[Path], runs: Sequence[dict[str, Any]]
                  ) -> list[dict[str, Any]]:
    """The scene files that did not load (``validate run --keep-going``), each once: every shard
    loads every scene file, so they report the same ones, and the whole run exits 2 for them."""
    out: list[dict[str, Any]] = []
    for folder, data in zip(folders, runs, strict=True):
        errors = data.get("scene_errors") or []
        if not isinstance(errors, list):
            raise ShardError(f"{folder / 'results.json'}: scene_errors: must be a list")
        out += [e for e in errors if e not in out]
    return out


def _copy_scene(src: Path, entry: dict[str, Any], staging: Path, taken: set[str]
                ) -> dict[str, Any]:
    """Copy the scene's image folder (``scenes/<dir>``) and return the entry with its image
    paths pointing at the copy."""
    images: dict[str, str] = dict(entry.get("images") or {})
    dirs = {Path(p).parts[1] for p in images.values()
            if len(Path(p).parts) > 2 and Path(p).parts[0] == "scenes"}
    entry = dict(entry)
    new_images = dict(images)
    for old in sorted(dirs):
        new = run_folder._safe_dirname(old, taken)
        source = src / "scenes" / old
        if not source.is_dir():
            raise ShardError(f"{src / 'results.json'}: scenes[{entry.get('name')!r}].images: "
                             f"{source} is missing")
        shutil.copytree(source, staging / "scenes" / new)
        for k, p in images.items():
            parts = Path(p).parts
            if len(parts) > 2 and parts[0] == "scenes" and parts[1] == old:
                new_images[k] = Path("scenes", new, *parts[2:]).as_posix()
    entry["images"] = new_images
    return entry


def _copy_sweep(src: Path, entry: dict[str, Any], staging: Path) -> None:
    paths = [entry.get("path"), entry.get("csv"), *(entry.get("plots") or {}).values()]
    dirs = {Path(p).parts[1] for p in paths
            if isinstance(p, str) and len(Path(p).parts) > 2 and Path(p).parts[0] == "sweeps"}
    for d in sorted(dirs):
        source = src / "sweeps" / d
        if source.is_dir() and not (staging / "sweeps" / d).exists():
            shutil.copytree(source, staging / "sweeps" / d)


def _merged_cache(runs: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    caches = [r["cache"] for r in runs if isinstance(r.get("cache"), dict)]
    if not caches:
        return None
    dirs = sorted({str(c.get("dir")) for c in caches})
    out: dict[str, Any] = {"dir": dirs[0] if len(dirs) == 1 else dirs}
    for k in CACHE_COUNTS:
        out[k] = sum(c.get(k) or 0 for c in caches)
    out["messages"] = [m for c in caches for m in c.get("messages") or []]
    return out


def _regression(runs: Sequence[dict[str, Any]], entries: Sequence[dict[str, Any]],
                override: str | os.PathLike[str] | None) -> dict[str, Any] | None:
    baseline = runs[0][SHARD_KEY].get("baseline")
    if not baseline:
        return None
    path = Path(override if override is not None else baseline["path"])
    records = {e["name"]: e["baseline_record"] for e in entries if e.get("baseline_record")}
    data = baselines.load(path)
    found = [r for r in runs if (r.get("regression") or {}).get("found")]
    if data is None and override is None and found:
        # the shards compared against it: a merge that cannot find it (another working
        # directory) would drop their regressions and pass a regressed run
        raise ShardError(f"{path}: the baseline the shards compared against is not found from "
                         f"{Path.cwd()}: run the merge in the checkout the shards ran in, or "
                         "name the file with --baseline FILE")
    return baselines.compare(data, path, records, strict=bool(baseline.get("strict")))


def merge_runs(folders: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
               command: str = "", baseline: str | os.PathLike[str] | None = None) -> Path:
    """Merge the run folders of every shard of one run into ``out_dir`` (replaced atomically);
    returns its results.json. ``ShardError`` names the file and the key when the folders are
    not the shards of one run (nothing is written then). ``baseline``: compare with this file
    instead of the one the shards recorded (when the shards ran without a baseline, none)."""
    from validate.report import page as report

    if not folders:
        raise ShardError("validate merge: no run folders given")
    paths = [Path(f) for f in folders]
    runs = [_load(p) for p in paths]
    _check_shards(paths, runs)
    scenes = _collect(paths, runs, "scenes")
    sweeps = _collect(paths, runs, "sweeps")
    out_dir = Path(out_dir)
    _check_out(out_dir, paths)
    run_folder.check_replaceable(out_dir)
    scene_errors = _scene_errors(paths, runs)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    run_folder.remove_abandoned(out_dir)
    staging = Path(tempfile.mkdtemp(prefix=run_folder.owned_prefix(out_dir.name),
                                    dir=out_dir.parent))
    try:
        os.chmod(staging, imageio.default_mode(directory=True))
        taken: set[str] = set()
        entries = [_copy_scene(*scenes[n], staging, taken) for n in runs[0][SHARD_KEY]["scenes"]]
        sweep_entries = []
        for name in runs[0][SHARD_KEY]["sweeps"]:
            src, entry = sweeps[name]
            _copy_sweep(src, entry, staging)
            sweep_entries.append(entry)
        regression = _regression(runs, entries, baseline)
        outcomes = [_Outcome(e.get("status", "fail"), bool(e.get("passed")), e.get("error"))
                    for e in entries]
        provenance = dict(runs[0].get("provenance") or {})
        provenance["shards"] = [
            {"folder": str(p), "shard": f"{r[SHARD_KEY]['index']}/{r[SHARD_KEY]['count']}",
             # each machine's own GL driver and reference target: the first shard's, at the
             # top, are not every scene's (each scene's entry names its GL renderer too)
             **{k: (r.get("provenance") or {}).get(k)
                for k in ("host", "platform", "command", "created", "gl", "mitsuba")}}
            for p, r in sorted(zip(paths, runs, strict=True),
                               key=lambda pr: pr[1][SHARD_KEY]["index"])]
        if command:
            provenance["command"] = command
        known = {"schema", "summary", "provenance", "scenes", "sweeps", "regression", "cache",
                 "scene_errors", SHARD_KEY}
        data: dict[str, Any] = {
            "schema": runs[0].get("schema", run_folder.SCHEMA_VERSION),
            "summary": run_folder.run_summary(outcomes, regression, sweep_entries,
                                              len(scene_errors)),
            "provenance": provenance,
            "scenes": entries,
            "sweeps": sweep_entries,
            # other top-level records (added by later work) are kept from the first shard
            **{k: v for k, v in runs[0].items() if k not in known},
        }
        if scene_errors:
            data["scene_errors"] = scene_errors
        if regression is not None:
            data["regression"] = regression
        cache = _merged_cache(runs)
        if cache is not None:
            data["cache"] = cache
        data["merged"] = {"shards": runs[0][SHARD_KEY]["count"]}
        (staging / "results.json").write_text(dumps(data))
        report.write_report(staging)
        run_folder._swap_in(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out_dir / "results.json"
