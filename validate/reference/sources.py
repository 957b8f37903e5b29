"""Where reference passes come from, and the one sum of a scene's model passes.

A ``ReferenceSource`` hands out one pass of one scene (``DirectReferences`` renders it with
Mitsuba every time; ``validate.reference.cache.ReferenceCache`` keeps it on disk by content).
``model_sum`` is how both ``validate run`` and the sweeps sum a scene's model passes into the
reference image the raster's frame is compared against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from validate.reference.mitsuba.adapter import (
    ReferenceImage,
    batch_specs,
    batchable,
    render_pass,
    render_passes,
)
from validate.scene.model import Scene
from validate.scene.passes import PassSpec, model_passes


class ReferenceSource(Protocol):
    """Where reference passes come from (a direct render, or a cache in front of one)."""

    def get(self, scene: Scene, spec: PassSpec, *, spp: int | None = None) -> tuple[ReferenceImage, bool]:
        """(image, cached)."""
        ...


class DirectReferences:
    """Render every reference pass with Mitsuba, every time: a scene's deterministic passes in
    one shared launch on the first request of one of them (``share_launches``), each handed out
    once; a pass asked for again is rendered again."""

    def __init__(self, variant: str | None = None, share_launches: bool = True) -> None:
        self.variant = variant
        self.share_launches = share_launches
        self._scene: Scene | None = None  # the scene of ``_pending``
        self._pending: dict[str, ReferenceImage] = {}  # its shared launch's passes not handed out

    def get(self, scene: Scene, spec: PassSpec, *, spp: int | None = None) -> tuple[ReferenceImage, bool]:
        if not (self.share_launches and batchable(scene, spec, spp)):
            return render_pass(scene, spec, variant=self.variant, spp=spp), False
        if self._scene is not scene or spec.name not in self._pending:
            specs = batch_specs(scene)
            if spec not in specs:
                specs.append(spec)
            self._scene = scene
            self._pending = render_passes(scene, specs, variant=self.variant)
        return self._pending.pop(spec.name), False


def timed_reference(source: Any, scene: Scene, spec: PassSpec,
                    measure: Callable[[], tuple[ReferenceImage, dict[str, Any]]], *,
                    retime: bool = False) -> tuple[ReferenceImage, dict[str, Any], bool]:
    """(image, timing, cached) of a pass whose render time is measured (``measure`` renders and
    times it): from a source that keeps timings with its passes (``ReferenceCache.get_timed``),
    else measured now."""
    get_timed = getattr(source, "get_timed", None)
    if get_timed is not None:
        return get_timed(scene, spec, measure, retime=retime)  # type: ignore[no-any-return]
    ref, timing = measure()
    return ref, timing, False


@dataclass
class ModelSum:
    """A scene's model passes and their sum.

    rgb    : (H, W, 3) float32, the sum of the passes (accumulated in float64)
    passes : (spec, image, cached) per model pass, in ``model_passes`` order
    """

    rgb: np.ndarray
    passes: list[tuple[PassSpec, ReferenceImage, bool]] = field(default_factory=list)

    @property
    def seconds(self) -> float:
        """Render time of the passes that were not cached."""
        return sum(0.0 if cached else ref.time_s for _, ref, cached in self.passes)

    @property
    def render_seconds(self) -> float:
        """Render time of every pass, cached ones at the time they took when rendered."""
        return sum(ref.time_s for _, ref, _ in self.passes)

    @property
    def cached(self) -> bool:
        return all(cached for _, _, cached in self.passes)

    @property
    def meta(self) -> dict[str, Any]:
        return dict(self.passes[-1][1].meta) if self.passes else {}


def model_sum(scene: Scene, references: ReferenceSource,
              spp_for: Callable[[PassSpec], int | None] = lambda spec: None) -> ModelSum:
    """Every model pass of ``scene`` from ``references`` (``spp_for``: each pass's spp
    override) and their sum."""
    total = np.zeros((scene.render.height, scene.render.width, 3), np.float64)
    out = ModelSum(total)
    for spec in model_passes(scene):
        ref, cached = references.get(scene, spec, spp=spp_for(spec))
        total += ref.rgb
        out.passes.append((spec, ref, cached))
    out.rgb = total.astype(np.float32)
    return out
