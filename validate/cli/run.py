"""``validate run``: render, compare and report every scene (the main job)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from validate.cli.common import (
    DEFAULT_OUT,
    DEFAULT_SCENES,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_TOO_NOISY,
    baseline_options,
    baseline_path,
    cache_options,
    cache_summary,
    esc,
    load_all,
    make_console,
    print_regression,
    references_for,
    renderer_options,
    renderer_under_test,
)
from validate.errors import ValidateError


def cmd_run(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from validate import sweeps
    from validate.judge import baselines
    from validate.report import results
    from validate.runner import RunSettings, run_scene

    scenes = load_all(args.scenes or [DEFAULT_SCENES])
    renderer = renderer_under_test(args)
    sweep_specs = ([] if args.no_sweeps else
                   [sweeps.load_sweep(f) for f in sweeps.discover(args.scenes or [DEFAULT_SCENES])])
    sweep_names: dict[str, str] = {}
    for spec in sweep_specs:
        if spec.name in sweep_names:
            from validate.errors import SweepError

            raise SweepError(spec.file, "name", f"{spec.name!r} is also the name of "
                                                f"{sweep_names[spec.name]}")
        sweep_names[spec.name] = spec.file
    settings = RunSettings(variant=args.variant, timing_frames=args.frames,
                           reference_spp=args.reference_spp, renderer=renderer)
    references = references_for(args)
    console = make_console()
    out = []
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), console=console, transient=False,
                  disable=args.quiet) as progress:
        task = progress.add_task("rendering", total=len(scenes))
        for scene in scenes:
            progress.update(task, description=f"{esc(scene.name):<36}")
            r = run_scene(scene, settings, references)
            out.append(r)
            progress.advance(task)
            if not args.quiet:
                status = {"pass": "[green]pass[/]", "fail": "[red]FAIL[/]",
                          "not_applicable": "[blue]n/a[/]"}.get(r.status,
                                                                "[yellow]too noisy[/]")
                metric = (f"rel_mae {r.metrics.rel_mae:.2e} max_rel {r.metrics.max_rel:.2e}"
                          if r.metrics else r.error.splitlines()[0] if r.error else "")
                timing = ("" if r.raster is None else
                          f"  raster {r.raster.timing.median_ms:.2f} ms  reference "
                          f"{r.reference_s:.2f} s")
                progress.console.print(f"{status} {esc(scene.name):<36} {esc(metric)}{timing}")
                for reason in r.verdict.reasons:
                    progress.console.print(f"      [red]{esc(reason)}[/]")
                for reason in r.verdict.too_noisy:
                    progress.console.print(f"      [yellow]{esc(reason)}[/]")
                if r.not_applicable:
                    progress.console.print(f"      [blue]not applicable: "
                                           f"{esc(r.not_applicable)}[/]")
                for finding in r.diagnosis[:3]:
                    progress.console.print(f"      [magenta]diagnosis: {esc(finding['summary'])}[/]")
        sweep_out = _run_sweeps(sweep_specs, args, progress, references)
    extra: dict = {}  # type: ignore[type-arg]
    regressed = 0
    if renderer is not None:
        # the baseline holds rt_shading's accepted metrics: it does not judge another renderer
        extra["renderer"] = renderer.describe()
    if not args.no_baseline and renderer is None:
        path_b = baseline_path(args, scenes)
        regression = baselines.compare(baselines.load(path_b), path_b,
                                       {r.scene.name: baselines.record(r) for r in out})
        extra["regression"] = regression
        regressed = regression["summary"]["regressed"]
        if not args.quiet:
            print_regression(console, regression)
    cache = cache_summary(references)
    if cache is not None:
        extra["cache"] = cache
        if not args.quiet:
            console.print(f"reference cache {esc(cache['dir'])}: {cache['hits']} hits, "
                          f"{cache['rendered']} rendered, {cache['corrupt']} corrupt")
    path = results.write_run(args.out, out, settings, extra, sweeps=sweep_out)
    failed = sum(r.status == "fail" for r in out)
    noisy = sum(r.status == "too_noisy" for r in out)
    inapplicable = sum(r.status == "not_applicable" for r in out)
    sweeps_failed = sum(isinstance(s, sweeps.SweepFailure) for s in sweep_out)
    console.print(f"{len(out) - failed - noisy - inapplicable}/{len(out)} scenes passed"
                  + (f", {noisy} too noisy to decide" if noisy else "")
                  + (f", {inapplicable} not applicable" if inapplicable else "")
                  + (f", {regressed} regressed" if regressed else "")
                  + (f"; {len(sweep_out) - sweeps_failed}/{len(sweep_out)} sweeps ran"
                     if sweep_out else "")
                  + f"; wrote {path} and {Path(args.out) / 'index.html'}")
    if failed or regressed or sweeps_failed:
        return EXIT_FAILED
    return EXIT_TOO_NOISY if noisy else EXIT_OK


def _run_sweeps(specs: Sequence, args: argparse.Namespace, progress,  # type: ignore[no-untyped-def, type-arg]
                references) -> list:  # type: ignore[type-arg]
    """Run ``validate run``'s sweeps (their converged references through the run's reference
    source, so the cache serves them); an error in one is reported and the others still run."""
    import traceback

    from validate import sweeps

    out: list = []  # type: ignore[type-arg]
    if not specs:
        return out
    task = progress.add_task("sweeps", total=len(specs))
    for spec in specs:
        progress.update(task, description=f"sweep {esc(spec.name):<30}")
        try:
            r = sweeps.run_sweep(spec, variant=args.variant, references=references)
            out.append(r)
            if not args.quiet:
                progress.console.print(f"[green]swept[/] {esc(spec.name):<36} "
                                       f"{len(r.points)} points in {r.wall_s:.1f} s")
        except ValidateError as err:
            out.append(sweeps.SweepFailure(spec.name, spec.file, str(err)))
            progress.console.print(f"[red]SWEEP FAILED[/] {esc(spec.name)}: {esc(err)}")
        except Exception as err:  # a bug: report it, keep the run going
            text = f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=6)}"
            out.append(sweeps.SweepFailure(spec.name, spec.file, text))
            progress.console.print(f"[red]SWEEP FAILED[/] {esc(spec.name)}: {esc(text)}")
        progress.advance(task)
    return out


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="render, compare and report every scene (the main job)",
                       description="Render each scene with both renderers, compare them, write "
                                   "DIR/results.json, the EXR images and DIR/index.html. Exit "
                                   "status 0 only when every scene passes.")
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"output folder, replaced atomically (default: {DEFAULT_OUT})")
    p.add_argument("--variant", default=None,
                   help="Mitsuba variant (default: llvm_ad_rgb if usable, else scalar_rgb)")
    p.add_argument("--frames", type=int, default=10, metavar="N",
                   help="timed raster frames per scene; the median is reported (default 10)")
    p.add_argument("--reference-spp", type=int, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes (ambient occlusion)")
    renderer_options(p)
    cache_options(p)
    baseline_options(p)
    p.add_argument("--no-baseline", action="store_true",
                   help="do not compare with the baseline")
    p.add_argument("--no-sweeps", action="store_true",
                   help="skip the default sweeps (DIR/sweeps/*.toml of each scene folder)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_run)
