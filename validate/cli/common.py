"""What every ``validate`` command shares: exit codes, the console, scene loading, the
reference source and the option blocks several commands take. Only the CLI prints and chooses
exit codes (validate/cli/main.py documents them)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from validate.errors import SceneError, ValidateError

DEFAULT_SCENES = "reference_scenes"
DEFAULT_OUT = "reports/latest"
DEFAULT_SWEEP_OUT = "reports"

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_ERROR = 2
EXIT_TOO_NOISY = 3

class UsageError(Exception):
    """A command line argparse rejected (raised instead of argparse's exit(2))."""

    def __init__(self, parser: argparse.ArgumentParser, message: str) -> None:
        super().__init__(message)
        self.parser = parser


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(self, message)


def nonneg_int(text: str) -> int:
    """argparse type: an integer >= 0 (``--frames``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0 (``--renderer-timeout``; 0 or less would
    time every call out at once, NaN and infinity are no limit the wait can take)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return value


def esc(text: object) -> str:
    """Escape rich markup in user-provided text (scene names, messages with [brackets])."""
    from rich.markup import escape

    return escape(str(text))


def make_console():  # type: ignore[no-untyped-def]
    from rich.console import Console

    return Console(stderr=True, highlight=False, soft_wrap=True)


class LazyConsole:
    """``make_console()``'s console, made at its first ``print``: a command that writes nothing
    to stderr does not import rich (~15 ms of start-up)."""

    def __init__(self) -> None:
        self._console: Any = None

    def print(self, *objects: object, **kwargs: Any) -> None:
        if self._console is None:
            self._console = make_console()
        self._console.print(*objects, **kwargs)


class SceneFilesError(ValidateError):
    """Several scene files do not load; ``errors`` holds each file's ``SceneError``."""

    def __init__(self, errors: Sequence[SceneError]) -> None:
        self.errors = list(errors)
        lines = "".join(f"\n  {e}" for e in self.errors)
        super().__init__(f"{len(self.errors)} scene file(s) do not load:{lines}")


def load_each(paths: Sequence[str]) -> tuple[list, list[SceneError]]:  # type: ignore[type-arg]
    """Load every scene file: ``(scenes that loaded, the errors of those that did not)``. A
    second scene of an already taken name is an error of its own file."""
    from validate.scene.loader import load_scene, scene_files

    files = scene_files(paths)
    if not files:
        raise SceneError(", ".join(paths), "", "no scene files (*.toml) found")
    scenes, errors = [], []
    names: dict[str, str] = {}
    for f in files:
        try:
            s = load_scene(f)
        except SceneError as err:
            errors.append(err)
            continue
        if s.name in names:
            errors.append(SceneError(s.file, "name",
                                     f"{s.name!r} is also the name of {names[s.name]}"))
            continue
        names[s.name] = s.file
        scenes.append(s)
    return scenes, errors


def unjudgeable(scenes: Sequence) -> list[SceneError]:  # type: ignore[type-arg]
    """An error for each scene that ``validate run`` could render but never pass: an
    approximation (flat or Gouraud shading, a native texture path, a cube map, ...) that does
    not state its expected error, ``[expect] rel_mae`` and ``max_rel`` (the suite's exact bounds
    do not apply to it: validate.judge.tolerances.scene_tolerance). ``validate render`` and the
    sweeps (whose points are judged by their own targets) do not need them."""
    from validate.judge.tolerances import scene_tolerance
    from validate.scene.classes import approximations

    errors = []
    for s in scenes:
        if scene_tolerance(s) is not None:
            continue
        missing = [k for k in ("rel_mae", "max_rel") if getattr(s.expect, k) is None]
        why = approximations(s)
        errors.append(SceneError(
            s.file, "expect." + " and expect.".join(missing),
            f"an approximate scene ({'; '.join(why)}) must state its expected error: the exact "
            f"bounds do not apply to it, so without {' and '.join(missing)} under [expect] it "
            "cannot pass (docs/scene-format.md)"))
    return errors


def load_all(paths: Sequence[str]) -> list:  # type: ignore[type-arg]
    """Load every scene first: bad files stop the command before anything is rendered, and
    every one of them is named (``SceneFilesError``)."""
    scenes, errors = load_each(paths)
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise SceneFilesError(errors)
    return scenes


def print_scene_errors(console, errors: Sequence[SceneError]) -> None:  # type: ignore[no-untyped-def]
    for err in errors:
        console.print(f"[red]error:[/] {esc(err)}")


def references_for(args: argparse.Namespace, update: bool = False):  # type: ignore[no-untyped-def]
    """The reference cache (or, with --no-cache, direct renders); the raster's cube-face cache
    (``rt_shading.cubecache``) follows the same folder and the same --no-cache."""
    from rt_shading import cubecache
    from validate.reference.sources import DirectReferences

    if getattr(args, "no_cache", False):
        cubecache.configure(None)
        return DirectReferences(args.variant)
    from validate.reference.cache import ReferenceCache, cache_root
    from validate.reference.mitsuba import variants

    cubecache.configure(cache_root(args.cache_dir))  # the raster's cube faces beside them
    variants.configure_record(cache_root(args.cache_dir))  # and the variant probe's verdict

    return ReferenceCache.open(args.cache_dir, variant=args.variant, update=update)


def cache_summary(references) -> dict | None:  # type: ignore[no-untyped-def,type-arg]
    from validate.reference.cache import ReferenceCache

    if not isinstance(references, ReferenceCache):
        return None
    return {"dir": str(references.folder), **references.stats.to_dict(),
            "messages": list(references.messages)}


def baseline_path(args: argparse.Namespace, scenes: list) -> Path:  # type: ignore[type-arg]
    from validate.judge import baselines

    if args.baseline:
        return Path(args.baseline)
    return baselines.default_path([Path(s.file) for s in scenes])


def print_regression(console, regression: dict) -> None:  # type: ignore[no-untyped-def,type-arg]
    if not regression.get("found"):
        console.print(f"[yellow]{esc(regression.get('note', 'no baseline'))}[/]")
        return
    c = regression["summary"]
    console.print(f"against {esc(regression['baseline'])}: "
                  + ", ".join(f"{c.get(k, 0)} {k.replace('_', ' ')}" for k in (
                      "regressed", "improved", "unchanged", "stale", "not_comparable", "new",
                      "removed", "not_run")))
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
            if s.get("differing"):
                detail = "differs in " + ", ".join(
                    f"{f} ({v['baseline']} -> {v['current']})" for f, v in s["differing"].items()
                ) + ("  " + detail if detail else "")
            if s.get("stale") and s["status"] != "stale":
                detail += "  (stale: the code changed since it was accepted)"
        console.print(f"  [{colour}]{s['status']:<9}[/] {esc(s['name']):<36} {esc(detail)}")


def progress_bar(console, quiet: bool):  # type: ignore[no-untyped-def]
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                    console=console, transient=True, disable=quiet)


def cache_options(p: argparse.ArgumentParser, no_cache: bool = True) -> None:
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="reference cache folder (default: $VALIDATE_CACHE_DIR, else the user's "
                        "cache directory)")
    if no_cache:
        p.add_argument("--no-cache", action="store_true",
                       help="render every reference, neither reading nor writing the cache")


def retime_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--retime", action="store_true",
                   help="measure again the reference passes whose render time a sweep reports "
                        "(the ambient-occlusion convergence sweep); otherwise the timing "
                        "cached with the reference is read back and nothing is rendered")


def baseline_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="baseline file (default: baseline.json in the scenes' folder)")


def scene_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")


def quiet_option(p: argparse.ArgumentParser, what: str = "no progress output") -> None:
    p.add_argument("-q", "--quiet", action="store_true", help=what)


def _reference_spp(text: str) -> int:
    """argparse type of --reference-spp: the range a scene's ``[reference] spp`` allows (0 was
    silently the scene's own spp, a negative count Mitsuba's error after rendering)."""
    from validate.scene.loader import MAX_REFERENCE_SPP

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= value <= MAX_REFERENCE_SPP:
        raise argparse.ArgumentTypeError(f"must be in [1, {MAX_REFERENCE_SPP}], got {text}")
    return value


def reference_spp_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reference-spp", type=_reference_spp, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes (ambient occlusion; "
                        "1 to 65536)")


def variant_options(p: argparse.ArgumentParser, what: str = "Mitsuba variant") -> None:
    """--variant and --reference-target: which Mitsuba variant renders the references, and for
    which numeric target its LLVM kernels are compiled."""
    p.add_argument("--variant", default=None,
                   help=f"{what} (default: llvm_ad_rgb if usable, else scalar_rgb)")
    p.add_argument("--reference-target", choices=("portable", "native", "other-width"),
                   default=None,
                   help="LLVM target of the reference's kernels: 'portable' (default: x86-64-v3 "
                        "at 8 lanes, the same round-off on every x86-64 machine), 'native' "
                        "(this CPU's own) or 'other-width' (another machine's round-off: 16 lanes "
                        "of AVX-512 where this CPU has it, else the portable target at 4 lanes). Each target's references are cached "
                        "apart")
def renderer_options(p: argparse.ArgumentParser, command: bool = True) -> None:
    """--shader / --vertex (a user's GLSL, docs/own-shaders.md) and, with ``command``,
    --renderer-cmd (an external program per pass, docs/scene-json.md)."""
    p.add_argument("--shader", default=None, metavar="FILE.frag",
                   help="validate your own GLSL 3.30 fragment shader (docs/own-shaders.md) "
                        "instead of rt_shading's built-in one")
    p.add_argument("--vertex", default=None, metavar="FILE.vert",
                   help="your own vertex shader (with --shader; default: the suite's)")
    if command:
        p.add_argument("--renderer-cmd", default=None, metavar="'CMD {scene} {out}'",
                       help="validate an external renderer: called once per pass with the "
                            "pass as JSON ({scene}, docs/scene-json.md); writes a linear EXR "
                            "to {out}")
        p.add_argument("--renderer-timeout", type=positive_seconds, default=120.0, metavar="S",
                       help="seconds one --renderer-cmd call may take (default 120)")


def renderer_under_test(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """The renderer under test the options ask for (None: rt_shading's built-in programs).
    A user shader is compiled once here, so that a shader with a syntax error stops the run
    before anything is rendered."""
    from validate.errors import ValidateError

    shader, vertex = getattr(args, "shader", None), getattr(args, "vertex", None)
    command = getattr(args, "renderer_cmd", None)
    # an empty value (an unset variable in a CI script: --renderer-cmd "$CMD") is an error,
    # never "not given": that would validate rt_shading's own renderer in its place
    for option, value in (("--shader", shader), ("--vertex", vertex)):
        if value is not None and not value.strip():
            raise ValidateError(f"{option} is empty")
    if vertex is not None and shader is None:
        raise ValidateError("--vertex needs --shader (the fragment shader it feeds)")
    if shader is not None and command is not None:
        raise ValidateError("--shader and --renderer-cmd exclude each other")
    if shader is not None:
        from rt_shading.user_shaders import check_compiles, load_user_shader
        from validate.renderers import UserShaderRaster

        user = load_user_shader(shader, vertex)
        check_compiles(user)
        return UserShaderRaster(shader=user)
    if command is not None:
        from validate.external import command_line
        from validate.renderers import ExternalCommand

        command_line(command, Path("pass.json"), Path("out.exr"))  # placeholders and quoting
        return ExternalCommand(command, args.renderer_timeout)
    return None
