"""What a sweep measured: one ``PointResult`` per grid point, the ``SweepResult`` of a sweep, and
the ``SweepFailure`` that stands in for a sweep that could not run."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from validate.judge import metrics as m
from validate.sweeps.grid import Point
from validate.sweeps.spec import SweepSpec


@dataclass
class PointResult:
    point: Point
    triangles: int
    raster_ms: float | None  # median frame (draw + finish) after warm-up (raster target)
    raster: dict[str, Any]  # frame times, GPU timer, compile, first frame, GPU bytes
    measured_s: float | None  # the measured pass's render time (reference-convergence target)
    measured_spp: int | None  # its samples per pixel
    reference_s: float  # render time of the converged reference this point is compared with
    reference_reused: bool  # that reference was rendered for an earlier point (or cached)
    reference_spp: int  # its samples per pixel
    metrics: dict[str, m.Metrics]  # region -> metrics (interior: DESIGN.md's; others: subsets)
    peak_rss_bytes: int | None
    memory_note: str = ""
    floor: m.Metrics | None = None  # the floor reference against the converged one (interior)

    @property
    def cost(self) -> float:
        """Raster ms per frame (raster target) or measured pass seconds (reference target)."""
        value = self.raster_ms if self.measured_s is None else self.measured_s
        return float("nan") if value is None else float(value)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.point.index,
            "label": self.point.label,
            "values": self.point.values,
            "assignments": self.point.assignments,
            "triangles": self.triangles,
            "raster_ms": self.raster_ms,
            "raster": self.raster,
            "measured_s": self.measured_s,
            "measured_spp": self.measured_spp,
            "reference_s": self.reference_s,
            "reference_reused": self.reference_reused,
            "reference_spp": self.reference_spp,
            "peak_rss_bytes": self.peak_rss_bytes,
            "memory_note": self.memory_note or None,
            "metrics": {r: mm.to_dict() for r, mm in self.metrics.items()},
            "reference_floor": self.floor.to_dict() if self.floor is not None else None,
        }


@dataclass
class SweepResult:
    spec: SweepSpec
    points: list[PointResult]
    references: list[dict[str, Any]]  # every distinct reference rendered (fingerprints, times)
    provenance: dict[str, Any]
    wall_s: float
    analysis: dict[str, Any] = field(default_factory=dict)

    @property
    def cost_name(self) -> str:
        return "raster_ms" if self.spec.target == "raster" else "measured_s"

    def costs(self) -> list[float]:
        return [p.cost for p in self.points]

    def errors(self, metric: str = "rel_mae", region: str = "interior") -> list[float]:
        out = []
        for p in self.points:
            mm = p.metrics.get(region)
            out.append(float(getattr(mm, metric)) if mm is not None and mm.pixels else math.nan)
        return out


@dataclass
class SweepFailure:
    """A sweep of ``validate run`` that raised: reported, and the run fails."""

    name: str
    file: str
    error: str
