"""Zero-length vectors, singular lights and overflow in the REAL shaders: no NaN or Inf may
reach the output, and where the model is defined the value is the closed form.

The inputs go straight into rt_shading's fragment stage (tests/glsl_probe.py draws one point
primitive per input), so cases that a mesh can only reach by accident (a zero interpolated
normal, a camera on the surface, a light exactly on the shading point, a half vector of zero
length, I / r^2 beyond float32) are each hit exactly. The Mitsuba side of the same cases is
checked on its own BSDF and emitters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_shading.programs import ProgramKey
from tests import oracle
from tests.glsl_probe import evaluate_brdf_cos, evaluate_surface

FLOAT32 = oracle.FLOAT32  # derived in tests/oracle.py
FLT_MAX = float(np.finfo(np.float32).max)
FLAG_NEAR, FLAG_BACK, FLAG_CLAMPED, FLAG_NAN = 1, 2, 4, 8

KD, KS = 0.5, 0.3
MATERIAL = {"ka": (0.0, 0.0, 0.0), "kd": (KD, KD, KD), "ks": (KS, KS, KS), "shininess": 10.0,
            "specular_norm": 1.0 / math.pi}


def _point(position, intensity=2.0, camera=(0.0, 2.0, 1.0), **extra):  # type: ignore[no-untyped-def]
    return {**MATERIAL, "point_position_world": [tuple(position)],
            "point_intensity": [(intensity,) * 3], "camera_position_world": camera, **extra}


def _phong(p, n, light, camera, intensity, shininess=10.0) -> float:  # type: ignore[no-untyped-def]
    """DESIGN.md's model in float64 for one point light (n, camera and light given)."""
    p, n, light, camera = (np.asarray(x, np.float64) for x in (p, n, light, camera))
    n = n / np.linalg.norm(n)
    d = light - p
    r2 = d @ d
    lv = d / math.sqrt(r2)
    v = (camera - p) / np.linalg.norm(camera - p)
    if n @ lv <= 0 or n @ v <= 0:
        return 0.0
    r = 2 * (n @ lv) * n - lv
    lobe = max(r @ v, 0.0) ** shininess
    return (KD / math.pi * (n @ lv) + KS / math.pi * lobe) * intensity / r2


def test_probe_reproduces_the_closed_form(gl_context) -> None:  # type: ignore[no-untyped-def]
    p = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, -0.2], [0.1, 0.2, 0.0]])
    n = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.9, 0.1]])
    rgb, flags = evaluate_surface(ProgramKey(light_counts=(("NUM_POINT", 1),), has_specular=True),
                                  _point((0.2, 1.0, 0.1)), p, n)
    expected = [_phong(p[i], n[i], (0.2, 1.0, 0.1), (0.0, 2.0, 1.0), 2.0) for i in range(3)]
    np.testing.assert_allclose(rgb[:, 0], expected, rtol=FLOAT32)
    assert np.all(flags == 0)


def test_zero_and_underflowing_normals_shade_black_and_are_flagged(gl_context) -> None:  # type: ignore[no-untyped-def]
    # A zero interpolated normal (an OBJ's zero normals, or opposite normals averaging out):
    # n.v = 0, so every term is zero (DESIGN.md) and the sample is flagged as grazing. A normal
    # whose squared length underflows float32 (|n| < ~1e-19) is zero to the shader.
    p = np.zeros((4, 3))
    n = np.array([[0.0, 0.0, 0.0], [0.0, 1e-25, 0.0], [0.0, 1e-15, 0.0], [0.0, 7.0, 0.0]])
    rgb, flags = evaluate_surface(ProgramKey(light_counts=(("NUM_POINT", 1),), has_specular=True),
                                  _point((0.0, 1.0, 0.0)), p, n)
    assert np.all(np.isfinite(rgb))
    assert np.all(rgb[:2] == 0.0) and np.all(flags[:2] & FLAG_NEAR)
    # tiny but representable and unnormalized normals are normalized: the closed form
    expected = _phong((0, 0, 0), (0, 1, 0), (0.0, 1.0, 0.0), (0.0, 2.0, 1.0), 2.0)
    np.testing.assert_allclose(rgb[2:, 0], expected, rtol=FLOAT32)
    assert np.all(flags[2:] == 0)


def test_camera_on_the_surface_point_is_black_not_nan(gl_context) -> None:  # type: ignore[no-untyped-def]
    # v = normalize(camera - p) with camera == p: a zero view vector, n.v = 0
    p = np.array([[0.25, 0.0, 0.5]])
    rgb, flags = evaluate_surface(ProgramKey(light_counts=(("NUM_POINT", 1),), has_specular=True),
                                  _point((0.0, 1.0, 0.0), camera=(0.25, 0.0, 0.5)), p,
                                  np.array([[0.0, 1.0, 0.0]]))
    assert np.all(rgb == 0.0) and flags[0] & FLAG_NEAR


@pytest.mark.parametrize("kind", ["point", "spot"])
def test_light_on_the_shading_point_adds_nothing_and_is_flagged(gl_context, kind: str) -> None:  # type: ignore[no-untyped-def]
    # r = 0: E = I / r^2 is singular and l = d / |d| undefined (inversesqrt(0) = inf, 0 * inf =
    # NaN before the guard). The singular light contributes 0, the sample is flagged, and a
    # second light still adds its closed-form value.
    on = (0.5, 0.0, -0.25)
    p = np.array([on, on, (0.5, 0.0, -0.25 + 1e-3)])
    n = np.tile([0.0, 1.0, 0.0], (3, 1))
    other = (0.0, 1.0, 0.0)
    if kind == "point":
        key = ProgramKey(light_counts=(("NUM_POINT", 2),), has_specular=True)
        uniforms = {**MATERIAL, "camera_position_world": (0.0, 2.0, 1.0),
                    "point_position_world": [on, other],
                    "point_intensity": [(2.0,) * 3, (0.0,) * 3]}
        lone = dict(uniforms, point_intensity=[(2.0,) * 3, (1.0,) * 3])
    else:
        key = ProgramKey(light_counts=(("NUM_SPOT", 1), ("NUM_POINT", 1)), has_specular=True)
        uniforms = {**MATERIAL, "camera_position_world": (0.0, 2.0, 1.0),
                    "spot_position_world": [on], "spot_axis_world": [(0.0, -1.0, 0.0)],
                    "spot_intensity": [(2.0,) * 3], "spot_cos_cutoff": [0.0],
                    "spot_cos_beam": [0.5], "spot_cutoff_rad": [math.pi / 2],
                    "spot_inv_transition_rad": [1.0 / (math.pi / 2 - math.pi / 3)],
                    "point_position_world": [other], "point_intensity": [(0.0,) * 3]}
        lone = dict(uniforms, point_intensity=[(1.0,) * 3])
    rgb, flags = evaluate_surface(key, uniforms, p, n)
    assert np.all(np.isfinite(rgb))
    assert np.all(rgb[:2] == 0.0) and np.all(flags[:2] & FLAG_NEAR)
    # 1 mm away the light is in the surface plane (n.l = 0): zero, and not a singular sample
    # (flagged only as the specular cut at n.l = 0)
    assert np.all(rgb[2] == 0.0)
    rgb, flags = evaluate_surface(key, lone, p[:1], n[:1])
    np.testing.assert_allclose(rgb[0, 0], _phong(on, (0, 1, 0), other, (0, 2, 1), 1.0),
                               rtol=FLOAT32)
    assert flags[0] & FLAG_NEAR


def test_half_vector_of_zero_length(gl_context) -> None:  # type: ignore[no-untyped-def]
    # Blinn-Phong's h = normalize(l + v) with l = -v: zero length. brdf_cos gives the diffuse
    # term and x = n.h = 0 for the lobe (0 for shininess > 0, 1 for shininess 0), never NaN.
    # (The renderer never gets here with n.v > 0, but brdf_cos must not depend on that.)
    to_light = np.array([[0.0, 0.6, 0.8], [0.0, 1.0, 0.0]])
    v = -to_light
    n = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    for shininess, lobe in ((10.0, 0.0), (0.0, 1.0)):
        uniforms = dict(MATERIAL, shininess=shininess)
        out, _ = evaluate_brdf_cos(ProgramKey(has_specular=True, model_blinn=True), uniforms,
                                   n, to_light, v)
        cos = np.einsum("ij,ij->i", n, to_light)
        np.testing.assert_allclose(out[:, 0], KD / math.pi * cos + KS / math.pi * lobe,
                                   rtol=FLOAT32)


def test_zero_vectors_in_brdf_cos(gl_context) -> None:  # type: ignore[no-untyped-def]
    # Any of n, l, v zero (and NaN-producing combinations such as reflect(-l, 0)): finite
    z = np.zeros(3)
    unit = np.array([0.0, 0.0, 1.0])
    cases = [(z, unit, unit), (unit, z, unit), (unit, unit, z), (z, z, z), (unit, -unit, unit)]
    n, to_light, v = (np.array([c[i] for c in cases]) for i in range(3))
    for key in (ProgramKey(has_specular=True), ProgramKey(has_specular=True, model_blinn=True)):
        for shininess in (0.0, 1.0, 1e4):
            out, _ = evaluate_brdf_cos(key, dict(MATERIAL, shininess=shininess), n, to_light, v)
            assert np.all(np.isfinite(out)), (key, shininess, out)
            # n.l <= 0 (zero n or l, light below): exactly zero
            assert np.all(out[[0, 1, 3, 4]] == 0.0)
            # v = 0 (the renderer's n.v rule is the caller's): diffuse plus lobe(0)
            lobe = 1.0 if shininess == 0.0 else 0.0
            if key.model_blinn:
                lobe = 1.0  # h = normalize(l + 0) = l = n: x = 1
            np.testing.assert_allclose(out[2, 0], KD / math.pi + KS / math.pi * lobe,
                                       rtol=FLOAT32)


def test_overflowing_irradiance_is_clamped_and_flagged_not_inf(gl_context) -> None:  # type: ignore[no-untyped-def]
    # I / r^2 = 1e15 / 1e-30 overflows float32. Lit from above the value is +inf before the
    # clamp: it becomes FLT_MAX with flag 4. Lit from below, f_cos = 0 and 0 * inf would be NaN:
    # light_term gives exactly 0 instead.
    p = np.zeros((2, 3))
    n = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    uniforms = _point((0.0, 1e-15, 0.0), intensity=1e15, camera=(0.0, 2.0, 2.0),
                      coordinate_scale_world=0.0)
    uniforms["ks"] = (0.0, 0.0, 0.0)
    rgb, flags = evaluate_surface(ProgramKey(light_counts=(("NUM_POINT", 1),)), uniforms, p, n)
    assert np.all(np.isfinite(rgb))
    assert np.all(rgb[0] == np.float32(FLT_MAX)) and flags[0] == FLAG_CLAMPED
    # n = -Y faces away from the camera: n.v < 0, every term zero, and no NaN either way
    assert np.all(rgb[1] == 0.0) and not flags[1] & (FLAG_CLAMPED | FLAG_NAN)
    # seen from below, lit from above: f_cos = 0 times an infinite E
    below = dict(uniforms, camera_position_world=(0.0, -2.0, 2.0))
    rgb, flags = evaluate_surface(ProgramKey(light_counts=(("NUM_POINT", 1),)), below, p[1:], n[1:])
    assert np.all(rgb == 0.0) and flags[0] == 0


@pytest.mark.parametrize("value, expected, flag", [
    (1e4, 1e4, 0),  # 10000 is a half float: exact
    (65504.0, 65504.0, 0),  # the largest half float
    (1e5, 65504.0, FLAG_CLAMPED),  # beyond: clamped by the shader (drivers may give Inf)
])
def test_half_float_framebuffer_range(gl_context, value: float, expected: float, flag: int) -> None:  # type: ignore[no-untyped-def]
    # An ambient term of exactly `value` into an f16 colour target
    key = ProgramKey(has_ambient=True, framebuffer_f16=True)
    uniforms = {**MATERIAL, "ka": (1.0, 1.0, 1.0), "ambient_radiance": (value,) * 3,
                "camera_position_world": (0.0, 2.0, 1.0)}
    rgb, flags = evaluate_surface(key, uniforms, np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]),
                                  f16=True)
    assert np.all(rgb == np.float32(expected)) and flags[0] == flag


@pytest.mark.parametrize("shininess", [0.0, 1.0, 1e3, 1e4])
def test_highlight_exactly_at_the_mirror_direction(gl_context, shininess: float) -> None:  # type: ignore[no-untyped-def]
    # Camera and light mirror each other about n at p: r.v = 1 exactly representable, so the
    # lobe is 1 for every shininess (pow(1, n) = 1, and x^0 = 1 without pow(0, 0)). Beside it
    # the lobe underflows to 0 for large n (0.5^1e4), never to NaN.
    p = np.zeros((1, 3))
    n = np.array([[0.0, 1.0, 0.0]])
    key = ProgramKey(light_counts=(("NUM_POINT", 1),), has_specular=True)
    uniforms = _point((0.0, 1.0, -1.0), intensity=2.0, camera=(0.0, 1.0, 1.0))
    uniforms.update(kd=(0.0, 0.0, 0.0), shininess=shininess)
    rgb, _ = evaluate_surface(key, uniforms, p, n)
    # float32 directions put r.v within a few ulps of 1, amplified n times by x^n
    # (tests/oracle.lobe_rtol derives the bound)
    np.testing.assert_allclose(rgb[0], KS / math.pi * 2.0 / 2.0,
                               rtol=oracle.lobe_rtol(shininess, FLOAT32))
    # 45 degrees off the mirror direction: v = +Y, r = (0, 1, 1) / sqrt(2)
    off = dict(uniforms, camera_position_world=(0.0, 1.0, 0.0))
    rgb, _ = evaluate_surface(key, off, p, n)
    x = math.cos(math.radians(45.0))
    lobe = 1.0 if shininess == 0 else x**shininess
    assert np.all(np.isfinite(rgb))
    np.testing.assert_allclose(rgb[0, 0], KS / math.pi * lobe * 2.0 / 2.0,
                               rtol=oracle.lobe_rtol(shininess, FLOAT32), atol=1e-38)


# -- the Mitsuba side of the same cases -------------------------------------------------------
def _mitsuba_eval(bsdf_dict, wi, wo) -> np.ndarray:  # type: ignore[no-untyped-def]
    import mitsuba as mi

    bsdf = mi.load_dict(bsdf_dict)
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(np.asarray(wi, np.float32).T)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    return np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(np.asarray(wo, np.float32).T))).T


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("shininess", [0.0, 1.0, 1e4])
def test_mitsuba_bsdf_with_zero_and_opposite_directions(mitsuba_variant, model: str,
                                                        shininess: float) -> None:
    import mitsuba as mi

    props = {"type": "rt_phong", "kd": {"type": "rgb", "value": [KD] * 3}, "kd_mean": KD,
             "ks": mi.ScalarColor3f(KS), "shininess": shininess,
             "specular_norm": 1.0 / math.pi, "model": model}
    z, up = [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    tilt = [0.0, 0.6, 0.8]
    wi = np.array([z, up, z, tilt, [0.0, -0.6, -0.8]])
    wo = np.array([up, z, z, [0.0, -0.6, -0.8], tilt])
    value = _mitsuba_eval(props, wi, wo)
    # both directions must be above the horizon: every case here has one that is not
    assert np.all(value == 0.0), value
    # the diffuse BSDF too
    value = _mitsuba_eval({"type": "diffuse"}, wi, wo)
    assert np.all(value == 0.0)


def test_mitsuba_point_light_on_the_shading_point_is_nan(mitsuba_variant) -> None:
    # What the reference does at r = 0 (the case the raster guards): Mitsuba's point emitter
    # returns d = 0/0 = NaN and I / 0 = inf; the BSDF of a NaN direction is 0 and 0 * inf is
    # NaN. The comparison counts such pixels as non-finite (tests/test_hard_cases.py).
    import mitsuba as mi

    emitter = mi.load_dict({"type": "point", "position": [0.5, 0.0, -0.25], "intensity": 2.0})
    it = mi.SurfaceInteraction3f()
    it.p = mi.Point3f(0.5, 0.0, -0.25)
    ds, value = emitter.sample_direction(it, mi.Point2f(0.5, 0.5))
    assert not np.all(np.isfinite(np.array(ds.d)))
    assert not np.all(np.isfinite(np.array(value)))
