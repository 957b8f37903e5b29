"""Light uniforms: the scene's lights packed into the arrays the specialized shader declares.

Spot constants are computed in float32 the way Mitsuba's ``spot`` plugin stores them
(deg_to_rad, cos of the float32 angle, 1 / (cutoff - beam)), so both sides threshold the same
numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from validate.scene.model import AmbientLight, DirectionalLight, Light, PointLight, SpotLight


@dataclass
class LightUniforms:
    num_point: int = 0
    num_spot: int = 0
    num_directional: int = 0
    has_ambient: bool = False
    values: dict[str, object] = field(default_factory=dict)


def _f32(x: float) -> float:
    return float(np.float32(x))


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


def pack_lights(lights: Sequence[Light], include: Sequence[int] | None, ambient: bool) -> LightUniforms:
    """Uniform values for the delta lights whose indices are in ``include`` (None: all) and,
    when ``ambient``, the summed ambient radiance."""
    out = LightUniforms()
    points: list[PointLight] = []
    spots: list[SpotLight] = []
    directionals: list[DirectionalLight] = []
    ambient_sum = np.zeros(3)
    for i, light in enumerate(lights):
        if isinstance(light, AmbientLight):
            if ambient:
                out.has_ambient = True
                ambient_sum += light.radiance
            continue
        if include is not None and i not in include:
            continue
        if isinstance(light, PointLight):
            points.append(light)
        elif isinstance(light, SpotLight):
            spots.append(light)
        else:
            directionals.append(light)
    v = out.values
    if points:
        out.num_point = len(points)
        v["point_position_world"] = [p.position for p in points]
        v["point_intensity"] = [p.intensity for p in points]
    if spots:
        out.num_spot = len(spots)
        consts = [spot_constants(s) for s in spots]
        v["spot_position_world"] = [s.position for s in spots]
        v["spot_axis_world"] = [spot_axis(s) for s in spots]
        v["spot_intensity"] = [s.intensity for s in spots]
        for name in ("cos_cutoff", "cos_beam", "cutoff_rad", "inv_transition_rad"):
            v[f"spot_{name}"] = [c[name] for c in consts]
    if directionals:
        out.num_directional = len(directionals)
        v["directional_to_light_world"] = [tuple(-c for c in d.direction) for d in directionals]
        v["directional_irradiance"] = [d.irradiance for d in directionals]
    if out.has_ambient:
        v["ambient_radiance"] = tuple(float(c) for c in ambient_sum)
    return out
