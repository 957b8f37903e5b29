"""The ``validate`` command line. Only this module prints for the user and chooses exit codes.

Exit codes of ``run``: 0 every scene passed and nothing regressed against the baseline; 1 some
scene failed or regressed; 2 bad input or an error; 3 no scene failed or regressed, but some
stochastic reference was too noisy to decide (raise its ``[reference] spp``).
``baseline`` (without ``--update``) exits 1 when a scene regressed; ``refs --verify`` exits 1
when a cache entry is corrupt.
Exit codes of ``compare`` (idiff's): 0 pass, 1 warn, 2 fail, 3 size or channel mismatch,
4 an input could not be read (or the arguments are invalid).
"""

from __future__ import annotations

import argparse
import logging
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from validate.errors import ValidateError

if TYPE_CHECKING:
    from validate.judge.imagecompare import ImageComparison

DEFAULT_SCENES = "reference_scenes"
DEFAULT_OUT = "reports/latest"
DEFAULT_SWEEP_OUT = "reports"

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_ERROR = 2
EXIT_TOO_NOISY = 3

COMPARE_EXIT = {"pass": 0, "warn": 1, "fail": 2}
COMPARE_EXIT_MISMATCH = 3
COMPARE_EXIT_UNREADABLE = 4


class UsageError(Exception):
    """A command line argparse rejected (raised instead of argparse's exit(2))."""

    def __init__(self, parser: argparse.ArgumentParser, message: str) -> None:
        super().__init__(message)
        self.parser = parser


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(self, message)


def _esc(text: object) -> str:
    """Escape rich markup in user-provided text (scene names, messages with [brackets])."""
    from rich.markup import escape

    return escape(str(text))


def _console():  # type: ignore[no-untyped-def]
    from rich.console import Console

    return Console(stderr=True, highlight=False, soft_wrap=True)


def _load_all(paths: Sequence[str]) -> list:  # type: ignore[type-arg]
    """Load every scene first: a bad file stops the run before anything is rendered."""
    from validate.errors import SceneError
    from validate.scene.loader import load_scene, scene_files

    files = scene_files(paths)
    if not files:
        raise SceneError(", ".join(paths), "", "no scene files (*.toml) found")
    scenes = [load_scene(f) for f in files]
    names: dict[str, str] = {}
    for s in scenes:
        if s.name in names:
            raise SceneError(s.file, "name", f"{s.name!r} is also the name of {names[s.name]}")
        names[s.name] = s.file
    return scenes


def _references(args: argparse.Namespace, update: bool = False):  # type: ignore[no-untyped-def]
    """The reference cache (or, with --no-cache, direct renders)."""
    from validate.runner import DirectReferences

    if getattr(args, "no_cache", False):
        return DirectReferences(args.variant)
    from validate.reference.cache import ReferenceCache

    return ReferenceCache.open(args.cache_dir, variant=args.variant, update=update)


def _cache_summary(references) -> dict | None:  # type: ignore[no-untyped-def,type-arg]
    from validate.reference.cache import ReferenceCache

    if not isinstance(references, ReferenceCache):
        return None
    return {"dir": str(references.folder), **references.stats.to_dict(),
            "messages": list(references.messages)}


def _baseline_path(args: argparse.Namespace, scenes: list) -> Path:  # type: ignore[type-arg]
    from validate.judge import baselines

    if args.baseline:
        return Path(args.baseline)
    return baselines.default_path([Path(s.file) for s in scenes])


def _print_regression(console, regression: dict) -> None:  # type: ignore[no-untyped-def,type-arg]
    if not regression.get("found"):
        console.print(f"[yellow]{_esc(regression.get('note', 'no baseline'))}[/]")
        return
    c = regression["summary"]
    console.print(f"against {_esc(regression['baseline'])}: {c['regressed']} regressed, "
                  f"{c['improved']} improved, {c['unchanged']} unchanged, {c['new']} new, "
                  f"{c['removed']} removed, {c['not_run']} not run")
    for s in regression["scenes"]:
        if s["status"] in ("unchanged", "not_run"):
            continue
        colour = {"regressed": "red", "improved": "green"}.get(s["status"], "yellow")
        detail = ""
        if "metrics" in s:
            detail = "  ".join(
                f"{k} {v['baseline']:.3g} -> {v['current']:.3g} (margin {v['margin']:.2g})"
                for k, v in s["metrics"].items()
                if v["status"] != "unchanged" and v["baseline"] is not None
                and v["current"] is not None)
            if s.get("baseline_status") != s.get("current_status"):
                detail = (f"verdict {s['baseline_status']} -> {s['current_status']}  "
                          + detail)
        console.print(f"  [{colour}]{s['status']:<9}[/] {_esc(s['name']):<36} {_esc(detail)}")


def cmd_run(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from validate.judge import baselines
    from validate.report import results
    from validate.runner import RunSettings, run_scene
    from validate.sweeps import run as sweeps

    scenes = _load_all(args.scenes or [DEFAULT_SCENES])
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
                           reference_spp=args.reference_spp)
    references = _references(args)
    console = _console()
    out = []
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), console=console, transient=False,
                  disable=args.quiet) as progress:
        task = progress.add_task("rendering", total=len(scenes))
        for scene in scenes:
            progress.update(task, description=f"{_esc(scene.name):<36}")
            r = run_scene(scene, settings, references)
            out.append(r)
            progress.advance(task)
            if not args.quiet:
                status = {"pass": "[green]pass[/]", "fail": "[red]FAIL[/]"}.get(
                    r.status, "[yellow]too noisy[/]")
                metric = (f"rel_mae {r.metrics.rel_mae:.2e} max_rel {r.metrics.max_rel:.2e}"
                          if r.metrics else r.error.splitlines()[0] if r.error else "")
                raster_ms = r.raster.timing.median_ms if r.raster is not None else float("nan")
                progress.console.print(f"{status} {_esc(scene.name):<36} {_esc(metric)}  raster "
                                       f"{raster_ms:.2f} ms  reference {r.reference_s:.2f} s")
                for reason in r.verdict.reasons:
                    progress.console.print(f"      [red]{_esc(reason)}[/]")
                for reason in r.verdict.too_noisy:
                    progress.console.print(f"      [yellow]{_esc(reason)}[/]")
        sweep_out = _run_sweeps(sweep_specs, args, progress, references)
    extra: dict = {}  # type: ignore[type-arg]
    regressed = 0
    if not args.no_baseline:
        path_b = _baseline_path(args, scenes)
        regression = baselines.compare(baselines.load(path_b), path_b,
                                       {r.scene.name: baselines.record(r) for r in out})
        extra["regression"] = regression
        regressed = regression["summary"]["regressed"]
        if not args.quiet:
            _print_regression(console, regression)
    cache = _cache_summary(references)
    if cache is not None:
        extra["cache"] = cache
        if not args.quiet:
            console.print(f"reference cache {_esc(cache['dir'])}: {cache['hits']} hits, "
                          f"{cache['rendered']} rendered, {cache['corrupt']} corrupt")
    path = results.write_run(args.out, out, settings, extra, sweeps=sweep_out)
    failed = sum(r.status == "fail" for r in out)
    noisy = sum(r.status == "too_noisy" for r in out)
    sweeps_failed = sum(isinstance(s, sweeps.SweepFailure) for s in sweep_out)
    console.print(f"{len(out) - failed - noisy}/{len(out)} scenes passed"
                  + (f", {noisy} too noisy to decide" if noisy else "")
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

    from validate.sweeps import run as sweeps

    out: list = []  # type: ignore[type-arg]
    if not specs:
        return out
    task = progress.add_task("sweeps", total=len(specs))
    for spec in specs:
        progress.update(task, description=f"sweep {_esc(spec.name):<30}")
        try:
            r = sweeps.run_sweep(spec, variant=args.variant, references=references)
            out.append(r)
            if not args.quiet:
                progress.console.print(f"[green]swept[/] {_esc(spec.name):<36} "
                                       f"{len(r.points)} points in {r.wall_s:.1f} s")
        except ValidateError as err:
            out.append(sweeps.SweepFailure(spec.name, spec.file, str(err)))
            progress.console.print(f"[red]SWEEP FAILED[/] {_esc(spec.name)}: {_esc(err)}")
        except Exception as err:  # a bug: report it, keep the run going
            text = f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=6)}"
            out.append(sweeps.SweepFailure(spec.name, spec.file, text))
            progress.console.print(f"[red]SWEEP FAILED[/] {_esc(spec.name)}: {_esc(text)}")
        progress.advance(task)
    return out


def cmd_refs(args: argparse.Namespace) -> int:
    import time

    from validate.reference.cache import ReferenceCache
    from validate.runner import RunSettings, reference_requests

    console = _console()
    cache = ReferenceCache.open(args.cache_dir, variant=args.variant, update=args.update)
    if args.verify:
        bad = cache.verify()
        for path, why in bad:
            console.print(f"[red]corrupt[/] {_esc(path)}: {_esc(why)}")
        console.print(f"{len(cache.entries())} entries in {_esc(cache.folder)}, "
                      f"{len(bad)} corrupt")
        return EXIT_FAILED if bad else EXIT_OK
    scenes = _load_all(args.scenes or [DEFAULT_SCENES])
    settings = RunSettings(variant=args.variant, reference_spp=args.reference_spp)
    for scene in scenes:
        start = time.perf_counter()
        before = (cache.stats.hits, cache.stats.rendered)
        for spec, spp in reference_requests(scene, settings):
            cache.get(scene, spec, spp=spp)
        hits = cache.stats.hits - before[0]
        rendered = cache.stats.rendered - before[1]
        if not args.quiet:
            console.print(f"{_esc(scene.name):<36} {rendered} rendered, {hits} cached  "
                          f"{time.perf_counter() - start:.2f} s")
    console.print(f"reference cache {_esc(cache.folder)}: {cache.stats.rendered} rendered, "
                  f"{cache.stats.hits} already cached, {cache.stats.corrupt} corrupt replaced")
    return EXIT_OK


def cmd_baseline(args: argparse.Namespace) -> int:
    import json

    from validate.judge import baselines
    from validate.report import results
    from validate.runner import RunSettings, run_scene

    console = _console()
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
            wanted = {s.name for s in _load_all(args.scenes)}
            records = {k: v for k, v in records.items() if k in wanted}
    else:
        scenes = _load_all(args.scenes or [DEFAULT_SCENES])
        settings = RunSettings(variant=args.variant, timing_frames=0,
                               reference_spp=args.reference_spp)
        references = _references(args)
        out = []
        for scene in scenes:
            if not args.quiet:
                console.print(f"rendering {_esc(scene.name)}")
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
        console.print(f"wrote {len(records)} scene(s) to {_esc(path)} "
                      f"({len(data_b['scenes'])} in all)")
        return EXIT_OK
    regression = baselines.compare(previous, path, records)
    _print_regression(console, regression)
    return EXIT_FAILED if regression["summary"]["regressed"] else EXIT_OK


def cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    from validate.scene import imageio
    from validate.scene.loader import load_scene

    scene = load_scene(args.scene)
    console = _console()
    if args.renderer == "raster":
        import rt_shading

        img = rt_shading.render(scene, rt_shading.RenderOptions(timing_frames=args.frames))
        imageio.write_exr(args.out, img.rgb, {"interior": img.interior.astype(np.float32)})
        console.print(f"wrote {args.out} ({scene.render.width}x{scene.render.height}, "
                      f"raster {img.timing.median_ms:.2f} ms on {img.meta['gl_renderer']})")
    else:
        from validate.reference.mitsuba.adapter import render_pass
        from validate.scene.passes import model_passes

        total = np.zeros((scene.render.height, scene.render.width, 3))
        seconds = 0.0
        variant = ""
        for spec in model_passes(scene):
            ref = render_pass(scene, spec, variant=args.variant)
            total += ref.rgb
            seconds += ref.time_s
            variant = ref.meta["variant"]
        imageio.write_exr(args.out, total.astype(np.float32))
        console.print(f"wrote {args.out} ({scene.render.width}x{scene.render.height}, "
                      f"Mitsuba {variant} {seconds:.2f} s)")
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from validate.report import page as report

    path = report.write_report(args.folder)
    _console().print(f"wrote {_esc(path)}")
    return EXIT_OK


class _AxisAction(argparse.Action):
    """--vary and --with in command-line order (a --with belongs to the --vary before it)."""

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        items = list(getattr(namespace, "axes", None) or [])
        items.append((self.dest, values))
        namespace.axes = items


def _assignments(texts: Sequence[str], option: str) -> dict:  # type: ignore[type-arg]
    from validate.errors import SweepError
    from validate.scene import keys as scene_keys

    out = {}
    for text in texts:
        try:
            key, values = scene_keys.parse_assignment(text)
        except ValueError as err:
            raise SweepError("command line", option, str(err)) from None
        if len(values) != 1:
            raise SweepError("command line", option, f"{key}: give one value, got {len(values)}")
        out[key] = values[0]
    return out


def _sweep_spec(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    import dataclasses
    import tomllib

    from validate.errors import SweepError
    from validate.scene import keys as scene_keys
    from validate.sweeps import run as sweeps

    path = Path(args.file)
    if args.frames is not None and args.frames < 1:
        raise SweepError("command line", "--frames", f"must be >= 1, got {args.frames}")
    if args.warmup is not None and args.warmup < 0:
        raise SweepError("command line", "--warmup", f"must be >= 0, got {args.warmup}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        data = {}  # the scene loader reports it with the file's name
    cli_axes = getattr(args, "axes", None) or []
    if sweeps.is_sweep_file(data):
        if cli_axes or args.set or args.converged:
            raise SweepError(str(path), "", "is a sweep definition: --vary, --with, --set and "
                                            "--converged apply to scene files only")
        spec = sweeps.load_sweep(path)
        timing = {k: v for k, v in (("frames", args.frames), ("warmup", args.warmup))
                  if v is not None}
        return dataclasses.replace(spec, **timing) if timing else spec
    if not cli_axes:
        raise SweepError(str(path), "", "nothing to vary: give --vary KEY=V1,V2,...")
    axes: list = []  # type: ignore[type-arg]
    for kind, text in cli_axes:
        try:
            key, values = scene_keys.parse_assignment(text)
        except ValueError as err:
            raise SweepError("command line", f"--{kind}", str(err)) from None
        if kind == "vary":
            axes.append((key, values, []))
        elif not axes:
            raise SweepError("command line", "--with", "must follow the --vary it goes with")
        else:
            axes[-1][2].append((key, values))
    varied = [a[0] for a in axes]
    target = args.target or ("ambient_occlusion" if all(k.startswith("reference.") or k == "spp"
                                                        for k in varied) else "raster")
    converged = _assignments(args.converged, "--converged")
    if target != "raster":
        top = max((v for a in axes for v in a[1] if isinstance(v, int)), default=256)
        converged.setdefault("reference.spp", min(1 << 16, 16 * top))
        converged.setdefault("reference.seed", 1 + int(data.get("reference", {}).get("seed", 0))
                             if isinstance(data.get("reference"), dict) else 1)
    analysis = None
    if args.x or args.group or args.error_target:
        default = sweeps.default_analysis([sweeps.Axis(k, (k,), tuple((v,) for v in vals))
                                           for k, vals, _ in axes])
        analysis = sweeps.Analysis(x=args.x or default.x, group=args.group or default.group,
                                   error_target=args.error_target or sweeps.DEFAULT_ERROR_TARGET)
    name = args.name or "-".join([path.stem, *(k.split(".")[-1] for k in varied)])
    return sweeps.make_spec(
        name=name, file="command line", scene_path=path.resolve(), axes=axes,
        set_values=_assignments(args.set, "--set"), converged=converged, target=target,
        frames=10 if args.frames is None else args.frames,
        warmup=3 if args.warmup is None else args.warmup,
        regions=tuple(r.strip() for r in args.regions.split(",")), analysis=analysis)


def cmd_sweep(args: argparse.Namespace) -> int:
    from rich.table import Table

    from validate.sweeps import outputs as sweep_outputs
    from validate.sweeps import run as sweeps

    spec = _sweep_spec(args)
    console = _console()
    total = len(sweeps.points(spec))  # validates every point before rendering
    with _progress(console, args.quiet) as progress:
        task = progress.add_task(f"sweep {_esc(spec.name)}", total=total)
        result = sweeps.run_sweep(spec, variant=args.variant, references=_references(args),
                                  progress=lambda n, _total, _p: progress.update(task, completed=n))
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
                *(_esc(sweeps.fmt_value(p.point.values[c])) for c in axis_cols), *costs,
                *(f"{p.metrics[r].rel_mae:.3e}" for r in regions),
                f"{p.peak_rss_bytes / 2**20:.0f}" if p.peak_rss_bytes else "-")
        console.print(table)
        console.print("*: on the Pareto front of (cost, interior rel_mae); =: the reference "
                      "rendered for an earlier point, reused")
        for line in sweep_outputs.summary_lines(result):
            console.print(_esc(line))
        console.print(_esc(result.provenance.get("line", "")))
    console.print(f"wrote {Path(args.out) / entry['path']} (+ csv, plots) in {result.wall_s:.1f} s")
    return EXIT_OK


def _progress(console, quiet: bool):  # type: ignore[no-untyped-def]
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                    console=console, transient=True, disable=quiet)


def cmd_scenes(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    scenes = _load_all(args.scenes or [DEFAULT_SCENES])
    table = Table(show_lines=False)
    for col in ("name", "tags", "description"):
        table.add_column(col, overflow="fold")
    for s in scenes:
        table.add_row(s.name, ", ".join(s.tags), s.description)
    Console().print(table)
    return EXIT_OK


def _fmt_value(value: object, digits: int = 6) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _print_comparison(result: ImageComparison, code: int) -> None:
    from rich.console import Console

    out = Console(highlight=False, soft_wrap=True)
    mt = result.metrics
    w, h = result.reference.size
    out.print(f"Comparing {_esc(result.reference.path)} (reference) and {_esc(result.test.path)}")
    out.print(f"  size {w}x{h}, mask: {_esc(result.mask_source)} ({result.mask_pixels} pixels)")
    rows: list[tuple[str, str]] = [
        ("RMSE", _fmt_value(mt.rmse)),
        ("PSNR (dB, peak = reference max)", _fmt_value(mt.psnr)),
        ("rel_mae", _fmt_value(mt.rel_mae)),
        ("max_rel", _fmt_value(mt.max_rel) + (f" @ {mt.max_rel_pixel} (ref {mt.max_rel_values[0]:.6g}, "
                                               f"test {mt.max_rel_values[1]:.6g})"
                                               if mt.max_rel_pixel and mt.max_rel_values else "")),
        ("relMSE", _fmt_value(result.rel_mse)),
    ]
    ma = result.max_abs
    rows.append(("max abs error", f"{ma.value:.6g} @ ({ma.pixel[0]}, {ma.pixel[1]}, {ma.channel}) "
                 f"(ref {ma.reference:.6g}, test {ma.test:.6g})" if ma else "-"))
    rows.append(("mean abs error", _fmt_value(result.mean_abs)))
    rows.append(("mean luminance difference (%)", _fmt_value(result.mean_luminance_diff_pct)))
    rows.append(("SSIM (sRGB display)", _fmt_value(result.ssim.mean if result.ssim else None)))
    rows.append(("FLIP (LDR)", _fmt_value(result.flip_ldr.mean if result.flip_ldr else None)))
    if result.reference.hdr or result.test.hdr:
        rows.append(("FLIP (HDR)", _fmt_value(result.flip_hdr.mean if result.flip_hdr else None)))
    if mt.nonfinite:
        rows.append(("non-finite values", f"reference {mt.nonfinite_reference}, test "
                                          f"{mt.nonfinite_test}"))
    for label, value in rows:
        out.print(f"  {label:<32} {_esc(value)}")
    n = max(result.mask_pixels, 1)
    th = result.thresholds
    out.print(f"  {result.pixels_failing} pixels ({100 * result.pixels_failing / n:.3g}%) over fail "
              f"threshold abs {th.fail:g} / rel {th.fail_relative:g}")
    out.print(f"  {result.pixels_warning} pixels ({100 * result.pixels_warning / n:.3g}%) over warn "
              f"threshold abs {th.warn:g} / rel {th.warn_relative:g}")
    for name, why in result.notes.items():
        out.print(f"  [dim]{_esc(name)}: {_esc(why)}[/]")
    colour = {"pass": "green", "warn": "yellow", "fail": "red"}[result.verdict]
    out.print(f"[{colour}]{result.verdict.upper()}[/] (exit {code})")
    for reason in result.reasons:
        out.print(f"  [{colour}]{_esc(reason)}[/]")


def cmd_compare(args: argparse.Namespace) -> int:
    from validate.errors import ComparisonError, ImageError, ImageMismatchError
    from validate.jsonio import dumps
    from validate.judge import imagecompare as ic
    from validate.scene import imageio

    console = _console()

    def refuse(code: int, message: str, **extra: object) -> int:
        """Exit 3 / 4: one message on stderr (and a JSON document with --json)."""
        if args.json:
            print(dumps({"verdict": "mismatch" if code == COMPARE_EXIT_MISMATCH else "error",
                         "exit_code": code, "reasons": [message], **extra}))
        console.print(f"[red]error:[/] {_esc(message)}")
        return code

    try:
        thresholds = ic.Thresholds(
            fail=args.fail, fail_relative=args.fail_relative, fail_percent=args.fail_percent,
            hard_fail=args.hard_fail, allow_failures=args.allow_failures, warn=args.warn,
            warn_relative=args.warn_relative, warn_percent=args.warn_percent,
            hard_warn=args.hard_warn)
        reference = ic.load_image(args.reference)
        test = ic.load_image(args.test)
        mask = ic.load_mask(args.mask, reference.size) if args.mask else None
        result = ic.compare_images(
            reference, test, mask=mask,
            mask_source=f"mask image {args.mask}" if args.mask else None,
            use_stored_mask=not args.no_mask, thresholds=thresholds, flip_ppd=args.ppd,
            with_flip=not args.no_flip, with_hdr_flip=not args.no_hdr_flip)
    except ImageMismatchError as err:
        return refuse(COMPARE_EXIT_MISMATCH, str(err))
    except ImageError as err:
        return refuse(COMPARE_EXIT_UNREADABLE, f"cannot read {err}")
    except ComparisonError as err:
        return refuse(COMPARE_EXIT_UNREADABLE, str(err))
    code = COMPARE_EXIT[result.verdict]
    if args.heatmap:
        try:
            imageio.write_png(args.heatmap, ic.heatmap(result, args.heatmap_metric))
        except (ComparisonError, ImageError, OSError) as err:
            return refuse(COMPARE_EXIT_UNREADABLE, f"heatmap {args.heatmap}: {err}")
    if args.json:
        doc = result.to_dict()
        doc["exit_code"] = code
        if args.heatmap:
            doc["heatmap"] = {"path": args.heatmap, "metric": args.heatmap_metric}
        print(dumps(doc))
    else:
        _print_comparison(result, code)
        if args.heatmap:
            console.print(f"wrote {_esc(args.heatmap)} ({args.heatmap_metric} error)")
    return code


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value >= 0:  # also rejects NaN
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _percent(text: str) -> float:
    value = _nonneg_float(text)
    if value > 100:
        raise argparse.ArgumentTypeError(f"a percentage is in [0, 100], got {text}")
    return value


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = _nonneg_float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _add_compare_parser(sub: argparse._SubParsersAction[_ArgumentParser]) -> None:
    from validate.judge.imagecompare import DEFAULT_THRESHOLD

    p = sub.add_parser(
        "compare", help="compare two images (EXR or PNG): metrics, idiff-like thresholds",
        description="Compare TEST against REFERENCE (EXR linear or PNG sRGB, any combination): "
                    "RMSE, PSNR, rel_mae, max_rel, relMSE, max abs error, mean luminance "
                    "difference, SSIM, FLIP (LDR; HDR when an input is EXR). A pixel fails "
                    "when a channel is over --fail absolutely AND over --fail-relative "
                    "relatively (DESIGN.md's relative error). Exit status: 0 pass, 1 warn, "
                    "2 fail, 3 size or channel mismatch, 4 unreadable input or bad arguments.")
    p.add_argument("reference", metavar="REFERENCE", help="the reference image (.exr or .png)")
    p.add_argument("test", metavar="TEST", help="the image under test (.exr or .png)")
    g = p.add_argument_group("thresholds (idiff semantics; over the mask)")
    g.add_argument("--fail", type=_nonneg_float, default=DEFAULT_THRESHOLD, metavar="A",
                   help=f"absolute difference a failing channel exceeds (default {DEFAULT_THRESHOLD:g})")
    g.add_argument("--fail-relative", type=_nonneg_float, default=0.0, metavar="R",
                   help="relative error a failing channel also exceeds (default 0)")
    g.add_argument("--fail-percent", type=_percent, default=0.0, metavar="P",
                   help="allow this percentage of masked pixels to fail (default 0)")
    g.add_argument("--hard-fail", type=_nonneg_float, default=float("inf"), metavar="H",
                   help="fail if any channel differs by more than H (default inf)")
    g.add_argument("--allow-failures", type=_nonneg_int, default=0, metavar="N",
                   help="allow this many pixels to fail by any amount (default 0)")
    g.add_argument("--warn", type=_nonneg_float, default=DEFAULT_THRESHOLD, metavar="A",
                   help=f"absolute warning threshold (default {DEFAULT_THRESHOLD:g})")
    g.add_argument("--warn-relative", type=_nonneg_float, default=0.0, metavar="R",
                   help="relative warning threshold (default 0)")
    g.add_argument("--warn-percent", type=_percent, default=0.0, metavar="P",
                   help="allow this percentage of masked pixels over the warn thresholds")
    g.add_argument("--hard-warn", type=_nonneg_float, default=float("inf"), metavar="H",
                   help="warn if any channel differs by more than H (default inf)")
    g = p.add_argument_group("mask")
    m = g.add_mutually_exclusive_group()
    m.add_argument("--mask", metavar="IMAGE",
                   help="compare only where this image is set (PNG first channel > 50%%, or EXR "
                        "channel interior/Y/R/A > 0.5); default: the 'interior' channel stored "
                        "in EXRs from validate render/run, else every pixel")
    m.add_argument("--no-mask", action="store_true",
                   help="ignore stored interior masks and compare every pixel")
    g = p.add_argument_group("output")
    g.add_argument("--json", action="store_true",
                   help="print one JSON document (no NaN or Infinity: null + a reason)")
    g.add_argument("--heatmap", metavar="OUT.png",
                   help="write a false-colour error image with a legend")
    g.add_argument("--heatmap-metric", choices=("relative", "absolute", "flip"),
                   default="relative", help="what the heatmap shows (default relative)")
    g.add_argument("--ppd", type=_positive_float, default=None, metavar="PPD",
                   help="FLIP's pixels per degree of visual angle (default 67: 0.7 m from a "
                        "0.7 m wide 4K monitor)")
    g.add_argument("--no-flip", action="store_true", help="skip FLIP (LDR and HDR)")
    g.add_argument("--no-hdr-flip", action="store_true",
                   help="skip HDR-FLIP, the slowest metric: one LDR-FLIP per exposure stop, and a "
                        "black background widens the exposure range to ~25 stops")
    p.set_defaults(func=cmd_compare)


def _cache_options(p: argparse.ArgumentParser, no_cache: bool = True) -> None:
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="reference cache folder (default: $VALIDATE_CACHE_DIR, else the user's "
                        "cache directory)")
    if no_cache:
        p.add_argument("--no-cache", action="store_true",
                       help="render every reference, neither reading nor writing the cache")


def _baseline_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="baseline file (default: baseline.json in the scenes' folder)")


def build_parser() -> argparse.ArgumentParser:
    parser = _ArgumentParser(
        prog="validate",
        description="Render scenes with the real-time renderer rt_shading and with Mitsuba 3 "
                    "as ground truth, and report how far apart they are and at what cost.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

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
    _cache_options(p)
    _baseline_options(p)
    p.add_argument("--no-baseline", action="store_true",
                   help="do not compare with the baseline")
    p.add_argument("--no-sweeps", action="store_true",
                   help="skip the default sweeps (DIR/sweeps/*.toml of each scene folder)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("refs", help="build or refresh the cached Mitsuba references",
                       description="Render every reference pass the scenes need that the cache "
                                   "lacks (or all of them with --update), so that later runs "
                                   "read them. Entries are keyed by everything that affects a "
                                   "pass; see validate/cache.py.")
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")
    p.add_argument("--update", action="store_true",
                   help="re-render every pass even if it is cached, replacing the entries")
    p.add_argument("--verify", action="store_true",
                   help="check every entry's checksum instead (exit 1 if one is corrupt)")
    p.add_argument("--variant", default=None, help="Mitsuba variant")
    p.add_argument("--reference-spp", type=int, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes")
    _cache_options(p, no_cache=False)
    p.add_argument("-q", "--quiet", action="store_true", help="no per-scene output")
    p.set_defaults(func=cmd_refs)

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
    p.add_argument("--variant", default=None, help="Mitsuba variant")
    p.add_argument("--reference-spp", type=int, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes")
    _cache_options(p)
    _baseline_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_baseline)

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
    p.add_argument("--variant", default=None, help="Mitsuba variant")
    _cache_options(p)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or tables")
    p.set_defaults(func=cmd_sweep, axes=None)

    p = sub.add_parser("render", help="render one scene to a linear float EXR",
                       description="Render one scene with one renderer to a linear float32 EXR "
                                   "(the raster's also carries an 'interior' mask channel).")
    p.add_argument("scene", metavar="SCENE.toml")
    p.add_argument("--renderer", choices=("raster", "mitsuba"), required=True)
    p.add_argument("--out", required=True, metavar="FILE.exr")
    p.add_argument("--variant", default=None, help="Mitsuba variant (mitsuba renderer only)")
    p.add_argument("--frames", type=int, default=0, metavar="N",
                   help="timed raster frames (raster renderer only; default 0)")
    p.set_defaults(func=cmd_render)

    _add_compare_parser(sub)

    p = sub.add_parser("report", help="re-render a run folder's index.html from its files",
                       description="Render DIR/index.html from DIR/results.json, the images it "
                                   "names and any DIR/sweeps/*/sweep.json (e.g. after adding a "
                                   "sweep to a run folder).")
    p.add_argument("folder", nargs="?", default=DEFAULT_OUT, metavar="DIR",
                   help=f"the run folder (default: {DEFAULT_OUT})")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("scenes", help="list scenes with their tags and descriptions")
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")
    p.set_defaults(func=cmd_scenes)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    console = _console()
    try:
        args = parser.parse_args(argv)
    except UsageError as err:
        command = next((a for a in argv if not a.startswith("-")), "")
        if command != "compare":  # argparse's own behaviour: usage, message, exit status 2
            argparse.ArgumentParser.error(err.parser, str(err))
        # compare's exit 2 means "the images differ": a bad command line is exit 4 instead
        err.parser.print_usage(sys.stderr)
        console.print(f"[red]error:[/] {_esc(err)}")
        return COMPARE_EXIT_UNREADABLE
    handler = _ConsoleLogHandler(console)
    library_log = logging.getLogger("validate")
    library_log.addHandler(handler)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            code = int(args.func(args))
        for w in caught:
            console.print(f"[yellow]warning:[/] {_esc(w.message)}")
        return code
    except ValidateError as err:
        console.print(f"[red]error:[/] {_esc(err)}")
        return EXIT_ERROR
    except KeyboardInterrupt:
        console.print("[red]interrupted[/]")
        return 130
    except Exception as err:
        from rt_shading.errors import RtShadingError

        if isinstance(err, RtShadingError):
            console.print(f"[red]error:[/] {_esc(err)}")
            return EXIT_ERROR
        raise
    finally:
        library_log.removeHandler(handler)


class _ConsoleLogHandler(logging.Handler):
    """Library warnings (a corrupt cache entry, ...) printed for the user."""

    def __init__(self, console) -> None:  # type: ignore[no-untyped-def]
        super().__init__(logging.WARNING)
        self.console = console

    def emit(self, record: logging.LogRecord) -> None:
        self.console.print(f"[yellow]warning:[/] {_esc(record.getMessage())}")


if __name__ == "__main__":
    sys.exit(main())
