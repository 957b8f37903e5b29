"""Formatting helpers of the report's template: numbers, JSON nulls with a non-finite reason,
sort keys and the generic \"more data\" rows."""

from __future__ import annotations

import json
from typing import Any

SWEEP_FILE = "sweep.json"

# -- formatting helpers used by the template ------------------------------------------------
_NONFINITE_TEXT = {"+Infinity": "\u221e", "-Infinity": "-\u221e", "NaN": "NaN"}
_NONFINITE_SORT = {"+Infinity": "Infinity", "-Infinity": "-Infinity", "NaN": ""}


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _metric(d: dict[str, Any] | None, key: str, digits: int = 3) -> str:
    """``d[key]`` formatted; a JSON null with a ``key_nonfinite`` reason shows that value."""
    if not d:
        return "-"
    value = d.get(key)
    if value is None:
        return _NONFINITE_TEXT.get(d.get(f"{key}_nonfinite", ""), "-")
    return _fmt(value, digits)


def _change(entry: dict[str, Any] | None) -> str:
    """A baseline comparison's metric (``{"baseline", "current", "margin", "status"}``,
    validate.judge.baselines) as ``b -> c (+d, margin m: status)``, the two values with as many
    digits as it takes to tell them apart: a regression of 2e-5 on 25.7 read "25.7 -> 25.7"."""
    if not isinstance(entry, dict):
        return "-"
    b, c = entry.get("baseline"), entry.get("current")
    if not (isinstance(b, int | float) and isinstance(c, int | float)):
        return f"{_fmt(b)} \u2192 {_fmt(c)}"
    digits = 3
    while digits < 12 and b != c and f"{b:.{digits}g}" == f"{c:.{digits}g}":
        digits += 1
    text = f"{b:.{digits}g} \u2192 {c:.{digits}g} ({c - b:+.2g}"
    if isinstance(entry.get("margin"), int | float):
        text += f", margin {entry['margin']:.2g}"
    if entry.get("status"):
        text += f": {entry['status']}"
    return text + ")"


def _sortval(d: dict[str, Any] | None, key: str) -> str:
    """A number JavaScript's Number() parses ("" = missing, sorts last)."""
    if not d:
        return ""
    value = d.get(key)
    if value is None:
        return _NONFINITE_SORT.get(d.get(f"{key}_nonfinite", ""), "")
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int | float):
        return repr(float(value))
    return ""


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """(dotted key, text) of every leaf of a nested record, for the "other" cells (a record
    reads as ``status=pass, z.max=3.1`` instead of raw JSON)."""
    out: list[tuple[str, str]] = []
    for key, value in d.items():
        if key.endswith("_nonfinite"):
            continue
        if isinstance(value, dict):
            out.extend(_flatten(value, f"{prefix}{key}."))
        elif isinstance(value, list):
            out.append((f"{prefix}{key}", "[" + ", ".join(_fmt(v, 4) for v in value) + "]"))
        else:
            out.append((f"{prefix}{key}", _metric(d, key, 4)))
    return out


def _scalar_items(d: dict[str, Any], skip: frozenset[str]) -> list[tuple[str, str]]:
    """(key, text) of entries the page does not lay out itself."""
    out = []
    for key, value in d.items():
        if key in skip or key.endswith("_nonfinite"):
            continue
        if isinstance(value, dict):
            text = ", ".join(f"{k}={v}" for k, v in _flatten(value))
        elif isinstance(value, list) and all(not isinstance(v, dict | list) for v in value):
            text = ", ".join(_fmt(v, 4) for v in value)
        elif isinstance(value, list):
            text = json.dumps(value, allow_nan=False, default=str)
        else:
            text = _metric(d, key, 4)
        out.append((key, text))
    return out


