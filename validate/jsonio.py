"""JSON without NaN or Infinity (DESIGN.md: such numbers are written as null with a reason).

``json_safe`` turns a tree of dicts / lists / numpy scalars into plain JSON values: a
non-finite float stored under key ``k`` becomes ``null`` with ``k_nonfinite`` beside it
(``"NaN"``, ``"+Infinity"`` or ``"-Infinity"``); inside a list it becomes ``null``.
Shared by ``results.json`` (``validate.report.results``) and ``validate compare --json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def nonfinite_reason(value: float) -> str:
    return "NaN" if math.isnan(value) else ("+Infinity" if value > 0 else "-Infinity")


def json_safe(value: Any) -> Any:
    """Recursively replace non-finite floats by None (+ a reason key), numpy by Python."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if isinstance(v, float | np.floating) and not math.isfinite(float(v)):
                out[k] = None
                out[f"{k}_nonfinite"] = nonfinite_reason(float(v))
            else:
                out[k] = json_safe(v)
        return out
    if isinstance(value, list | tuple):
        return [json_safe(v) if not (isinstance(v, float | np.floating)
                                     and not math.isfinite(float(v))) else None
                for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def dumps(data: Any, indent: int | None = 2) -> str:
    """JSON text of ``data``; raises ValueError if a non-finite number slipped through."""
    return json.dumps(json_safe(data), indent=indent, allow_nan=False)
