"""``validate report``: re-render a run folder's index.html from its files (the module is not
named report.py, beside validate/report/, to keep the two apart)."""

from __future__ import annotations

import argparse
from typing import Any

from validate.cli.common import (
    DEFAULT_OUT,
    EXIT_OK,
    esc,
    make_console,
)


def cmd_report(args: argparse.Namespace) -> int:
    from validate.report import page as report

    path = report.write_report(args.folder)
    make_console().print(f"wrote {esc(path)}")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("report", help="re-render a run folder's index.html from its files",
                       description="Render DIR/index.html from DIR/results.json, the images it "
                                   "names and any DIR/sweeps/*/sweep.json (e.g. after adding a "
                                   "sweep to a run folder).")
    p.add_argument("folder", nargs="?", default=DEFAULT_OUT, metavar="DIR",
                   help=f"the run folder (default: {DEFAULT_OUT})")
    p.set_defaults(func=cmd_report)
