"""``validate merge``: the run folders of ``validate run --shard K/N`` put back into one run
folder (results.json, images, sweeps, report), as one whole run would have written it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from validate.cli.common import DEFAULT_OUT, esc, make_console


def cmd_merge(args: argparse.Namespace) -> int:
    from validate.report.merge import merge_runs

    path = merge_runs(args.folders, args.out, command=" ".join(
        [Path(sys.argv[0]).name, *sys.argv[1:]]), baseline=args.baseline)
    data = json.loads(path.read_text())
    summary, errors = data["summary"], data.get("scene_errors") or []
    code = int(summary["exit_code"])
    make_console().print(
        f"{summary['verdict'].upper().replace('_', ' ')}: {summary['passed']}/"
        f"{summary['scenes']} scenes passed"
        + (f", {summary['regressed']} regressed" if summary["regressed"] else "")
        + (f", {len(errors)} scene file(s) did not load" if errors else "")
        + (f"; {summary['sweeps'] - summary['sweeps_failed']}/{summary['sweeps']} sweeps ran"
           if summary["sweeps"] else "")
        + f"; merged {len(args.folders)} shards into {esc(path)} and "
          f"{esc(Path(args.out) / 'index.html')} (exit {code})")
    return code


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "merge", help="merge the run folders of `validate run --shard K/N` into one",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Merge the N run folders of `validate run --shard K/N` (one per shard, "
                    "every shard once) into one run folder: results.json (the summary and the "
                    "comparison with the baseline recomputed over every scene), the images, "
                    "the sweeps and index.html.",
        epilog="""exit status: the merged run's, as `validate run` without --shard would have
exited (0 pass, 1 fail or regressed, 2 a scene's error or a scene file that did not load,
3 too noisy); 2 also when the folders are not the shards of one run (a shard missing or given
twice, other scene lists or scene files, another baseline, renderer, variant, --reference-spp
or --reference-target) or --out is
or holds one of them; nothing is written then.""")
    p.add_argument("folders", nargs="+", metavar="DIR",
                   help="the shards' run folders (any order)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"output folder, replaced atomically (default: {DEFAULT_OUT})")
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="the baseline to compare with (default: the one the shards used, by "
                        "the path they recorded)")
    p.set_defaults(func=cmd_merge)
