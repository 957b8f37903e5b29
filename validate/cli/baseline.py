"""``validate baseline``: compare with, or accept, the metrics in the baseline."""

from __future__ import annotations

import argparse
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


def cmd_baseline(args: argparse.Namespace) -> int:
    import json

    from validate.judge import baselines
    from validate.report import results
    from validate.runner import RunSettings, run_scene

    console = make_console()
    if args.from_results:
        source = Path(args.from_results)
        try:
            data = json.loads(source.read_text(encoding="utf-8"))
            records = {e["name"]: e["baseline_record"] for e in data["scenes"]}
        except FileNotFoundError:
            raise ValidateError(f"{source}: results file not found") from None
        except (ValueError, KeyError, TypeError) as err:
            raise ValidateError(f"{source}: not a results.json with baseline records "
                                f"({err})") from None
        scene_files = [Path(r["file"]) for r in records.values()]
        provenance = data.get("provenance", {})
        if args.scenes:
            wanted = {s.name for s in load_all(args.scenes)}
            records = {k: v for k, v in records.items() if k in wanted}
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
    path = Path(args.baseline) if args.baseline else baselines.default_path(scene_files)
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
    p = sub.add_parser("baseline", help="compare with, or update, the accepted metrics",
                       description="Compare the scenes' current errors with the baseline (the "
                                   "accepted metrics stored in the repository), or, with "
                                   "--update, accept them. Renders the scenes (through the "
                                   "cache) unless --from names a results.json.")
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")
    p.add_argument("--update", action="store_true",
                   help="write the current metrics into the baseline (the only way it changes)")
    p.add_argument("--from", dest="from_results", default=None, metavar="RESULTS.json",
                   help="take the metrics from a run's results.json instead of rendering")
    variant_options(p)
    p.add_argument("--reference-spp", type=int, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes")
    cache_options(p)
    baseline_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_baseline)
