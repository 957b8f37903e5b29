"""What a sweep's results say: series, log-log convergence fits, the Pareto front of cost
against error, the cost of reaching an error target and the reference's own floor."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from validate.sweeps import tradeoffs
from validate.sweeps.spec import fmt_value

if TYPE_CHECKING:
    from validate.sweeps.results import SweepResult

ERROR_METRIC = "rel_mae"  # the error axis of every plot and of the Pareto front


# -- analysis ------------------------------------------------------------------------------
def series(result: SweepResult) -> dict[str, list[int]]:
    """Point indices per series: the points that share every axis value except ``analysis.x``,
    ordered by x (one series, ``all``, when only x varies)."""
    x = result.spec.analysis.x
    out: dict[str, list[int]] = {}
    for i, p in enumerate(result.points):
        label = " ".join(f"{k}={fmt_value(v)}" for k, v in p.point.values.items() if k != x)
        out.setdefault(label or "all", []).append(i)
    if x is not None:
        for idx in out.values():
            idx.sort(key=lambda i: float(result.points[i].point.values[x]))
    return out


def x_values(result: SweepResult, idx: list[int]) -> list[float]:
    x = result.spec.analysis.x
    if x is None:
        return []
    return [float(result.points[i].point.values[x]) for i in idx]


def analyse(result: SweepResult) -> dict[str, Any]:
    """Pareto front, log-log fits per series / region / metric, and the cost of the error target."""
    spec, analysis = result.spec, result.spec.analysis
    costs = result.costs()
    errors = result.errors(ERROR_METRIC)
    out: dict[str, Any] = {
        "error_metric": ERROR_METRIC,
        "cost": result.cost_name,
        "pareto": tradeoffs.pareto_front(costs, errors),
        "x": analysis.x,
        "group": analysis.group,
        "error_target": analysis.error_target,
        "fits": {},
        "targets": {},
    }
    for label, idx in series(result).items():
        xs = x_values(result, idx)
        if xs:
            fits: dict[str, Any] = {}
            for region in spec.regions:
                for metric in analysis.fit_metrics:
                    ys = [result.errors(metric, region)[i] for i in idx]
                    entry = {"all": _fit_dict(tradeoffs.loglog_fit(xs, ys))}
                    if analysis.fit_min_x is not None:
                        entry["asymptotic"] = _fit_dict(
                            tradeoffs.loglog_fit(xs, ys, analysis.fit_min_x))
                    fits.setdefault(region, {})[metric] = entry
            out["fits"][label] = fits
        target_costs: dict[str, list[float]] = {}
        if xs:
            target_costs[analysis.x or "x"] = xs
        if spec.target == "raster":
            target_costs["triangles"] = [float(result.points[i].triangles) for i in idx]
        target_costs[result.cost_name] = [costs[i] for i in idx]
        targets = {}
        for region in spec.regions:
            ys = [result.errors(ERROR_METRIC, region)[i] for i in idx]
            reached = tradeoffs.cost_at_target(ys, target_costs, analysis.error_target)
            for k in ("index", "best_index"):
                if reached.get(k) is not None:
                    reached[k] = idx[int(reached[k])]
            if not reached["reached"] and xs:
                fit = out["fits"].get(label, {}).get(region, {}).get(ERROR_METRIC, {})
                line = fit.get("asymptotic") or fit.get("all")
                if line and line["slope"] < 0:
                    reached["extrapolated_x"] = 10.0 ** (
                        (math.log10(analysis.error_target) - line["intercept"]) / line["slope"])
                    reached["extrapolated_from"] = ("asymptotic" if fit.get("asymptotic")
                                                    else "all") + " fit"
            floors = floor_values(result)
            if floors and analysis.error_target < max(floors):
                # the converged reference itself may be off by about the floor: an error below
                # it is not measurable against this reference
                reached["below_reference_floor"] = True
            targets[region] = reached
        out["targets"][label] = targets
    return out


def _fit_dict(fit: tradeoffs.Fit | None) -> dict[str, float] | None:
    return fit.to_dict() if fit is not None else None


# -- files ---------------------------------------------------------------------------------


def floor_values(result: SweepResult, metric: str = ERROR_METRIC) -> list[float]:
    """Distinct interior ``metric`` of the floor reference against the converged one."""
    return sorted({float(getattr(p.floor, metric)) for p in result.points if p.floor is not None})
