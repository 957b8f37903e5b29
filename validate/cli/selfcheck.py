"""``validate selfcheck``: both renderers and Mitsuba's BSDF against float64 closed forms
(``validate.selfcheck``). Exit 0 when every case is within its bound, 1 otherwise."""

from __future__ import annotations

import argparse
import json
from typing import Any

from validate.cli.common import EXIT_FAILED, EXIT_OK, esc, make_console


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3g}"


def cmd_selfcheck(args: argparse.Namespace) -> int:
    from rich.table import Table

    from validate.selfcheck import run_selfcheck

    results = run_selfcheck(args.variant)
    out = make_console()
    if args.json:
        print(json.dumps([r.to_dict() for r in results], indent=2))
    else:
        table = Table(title="validate selfcheck: max_rel against float64 closed forms "
                            "(raw / beyond the float32 budget)")
        for col in ("case", "closed form", "raster", "Mitsuba", "bound", "ok"):
            table.add_column(col, overflow="fold")
        for r in results:
            table.add_row(
                esc(r.case), esc(r.quantity),
                f"{_fmt(r.raster_max_rel)} / {_fmt(r.raster)}",
                f"{_fmt(r.mitsuba_max_rel)} / {_fmt(r.mitsuba)}", f"{r.bound:.3g}",
                "[green]ok[/]" if r.ok else "[red]FAIL[/]")
        out.print(table)
    failed = [r for r in results if not r.ok]
    if failed:
        out.print(f"[red]{len(failed)} of {len(results)} closed-form cases fail:[/] "
                  + esc(", ".join(r.case for r in failed)))
        return EXIT_FAILED
    if not args.json:
        out.print(f"all {len(results)} closed-form cases within their bounds")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "selfcheck", help="check both renderers and Mitsuba's BSDF against float64 closed forms",
        description="Render closed-form cases (point, spot and directional lights on a plane, "
                    "Phong and Blinn-Phong highlights, a uniform environment on a mirror, "
                    "nearest and bilinear textures) with the raster and with Mitsuba, integrate "
                    "rt_phong's lobes, and compare each with its float64 closed form. Exit "
                    "status 0 when every case is within its bound, 1 otherwise.")
    p.add_argument("--variant", default=None,
                   help="Mitsuba variant (default: llvm_ad_rgb if usable, else scalar_rgb)")
    p.add_argument("--json", action="store_true", help="print the cases as JSON")
    p.set_defaults(func=cmd_selfcheck)
