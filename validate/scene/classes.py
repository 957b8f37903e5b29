"""A scene's class, exact or approximation, and the suite's float32 bounds of an exact scene.

On the ground floor so that the loader can enforce its rules (an exact scene that raises its
bounds states a derivation; a scene that lowers its judged-fraction floor says why) with the
same definitions ``validate.judge.tolerances`` judges by.

- ``approximations``: why a scene is not an exact-equivalence scene (empty: it is exact);
- ``exact_bounds``: rel_mae <= 2e-5 and max_rel <= 1e-4 * max(1, n/100) (a highlight of
  shininess n loses about n * 1e-7 relative precision), with a half-float framebuffer's ulp
  on rel_mae; a spot ramp's float32 amplification is a per-pixel budget
  (``validate.judge.spot_ramps``), not a raised bound;
- ``JUDGED_FLOORS``: the smallest judged share of the covered pixels per class.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from validate.scene.lights import LIGHT_TYPES
from validate.scene.model import Scene

SceneClass = Literal["exact", "approximation"]

TAU = 1e-3  # the metric's floor: relative errors are taken against max(|ref|, TAU * peak)
EXACT_REL_MAE = 2e-5
EXACT_MAX_REL = 1e-4
F16_REL = 2.0**-10  # one half-float ulp relative to a normal value: the most rounding loses

# The judged-fraction floors (judged pixels / covered pixels). Judged are the interior and the
# edge pixels (judged with the sub-pixel bound); what is left out is every pixel with a raster
# sample flagged near a model discontinuity (or clamped). In an exact scene that is a band of
# float32 reach along each cut of the model (n.l = 0, n.v = 0 and grazing views, spot edges, the
# texel and bevel edges of exact normal and bump maps): measured on the reference scenes, 0 % to
# 9 % of the covered pixels (bumpmap_brick_sphere), hard cases apart. An approximation adds the
# flags of its own path (minification, grazing mirrors): up to 13 % (checker_horizon_minification). A bug that flags
# every third pixel leaves at most 2/3 judged, below both floors; a scene whose geometry makes
# flags the majority (the hard cases) states its own floor with a reason.
JUDGED_FLOORS: dict[SceneClass, float] = {"exact": 0.9, "approximation": 0.8}


def approximations(scene: Scene) -> list[str]:
    """Why a scene is not an exact-equivalence scene (empty list: it is exact)."""
    out: list[str] = []
    for obj in scene.objects:
        mat = scene.material_of(obj)
        if obj.shading != "phong":
            out.append(f"{obj.key} uses {obj.shading} shading")
        if obj.analytic_reference:
            out.append(f"{obj.key} is compared against Mitsuba's analytic sphere")
        if mat.has_maps and (
            mat.texture_mode != "exact" or mat.texture_filter not in ("nearest", "bilinear")
        ):
            out.append(f"{mat.key} uses the {mat.texture_mode}/{mat.texture_filter} texture path")
        if mat.normal_map is not None and mat.tangent_frame != "mitsuba":
            out.append(f"{mat.key} uses per-vertex tangents, not Mitsuba's per-triangle frame")
        if mat.bump_map is not None and mat.bump_derivative != "exact":
            out.append(f"{mat.key} uses finite-difference bump gradients")
    if scene.reference.supersample > 1:
        out.append("the reference is supersampled (the pixel's box integral, not the raster's "
                   "sample grid)")
    env = scene.environment
    if env is not None:
        # (kr without an environment reflects nothing: no term, nothing approximate)
        if env.faces is None:
            out.append(f"{env.key}: the raster resamples the lat-long map to a cube map of "
                       f"{env.cube_size}^2 texels per face")
        else:
            out.append(f"{env.key}: Mitsuba sees the six faces resampled to a lat-long map")
        if env.mipmaps:
            out.append(f"{env.key}: mipmapped cube-map lookups (Mitsuba's envmap has no mipmaps)")
    return out


def scene_class(scene: Scene) -> SceneClass:
    return "approximation" if approximations(scene) else "exact"


@dataclass(frozen=True)
class ExactBounds:
    rel_mae: float
    max_rel: float
    why: str


def exact_bounds(scene: Scene) -> ExactBounds:
    """The suite's float32 bounds for ``scene`` judged as an exact scene."""
    n = scene.max_shininess
    max_rel = EXACT_MAX_REL * max(1.0, n / 100.0)
    why = f"exact scene: float32 round-off; max_rel 1e-4 * max(1, shininess {n:g} / 100)"
    # A narrow spot ramp amplifies float32 cos error (validate.scene.lights.spot_floor), but
    # only on the ramp: the runner judges max_rel beyond each pixel's ramp budget
    # (validate.judge.spot_ramps, runner._judge_amplified), so the bound itself stays the
    # exact one. Raising it to the worst ramp pixel's floor let an error of that size pass
    # anywhere in the image (a 3 x 3 block 0.5 % too bright passed spot_plane_cone).
    if any(LIGHT_TYPES[light.type].precision_floor is not None for light in scene.lights):
        why += "; spot ramps judged beyond their per-pixel float32 budget"
    rel_mae = EXACT_REL_MAE
    if scene.render.framebuffer == "f16":
        rel_mae += F16_REL
        why += ("; f16 framebuffer: rel_mae + 2^-10 (one half-float ulp), max_rel judged beyond "
                "each pixel's half-float rounding")
    return ExactBounds(rel_mae, max_rel, why)


def judged_floor(scene: Scene) -> tuple[float, str]:
    """(the scene's judged-fraction floor, why): ``[expect] judged_fraction`` or its class's."""
    if scene.expect.judged_fraction is not None:
        return scene.expect.judged_fraction, (scene.expect.judged_fraction_why
                                              or "stated by the scene's [expect]")
    cls = scene_class(scene)
    return JUDGED_FLOORS[cls], f"the default floor of {cls} scenes"
