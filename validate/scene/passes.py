"""The passes a scene is split into (DESIGN.md: the reference is a sum of passes).

Model passes (their sum is what the raster computes, and what it is compared against):
- ``light[i]``: diffuse + specular from the delta light ``scene.lights[i]``, no shadows
- ``ambient``: ka * La, unoccluded
- ``reflection``: kr * env(reflect(-v, n)), the environment at infinity, unoccluded
- ``background``: the environment seen by camera rays that hit nothing
Deviation passes (Mitsuba's real light transport, reported against the model pass they shadow):
- ``shadow[i]``: light i through Mitsuba's ``direct`` integrator, with shadow rays
- ``ambient_occlusion``: ka * La through ``direct`` with a constant emitter (occlusion included)
- ``parallax``: the reflection through Mitsuba's ``path`` integrator: nearby geometry occludes
  the environment and mirrors reflect each other (what "environment at infinity" leaves out)
Auxiliary pass:
- ``coverage``: the object hit by each of the k x k samples of every pixel in Mitsuba (an AOV
  render at k times the resolution, one sample at each pixel centre); with the raster's id
  buffer it gives the interior mask on which both renderers agree.
Both renderers and the report use these names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from validate.scene.lights import LIGHT_TYPES
from validate.scene.model import Scene

PassKind = Literal["delta", "ambient", "reflection", "background", "shadow",
                   "ambient_occlusion", "parallax", "coverage"]


@dataclass(frozen=True)
class PassKindInfo:
    """What a pass kind is: a term of the model (its sum is the raster's image), a deviation
    (Mitsuba's real transport, measured against the model pass it shadows), or auxiliary."""

    name: PassKind
    role: Literal["model", "deviation", "auxiliary"]
    stochastic: bool = False  # sampled with noise: judged by the noise-aware tests
    expectation: str | None = None  # deviations: the ``[expect]`` field that states it


# Every pass kind, in the order a scene's passes are listed
PASS_KINDS: dict[str, PassKindInfo] = {k.name: k for k in (
    PassKindInfo("delta", "model"),
    PassKindInfo("ambient", "model"),
    PassKindInfo("reflection", "model"),
    PassKindInfo("background", "model"),
    PassKindInfo("shadow", "deviation", expectation="shadow"),
    PassKindInfo("ambient_occlusion", "deviation", stochastic=True,
                 expectation="ambient_occlusion"),
    PassKindInfo("parallax", "deviation", expectation="parallax"),
    PassKindInfo("coverage", "auxiliary"),
)}
STOCHASTIC_KINDS = tuple(k for k, info in PASS_KINDS.items() if info.stochastic)


@dataclass(frozen=True)
class PassSpec:
    name: str
    kind: PassKind
    light_index: int | None = None  # for delta and shadow passes
    model_pass: str | None = None  # for deviation passes: the model pass they deviate from

    @property
    def is_deviation(self) -> bool:
        return PASS_KINDS[self.kind].role == "deviation"

    @property
    def info(self) -> PassKindInfo:
        return PASS_KINDS[self.kind]


def light_pass_name(index: int) -> str:
    return f"light[{index}]"


def model_passes(scene: Scene) -> list[PassSpec]:
    out = [
        PassSpec(light_pass_name(i), "delta", i)
        for i, light in enumerate(scene.lights)
        if LIGHT_TYPES[light.type].delta
    ]
    if scene.has_ambient:
        out.append(PassSpec("ambient", "ambient"))
    if has_reflection_pass(scene):
        out.append(PassSpec("reflection", "reflection"))
    if scene.environment is not None:
        out.append(PassSpec("background", "background"))
    return out


def has_reflection_pass(scene: Scene) -> bool:
    """A reflection term exists: an environment and an object whose material has kr > 0."""
    return scene.environment is not None and any(
        scene.material_of(o).has_reflection for o in scene.objects)


def deviation_passes(scene: Scene) -> list[PassSpec]:
    out = [
        PassSpec(f"shadow[{p.light_index}]", "shadow", p.light_index, p.name)
        for p in model_passes(scene)
        if p.kind == "delta"
    ]
    if scene.has_ambient:
        out.append(PassSpec("ambient_occlusion", "ambient_occlusion", None, "ambient"))
    if has_reflection_pass(scene):
        out.append(PassSpec("parallax", "parallax", None, "reflection"))
    return out


COVERAGE = PassSpec("coverage", "coverage")
