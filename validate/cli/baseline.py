"""``validate baseline``: compare a run's results with, or accept them into, the baseline.

The baseline accepts exactly the reviewed results, never a re-render: the metrics come from a
run's results.json (``--from``, default ``reports/latest/results.json``, the folder
``validate run`` writes by default), which is the run its report showed. The command says which
run it read. The report offers, per failing or regressed scene, the command that accepts it:
``validate baseline --update --from RESULTS SCENE``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from validate.cli.common import (
    DEFAULT_OUT,
    EXIT_FAILED,
    EXIT_OK,
    baseline_options,
    esc,
    make_console,
    print_regression,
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
    except (ValueError, KeyError, TypeError) as err:
        raise ValidateError(f"{source}: not a results.json with baseline records "
                            f"({err})") from None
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


def cmd_baseline(args: argparse.Namespace) -> int:
    from validate.judge import baselines

    console = make_console()
    source = Path(args.from_results)
    records, provenance = read_records(source)
    scene_files = [Path(r["file"]) for r in records.values()]
    records = select(records, args.scenes, source)
    path = Path(args.baseline) if args.baseline else baselines.default_path(scene_files)
    console.print(f"metrics of {len(records)} scene(s) from {esc(source)} (run of "
                  f"{esc(provenance.get('created', '?'))}); baseline {esc(path)}")
    previous = baselines.load(path)
    if args.update:
        keep = {"versions", "gl", "mitsuba", "host", "platform"}
        data_b = baselines.build(records, path, {k: v for k, v in provenance.items() if k in keep},
                                 previous)
        baselines.write(path, data_b)
        console.print(f"wrote {len(records)} scene(s) to {esc(path)} "
                      f"({len(data_b['scenes'])} in all)")
        return EXIT_OK
    regression = baselines.compare(previous, path, records)
    print_regression(console, regression)
    return EXIT_FAILED if regression["summary"]["regressed"] else EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("baseline", help="compare a run with, or accept it into, the baseline",
                       description="Compare the errors of a run (its results.json) with the "
                                   "baseline (the accepted metrics stored beside the scenes), "
                                   "or, with --update, accept them. Nothing is rendered: the "
                                   "baseline takes exactly the results that were reviewed.")
    p.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="scene names, or scene files or folders (default: every scene of "
                        "the run)")
    p.add_argument("--update", action="store_true",
                   help="write the run's metrics into the baseline (the only way it changes)")
    p.add_argument("--from", dest="from_results", default=DEFAULT_RESULTS,
                   metavar="RESULTS.json",
                   help=f"the run's results.json (default: {DEFAULT_RESULTS})")
    baseline_options(p)
    p.set_defaults(func=cmd_baseline)
