"""The raster's render of one model pass of the scene's sum of passes (``validate.scene.passes``):
which terms ``rt_shading.render`` draws for it."""

from __future__ import annotations

from rt_shading.renderer import RenderOptions
from validate.scene.passes import PassSpec


def raster_options_for(spec: PassSpec, environment_lookup: str = "cube") -> RenderOptions:
    """The raster render of one model pass (``environment_lookup`` "latlong": the baseline)."""
    only = {"reflection": False, "background": False, "environment_lookup": environment_lookup}
    if spec.kind == "delta":
        assert spec.light_index is not None
        return RenderOptions(lights=(spec.light_index,), ambient=False, **only)  # type: ignore[arg-type]
    if spec.kind == "ambient":
        return RenderOptions(lights=(), ambient=True, **only)  # type: ignore[arg-type]
    if spec.kind in ("reflection", "background"):
        only[spec.kind] = True
        return RenderOptions(lights=(), ambient=False, **only)  # type: ignore[arg-type]
    raise ValueError(f"no raster counterpart for pass {spec.name}")
