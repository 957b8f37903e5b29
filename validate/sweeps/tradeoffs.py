"""Speed against error: the Pareto front of (cost, error) points, log-log convergence fits and the
cost of reaching an error target. Pure functions on plain numbers (used by ``validate.sweeps``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any


def pareto_front(costs: Sequence[float], errors: Sequence[float]) -> list[int]:
    """Indices of the points no other point dominates (another point is at least as cheap AND at
    least as accurate, and strictly better in one), sorted by cost. Non-finite points never
    belong to the front."""
    pts = [(c, e, i) for i, (c, e) in enumerate(zip(costs, errors, strict=True))
           if math.isfinite(c) and math.isfinite(e)]
    pts.sort(key=lambda t: (t[0], t[1]))
    front: list[int] = []
    best = math.inf
    for _cost, e, i in pts:
        if e < best:
            front.append(i)
            best = e
    # ties in cost: the sort put the lowest error first, so later equal-cost points are dominated
    return front


@dataclass(frozen=True)
class Fit:
    """log10(y) = slope * log10(x) + intercept over ``n`` points with x in [x_min, x_max]."""

    slope: float
    intercept: float
    r2: float
    n: int
    x_min: float
    x_max: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def loglog_fit(x: Sequence[float], y: Sequence[float], x_min: float | None = None) -> Fit | None:
    """Least-squares line through (log10 x, log10 y) over the points with x, y > 0 (and
    x >= ``x_min``); None with fewer than two such points or a single distinct x."""
    pairs = [(math.log10(a), math.log10(b)) for a, b in zip(x, y, strict=True)
             if a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)
             and (x_min is None or a >= x_min)]
    if len(pairs) < 2:
        return None
    n = len(pairs)
    mx = sum(p[0] for p in pairs) / n
    my = sum(p[1] for p in pairs) / n
    sxx = sum((p[0] - mx) ** 2 for p in pairs)
    if sxx == 0.0:
        return None
    sxy = sum((p[0] - mx) * (p[1] - my) for p in pairs)
    slope = sxy / sxx
    intercept = my - slope * mx
    syy = sum((p[1] - my) ** 2 for p in pairs)
    residual = sum((p[1] - (slope * p[0] + intercept)) ** 2 for p in pairs)
    r2 = 1.0 - residual / syy if syy > 0 else 1.0
    xs = [10.0 ** p[0] for p in pairs]
    return Fit(slope, intercept, r2, n, min(xs), max(xs))


def _interp_log(e0: float, e1: float, v0: float, v1: float, target: float) -> float:
    """v at error ``target`` on the straight line through (log e0, log v0), (log e1, log v1)."""
    if e0 == e1 or min(e0, e1, v0, v1, target) <= 0:
        return v1
    t = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
    return math.exp(math.log(v0) + t * (math.log(v1) - math.log(v0)))


def cost_at_target(errors: Sequence[float], costs: Mapping[str, Sequence[float]],
                   target: float) -> dict[str, Any]:
    """What reaching ``error <= target`` costs along a series ordered by increasing effort.

    ``costs`` maps names (``segments``, ``triangles``, ``raster_ms``) to per-point values.
    Returns ``reached`` (bool), ``first``: the index and costs of the first point meeting the
    target, and ``interpolated``: each cost at the target on the log-log line between that point
    and the one before it (None when the first point already meets it). When the target is never
    met: ``best`` is the index of the smallest error.
    """
    for i, e in enumerate(errors):
        if math.isfinite(e) and e <= target:
            first = {name: values[i] for name, values in costs.items()}
            interpolated = None
            if i > 0 and math.isfinite(errors[i - 1]):
                interpolated = {
                    name: _interp_log(errors[i - 1], e, values[i - 1], values[i], target)
                    for name, values in costs.items()
                }
            return {"reached": True, "index": i, "error": e, "first": first,
                    "interpolated": interpolated}
    finite = [(e, i) for i, e in enumerate(errors) if math.isfinite(e)]
    best = min(finite)[1] if finite else None
    return {"reached": False, "best_index": best,
            "best_error": errors[best] if best is not None else None}
