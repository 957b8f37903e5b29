"""``validate sweep``: speed against error over a grid of scene settings."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from validate.cli.common import (
    DEFAULT_SWEEP_OUT,
    EXIT_OK,
    cache_options,
    esc,
    make_console,
    progress_bar,
    quiet_option,
    references_for,
    retime_option,
    variant_options,
)


class _AxisAction(argparse.Action):
    """--vary and --with in command-line order (a --with belongs to the --vary before it)."""

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        items = list(getattr(namespace, "axes", None) or [])
        items.append((self.dest, values))
        namespace.axes = items


def _sweep_spec(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from validate.sweeps.spec import CommandLine, spec_from_command_line

    return spec_from_command_line(CommandLine(
        file=Path(args.file), axes=tuple(getattr(args, "axes", None) or ()),
        set=tuple(args.set), converged=tuple(args.converged), target=args.target,
        regions=args.regions, x=args.x, group=args.group, error_target=args.error_target,
        frames=args.frames, warmup=args.warmup, name=args.name))


def cmd_sweep(args: argparse.Namespace) -> int:
    from rich.table import Table

    from validate import sweeps
    from validate.sweeps import outputs as sweep_outputs

    spec = _sweep_spec(args)
    console = make_console()
    total = len(sweeps.points(spec))  # validates every point before rendering
    with progress_bar(console, args.quiet) as progress:
        task = progress.add_task(f"sweep {esc(spec.name)}", total=total)
        result = sweeps.run_sweep(spec, variant=args.variant, references=references_for(args),
                                  progress=lambda n, _total, _p: progress.update(task, completed=n),
                                  retime=args.retime)
        progress.update(task, completed=total)
    entry = sweep_outputs.write_sweep(result, args.out)
    if not args.quiet:
        regions = list(spec.regions)
        table = Table(title=f"{spec.name}: rel_mae against {spec.target} cost", show_lines=False)
        axis_cols = [a.name for a in spec.axes]
        raster = spec.target == "raster"
        cost_cols = (["triangles", "raster ms", "ref s"] if raster else ["pass s", "converged s"])
        for col in ("#", *(c.split(".")[-1] for c in axis_cols), *cost_cols,
                    *regions, "peak MB"):
            table.add_column(col, justify="right", no_wrap=True)
        pareto = set(result.analysis["pareto"])
        for i, p in enumerate(result.points):
            ref = f"{p.reference_s:.3f}" + ("=" if p.reference_reused else "")
            costs = ([str(p.triangles), f"{p.raster_ms:.3f}", ref] if raster
                     else [f"{p.measured_s:.3f}", ref])
            table.add_row(
                f"{'*' if i in pareto else ''}{i}",
                *(esc(sweeps.fmt_value(p.point.values[c])) for c in axis_cols), *costs,
                *(f"{p.metrics[r].rel_mae:.3e}" for r in regions),
                f"{p.peak_rss_bytes / 2**20:.0f}" if p.peak_rss_bytes else "-")
        console.print(table)
        console.print("*: on the Pareto front of (cost, interior rel_mae); =: the reference "
                      "rendered for an earlier point, reused")
        for line in sweep_outputs.summary_lines(result):
            console.print(esc(line))
        console.print(esc(result.provenance.get("line", "")))
    console.print(f"wrote {Path(args.out) / entry['path']} (+ csv, plots) in {result.wall_s:.1f} s")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "sweep", help="speed against error over a grid of scene settings",
        description="Vary keys of a scene (or run a sweep definition file), measure each point's "
                    "error against a converged reference and its cost; write "
                    "DIR/sweeps/NAME/sweep.json, sweep.csv and plots (docs/sweeps.md).")
    p.add_argument("file", metavar="SCENE.toml|SWEEP.toml")
    p.add_argument("--vary", action=_AxisAction, metavar="KEY=V1,V2,...", default=None,
                   help="a swept key: dotted (objects[0].segments, render.ssaa, "
                        "materials.gold.texture_filter) or bare (segments: every table that "
                        "sets it); several --vary make a grid")
    p.add_argument("--with", dest="with", action=_AxisAction, metavar="KEY=W1,W2,...",
                   default=None, help="a key varied in lockstep with the --vary before it "
                                      "(same number of values)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=V",
                   help="a value written into every point and the reference")
    p.add_argument("--converged", action="append", default=[], metavar="KEY=V",
                   help="a value written into the reference only (render.ssaa=16, "
                        "reference.spp=65536)")
    p.add_argument("--target", default=None,
                   help="'raster' (default) or a stochastic pass (ambient_occlusion) whose own "
                        "convergence is measured (the default when only reference.* varies)")
    p.add_argument("--regions", default="interior", metavar="R1,R2",
                   help="interior, highlight, elsewhere (default: interior)")
    p.add_argument("--x", default=None, metavar="KEY", help="the axis the convergence fits use")
    p.add_argument("--group", default=None, metavar="KEY", help="the axis that splits series")
    p.add_argument("--error-target", type=float, default=None, metavar="E",
                   help="rel_mae whose cost is reported (default 1e-2)")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="timed raster frames per point, median reported (default: the sweep "
                        "file's, else 10)")
    p.add_argument("--warmup", type=int, default=None, metavar="N",
                   help="untimed raster frames before them (default: the sweep file's, else 3)")
    p.add_argument("--name", default=None, help="the sweep's name (default: scene stem + keys)")
    p.add_argument("--out", default=DEFAULT_SWEEP_OUT, metavar="DIR",
                   help=f"writes DIR/sweeps/NAME/ (default: {DEFAULT_SWEEP_OUT})")
    variant_options(p)
    cache_options(p)
    retime_option(p)
    quiet_option(p, "no progress or tables")
    p.set_defaults(func=cmd_sweep, axes=None)
