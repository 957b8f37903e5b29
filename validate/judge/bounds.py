"""How much of a scene is judged, how much of its bound it uses, and its three-way verdict.

- ``judged_fraction``: the judged share of the covered pixels (interior + edge pixels), the
  excluded pixels counted by reason (``validate.judge.masks``), against the scene's floor
  (``validate.scene.classes.judged_floor``): below it the scene fails, naming the reasons.
- ``edge_budget``: the sub-pixel bound of an edge pixel (silhouettes, mixed objects), judged
  against the reference's coverage-weighted average of the same samples instead of dropped.
- ``bound_use``: the judged error over the bound, per metric; a stated bound more than
  ``LOOSE`` times the current error is reported as loose.
- ``scene_verdict``: pass, warn (a quality warning: within the bound but over ``WARN_USE`` of
  it, or passing only under an approximation's relaxed bounds) or fail, and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from validate.judge import metrics as m
from validate.judge.masks import NOT_EXCLUSIONS
from validate.judge.tolerances import Tolerance, Verdict, float32_budget
from validate.scene.classes import exact_bounds, judged_floor, scene_class
from validate.scene.model import Scene

# A bound more than 2x the current error is loose: it would let the error double unnoticed.
LOOSE = 2.0
# Over 80 % of its bound a scene passes with a quality warning: the run-to-run spread of the
# judged error between hosts (DESIGN.md: 16 vs 8 Dr.Jit lanes moved max_rel by 7e-5, about two
# thirds of the exact bound) can take such a scene over its bound on another machine.
WARN_USE = 0.8

SceneVerdict = Literal["pass", "warn", "fail", "not_applicable"]


# -- judged fraction -------------------------------------------------------------------------
# What the most frequent reason for leaving pixels unjudged usually means, for the message.
EXCLUSION_HINTS = {
    "intersection": (
        "; most are samples whose first two surfaces lie within the depth budget of each other:"
        " interpenetrating or coplanar surfaces, or a 24-bit depth buffer too coarse at this"
        " distance (its budget grows as distance^2 / camera.near, so a larger camera.near"
        " shrinks it; docs/meshes.md), or, for an object much smaller than its distance, the"
        " hit points' own float32 error (16 eps32 x distance: 1e-3 m at 1000 m), which only a"
        " nearer camera shrinks"),
}


@dataclass(frozen=True)
class JudgedFraction:
    value: float  # judged / covered (1.0 when nothing is covered)
    judged: int  # interior + judged edge pixels
    covered: int  # pixels some raster sample covers
    floor: float
    floor_why: str
    excluded: dict[str, int]  # reason -> covered pixels left unjudged for it (may overlap)

    @property
    def ok(self) -> bool:
        return self.covered == 0 or self.value >= self.floor

    def reason(self) -> str:
        worst = sorted(self.excluded.items(), key=lambda kv: -kv[1])
        named = ", ".join(f"{k} {v}" for k, v in worst if v) or "none counted"
        hint = EXCLUSION_HINTS.get(worst[0][0], "") if worst and worst[0][1] else ""
        return (f"judged fraction {self.value:.3f} < floor {self.floor:g} ({self.floor_why}): "
                f"{self.covered - self.judged} of {self.covered} covered pixels unjudged "
                f"({named}){hint}")

    def to_dict(self) -> dict[str, object]:
        return {"value": self.value, "judged": self.judged, "covered": self.covered,
                "floor": self.floor, "floor_why": self.floor_why, "ok": self.ok,
                "excluded": dict(self.excluded)}


def judged_fraction(scene: Scene, counts: dict[str, int]) -> JudgedFraction:
    """From the mask counts (``validate.judge.masks.coverage_masks``): every count key that is
    not in ``NOT_EXCLUSIONS`` is a reason a covered pixel was left out."""
    covered = counts.get("covered", 0)
    judged = counts.get("interior", 0) + counts.get("judged_edges", 0)
    floor, why = judged_floor(scene)
    excluded = {k: v for k, v in counts.items() if k not in NOT_EXCLUSIONS}
    return JudgedFraction(judged / covered if covered else 1.0, judged, covered, floor, why,
                          excluded)


# -- the edge pixels' sub-pixel bound --------------------------------------------------------
def edge_budget(scene: Scene, reference: np.ndarray, displacement_px: float) -> np.ndarray:
    """(H, W, 3) float64 absolute bound of |test - reference| at an edge pixel whose k x k
    samples hit the same objects, on the same sides, in both renderers (mixed objects, or an
    object and the background).

    Both images are box averages of the same samples. Each sample differs by its shading
    point's displacement (``displacement_px``) times the image gradient; across an edge the
    gradient between pixels is the edge contrast, larger than the surface's own, so the full
    gradient (not only the interior's) bounds it.

    A pixel where some sample's object or side differs is not judged: its error is the
    contrast of two surfaces at that sample, and pixel values do not bound one sample's
    radiance (measured: hard_extreme_scale squashed to 1e-6, a sample 5 % brighter than every
    pixel around it, on the face the raster's depth test lost). It is counted under
    ``coverage_disagreement`` and so limited by the judged-fraction floor.
    """
    everywhere = np.ones(reference.shape[:2], bool)
    return float32_budget(scene, reference, everywhere, displacement_px)


@dataclass(frozen=True)
class EdgeCheck:
    pixels: int
    max_rel_excess: float  # max over the edges of the error beyond edge_budget, relative
    pixel: tuple[int, int] | None  # (x, y) of it

    def to_dict(self) -> dict[str, object]:
        return {"pixels": self.pixels, "max_rel_excess": self.max_rel_excess,
                "pixel": list(self.pixel) if self.pixel else None}


def check_edges(test: np.ndarray, reference: np.ndarray, edges: np.ndarray,
                interior: np.ndarray, budget: np.ndarray) -> EdgeCheck:
    """The error of the edge pixels beyond their bound, relative to max(|ref|, tau P) with P
    the reference's peak over the interior and the edges."""
    t = np.asarray(test, np.float64)
    r = np.asarray(reference, np.float64)
    _, peak = m.relative_error(t, r, edges | interior)
    with np.errstate(invalid="ignore"):
        excess = np.maximum(np.abs(t - r) - budget, 0.0) / np.maximum(
            np.abs(r), m.TAU * peak if peak > 0 else 1e-30)
    excess = np.where(edges[..., None] & np.isfinite(excess), excess, 0.0)
    if not edges.any():
        return EdgeCheck(0, 0.0, None)
    y, x, _ = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return EdgeCheck(int(edges.sum()), float(excess[y, x].max()), (int(x), int(y)))


# -- bound use and the three-way verdict -----------------------------------------------------
@dataclass(frozen=True)
class BoundUse:
    """The judged error over the bound, per metric (max_rel: the smaller of the raw value and
    the part beyond the float32 budget, as the check judges it)."""

    rel_mae: float
    max_rel: float
    source: str  # "default" (the suite's), "scene" ([expect]) or "derived"
    basis: str  # "float32", "derivation", "measured" or "unstated"
    loose: list[str] = field(default_factory=list)  # stated bounds > LOOSE x the error
    # the edge pixels' max_rel beyond their sub-pixel bound over max_rel, and the background's
    # metrics over their bounds: judged against bounds too, so they use them as well
    edges: float = 0.0
    background: float = 0.0

    @property
    def use(self) -> float:
        return max(self.rel_mae, self.max_rel, self.edges, self.background)

    @property
    def worst(self) -> str:
        """The judged quantity that uses most of its bound."""
        return max((("rel_mae", self.rel_mae), ("max_rel", self.max_rel),
                    ("the edges' max_rel", self.edges), ("the background", self.background)),
                   key=lambda item: item[1])[0]

    def to_dict(self) -> dict[str, object]:
        return {"rel_mae": self.rel_mae, "max_rel": self.max_rel, "edges": self.edges,
                "background": self.background, "use": self.use,
                "source": self.source, "basis": self.basis, "loose": list(self.loose)}


def judged_errors(metrics: m.Metrics, excess: float | None, mae_excess: float | None
                  ) -> tuple[float, float]:
    """(rel_mae, max_rel) as the checks judge them: each the smaller of the raw metric and the
    part beyond its budget where one was computed (None: the raw metric)."""
    return (metrics.rel_mae if mae_excess is None else min(metrics.rel_mae, mae_excess),
            metrics.max_rel if excess is None else min(metrics.max_rel, excess))


def bound_use(scene: Scene, tol: Tolerance | None, metrics: m.Metrics | None,
              excess: float | None, mae_excess: float | None = None,
              edges: EdgeCheck | None = None, background: m.Metrics | None = None,
              background_tol: Tolerance | None = None) -> BoundUse | None:
    """Each judged quantity over its bound: the interior's rel_mae and max_rel, the edge
    pixels' max_rel beyond their sub-pixel bound (judged against max_rel) and the background's
    metrics (judged against the background bounds). A scene is as close to failing as the
    nearest of them."""
    if tol is None or metrics is None or metrics.pixels == 0:
        return None
    judged_mae, judged_max = judged_errors(metrics, excess, mae_excess)
    use_mae = judged_mae / tol.rel_mae if tol.rel_mae > 0 else float("inf")
    use_max = judged_max / tol.max_rel if tol.max_rel > 0 else float("inf")
    use_edges = 0.0
    if edges is not None and edges.pixels:
        use_edges = (edges.max_rel_excess / tol.max_rel if tol.max_rel > 0
                     else float("inf") if edges.max_rel_excess > 0 else 0.0)
    use_background = 0.0
    if background is not None and background.pixels and background_tol is not None:
        use_background = max(
            background.rel_mae / background_tol.rel_mae if background_tol.rel_mae > 0
            else float("inf"),
            background.max_rel / background_tol.max_rel if background_tol.max_rel > 0
            else float("inf"))
    e = scene.expect
    basis = ("float32" if tol.source == "default" else "derivation" if e.derivation.strip()
             else "measured" if e.measured is not None else "unstated")
    loose: list[str] = []
    if tol.source == "scene":
        # max_rel bounds the edge pixels too: it is loose only if they are far within it too
        for name, use, stated in (("rel_mae", use_mae, e.rel_mae),
                                  ("max_rel", max(use_max, use_edges), e.max_rel)):
            if stated is not None and use * LOOSE < 1.0:
                loose.append(f"{name} bound {stated:g} is {1.0 / use:.3g} x the current error"
                             if use > 0 else f"{name} bound {stated:g}: the judged error is 0")
    return BoundUse(use_mae, use_max, tol.source, basis, loose, use_edges, use_background)


@dataclass(frozen=True)
class SceneJudgement:
    """A scene's three-way verdict (dEQP's pass / quality warning / fail) and why; a scene the
    renderer under test cannot be judged on is ``not_applicable`` (never judged at all)."""

    verdict: SceneVerdict
    why: str
    scene_class: str

    def to_dict(self) -> dict[str, object]:
        return {"verdict": self.verdict, "why": self.why, "class": self.scene_class}


def scene_verdict(scene: Scene, verdict: Verdict, use: BoundUse | None,
                  metrics: m.Metrics | None, excess: float | None,
                  fraction: JudgedFraction | None, mae_excess: float | None = None
                  ) -> SceneJudgement:
    """fail: the verdict failed, or a stochastic reference could not decide (``status``
    too_noisy says which); warn: within the bound but over ``WARN_USE`` of it, or an
    approximation that would fail the exact scenes' float32 bounds (it passes only under its
    relaxed bounds); pass otherwise."""
    cls = scene_class(scene)
    if verdict.reasons:
        return SceneJudgement("fail", verdict.reasons[0], cls)
    if verdict.too_noisy:
        return SceneJudgement("fail", f"undecided: {verdict.too_noisy[0]}", cls)
    frac = f"; judged {fraction.value:.1%} of covered pixels" if fraction else ""
    if use is None or metrics is None:
        return SceneJudgement("pass", "judged by the noise-aware checks" + frac, cls)
    if metrics.pixels and not metrics.peak > 0.0:
        # every judged reference pixel is 0 (a light behind every surface, a camera behind a
        # one-lit wall): the relative error is 0 / 0 = 0 wherever the test is 0 too, so the
        # scene checks only that the test writes black, whatever its bounds
        return SceneJudgement("warn", "the reference is black over all "
                              f"{metrics.pixels} judged interior pixels: the scene checks only "
                              "that the test is black there too" + frac, cls)
    if use.use > WARN_USE:
        return SceneJudgement("warn", f"{use.worst} uses {use.use:.0%} of its bound (over "
                              f"{WARN_USE:.0%}: little margin)" + frac, cls)
    if cls == "approximation":
        exact = exact_bounds(scene)
        judged_mae, judged_max = judged_errors(metrics, excess, mae_excess)
        over = [f"{name} {value:.3g} > {bound:.3g}" for name, value, bound in (
            ("rel_mae", judged_mae, exact.rel_mae), ("max_rel", judged_max, exact.max_rel))
            if value > bound]
        if over:
            return SceneJudgement("warn", "passes only under the approximation's relaxed "
                                  f"bounds (exact tier: {', '.join(over)}); uses "
                                  f"{use.use:.0%} of them" + frac, cls)
    what = "float32 bounds" if use.source == "default" else f"{use.basis} bounds"
    return SceneJudgement("pass", f"within its {what}, using {use.use:.0%}" + frac, cls)


def to_dict(value: Any) -> Any:
    return value.to_dict() if value is not None else None
