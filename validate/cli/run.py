"""``validate run``: render, compare and report every scene (the main job)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from validate.cli.common import (
    DEFAULT_OUT,
    DEFAULT_SCENES,
    SceneFilesError,
    baseline_options,
    baseline_path,
    cache_options,
    cache_summary,
    esc,
    load_each,
    make_console,
    nonneg_int,
    print_regression,
    print_scene_errors,
    quiet_option,
    reference_spp_option,
    references_for,
    renderer_options,
    renderer_under_test,
    retime_option,
    scene_arguments,
    unjudgeable,
    variant_options,
)
from validate.errors import ValidateError


def cmd_run(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from validate import sweeps
    from validate.judge import baselines
    from validate.report import results
    from validate.runner import RunSettings, run_verdict

    console = make_console()
    _check_out_folder(Path(args.out), args.scenes or [DEFAULT_SCENES])
    # Every scene file that does not load is named. Bad input leaves no partial output: by
    # default nothing is rendered and the previous report stays as it was; with --keep-going
    # the others run, results.json lists the broken files ("scene_errors") and the run exits 2.
    scenes, scene_errors = load_each(args.scenes or [DEFAULT_SCENES])
    # an approximate scene without its expected error could only fail, after rendering: it is
    # a scene file that cannot be judged, refused with the others
    unbounded = unjudgeable(scenes)
    scenes = [s for s in scenes if s.file not in {e.file for e in unbounded}]
    scene_errors += unbounded
    if scene_errors and not (args.keep_going and scenes):
        if len(scene_errors) == 1:
            raise scene_errors[0]
        raise SceneFilesError(scene_errors)
    renderer = renderer_under_test(args)  # a user's shader is compiled before anything renders
    print_scene_errors(console, scene_errors)
    from validate.scene.energy import energy_warnings

    for scene in scenes:  # accepted (a scene may mean it), but said
        for warning in energy_warnings(scene):
            console.print(f"[yellow]warning:[/] {esc(warning)}")
    sweep_specs = ([] if args.no_sweeps else
                   [sweeps.load_sweep(f) for f in sweeps.discover(args.scenes or [DEFAULT_SCENES])])
    sweep_names: dict[str, str] = {}
    for spec in sweep_specs:
        if spec.name in sweep_names:
            from validate.errors import SweepError

            raise SweepError(spec.file, "name", f"{spec.name!r} is also the name of "
                                                f"{sweep_names[spec.name]}")
        sweep_names[spec.name] = spec.file
    shard_record = None
    whole_run = scenes  # the baseline's default folder is the whole run's, whatever the shard
    if args.shard:
        from validate.shards import input_digests, parse_shard

        shard = parse_shard(args.shard)
        all_scenes = [s.name for s in scenes]
        all_sweeps = [s.name for s in sweep_specs]
        inputs = input_digests(scenes, sweep_specs)  # every scene's, not only this shard's
        scenes = [scenes[i] for i in shard.select(all_scenes)]
        sweep_specs = [sweep_specs[i] for i in shard.select(all_sweeps)]
        shard_record = {"index": shard.index, "count": shard.count, "scenes": all_scenes,
                        "sweeps": all_sweeps, "baseline": None, "code": baselines.code_digest(),
                        "inputs": inputs}
    settings = RunSettings(variant=args.variant, timing_frames=args.frames,
                           reference_spp=args.reference_spp, renderer=renderer)
    from validate.jobs import RunJobs, default_jobs

    jobs = getattr(args, "jobs", None)
    jobs = default_jobs(settings) if jobs is None else jobs  # a bad $VALIDATE_JOBS: before
    # a baseline that does not load is bad input: said before anything renders, not after
    path_b = baseline_data = None
    if not args.no_baseline and renderer is None:
        path_b = baseline_path(args, whole_run)
        baseline_data = baselines.load(path_b)
    references = references_for(args)  # the cache is opened (made)
    out = []
    # the run folder is staged from the start: each scene's and sweep's files are written into
    # it as the item finishes (by its worker); results.json and the page last, then the swap
    with results.RunFolder(args.out, [s.name for s in scenes], args.exrs) as folder:
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=console, transient=False,
                      disable=args.quiet) as progress, \
                RunJobs(scenes, sweep_specs, settings, references, jobs=jobs,
                        retime=args.retime, folder=folder) as work:
            task = progress.add_task("rendering", total=len(scenes))
            for scene, r in zip(scenes, work.scenes(), strict=True):
                progress.update(task, description=f"{esc(scene.name):<36}")
                out.append(r)
                progress.advance(task)
                if not args.quiet:
                    _print_scene(progress.console, r)
            sweep_out = _collect_sweeps(sweep_specs, work, args, progress)
        extra: dict = {}  # type: ignore[type-arg]
        if scene_errors:
            extra["scene_errors"] = [{"file": e.file, "key": e.key, "message": e.message}
                                     for e in scene_errors]
        regressed = 0
        if renderer is not None:
            # the baseline holds rt_shading's accepted metrics: it does not judge another renderer
            extra["renderer"] = renderer.describe()
        if path_b is not None:
            if shard_record is not None:
                shard_record["baseline"] = {"path": _portable(path_b), "strict": bool(args.strict)}
            regression = baselines.compare(baseline_data, path_b,
                                           {r.scene.name: baselines.record(r) for r in out},
                                           strict=args.strict)
            extra["regression"] = regression
            regressed = regression["summary"]["regressed"]
            if not args.quiet:
                print_regression(console, regression)
        if shard_record is not None:
            extra["shard"] = shard_record
        cache = cache_summary(references)
        if cache is not None:
            extra["cache"] = cache
            if not args.quiet:
                console.print(f"reference cache {esc(cache['dir'])}: {cache['hits']} hits, "
                              f"{cache['rendered']} rendered, {cache['corrupt']} corrupt")
        path = folder.finish(out, settings, extra, sweep_out, work.files, work.sweep_entries)
        failed = sum(r.status == "fail" for r in out)
        noisy = sum(r.status == "too_noisy" for r in out)
        inapplicable = sum(r.status == "not_applicable" for r in out)
        sweeps_failed = sum(isinstance(s, sweeps.SweepFailure) for s in sweep_out)
        verdict, code = run_verdict(out, regressed, sweeps_failed, len(scene_errors))
        if out and inapplicable == len(out):
            # not applicable changes no exit status (docs/own-shaders.md), but a run that
            # judged nothing must not read as a plain pass
            console.print(f"[yellow]warning: no scene was judged: all {len(out)} are not "
                          "applicable to this renderer (reasons above)[/]")
        console.print(f"{verdict.upper().replace('_', ' ')}: "
                      f"{len(out) - failed - noisy - inapplicable}/{len(out)} scenes passed"
                      + (f", {noisy} too noisy to decide" if noisy else "")
                      + (f", {inapplicable} not applicable" if inapplicable else "")
                      + (f", {regressed} regressed" if regressed else "")
                      + (f", {len(scene_errors)} scene file(s) did not load" if scene_errors
                         else "")
                      + (f"; {len(sweep_out) - sweeps_failed}/{len(sweep_out)} sweeps ran"
                         if sweep_out else "")
                      + f"; wrote {path} and {Path(args.out) / 'index.html'} (exit {code})")
        return code


def _check_out_folder(out: Path, inputs: Sequence[str]) -> None:
    """Refuse an ``--out`` that is a scene folder given, or holds a scene file or folder given:
    the run folder replaces ``--out`` whole, which would delete the scenes (``validate run
    scenes --out scenes``)."""
    from validate.report.results import check_replaceable

    target = out.resolve()
    for given in inputs:
        path = Path(given).resolve()
        if path == target or target in path.parents:
            raise ValidateError(f"--out {out}: " + ("is" if path == target else "holds")
                                + f" the scenes {given}; the run folder replaces --out, which "
                                  "would delete them: write it elsewhere")
    check_replaceable(out)  # before any scene is read or rendered


def _portable(path: Path) -> str:
    """``path`` relative to the working directory when it lies below it (the shards of a CI
    matrix run in checkouts at different places; ``validate merge`` runs in another)."""
    try:
        return Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def _print_scene(console, r) -> None:  # type: ignore[no-untyped-def]
    status = {"pass": "[green]pass[/]", "fail": "[red]FAIL[/]",
              "not_applicable": "[blue]n/a[/]"}.get(r.status, "[yellow]too noisy[/]")
    # a quality warning passes (exit 0) but is not a plain pass: say so, as results.json's
    # verdict and the report do (a black reference, a bound nearly used up, an approximation
    # passing only under its relaxed bounds)
    judgement = r.judgement if r.status == "pass" and r.metrics is not None else None
    warned = judgement is not None and judgement.verdict == "warn"
    if warned:
        status = "[yellow]warn[/]"
    metric = (f"rel_mae {r.metrics.rel_mae:.2e} max_rel {r.metrics.max_rel:.2e}"
              if r.metrics else r.error.splitlines()[0] if r.error else "")
    # a reference read from the cache took no time in this run: say so rather than "0.00 s"
    from_cache = r.passes and all(p.cached for p in r.passes.values()) and r.reference_s == 0.0
    reference = "reference cached" if from_cache else f"reference {r.reference_s:.2f} s"
    timing = ("" if r.raster is None else
              f"  raster {r.raster.timing.median_ms:.2f} ms  {reference}")
    console.print(f"{status} {esc(r.scene.name):<36} {esc(metric)}{timing}")
    if warned:
        console.print(f"      [yellow]{esc(judgement.why)}[/]")
    for reason in r.verdict.reasons:
        console.print(f"      [red]{esc(reason)}[/]")
    for reason in r.verdict.too_noisy:
        console.print(f"      [yellow]{esc(reason)}[/]")
    if r.not_applicable:
        console.print(f"      [blue]not applicable: {esc(r.not_applicable)}[/]")
    for finding in r.diagnosis[:3]:
        console.print(f"      [magenta]diagnosis: {esc(finding['summary'])}[/]")


def _collect_sweeps(specs: Sequence, work, args: argparse.Namespace,  # type: ignore[no-untyped-def, type-arg]
                    progress) -> list:  # type: ignore[no-untyped-def, type-arg]
    """``validate run``'s sweeps (their converged references through the run's reference
    source, so the cache serves them; run by ``work``, a ``validate.jobs.RunJobs``, beside the
    scenes); an error in one is reported and the others still run."""
    from validate import sweeps

    out: list = []  # type: ignore[type-arg]
    if not specs:
        return out
    task = progress.add_task("sweeps", total=len(specs))
    for spec, outcome in zip(specs, work.sweeps(), strict=True):
        progress.update(task, description=f"sweep {esc(spec.name):<30}")
        if outcome.error:
            out.append(sweeps.SweepFailure(spec.name, spec.file, outcome.error))
            progress.console.print(f"[red]SWEEP FAILED[/] {esc(spec.name)}: {esc(outcome.error)}")
        else:
            r = outcome.result
            out.append(r)
            if not args.quiet:
                progress.console.print(f"[green]swept[/] {esc(spec.name):<36} "
                                       f"{len(r.points)} points in {r.wall_s:.1f} s")
        progress.advance(task)
    return out


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "run", help="render, compare and report every scene (the main job)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Render each scene with both renderers, compare them, write DIR/results.json "
                    "(its summary records the verdict and the exit status), the EXR images and "
                    "DIR/index.html.",
        epilog="""exit status (results.json summary.verdict in brackets):
  0  [pass]       every scene passed, no scene regressed against the baseline, every sweep ran
  1  [fail]       a scene failed its bounds (or its expected deviations), or a sweep could not run
  1  [regressed]  no scene failed, but one regressed against the baseline (entries whose
                  provenance differs are 'not comparable', not regressions, unless --strict)
  2  [error]      a scene could not be rendered or judged (an error inside it, in results.json),
                  or, with --keep-going, a scene file did not load (the others ran)
  2               bad input before anything ran: an invalid scene or sweep file, a bad option, an
                  unusable Mitsuba variant (nothing is written then)
  3  [too_noisy]  nothing failed or regressed, but a stochastic reference was too noisy to
                  decide (raise its [reference] spp)""")
    scene_arguments(p)
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"output folder, replaced atomically (default: {DEFAULT_OUT}); "
                        "refused when it is or holds a scene file or folder given, or "
                        "exists and is neither empty nor a run folder (no results.json)")
    variant_options(p)
    p.add_argument("--frames", type=nonneg_int, default=10, metavar="N",
                   help="timed raster frames per scene; the median is reported (default 10)")
    reference_spp_option(p)
    renderer_options(p)
    cache_options(p)
    retime_option(p)
    baseline_options(p)
    p.add_argument("--no-baseline", action="store_true",
                   help="do not compare with the baseline")
    p.add_argument("--strict", action="store_true",
                   help="judge baseline entries whose provenance fingerprint differs (another "
                        "GL driver, Mitsuba or reference target) instead of reporting them as "
                        "not comparable")
    p.add_argument("--keep-going", action="store_true",
                   help="when scene files do not load, run the others and list the broken "
                        "files in the report (exit 2); default: name them all and stop "
                        "before rendering anything")
    p.add_argument("--exrs", choices=("failed", "main", "all", "none"), default="failed",
                   help="which float32 EXRs the run folder keeps (the page shows half-float "
                        "view data and PNGs, never an EXR): failed (default) raster.exr and "
                        "reference.exr of each scene that did not pass; main: those of every "
                        "scene; all: also each deviation pass and the FLIP map; none")
    p.add_argument("--no-sweeps", action="store_true",
                   help="skip the default sweeps (DIR/sweeps/*.toml of each scene folder)")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="run only shard K of N: the scenes and the sweeps, sorted by name, "
                        "dealt round-robin (`validate merge` puts the N run folders back "
                        "together; docs/ci.md)")
    p.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                   help="scenes and sweeps run in N worker processes at once, results in the "
                        "same order (default: $VALIDATE_JOBS, else auto: one per CPU, 1 "
                        "with --renderer-cmd); "
                        "--jobs 1 runs them one after another in this process, for timings "
                        "to quote")
    quiet_option(p)
    p.set_defaults(func=cmd_run)


def _jobs(text: str) -> int | None:
    from validate.jobs import parse_jobs

    try:
        return parse_jobs(text)
    except ValidateError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
