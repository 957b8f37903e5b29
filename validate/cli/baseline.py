"""``validate baseline``: compare with, or accept, the metrics in the baseline.

Accepting (``--update``) stores, per scene, the judged metrics of one run and the margin their
regression check allows, measured as the spread between numeric targets: the accepted run's
records against those of the same scenes rendered under another target (``--from`` given twice,
or a run under ``--spread-target``, default this CPU at the other vector width, in a subprocess).
validate/judge/baselines.py derives the margins.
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
    DEFAULT_SCENES,
    EXIT_FAILED,
    EXIT_OK,
    baseline_options,
    cache_options,
    esc,
    load_all,
    make_console,
    print_regression,
    references_for,
    variant_options,
)
from validate.errors import ValidateError


def read_records(source: Path) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """(scene name -> baseline record, provenance) of a run's results.json."""
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
        records = {e["name"]: e["baseline_record"] for e in data["scenes"]}
    except FileNotFoundError:
        raise ValidateError(f"{source}: results file not found") from None
    except (ValueError, KeyError, TypeError) as err:
        raise ValidateError(f"{source}: not a results.json with baseline records "
                            f"({err})") from None
    return records, data.get("provenance", {})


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
    if getattr(args, "no_cache", False):
        cmd += ["--no-cache"]
    if not args.quiet:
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
    from validate.report import results
    from validate.runner import RunSettings, run_scene

    console = make_console()
    sources = [Path(f) for f in args.from_results or []]
    wanted = {s.name for s in load_all(args.scenes)} if args.scenes else None
    if sources:
        records, provenance = read_records(sources[0])
        scene_files = [Path(r["file"]) for r in records.values()]
    else:
        scenes = load_all(args.scenes or [DEFAULT_SCENES])
        settings = RunSettings(variant=args.variant, timing_frames=0,
                               reference_spp=args.reference_spp)
        references = references_for(args)
        out = []
        for scene in scenes:
            if not args.quiet:
                console.print(f"rendering {esc(scene.name)}")
            out.append(run_scene(scene, settings, references))
        records = {r.scene.name: baselines.record(r) for r in out}
        scene_files = [Path(s.file) for s in scenes]
        provenance = results.provenance(out, settings)
    if wanted is not None:
        records = {k: v for k, v in records.items() if k in wanted}
    path = Path(args.baseline) if args.baseline else baselines.default_path(scene_files)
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
        others = [read_records(_spread_run(args, files, console))[0]]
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
    p = sub.add_parser("baseline", help="compare with, or update, the accepted metrics",
                       description="Compare the scenes' current errors with the baseline (the "
                                   "accepted metrics stored in the repository), or, with "
                                   "--update, accept them. Renders the scenes (through the "
                                   "cache) unless --from names a results.json. Accepting also "
                                   "measures each metric's spread under a second numeric "
                                   "target, which sets its regression margin.")
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/; with --from: "
                        "the scenes of the results to take)")
    p.add_argument("--update", action="store_true",
                   help="write the current metrics into the baseline (the only way it changes)")
    p.add_argument("--from", dest="from_results", action="append", default=None,
                   metavar="RESULTS.json",
                   help="take the metrics from a run's results.json instead of rendering; given "
                        "again, the further runs (under other --reference-target) set the spread")
    p.add_argument("--spread-target", choices=("other-width", "native", "portable", "none"),
                   default="other-width",
                   help="with --update and one results source: the numeric target of the "
                        "second run that measures the spread (default other-width: another "
                        "machine's round-off; none: margins from the derivation only)")
    p.add_argument("--strict", action="store_true",
                   help="judge entries whose provenance fingerprint differs instead of "
                        "reporting them as not comparable")
    variant_options(p)
    p.add_argument("--reference-spp", type=int, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes")
    cache_options(p)
    baseline_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_baseline)
