"""``validate scenes``: list scenes with their tags and descriptions."""

from __future__ import annotations

import argparse
from typing import Any

from validate.cli.common import (
    DEFAULT_SCENES,
    EXIT_OK,
    load_all,
)


def cmd_scenes(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    scenes = load_all(args.scenes or [DEFAULT_SCENES])
    table = Table(show_lines=False)
    for col in ("name", "tags", "description"):
        table.add_column(col, overflow="fold")
    for s in scenes:
        table.add_row(s.name, ", ".join(s.tags), s.description)
    Console().print(table)
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("scenes", help="list scenes with their tags and descriptions")
    p.add_argument("scenes", nargs="*", metavar="SCENE.toml|DIR",
                   help=f"scene files or folders (default: {DEFAULT_SCENES}/)")
    p.set_defaults(func=cmd_scenes)
