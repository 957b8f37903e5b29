"""The ``[expect]`` table of scene format v1: per-scene acceptance (bounds, their basis: a
derivation or a measurement with its date and provenance, the judged-fraction floor) and the
expected deviations. Read by ``validate.scene.loader``; errors name the file and the key."""

from __future__ import annotations

import datetime
import math
from typing import get_args

from validate.scene.classes import approximations, exact_bounds
from validate.scene.model import (
    DeviationExpectation,
    Expectation,
    Measurement,
    Scene,
)
from validate.scene.tables import (
    Table,
)


def read_expect(table: Table) -> Expectation:
    def bound(name: str) -> float | None:
        """An optional error bound: any finite positive number (no float32-safe limit)."""
        if not table.has(name):
            table.used.add(name)
            return None
        return table.number(name, None, check=lambda v: v > 0.0, rule="> 0", limit=math.inf)

    rel_mae = bound("rel_mae")
    max_rel = bound("max_rel")
    table.used.update({"rel_mae", "max_rel"})
    options = get_args(DeviationExpectation)
    shadow: DeviationExpectation = table.choice("shadow", options, "report")
    occlusion: DeviationExpectation = table.choice("ambient_occlusion", options, "report")
    parallax: DeviationExpectation = table.choice("parallax", options, "report")
    bg_rel_mae = bound("background_rel_mae")
    bg_max_rel = bound("background_max_rel")
    table.used.update({"background_rel_mae", "background_max_rel"})
    note = table.string("note", "")
    detect_bias = table.number("detect_bias", 0.01, check=lambda v: 0.0 < v < 1.0,
                               rule="in (0, 1)")
    derivation = table.string("derivation", "")
    measured = (_measurement(Table(table.ctx, table.raw("measured"), table.sub("measured")))
                if table.has("measured") else None)
    table.used.add("measured")
    floor = None
    floor_why = table.string("judged_fraction_why", "")
    if table.has("judged_fraction"):
        floor = table.number("judged_fraction", None, check=lambda v: 0.0 < v <= 1.0,
                             rule="in (0, 1]")
        if not floor_why.strip():
            raise table.error("judged_fraction_why", "must say why the scene's judged-fraction "
                              "floor differs from its class's default (docs/scene-format.md)")
    table.used.add("judged_fraction")
    table.finish()
    return Expectation(table.key, rel_mae, max_rel, shadow, occlusion, note,
                       detect_bias=detect_bias, parallax=parallax,
                       background_rel_mae=bg_rel_mae, background_max_rel=bg_max_rel,
                       derivation=derivation, measured=measured, judged_fraction=floor,
                       judged_fraction_why=floor_why)


def _measurement(table: Table) -> Measurement:
    """``[expect.measured]``: the error a bound was set from, its date and provenance."""
    def value(name: str) -> float | None:
        if not table.has(name):
            table.used.add(name)
            return None
        return table.number(name, None, check=lambda v: v >= 0.0, rule=">= 0", limit=math.inf)

    rel_mae, max_rel = value("rel_mae"), value("max_rel")
    if rel_mae is None and max_rel is None:
        raise table.error("rel_mae", "a measurement needs rel_mae or max_rel")
    raw_date = table.data.get("date")
    if isinstance(raw_date, datetime.date) and not isinstance(raw_date, datetime.datetime):
        # TOML's own local date (date = 2024-05-01, unquoted) is the YYYY-MM-DD the docs ask
        table.used.add("date")
        date = raw_date.isoformat()
    else:
        date = table.string("date")
    try:
        datetime.date.fromisoformat(date)
    except ValueError:
        raise table.error("date", f"must be an ISO date YYYY-MM-DD, got {date!r}") from None
    provenance = table.string("provenance")
    if not provenance.strip():
        raise table.error("provenance", "must say where the measurement was made")
    table.finish()
    return Measurement(table.key, rel_mae, max_rel, date, provenance)


def check_exact_bounds(scene: Scene, root: Table) -> None:
    """An exact scene may state bounds above the suite's float32 bounds only with a stated
    derivation of them (``expect.derivation``): else a raise would hide a real difference."""
    e = scene.expect
    if e.derivation.strip() or approximations(scene):
        return
    exact = exact_bounds(scene)
    raised = [f"{name} {value:g} > {bound:g}" for name, value, bound in (
        ("rel_mae", e.rel_mae, exact.rel_mae), ("max_rel", e.max_rel, exact.max_rel),
        ("background_rel_mae", e.background_rel_mae, exact.rel_mae),
        ("background_max_rel", e.background_max_rel, exact.max_rel))
        if value is not None and value > bound]
    if raised:
        raise root.error("expect.derivation", "an exact scene raises its bounds above the "
                         f"float32 bounds ({', '.join(raised)}): state their derivation "
                         "(expect.derivation), or keep the defaults")
