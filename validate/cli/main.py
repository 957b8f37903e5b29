"""The ``validate`` command line. Only this module prints for the user and chooses exit codes.

Exit codes of ``run``: 0 every scene passed and nothing regressed against the baseline; 1 some
scene failed or regressed; 2 bad input or an error; 3 no scene failed or regressed, but some
stochastic reference was too noisy to decide (raise its ``[reference] spp``). A scene whose
``verdict`` is "warn" (a quality warning: within its bound but close to it, or passing only
under an approximation's relaxed bounds) passes: it does not change the exit status. Scenes
"not applicable" to a renderer under test (``--shader``, ``--renderer-cmd``) change none of
these; a user shader that does not compile and an external command that fails are exit 2.
``selfcheck`` exits 0 when every closed-form case is within its bound, 1 otherwise.
``baseline`` (without ``--update``) exits 1 when a scene regressed; ``refs --verify`` exits 1
when a cache entry is corrupt. ``merge`` exits as the merged run would have (``run``'s codes), or
2 when its folders are not the shards of one run.
Exit codes of ``compare`` (idiff's): 0 pass, 1 warn, 2 fail, 3 size or channel mismatch,
4 an input could not be read (or the arguments are invalid).
Interrupted: 130 (Ctrl-C, SIGINT), 143 (SIGTERM: a CI job cancelled, ``timeout``); either way
the command's half-written output (a run's or merge's staging folder) is removed first.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from validate.cli.common import (
    EXIT_ERROR,
    LazyConsole,
    UsageError,
    _ArgumentParser,
    esc,
)
from validate.cli.compare import COMPARE_EXIT_UNREADABLE
from validate.errors import ValidateError

# The commands in the order ``validate --help`` lists them, each with its module under
# validate.cli (which adds its sub-parser); a module is imported only when its parser is built.
COMMANDS = (("run", "run"), ("merge", "merge"), ("refs", "refs"), ("baseline", "baseline"),
            ("sweep", "sweep"), ("render", "render"), ("compare", "compare"),
            ("report", "report_page"), ("scenes", "scenes"), ("selfcheck", "selfcheck"))


def version() -> str:
    """The installed package's version (pyproject.toml's ``version``)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("rt-shading-validate")
    except PackageNotFoundError:  # a source tree that was never installed
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked for (importlib.metadata
    costs every other command ~40 ms of start-up)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str = "show program's version number "
                 "and exit") -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        sys.stdout.write(f"{parser.prog} {version()}\n")
        parser.exit()


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``validate`` parser; with ``command`` (a command line's first word) one of COMMANDS,
    only that command's sub-parser is added and only its module imported. Nothing else changes
    for such a command line: the top-level usage names the commands only as COMMAND, and the
    list of commands is printed only for ``validate --help`` or an unknown command."""
    modules = dict(COMMANDS)
    chosen = [modules[command]] if command in modules else list(modules.values())
    parser = _ArgumentParser(
        prog="validate",
        description="Render scenes with the real-time renderer rt_shading and with Mitsuba 3 "
                    "as ground truth, and report how far apart they are and at what cost.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in chosen:
        importlib.import_module(f"validate.cli.{module}").add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is (a KeyboardInterrupt: the staging folder and the cache's
    temporary files are removed on the way out), but with exit status 143 (128 + 15). Without it
    SIGTERM ended the process at once, as SIGKILL does, leaving the staging folder to the next
    run into the same destination."""


EXIT_TERMINATED = 143


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def _handle_sigterm() -> None:
    import signal
    import threading

    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _on_sigterm)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: this program's, ``sys.argv[1:]``); the exit
    status."""
    whole_process = argv is None  # the process is this command (commands may tune it)
    if whole_process:
        _handle_sigterm()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    out = LazyConsole()
    try:
        args = parser.parse_args(argv)
        args.whole_process = whole_process
    except UsageError as err:
        command = next((a for a in argv if not a.startswith("-")), "")
        if command != "compare":  # argparse's own behaviour: usage, message, exit status 2
            argparse.ArgumentParser.error(err.parser, str(err))
        # compare's exit 2 means "the images differ": a bad command line is exit 4 instead,
        # and with --json (or an abbreviation argparse accepts) its JSON document too
        options = argv[:argv.index("--")] if "--" in argv else argv
        if any(len(a) > 2 and "--json".startswith(a) for a in options):
            from validate.jsonio import dumps

            print(dumps({"verdict": "error", "exit_code": COMPARE_EXIT_UNREADABLE,
                         "reasons": [str(err)]}))
        err.parser.print_usage(sys.stderr)
        out.print(f"[red]error:[/] {esc(err)}")
        return COMPARE_EXIT_UNREADABLE
    if getattr(args, "reference_target", None):
        from validate.reference.mitsuba import targets

        targets.request(args.reference_target)
    # Library warnings (validate.reference's: a corrupt cache entry, ...) are printed for the
    # user. A command that imports no module that logs (compare) says so (``library_log``
    # False): logging is ~5 ms of its start-up.
    remove_handler = _log_to(out) if getattr(args, "library_log", True) else None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            code = int(args.func(args))
        for w in caught:
            out.print(f"[yellow]warning:[/] {esc(w.message)}")
        if whole_process and getattr(args, "exit_at_once", False):
            _exit_at_once(code)
        return code
    except ValidateError as err:
        out.print(f"[red]error:[/] {esc(err)}")
        return EXIT_ERROR
    except KeyboardInterrupt as err:
        return _interrupted_exit(out, err)
    except Exception as err:
        from rt_shading.errors import RtShadingError

        if isinstance(err, RtShadingError):
            out.print(f"[red]error:[/] {esc(err)}")
            return EXIT_ERROR
        cause = _interrupted(err)
        if cause is not None:
            return _interrupted_exit(out, cause)
        raise
    finally:
        if remove_handler is not None:
            remove_handler()


def _interrupted_exit(out: LazyConsole, err: BaseException) -> int:
    if isinstance(err, Terminated):
        out.print("[red]terminated[/] (SIGTERM)")
        return EXIT_TERMINATED
    out.print("[red]interrupted[/]")
    return 130


def _interrupted(err: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt ``err`` comes of, if any: Ctrl-C while an extension module runs
    Python code (Mitsuba's ``set_variant`` importing its integrators) reaches us as the
    extension's SystemError or RuntimeError with the KeyboardInterrupt as its cause."""
    seen: set[int] = set()
    cause: BaseException | None = err
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None


def _exit_at_once(code: int) -> None:
    """End this process with ``code`` now, without the interpreter's teardown (module by
    module, numpy's included: ~12 ms, a tenth of a ``validate compare`` run), when there is
    nothing to tear down: the command says so (``exit_at_once``: it leaves no file open), no
    exit handler is registered (matplotlib, logging, ``weakref.finalize`` register one), no
    other Python thread runs, and no profiler or tracer (cProfile, coverage) waits to report
    at exit. Otherwise, or if stdout or stderr cannot be flushed, it returns and the process
    exits as usual."""
    import atexit
    import os

    monitoring = getattr(sys, "monitoring", None)  # Python 3.12+ (coverage's sysmon core)
    handlers = getattr(atexit, "_ncallbacks", None)  # CPython's; elsewhere: the usual exit
    if (handlers is None or handlers() or sys.getprofile() is not None
            or sys.gettrace() is not None
            or ("threading" in sys.modules and sys.modules["threading"].active_count() > 1)
            or (monitoring is not None
                and any(monitoring.get_tool(i) for i in range(6)))):
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):  # a closed pipe or file: the usual exit reports it
        return
    os._exit(code)


def _log_to(console: LazyConsole):  # type: ignore[no-untyped-def]
    """Print the ``validate`` logger's warnings on ``console``; returns what undoes it."""
    import logging

    class ConsoleLogHandler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            console.print(f"[yellow]warning:[/] {esc(record.getMessage())}")

    handler = ConsoleLogHandler(logging.WARNING)
    library_log = logging.getLogger("validate")
    library_log.addHandler(handler)
    return lambda: library_log.removeHandler(handler)


if __name__ == "__main__":
    sys.exit(main())
