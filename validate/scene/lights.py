"""The light types: one record each, the single list of them (``LIGHT_TYPES``).

A light type is its scene-format record (a frozen dataclass), how the loader reads it, whether
it is a delta light (one model pass of its own) or summed into the ambient pass, and the largest
max_rel float32 round-off can cause on its falloff (the tolerances raise an exact scene's bound
to it). The loader, both renderers' dispatch and the tolerances consult ``LIGHT_TYPES``; adding
a type is one record here plus its two implementations: the raster's uniforms and GLSL
(``rt_shading/lights.py``, ``rt_shading/shaders/lighting.glsl``) and the Mitsuba emitter
(``validate.reference.mitsuba.adapter.EMITTERS``).

Units: positions world-space metres, intensities W/sr, irradiance W/m^2, radiance W/(m^2 sr),
angles degrees.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

Vec3 = tuple[float, float, float]
Color = tuple[float, float, float]
EPS32 = 2.0**-24  # float32 unit round-off


@dataclass(frozen=True)
class PointLight:
    key: str
    position: Vec3
    intensity: Color  # W/sr
    type: Literal["point"] = "point"


@dataclass(frozen=True)
class SpotLight:
    key: str
    position: Vec3
    target: Vec3
    intensity: Color  # W/sr on the axis
    cutoff_angle: float  # degrees, half-angle
    beam_width: float  # degrees, half-angle, <= cutoff_angle
    type: Literal["spot"] = "spot"


@dataclass(frozen=True)
class DirectionalLight:
    key: str
    direction: Vec3  # direction of travel, normalized by the loader
    irradiance: Color  # W/m^2 on a surface facing the light
    type: Literal["directional"] = "directional"


@dataclass(frozen=True)
class AmbientLight:
    key: str
    radiance: Color
    type: Literal["ambient"] = "ambient"


Light = PointLight | SpotLight | DirectionalLight | AmbientLight
DeltaLight = PointLight | SpotLight | DirectionalLight


# -- reading each type from its ``validate.scene.tables.Table`` (``type`` is already read) ----
def _fmt(value: float) -> str:
    return str(int(value)) if value.is_integer() else str(value)


def _read_point(table: Any) -> PointLight:
    return PointLight(table.key, table.vec3("position"), table.color("intensity"))


def _read_spot(table: Any) -> SpotLight:
    position = table.vec3("position")
    target = table.vec3("target")
    if max(abs(t - p) for t, p in zip(target, position, strict=True)) < 1e-12:
        raise table.error("target", "must differ from the light's position")
    intensity = table.color("intensity")
    cutoff = table.number("cutoff_angle", 20.0, check=lambda v: 0.0 < v <= 90.0,
                          rule="in (0, 90]")
    beam = table.number("beam_width", 0.75 * cutoff, check=lambda v: 0.0 < v <= cutoff,
                        rule=f"in (0, cutoff_angle = {_fmt(cutoff)}]")
    return SpotLight(table.key, position, target, intensity, cutoff, beam)


def _read_directional(table: Any) -> DirectionalLight:
    d = table.direction("direction")
    n = math.sqrt(sum(c * c for c in d))
    return DirectionalLight(table.key, (d[0] / n, d[1] / n, d[2] / n), table.color("irradiance"))


def _read_ambient(table: Any) -> AmbientLight:
    return AmbientLight(table.key, table.color("radiance"))


# -- precision floors ------------------------------------------------------------------------
def spot_floor(light: SpotLight, tau: float) -> float:
    """max_rel that float32 round-off in cos(theta) can cause on this spot's ramp: the falloff's
    slope is 1 / (cutoff - beam) per radian and d(theta) = d(cos) / sin(theta), so near the
    cutoff (where the metric's floor tau * P is the denominator) the error reaches
    8 eps / (sin(cutoff) (cutoff - beam) tau), with 8 eps the cos error of both renderers."""
    if light.cutoff_angle <= light.beam_width:
        return 0.0
    width = math.radians(light.cutoff_angle - light.beam_width)
    return 8.0 * EPS32 / (math.sin(math.radians(light.cutoff_angle)) * width * tau)


@dataclass(frozen=True)
class LightType:
    """One light type of the scene format."""

    name: str  # the scene file's ``type``
    record: type
    read: Callable[[Any], Any]  # the loader's reader of its keys
    delta: bool  # a model pass of its own (False: summed into the ambient pass)
    # max_rel float32 round-off can cause on its falloff (None: no amplification beyond the
    # exact scenes' default bound)
    precision_floor: Callable[[Any, float], float] | None = None
    floor_why: str = ""  # the floor's derivation, quoted in the tolerance's "why"


LIGHT_TYPES: dict[str, LightType] = {t.name: t for t in (
    LightType("point", PointLight, _read_point, delta=True),
    LightType("spot", SpotLight, _read_spot, delta=True, precision_floor=spot_floor,
              floor_why="the spot ramp's amplification of float32 cos error, "
                        "8 eps / (sin(cutoff) (cutoff - beam) tau)"),
    LightType("directional", DirectionalLight, _read_directional, delta=True),
    LightType("ambient", AmbientLight, _read_ambient, delta=False),
)}


def light_type(light: Light) -> LightType:
    return LIGHT_TYPES[light.type]
