"""``validate baseline``: compare a run's results with, or accept them into, the baseline.

The baseline accepts exactly the reviewed results, never a re-render: the metrics come from a
run's results.json (``--from``, default ``reports/latest/results.json``, the folder
``validate run`` writes by default), which is the run its report showed. The command says which
run it read. The report offers, per failing or regressed scene, the command that accepts it:
``validate baseline --update --from RESULTS SCENE``.

Accepting also stores, per metric, the margin its regression check allows, measured as the
spread between numeric targets: the accepted records against those of the same scenes under
another target (a second ``--from``, or a run under ``--spread-target``, default another
machine's round-off, in a subprocess: a render of the OTHER target only).
validate/judge/baselines.py derives the margins.

The default baseline is baseline.json beside the run's scene files, which results.json names as
``validate run`` was given them (relative to its working directory): when they are not found
from here, the command refuses to guess (exit 2) unless ``--baseline`` names the file.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from validate.cli.common import (
    DEFAULT_OUT,
    EXIT_FAILED,
    EXIT_OK,
    esc,
    make_console,
    print_regression,
    variant_options,
)
from validate.errors import ValidateError

DEFAULT_RESULTS = f"{DEFAULT_OUT}/results.json"


def read_records(source: Path) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """``(scene name -> baseline record, provenance)`` of a run's results.json."""
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
        records = {e["name"]: e["baseline_record"] for e in data["scenes"]}
    except FileNotFoundError:
        raise ValidateError(f"{source}: results file not found (run `validate run` first, "
                            "or name one with --from)") from None
    except IsADirectoryError:
        hint = (f": name its results.json, --from {source / 'results.json'}"
                if (source / "results.json").is_file() else "")
        raise ValidateError(f"{source}: --from: is a folder, not a results.json{hint}") from None
    except OSError as err:
        raise ValidateError(f"{source}: cannot read the results file ({err.strerror or err})"
                            ) from None
    except (ValueError, KeyError, TypeError) as err:
        raise ValidateError(f"{source}: not a results.json with baseline records "
                            f"({err})") from None
    renderer = data.get("renderer")
    if isinstance(renderer, dict):  # validate run --shader / --renderer-cmd
        what = renderer.get("fragment") or renderer.get("command") or "?"
        raise ValidateError(f"{source}: a run of a renderer under test ({renderer.get('kind')} "
                            f"{what}): the baseline holds rt_shading's metrics, not another "
                            "renderer's")
    provenance = data.get("provenance") if isinstance(data.get("provenance"), dict) else {}
    return records, provenance


def select(records: dict[str, dict[str, Any]], wanted: list[str], source: Path
           ) -> dict[str, dict[str, Any]]:
    """The records named by ``wanted``: scene names, or scene files / folders (their names)."""
    if not wanted:
        return records
    from validate.cli.common import load_all

    names: list[str] = []
    paths = [w for w in wanted if Path(w).exists()]
    names.extend(s.name for s in (load_all(paths) if paths else []))
    names.extend(w for w in wanted if not Path(w).exists())
    missing = [n for n in names if n not in records]
    if missing:
        raise ValidateError(f"{source}: scenes: no results for {', '.join(missing)} (the run "
                            f"has {', '.join(sorted(records)) or 'none'})")
    return {n: records[n] for n in names}


def _check_scene_files(files: list[Path], source: Path) -> None:
    """The default baseline lies beside the run's scene files, which results.json names as
    ``validate run`` was given them (relative to its working directory): refuse to guess it
    when they are not found from here (another working directory, scenes moved since), which
    would compare with, or write, a baseline.json in an unrelated folder."""
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise ValidateError(
            f"{source}: {len(missing)} of the run's {len(files)} scene file(s) are not found "
            f"from {Path.cwd()} (e.g. {missing[0]}): the baseline's folder is theirs. Run "
            "`validate baseline` in the folder `validate run` ran in, or name the baseline "
            "with --baseline FILE")


def _spread_run(args: argparse.Namespace, files: list[Path], console: Any) -> Path:
    """Run the scenes under ``args.spread_target`` in a subprocess (the target is fixed per
    process); returns its results.json."""
    out = Path(tempfile.mkdtemp(prefix="validate-spread-")) / "run"
    cmd = [sys.executable, "-m", "validate.cli", "run", *map(str, files), "--out", str(out),
           "--reference-target", args.spread_target, "--no-baseline", "--no-sweeps", "-q",
           "--frames", "0"]
    if args.variant:
        cmd += ["--variant", args.variant]
    if args.cache_dir:
        cmd += ["--cache-dir", args.cache_dir]
    console.print(f"measuring the spread: the scenes under --reference-target "
                  f"{args.spread_target}")
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    results = out / "results.json"
    if not results.is_file():
        tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
        raise ValidateError(f"the spread run under {args.spread_target} wrote no results "
                            f"(exit {proc.returncode}): {tail}")
    return results


def cmd_baseline(args: argparse.Namespace) -> int:
    from validate.judge import baselines

    console = make_console()
    sources = [Path(f) for f in args.from_results or [DEFAULT_RESULTS]]
    source = sources[0]
    records, provenance = read_records(source)
    scene_files = [Path(r["file"]) for r in records.values()]
    records = select(records, args.scenes, source)
    if args.update and not records:
        raise ValidateError(f"{source}: the run has no scene results: nothing to accept")
    if not args.baseline:
        _check_scene_files(scene_files, source)
    path = Path(args.baseline) if args.baseline else baselines.default_path(scene_files)
    console.print(f"metrics of {len(records)} scene(s) from {esc(source)} (run of "
                  f"{esc(provenance.get('created', '?'))}); baseline {esc(path)}")
    try:
        previous = baselines.load(path)
    except baselines.BaselineError as err:
        if not (args.update and baselines.older_format(path)):
            raise
        console.print(f"[yellow]replacing an older baseline:[/] {esc(err)}")
        previous = None
    if not args.update:
        regression = baselines.compare(previous, path, records, strict=args.strict)
        print_regression(console, regression)
        return EXIT_FAILED if regression["summary"]["regressed"] else EXIT_OK
    others = [read_records(s)[0] for s in sources[1:]]
    if not others and args.spread_target != "none":
        files = [Path(r["file"]) for r in records.values()]
        try:
            others = [read_records(_spread_run(args, files, console))[0]]
        except ValidateError as err:  # the reviewed records are still accepted, as they are
            console.print(f"[yellow]warning:[/] no spread measured, the margins are the float32 "
                          f"derivation's: {esc(err)}")
    if others:
        records = {name: baselines.with_spread(rec, [o[name] for o in others if name in o])
                   for name, rec in records.items()}
    keep = {"versions", "gl", "mitsuba", "host", "platform"}
    data_b = baselines.build(records, path, {k: v for k, v in provenance.items() if k in keep},
                             previous)
    baselines.write(path, data_b)
    how = (f"margins from the spread against {len(others)} other target(s)" if others
           else "margins from the float32 derivation only (no spread measured)")
    console.print(f"wrote {len(records)} scene(s) to {esc(path)} "
                  f"({len(data_b['scenes'])} in all; {how})")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("baseline", help="compare a run with, or accept it into, the baseline",
                       description="Compare the errors of a run (its results.json) with the "
                                   "baseline (the accepted metrics stored beside the scenes), "
                                   "or, with --update, accept them. What is accepted is never "
                                   "re-rendered: the baseline takes exactly the results that "
                                   "were reviewed; accepting also runs the scenes under a "
                                   "second numeric target (--spread-target; none to skip) to "
                                   "measure each metric's spread, which sets its margin.")
    p.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="scene names, or scene files or folders (default: every scene of "
                        "the run)")
    p.add_argument("--update", action="store_true",
                   help="write the run's metrics into the baseline (the only way it changes)")
    p.add_argument("--from", dest="from_results", action="append", default=None,
                   metavar="RESULTS.json",
                   help=f"the run's results.json (default: {DEFAULT_RESULTS}); given again, "
                        "the further runs (made under another --reference-target) set the "
                        "spread when accepting")
    p.add_argument("--spread-target", choices=("other-width", "native", "portable", "none"),
                   default="other-width",
                   help="with --update and one --from: the numeric target of the second run "
                        "that measures the spread (default other-width: another machine's "
                        "round-off; none: margins from the derivation only)")
    p.add_argument("--strict", action="store_true",
                   help="judge entries whose provenance fingerprint differs instead of "
                        "reporting them as not comparable")
    variant_options(p, "Mitsuba variant of the spread run")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="reference cache folder of the spread run")
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="baseline file (default: baseline.json in the folder of the run's "
                        "scene files, as results.json names them: run the command where "
                        "`validate run` ran, or name the file)")
    p.set_defaults(func=cmd_baseline)
