"""What every ``validate`` command shares: exit codes, the console, scene loading, the
reference source and the option blocks several commands take. Only the CLI prints and chooses
exit codes (validate/cli/main.py documents them)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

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


def esc(text: object) -> str:
    """Escape rich markup in user-provided text (scene names, messages with [brackets])."""
    from rich.markup import escape

    return escape(str(text))


def make_console():  # type: ignore[no-untyped-def]
    from rich.console import Console

    return Console(stderr=True, highlight=False, soft_wrap=True)


def load_all(paths: Sequence[str]) -> list:  # type: ignore[type-arg]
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


def references_for(args: argparse.Namespace, update: bool = False):  # type: ignore[no-untyped-def]
    """The reference cache (or, with --no-cache, direct renders)."""
    from validate.reference.sources import DirectReferences

    if getattr(args, "no_cache", False):
        return DirectReferences(args.variant)
    from validate.reference.cache import ReferenceCache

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
    console.print(f"against {esc(regression['baseline'])}: {c['regressed']} regressed, "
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


def baseline_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="baseline file (default: baseline.json in the scenes' folder)")


def scene_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")


def quiet_option(p: argparse.ArgumentParser, what: str = "no progress output") -> None:
    p.add_argument("-q", "--quiet", action="store_true", help=what)


def reference_spp_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reference-spp", type=int, default=None, metavar="N",
                   help="samples per pixel of stochastic reference passes (ambient occlusion)")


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
        p.add_argument("--renderer-timeout", type=float, default=120.0, metavar="S",
                       help="seconds one --renderer-cmd call may take (default 120)")


def renderer_under_test(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """The renderer under test the options ask for (None: rt_shading's built-in programs).
    A user shader is compiled once here, so that a shader with a syntax error stops the run
    before anything is rendered."""
    from validate.errors import ValidateError

    shader, vertex = getattr(args, "shader", None), getattr(args, "vertex", None)
    command = getattr(args, "renderer_cmd", None)
    if vertex and not shader:
        raise ValidateError("--vertex needs --shader (the fragment shader it feeds)")
    if shader and command:
        raise ValidateError("--shader and --renderer-cmd exclude each other")
    if shader:
        from rt_shading.user_shaders import check_compiles, load_user_shader
        from validate.renderers import UserShaderRaster

        user = load_user_shader(shader, vertex)
        check_compiles(user)
        return UserShaderRaster(shader=user)
    if command:
        from validate.external import command_line
        from validate.renderers import ExternalCommand

        command_line(command, Path("pass.json"), Path("out.exr"))  # placeholders and quoting
        return ExternalCommand(command, args.renderer_timeout)
    return None
