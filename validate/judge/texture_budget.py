"""The float32 share of an exact texture lookup's error, per pixel: the budget the exact scenes'
metrics are judged beyond where a detailed map is minified.

The raster's interpolated uv and Mitsuba's ray-traced uv differ by up to the reach
``rt_shading.textures.UV_AGREEMENT * |uv_scale| / max(|n.v|, GRAZING_COS)`` per component
(measured: tests/test_texture_bounds.py, tests/test_uv_agreement.py). A lookup is a function
of uv, so the two renderers' texels may differ by what moving uv that far changes, and in
texel units that is the reach times the map's size: a few thousandths of a texel on a 1024
map, times the contrast between neighbouring texels. The image-space budget
(``tolerances.float32_budget``) does not see it where the map is minified (the texture's
slope inside a pixel is not the image's slope between pixels), and rel_mae's fixed bound
(2e-5, a few ulp of unamplified round-off) not at all: a random 256 x 256 map on a 64 x 48
plane reached rel_mae 4e-5 with both renderers right, a 1024 map 1.8e-4.

The bound at each pixel: the frame drawn with every lookup's uv moved by the reach along +u,
-u, +v and -v (rt_shading's ``RenderOptions.uv_shift``: derivatives, reach and edge flags are
those of the unmoved uv); to first order a move (a, b) with |a|, |b| <= reach changes a pixel
by at most |dI/du| reach + |dI/dv| reach, bounded by the largest change along each axis, added.
rt_shading's model draws it: the slope is the model's, the same for any renderer that
implements it.
"""

from __future__ import annotations

import numpy as np

from validate.scene.model import Scene

AXES = (((1.0, 0.0), (-1.0, 0.0)), ((0.0, 1.0), (0.0, -1.0)))


def exact_lookups(scene: Scene) -> bool:
    """Whether some object's material has maps looked up exactly (the shader's nearest or
    bilinear filtering of float32 texels: ``texture_mode = "exact"``)."""
    return any(m.has_maps and m.texture_mode == "exact"
               and m.texture_filter in ("nearest", "bilinear")
               for m in (scene.material_of(o) for o in scene.objects))


def lookup_budget(scene: Scene) -> np.ndarray | None:
    """(H, W, 3) float64 absolute error the exact lookups may carry from the renderers' uv
    disagreement alone, or None when the scene has none."""
    if not exact_lookups(scene):
        return None
    import rt_shading

    def draw(shift: tuple[float, float]) -> np.ndarray:
        options = rt_shading.RenderOptions(warmup_frames=0, uv_shift=shift)
        return np.asarray(rt_shading.render(scene, options).rgb, np.float64)

    centre = draw((0.0, 0.0))
    total = np.zeros_like(centre)
    for pair in AXES:
        total += np.max([np.abs(draw(shift) - centre) for shift in pair], axis=0)
    return total
