"""The renderer under test: what ``validate.runner`` compares with the reference, pass by pass.

- ``BuiltinRaster``: rt_shading's own per-pixel model (the suite's reference raster).
- ``UserShaderRaster``: rt_shading drawing a user's GLSL shader (docs/own-shaders.md) in
  place of its model program, once per pass through the same uniforms.
- ``ExternalCommand``: any program, called once per pass with the pass as JSON
  (docs/scene-json.md, ``validate.external``); its full frame is the sum of its passes.

Each gives the full frame (a ``rt_shading.RasterImage``: radiance plus the coverage the masks
use) and the image of one model pass, and says when a scene is not applicable to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from validate.scene.model import Scene
from validate.scene.passes import PassSpec, model_passes


class NotApplicableError(Exception):
    """The renderer under test does not implement a feature the scene needs (the scene is
    reported "not applicable", neither passed nor failed)."""


class RendererUnderTest(Protocol):
    """What the runner asks of the renderer under test."""

    label: str

    def not_applicable(self, scene: Scene) -> str:
        """Why ``scene`` cannot be judged with this renderer ("" when it can)."""

    def full_frame(self, scene: Scene, timing_frames: int, warmup_frames: int) -> Any:
        """The whole frame as a ``rt_shading.RasterImage`` (radiance, coverage, timing)."""

    def pass_image(self, scene: Scene, spec: PassSpec) -> np.ndarray:
        """(H, W, 3) float32 linear radiance of one model pass, row 0 = top."""

    def describe(self) -> dict[str, Any]:
        """What results.json records about this renderer."""


@dataclass
class BuiltinRaster:
    """rt_shading's own programs (the default)."""

    label: str = "rt_shading"

    def options(self, base: Any) -> Any:
        return base

    def not_applicable(self, scene: Scene) -> str:
        return ""

    def full_frame(self, scene: Scene, timing_frames: int, warmup_frames: int) -> Any:
        import rt_shading

        # surface_layers: where two surfaces cross within the depth budget (an edge reason);
        # primitive_ids: which triangle each sample shows (validate.judge.creases)
        return rt_shading.render(scene, self.options(rt_shading.RenderOptions(
            timing_frames=timing_frames, warmup_frames=warmup_frames, surface_layers=True,
            primitive_ids=True)))

    def pass_image(self, scene: Scene, spec: PassSpec) -> np.ndarray:
        import rt_shading
        from rt_shading.passes import raster_options_for

        return rt_shading.render(scene, self.options(raster_options_for(spec))).rgb

    def describe(self) -> dict[str, Any]:
        return {"kind": "rt_shading"}


@dataclass
class UserShaderRaster(BuiltinRaster):
    """rt_shading drawing a user's shader (``rt_shading.user_shaders.UserShader``)."""

    shader: Any = None
    label: str = "user shader"

    def options(self, base: Any) -> Any:
        return replace(base, user_shader=self.shader)

    def not_applicable(self, scene: Scene) -> str:
        from validate.scene.features import not_applicable

        return not_applicable(scene, self.shader.features)

    def describe(self) -> dict[str, Any]:
        return {"kind": "shader", "fragment": self.shader.fragment_path,
                "vertex": self.shader.vertex_path, "features": sorted(self.shader.features)}


@dataclass
class ExternalCommand:
    """An external program, once per pass (``validate.external.run_pass``). Its full frame is
    the sum of its model passes; its coverage (ids, discontinuity flags) is rt_shading's over
    the same geometry, intersected with the reference's coverage by the runner's masks."""

    command: str
    timeout_s: float = 120.0
    label: str = "external command"
    _passes: dict[tuple[str, str], np.ndarray] = field(default_factory=dict, repr=False)

    def not_applicable(self, scene: Scene) -> str:
        return ""

    def pass_image(self, scene: Scene, spec: PassSpec) -> np.ndarray:
        from validate.external import NotSupportedByCommand, run_pass

        key = (scene.file, spec.name)
        if key not in self._passes:
            try:
                self._passes[key] = run_pass(self.command, scene, spec, self.timeout_s)
            except NotSupportedByCommand as err:
                raise NotApplicableError(str(err)) from None
        return self._passes[key]

    def full_frame(self, scene: Scene, timing_frames: int, warmup_frames: int) -> Any:
        import time

        import rt_shading

        # one scene's pass images at a time (the runner asks for each again after this)
        self._passes = {k: v for k, v in self._passes.items() if k[0] == scene.file}
        coverage = rt_shading.render(scene, rt_shading.RenderOptions(surface_layers=True,
                                                                     primitive_ids=True))
        start = time.perf_counter()
        total = np.zeros((scene.render.height, scene.render.width, 3), np.float64)
        for spec in model_passes(scene):
            total += self.pass_image(scene, spec)
        timing = rt_shading.RasterTiming(first_frame_ms=(time.perf_counter() - start) * 1e3)
        meta = {**coverage.meta, "renderer": "external", "command": self.command,
                "coverage": "rt_shading's geometry"}
        return replace(coverage, rgb=total.astype(np.float32), timing=timing, meta=meta)

    def describe(self) -> dict[str, Any]:
        return {"kind": "command", "command": self.command, "timeout_s": self.timeout_s}
