"""The diagnosis's findings about the surface's normal and what is looked up with it
(``validate.judge.diagnosis`` has the table of findings): the normal taken through M instead
of its inverse transpose (``normal_not_inverse_transpose``) or not renormalised
(``normal_not_renormalised``), the error growing towards silhouettes (``silhouette_growth``),
a map read with another convention (``normal_map_green_inverted``: the normal map's green
negated; ``normal_map_not_decoded``: its texel used without * 2 - 1; ``texture_v_flipped``: the
maps looked up at 1 - v; ``uv_scale_ignored``: at v_uv, or v_uv * uv_scale^2;
``diffuse_map_decoded_twice``), a declared feature switched off
(``feature_not_implemented``: two-sided, the normal map, the bump map), and the environment
looked up along a permuted mirror direction (``cube_map_convention``).

Arrays as in ``validate.judge.diagnosis``.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import permutations, product
from typing import Any

import numpy as np

from validate.judge.diagnosis_common import (
    EXPLAINS,
    MIN_PIXELS,
    REGION_SHARE,
    Finding,
    _linear_fit,
    _rms,
)
from validate.judge.pixel_geometry import Geometry, LightField, pass_model, per_object
from validate.scene.model import Scene


def _normal_transform_finding(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                              g: Geometry, light: LightField) -> Finding | None:
    """Normals through world_from_object M instead of its inverse transpose: the object-space
    normal is M^T n (up to length), so the bug's normal is normalize(M M^T n). Fitted where the
    objects in view are non-uniformly scaled and have constant materials."""
    from validate.scene import shapes

    bent = np.array(g.normal)
    found = False
    for obj in scene.objects:
        sel = g.ids == obj.index + 1
        m = scene.material_of(obj)
        if not (sel & mask).any():
            continue
        if m.has_maps:
            return None
        linear = shapes.world_from_object(obj)[:3, :3]
        sv = np.linalg.svd(linear, compute_uv=False)
        if sv.max() / sv.min() < 1.05:
            continue  # a uniform scale: the two transforms give the same normal
        found = True
        nb = g.normal[sel] @ (linear @ linear.T).T
        bent[sel] = nb / np.maximum(np.linalg.norm(nb, axis=-1, keepdims=True), 1e-30)
    if not found or mask.sum() < MIN_PIXELS:
        return None
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    right = _rms(t - pass_model(scene, g, light, g.normal)[mask]) / scale
    wrong = _rms(t - pass_model(scene, g, light, bent)[mask]) / scale
    angle = np.degrees(np.arccos(np.clip(np.einsum("...i,...i", bent, g.normal)[mask], -1, 1)))
    return Finding("normal_not_inverse_transpose", name,
                   {"mean_normal_tilt_deg": float(angle.mean())}, wrong, right,
                   "the test matches the model shaded with normalize(M M^T n)")


def _renormalise_finding(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                         g: Geometry, light: LightField) -> Finding | None:
    """The interpolated normal used without renormalising: the model shaded with the raw
    interpolated normal (shorter than 1 inside triangles whose vertex normals differ) fits."""
    length = np.linalg.norm(g.normal_raw, axis=-1)
    if mask.sum() < MIN_PIXELS or float(np.mean(1.0 - length[mask])) < 1e-5:
        return None  # flat triangles: the raw normal is already unit
    for obj in scene.objects:
        m = scene.material_of(obj)
        if (g.ids[mask] == obj.index + 1).any() and m.has_maps:
            return None
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    right = _rms(t - pass_model(scene, g, light, g.normal)[mask]) / scale
    wrong = _rms(t - pass_model(scene, g, light, g.normal_raw)[mask]) / scale
    return Finding("normal_not_renormalised", name,
                   {"mean_normal_length": float(length[mask].mean()),
                    "min_normal_length": float(length[mask].min())}, wrong, right,
                   "the test matches the model shaded with the interpolated normal as it is")


def _silhouette_finding(name: str, lq: np.ndarray, nv: np.ndarray) -> Finding | None:
    e = np.abs(lq)
    outer, inner = nv < 0.4, nv > 0.8
    if outer.sum() < MIN_PIXELS or inner.sum() < MIN_PIXELS:
        return None
    ratio = float(e[outer].mean() / max(e[inner].mean(), 1e-30))
    ok = e > 0
    if ratio < 3.0 or ok.sum() < MIN_PIXELS:
        return None
    p, _, res = _linear_fit(np.log(1.0 / np.maximum(nv[ok], 1e-6)), np.log(e[ok]))
    if p <= 0.5:
        return None
    base = _rms(np.log(e[ok]) - np.mean(np.log(e[ok])))
    return Finding("silhouette_growth", name, {"growth_exponent_of_1_over_nv": p,
                                               "error_ratio_rim_to_centre": ratio},
                   res, base)


# The share of the error a convention's model may leave (below): it is rt_shading's own model
# re-rendered, so the bug's image is reproduced to round-off (residual ratio ~1e-7 on the
# probes' cases). A looser fit is another error the convention happens to resemble: an n.l
# missing on a normal-mapped sphere left 0.49 of its error to the undecoded map's tilted normals
CONVENTION_EXPLAINS = 0.1

def _has(field: str) -> Any:
    """Whether an object's material has ``field`` set (a map, or any map: ``has_maps``)."""
    return lambda scene, obj: getattr(scene.material_of(obj), field) not in (None, False)


def _encoded_diffuse_map(scene: Scene, obj: Any) -> bool:
    """An sRGB-encoded (PNG) diffuse map: the only kind a reader can forget to decode."""
    path = scene.material_of(obj).diffuse_map
    return path is not None and path.suffix.lower() == ".png"


def _nonuniform_scale(scene: Scene, obj: Any) -> bool:
    """A per-pixel shaded object scaled non-uniformly: its vertex normals' lengths differ after the
    inverse transpose (a uniform scale changes them all alike: normalising after the
    interpolation then gives the same normal)."""
    from validate.scene import shapes

    sv = np.linalg.svd(shapes.world_from_object(obj)[:3, :3], compute_uv=False)
    return obj.shading == "phong" and bool(sv.max() / sv.min() >= 1.05)


# finding -> (the diagnostic RenderOptions field that switches rt_shading's model to the bug's
# convention, whether an object (scene, obj) is one it applies to, its parameters, the detail,
# the largest score reported: EXPLAINS for the green convention as it was, else the above)
_CONVENTIONS: dict[str, tuple[str, Any, dict[str, float | str], str, float]] = {
    "normal_map_green_inverted": (
        "flip_normal_map_green", _has("normal_map"), {"green": "negated"},
        "the test matches the model with the normal map's green channel negated", EXPLAINS),
    "normal_map_not_decoded": (
        "normal_map_undecoded", _has("normal_map"), {"normal": "rgb, not rgb * 2 - 1"},
        "the test matches the model with the normal map's texel used as the normal",
        CONVENTION_EXPLAINS),
    "texture_v_flipped": (
        "flip_texture_v", _has("has_maps"), {"lookup": "(u, 1 - v)"},
        "the test matches the model with the maps looked up at v' = 1 - v",
        CONVENTION_EXPLAINS),
    "diffuse_map_decoded_twice": (
        "diffuse_map_decoded_twice", _has("diffuse_map"), {"texel": "pow(texel, 2.2)"},
        "the test matches the model with the linear diffuse map decoded again, pow(x, 2.2)",
        CONVENTION_EXPLAINS),
    "diffuse_map_not_decoded": (
        "diffuse_map_undecoded", _encoded_diffuse_map, {"texel": "the file's sRGB value"},
        "the test matches the model with the PNG diffuse map's sRGB values used as linear "
        "albedo (no sRGB decode)", CONVENTION_EXPLAINS),
    "vertex_normal_not_normalised": (
        "vertex_normals_unnormalised", _nonuniform_scale,
        {"normal": "normalize(interpolated M^-T n), not unit per vertex"},
        "the test matches the model with the vertex normals interpolated at their length "
        "after the inverse transpose, normalised only per pixel", CONVENTION_EXPLAINS),
}


def _convention_findings(scene: Scene, spec: Any, test: np.ndarray, mask: np.ndarray
                         ) -> list[Finding]:
    """A map read with another convention, or the vertex normals left unnormalised:
    rt_shading's own model with the convention switched (``RenderOptions``'s
    ``flip_normal_map_green``, ``normal_map_undecoded``, ``flip_texture_v``,
    ``diffuse_map_decoded_twice``, ``diffuse_map_undecoded``, ``vertex_normals_unnormalised``)
    against the test, where the model as specified (rt_shading's pass) fits worse. Each only
    where an object in view is one it applies to (its material has the map; a non-uniform
    scale), and (but the green convention) only where it leaves at most
    ``CONVENTION_EXPLAINS`` of the error."""
    import rt_shading
    from rt_shading.passes import raster_options_for

    if mask.sum() < MIN_PIXELS:
        return []
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return []
    options = raster_options_for(spec)
    right: np.ndarray | None = None
    out = []
    for bug, (flag, applies, parameters, detail, explains) in _CONVENTIONS.items():
        if not any(applies(scene, o) for o in scene.objects):
            continue
        if right is None:
            right = rt_shading.render(scene, options).rgb[mask]
        wrong = rt_shading.render(scene, replace(options, **{flag: True})).rgb[mask]
        f = Finding(bug, spec.name, dict(parameters), _rms(t - wrong) / scale,
                    _rms(t - right) / scale, detail)
        out.extend([f] if f.score <= explains else [])
    # uv_scale ignored (or applied twice) in the lookups: the scene re-rendered with every
    # mapped object's uv_scale 1 (or squared), the one convention a scene value carries. An
    # object out of view leaves that model equal to the right one (score 1: not named)
    scaled = [o for o in scene.objects if scene.material_of(o).has_maps
              and tuple(o.uv_scale) != (1.0, 1.0)]
    if not scaled:
        return out
    if right is None:
        right = rt_shading.render(scene, options).rgb[mask]
    fits = {}
    for lookup, factor in _UV_SCALE_SLIPS.items():
        wrong_scene = replace(scene, objects=tuple(
            replace(o, uv_scale=factor(tuple(o.uv_scale))) if o in scaled else o
            for o in scene.objects))
        wrong = rt_shading.render(wrong_scene, options).rgb[mask]
        fits[lookup] = _rms(t - wrong) / scale
    lookup = min(fits, key=fits.__getitem__)
    f = Finding("uv_scale_ignored", spec.name, {
        "lookup": lookup, "uv_scale": ", ".join(f"{o.key} ({o.uv_scale[0]:g}, {o.uv_scale[1]:g})"
                                                for o in scaled)},
        fits[lookup], _rms(t - right) / scale,
        f"the test matches the model with the maps looked up at {lookup}")
    out.extend([f] if f.score <= CONVENTION_EXPLAINS else [])
    return out


# uv_scale's slips in a lookup -> the uv_scale that gives that lookup at v_uv * uv_scale
_UV_SCALE_SLIPS = {
    "v_uv (uv_scale ignored)": lambda s: (1.0, 1.0),
    "v_uv * uv_scale * uv_scale (applied twice)": lambda s: (s[0] * s[0], s[1] * s[1]),
}


_FEATURES = {  # feature -> (the material field, its value switched off)
    "two_sided": ("two_sided", False),
    "normal_map": ("normal_map", None),
    "bump_map": ("bump_map", None),
}


def _feature_findings(scene: Scene, spec: Any, test: np.ndarray, good: np.ndarray
                      ) -> list[Finding]:
    """A declared feature not implemented: rt_shading's model of the pass with the feature
    switched off in every material (one-sided, no normal map, no bump map) against the model
    as specified, over every judged pixel (a one-sided back side is black, so the test may be
    black where the reference is not)."""
    import rt_shading
    from rt_shading.passes import raster_options_for

    if good.sum() < MIN_PIXELS:
        return []
    out = []
    options = raster_options_for(spec)
    right: np.ndarray | None = None
    for feature, (attr, off) in _FEATURES.items():
        if not any(getattr(m, attr) not in (None, False) for m in scene.materials.values()):
            continue
        if right is None:
            right = np.asarray(rt_shading.render(scene, options).rgb, np.float64)[good]
        without = replace(scene, materials={k: replace(m, **{attr: off})
                                            for k, m in scene.materials.items()})
        wrong = np.asarray(rt_shading.render(without, options).rgb, np.float64)[good]
        t = test[good]
        scale = max(_rms(t), _rms(right))
        if scale == 0:
            continue
        # the model without the feature must explain the test better than a black image does
        # (EXPLAINS); where it is black itself (the one-sided model of a pass that lights only
        # back sides) it cannot tell the feature missing from nothing written: say both
        if _rms(t - wrong) > EXPLAINS * _rms(t):
            continue
        parameters = {"feature": feature}
        detail = f"the test matches the model without {feature}"
        if _rms(t) == 0:
            parameters["test"] = "black, as is that model: or nothing is written at all"
            detail = (f"the test is black where the reference is lit, as the model without "
                      f"{feature} is: {feature} not implemented, or nothing written at all")
        out.append(Finding("feature_not_implemented", spec.name, parameters,  # type: ignore[arg-type]
                           _rms(t - wrong) / scale, _rms(t - right) / scale, detail))
    return out


def _axis_maps() -> list[tuple[str, np.ndarray]]:
    out = []
    for perm in permutations(range(3)):
        for signs in product((1.0, -1.0), repeat=3):
            a = np.zeros((3, 3))
            for row, (col, s) in enumerate(zip(perm, signs, strict=True)):
                a[row, col] = s
            label = "(" + ", ".join(("-" if s < 0 else "") + "xyz"[col]
                                    for col, s in zip(perm, signs, strict=True)) + ")"
            out.append((label, a))
    return out


def _cube_finding(scene: Scene, name: str, test: np.ndarray, mask: np.ndarray,
                  g: Geometry) -> Finding | None:
    from validate.scene.environments import environment_latlong, sample_latlong

    env = scene.environment
    if env is None or mask.sum() < MIN_PIXELS:
        return None
    latlong = environment_latlong(env)
    cos_nv = np.einsum("...i,...i", g.normal, g.view)
    r = (2.0 * cos_nv[..., None] * g.normal - g.view)[mask]
    kr = per_object(scene, g.ids, lambda m: m.kr)[mask]
    t = test[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    fits = {}
    for label, a in _axis_maps():
        pred = kr * sample_latlong(latlong, r @ a.T) * env.scale
        fits[label] = _rms(t - pred) / scale
    best = min(fits, key=fits.__getitem__)
    identity = fits["(x, y, z)"]
    if best == "(x, y, z)" or fits[best] > EXPLAINS * identity:
        return None
    return Finding("cube_map_convention", name, {"lookup_direction": best}, fits[best],
                   identity, "the test's reflection matches env(A r) with A = " + best)


def _back_facing_finding(scene: Scene, name: str, test: np.ndarray, ref: np.ndarray,
                         good: np.ndarray, g: Geometry, light: LightField | None
                         ) -> Finding | None:
    """``back_facing_not_black``: the error lies where the visible surface's normal faces away
    from the viewer (n.v < 0 at the pixel's mean normal; the model, and the reference, are
    black there, and such a sample still occludes), and the test is lit there. The model of
    the near surface shaded without the n.v test (``light``: a delta pass; None: the ambient
    pass, ka La) is fitted there: where it explains the test (EXPLAINS, against a black
    image) the n.v test is missing; else the test shows something the near surface does not
    give: a farther object, the sample discarded (``discard`` where n.v <= 0 lets the depth
    test keep what lies behind). The geometry behind is not rendered: that case is named by
    elimination. Constant one-sided materials in that region."""
    nv = np.einsum("...i,...i", g.normal, g.view)
    # pixels within 0.02 of n.v = 0 may have samples on both sides (as missing_clamp's n.l)
    below = good & (nv < -0.02)
    if below.sum() < MIN_PIXELS:
        return None
    for obj in scene.objects:
        m = scene.material_of(obj)
        if (g.ids[below] == obj.index + 1).any() and (m.has_maps or m.two_sided):
            return None
    err = np.abs(test - ref).sum(axis=-1)
    total = float(err[below].sum() + err[good & (nv > 0.02)].sum())
    share = float(err[below].sum()) / total if total > 0 else 0.0
    t = test[below]
    if share < REGION_SHARE or _rms(t) == 0:
        return None
    if light is not None:
        ungated = pass_model(scene, g, light, g.normal, view_gate=False)[below]
    else:
        la = np.asarray(scene.ambient_radiance, np.float64)
        ungated = np.zeros(g.position.shape)
        for obj in scene.objects:
            ungated[g.ids == obj.index + 1] = np.asarray(scene.material_of(obj).ka) * la
        ungated = ungated[below]
    params: dict[str, float | str] = {"error_share_where_n_dot_v_lt_0": share,
                                      "pixels": float(below.sum())}
    res_ungated = _rms(t - ungated) / _rms(t)
    if res_ungated <= EXPLAINS:
        shows = "the near surface shaded without the n.v > 0 test"
        if light is None:  # the ambient pass: ka La alone, which a surface behind may share
            shows += " (or what lies behind it, discarded, if its ka La is the same)"
        params["shows"] = shows
        detail = "the test there matches the model with no n.v test: it is missing"
        res = res_ungated
    else:
        params["shows"] = ("not the near surface (its model without the n.v test does not "
                           "fit): what lies behind it, the samples discarded")
        detail = ("write black where n.v <= 0 instead of discarding: such a sample still "
                  "occludes what lies behind")
        res = 1.0 - share  # named by elimination: the error's share outside the region
    return Finding("back_facing_not_black", name, params, res, 1.0, detail)
