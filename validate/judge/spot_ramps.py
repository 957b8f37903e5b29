"""The float32 share of a soft spot ramp's error, per pixel: the budget the exact scenes'
rel_mae is judged beyond where a spot's ramp is narrow.

On its ramp a spot's falloff is (cutoff - theta) / (cutoff - beam), theta = acos(cos theta).
Each renderer's cos theta carries float32 round-off, at most 8 eps between the two (the
derivation of ``validate.scene.lights.spot_floor``), and d(theta) = d(cos) / sin(theta): on
the ramp (theta >= beam) the two thetas may differ by delta = 8 eps / sin(beam), and never by
more than acos's own conditioning at 0 allows, acos(1 - x) ~ sqrt(2 x): sqrt(16 eps). rel_mae's
fixed bound (2e-5, a few ulp of unamplified round-off) does not hold there: a 1 degree spot
with a 0.5 degree ramp filling the view reaches 1e-4 with both renderers right.

The falloff depends on theta only through cutoff - theta (and beam - theta at the ramp's top),
so an error delta in theta is the image drawn with both cone angles moved by delta. The bound
at each pixel is the larger of |R(+delta) - R(0)| and |R(0) - R(-delta)|, R the spot's pass
drawn by rt_shading's model (the slope is the model's: it is the same for any renderer that
implements it). Only -delta is skipped where it would take the beam angle below 0.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from validate.scene.lights import EPS32, SpotLight
from validate.scene.model import Scene
from validate.scene.passes import model_passes

COS_ERROR = 8.0 * EPS32  # the two renderers' cos(theta) may differ by this (spot_floor)


def angle_error(light: SpotLight) -> float:
    """delta (radians): how far the two renderers' theta may differ on the ramp."""
    return min(COS_ERROR / math.sin(math.radians(light.beam_width)), math.sqrt(2.0 * COS_ERROR))


def soft_spots(scene: Scene) -> list[int]:
    """Indices of the spot lights with a ramp (beam < cutoff)."""
    return [i for i, light in enumerate(scene.lights)
            if isinstance(light, SpotLight) and light.cutoff_angle > light.beam_width]


def ramp_budget(scene: Scene) -> np.ndarray | None:
    """(H, W, 3) float64 absolute error the spots' ramps may carry from float32 alone (the sum
    over the soft spots), or None when the scene has none."""
    spots = soft_spots(scene)
    if not spots:
        return None
    from rt_shading.passes import raster_options_for

    specs = {s.light_index: s for s in model_passes(scene) if s.kind == "delta"}
    total = np.zeros((scene.render.height, scene.render.width, 3), np.float64)
    for i in spots:
        light = scene.lights[i]
        assert isinstance(light, SpotLight)
        options = raster_options_for(specs[i])
        delta = math.degrees(angle_error(light))
        centre = _draw(scene, i, 0.0, options)
        shifts = [delta] + ([-delta] if light.beam_width - delta > 0.0 else [])
        total += np.max([np.abs(_draw(scene, i, s, options) - centre) for s in shifts], axis=0)
    return total


def _draw(scene: Scene, i: int, shift: float, options: object) -> np.ndarray:
    """Spot ``i``'s pass with both its cone angles moved by ``shift`` degrees."""
    import rt_shading

    light = scene.lights[i]
    assert isinstance(light, SpotLight)
    moved = replace(light, cutoff_angle=light.cutoff_angle + shift,
                    beam_width=light.beam_width + shift)
    lights = (*scene.lights[:i], moved, *scene.lights[i + 1:])
    return np.asarray(rt_shading.render(replace(scene, lights=lights), options).rgb,  # type: ignore[arg-type]
                      np.float64)
