"""``validate scenes``: list scenes with their tags and descriptions.

On a terminal: a table. Piped into another program: one line per scene, ``name<TAB>tags<TAB>
description`` (tags comma-separated), never wrapped. Every scene file that does not load is
named on stderr, the others are still listed, and the command exits 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from validate.cli.common import (
    DEFAULT_SCENES,
    EXIT_ERROR,
    EXIT_OK,
    SceneFilesError,
    load_each,
    make_console,
    print_scene_errors,
    scene_arguments,
)


def cmd_scenes(args: argparse.Namespace) -> int:
    scenes, errors = load_each(args.scenes or [DEFAULT_SCENES])
    if errors and not scenes:  # nothing to list: the errors once (main prints them)
        raise errors[0] if len(errors) == 1 else SceneFilesError(errors)
    if sys.stdout.isatty():
        from rich.console import Console
        from rich.table import Table

        table = Table(show_lines=False)
        for col in ("name", "tags", "description"):
            table.add_column(col, overflow="fold")
        for s in scenes:
            table.add_row(s.name, ", ".join(s.tags), s.description)
        Console().print(table)
    else:
        for s in scenes:
            fields = (s.name, ",".join(s.tags), s.description)
            sys.stdout.write("\t".join(" ".join(f.split()) for f in fields) + "\n")
    print_scene_errors(make_console(), errors)
    return EXIT_ERROR if errors else EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("scenes", help="list scenes with their tags and descriptions",
                       description="List scenes: a table on a terminal, one tab-separated line "
                                   "per scene (name, tags, description) when piped.")
    scene_arguments(p)
    p.set_defaults(func=cmd_scenes)
