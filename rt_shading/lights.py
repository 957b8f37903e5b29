"""Light uniforms: the scene's lights packed into the arrays the specialized shader declares.

``PACKERS`` holds, for each delta light type of ``validate.scene.lights.LIGHT_TYPES``, the
uniform arrays its GLSL loop in ``shaders/lighting.glsl`` reads (``<type>_<name>``, one entry
per light); the light counts become the program's ``NUM_<TYPE>`` defines (0 compiles the type's
loop out). Ambient lights are summed into ``ambient_radiance``.

Spot constants are computed in float32 the way Mitsuba's ``spot`` plugin stores them
(deg_to_rad, cos of the float32 angle, 1 / (cutoff - beam)), so both sides threshold the same
numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from validate.scene.lights import (
    LIGHT_TYPES,
    AmbientLight,
    DirectionalLight,
    Light,
    PointLight,
    SpotLight,
)


@dataclass
class LightUniforms:
    counts: dict[str, int] = field(default_factory=dict)  # delta light type -> lights packed
    has_ambient: bool = False
    values: dict[str, object] = field(default_factory=dict)

    def defines(self) -> tuple[tuple[str, int], ...]:
        """(NUM_<TYPE>, count) for every delta light type, in the registry's order."""
        return tuple((f"NUM_{name.upper()}", self.counts.get(name, 0))
                     for name, t in LIGHT_TYPES.items() if t.delta)


def spot_constants(light: SpotLight) -> dict[str, float]:
    """(cos_cutoff, cos_beam, cutoff_rad, inv_transition_rad) as Mitsuba computes them."""
    deg = np.float32(np.pi / 180.0)
    cutoff = np.float32(light.cutoff_angle) * deg
    beam = np.float32(light.beam_width) * deg
    with np.errstate(divide="ignore"):
        inv = np.float32(1.0) / (cutoff - beam) if cutoff > beam else np.float32(np.inf)
    return {
        "cos_cutoff": float(np.cos(cutoff)),
        "cos_beam": float(np.cos(beam)),
        "cutoff_rad": float(cutoff),
        "inv_transition_rad": float(min(inv, np.float32(3.0e38))),
    }


def spot_axis(light: SpotLight) -> tuple[float, float, float]:
    d = np.subtract(light.target, light.position).astype(np.float64)
    d /= np.linalg.norm(d)
    return (float(d[0]), float(d[1]), float(d[2]))


# -- one packer per delta light type: light -> {uniform name without the type prefix: value} --
def _point(light: PointLight) -> dict[str, Any]:
    return {"position_world": light.position, "intensity": light.intensity}


def _spot(light: SpotLight) -> dict[str, Any]:
    return {"position_world": light.position, "axis_world": spot_axis(light),
            "intensity": light.intensity, **spot_constants(light)}


def _directional(light: DirectionalLight) -> dict[str, Any]:
    return {"to_light_world": tuple(-c for c in light.direction),
            "irradiance": light.irradiance}


PACKERS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "point": _point,
    "spot": _spot,
    "directional": _directional,
}


def pack_lights(lights: Sequence[Light], include: Sequence[int] | None, ambient: bool) -> LightUniforms:
    """Uniform values for the delta lights whose indices are in ``include`` (None: all) and,
    when ``ambient``, the summed ambient radiance."""
    out = LightUniforms()
    per_type: dict[str, list[dict[str, Any]]] = {}
    ambient_sum = np.zeros(3)
    for i, light in enumerate(lights):
        if not LIGHT_TYPES[light.type].delta:
            assert isinstance(light, AmbientLight)
            if ambient:
                out.has_ambient = True
                ambient_sum += light.radiance
            continue
        if include is not None and i not in include:
            continue
        per_type.setdefault(light.type, []).append(PACKERS[light.type](light))
    for name, packed in per_type.items():
        out.counts[name] = len(packed)
        for uniform in packed[0]:
            out.values[f"{name}_{uniform}"] = [p[uniform] for p in packed]
    if out.has_ambient:
        out.values["ambient_radiance"] = tuple(float(c) for c in ambient_sum)
    return out
