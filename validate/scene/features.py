"""The features a scene needs from a test renderer (a user's shader, an external command).

A user's shader declares what it implements (``#pragma rt_features ...``, docs/own-shaders.md);
a scene that needs a feature the shader does not declare is "not applicable" to it, reported
and not failed. ``scene_needs`` names, for each feature, the first key of the scene file that
needs it, so the report can say why.
"""

from __future__ import annotations

from validate.scene.model import Scene

# feature -> what it means (docs/own-shaders.md lists the same words)
FEATURES: dict[str, str] = {
    "point": "point lights (E = I / r^2)",
    "spot": "spot lights (E = I f / r^2, Mitsuba's ramp linear in angle)",
    "directional": "directional lights (E = irradiance)",
    "ambient": "the ambient term ka * La",
    "phong": "the Phong specular lobe max(r.v, 0)^shininess",
    "blinn": "the Blinn-Phong specular lobe max(n.h, 0)^shininess",
    "diffuse_map": "kd multiplied by a diffuse texture",
    "normal_map": "tangent-space normal maps",
    "bump_map": "bump maps (height per unit uv)",
    "reflection": "cube-map reflection mapping kr * env(reflect(-v, n))",
    "two_sided": "two-sided materials (n flipped toward the viewer)",
}

# What a shader without a ``#pragma rt_features`` line is taken to implement
DEFAULT_FEATURES: frozenset[str] = frozenset({"point", "spot", "directional", "ambient", "phong"})


class UnknownFeatureError(ValueError):
    """A declared feature name that ``FEATURES`` does not know."""


def check_features(names: set[str] | frozenset[str]) -> frozenset[str]:
    unknown = sorted(set(names) - set(FEATURES))
    if unknown:
        raise UnknownFeatureError(f"unknown feature(s) {', '.join(unknown)}; known: "
                                  f"{', '.join(FEATURES)}")
    return frozenset(names)


def scene_needs(scene: Scene) -> dict[str, str]:
    """feature -> the scene key (``file: key``) that first needs it."""
    needs: dict[str, str] = {}

    def need(feature: str, key: str) -> None:
        needs.setdefault(feature, scene.where(key))

    for i, light in enumerate(scene.lights):
        need(light.type, f"lights[{i}].type")
    for obj in scene.objects:
        m = scene.material_of(obj)
        mkey = f"materials.{obj.material}"
        if m.has_specular:
            need("blinn" if m.model == "blinn-phong" else "phong", f"{mkey}.model")
        if m.diffuse_map is not None:
            need("diffuse_map", f"{mkey}.diffuse_map")
        if m.normal_map is not None:
            need("normal_map", f"{mkey}.normal_map")
        if m.bump_map is not None:
            need("bump_map", f"{mkey}.bump_map")
        if m.has_reflection and scene.environment is not None:
            need("reflection", f"{mkey}.kr")
        if m.two_sided:
            need("two_sided", f"{mkey}.two_sided")
    return needs


def not_applicable(scene: Scene, declared: frozenset[str]) -> str:
    """Why a shader declaring ``declared`` cannot be judged on ``scene`` ("" when it can)."""
    reasons = [f"{where} needs '{feature}' ({FEATURES[feature]})"
               for feature, where in scene_needs(scene).items() if feature not in declared]
    for obj in scene.objects:
        if obj.shading != "phong":
            reasons.append(f"{scene.where(obj.key + '.shading')} is '{obj.shading}': a user "
                           "shader replaces per-pixel (phong) shading only")
    return "; ".join(reasons)
