"""Closed-form answers on both renderers: tiny renders whose pixels are known analytically.

Tolerances are named after their cause: FLOAT32 for round-off of single-precision rendering
(each renderer computes positions, directions and pow/acos in float32).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests import oracle

FLOAT32 = oracle.FLOAT32  # derived in tests/oracle.py


def _render_both(scene):  # type: ignore[no-untyped-def]
    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    raster = rt_shading.render(scene).rgb.astype(np.float64)
    mitsuba = sum(render_pass(scene, p).rgb.astype(np.float64) for p in model_passes(scene))
    return raster, np.asarray(mitsuba)


FACING_QUAD = """
[render]
width = 33
height = 33
[camera]
position = [0.0, 0.0, {distance}]
target = [0.0, 0.0, 0.0]
fov = 30.0
[[lights]]
type = "point"
position = [0.0, 0.0, {distance}]
intensity = {intensity}
[materials.m]
kd = [0.9, 0.6, 0.3]
[[objects]]
shape = "plane"
material = "m"
rotation = [90.0, 0.0, 0.0]
scale = 4.0
"""


def test_head_on_light_on_a_camera_facing_quad(make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # Centre pixel of an odd-sized image looks straight down the axis at the quad:
    # L = kd / pi * I / r^2 * cos(0)
    scene = make_scene(FACING_QUAD.format(distance=2.0, intensity=8.0))
    expected = np.array([0.9, 0.6, 0.3]) / math.pi * 8.0 / 2.0**2
    for name, image in zip(("raster", "mitsuba"), _render_both(scene), strict=True):
        np.testing.assert_allclose(image[16, 16], expected, rtol=FLOAT32, err_msg=name)


def test_inverse_square_at_two_distances(make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    near = _render_both(make_scene(FACING_QUAD.format(distance=1.5, intensity=8.0)))
    far = _render_both(make_scene(FACING_QUAD.format(distance=4.5, intensity=8.0)))
    for n, f in zip(near, far, strict=True):
        ratio = n[16, 16] / f[16, 16]
        np.testing.assert_allclose(ratio, (4.5 / 1.5) ** 2, rtol=FLOAT32)


SPOT_PLANE = """
[render]
width = 96
height = 96
[camera]
position = [0.0, 3.0, 0.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov = 60.0
[[lights]]
type = "spot"
position = [0.0, 1.0, 0.0]
target = [0.0, 0.0, 0.0]
intensity = 5.0
cutoff_angle = 30.0
beam_width = 15.0
[materials.m]
kd = 0.8
[[objects]]
shape = "plane"
material = "m"
scale = 4.0
"""


@pytest.mark.parametrize("angle", [7.5, 15.0 - 1e-3, 18.0, 22.5, 27.0, 29.5, 35.0])
def test_spot_ramp_at_chosen_angles(make_scene, gl_context, mitsuba_variant, angle: float) -> None:  # type: ignore[no-untyped-def]
    # The spot looks straight down at the plane from height 1: a point at horizontal distance
    # tan(theta) is at angle theta off the axis. Compare both renderers with the closed form at
    # the pixel whose centre is nearest that angle.
    scene = make_scene(SPOT_PLANE)
    expected, _ = oracle.shade_plane(scene)
    rays = oracle.camera_rays(scene)
    t = -3.0 / rays[..., 1]
    p = np.array(scene.camera.position) + t[..., None] * rays
    theta = np.degrees(np.arctan(np.hypot(p[..., 0], p[..., 2]) / 1.0))
    y, x = np.unravel_index(np.argmin(np.abs(theta - angle)), theta.shape)
    f = oracle.spot_falloff(scene.lights[0], (p[y, x] - (0, 1, 0)) / np.linalg.norm(p[y, x] - (0, 1, 0)))
    raster, mitsuba = _render_both(scene)
    # Round-off in cos(theta) is amplified by the ramp's slope: the comparison allows it
    from validate.judge.tolerances import spot_floor

    tol = max(FLOAT32, spot_floor(scene.lights[0]) * 1e-3 / max(float(f), 1e-3))
    for name, image in (("raster", raster), ("mitsuba", mitsuba)):
        np.testing.assert_allclose(image[y, x], expected[y, x], rtol=tol, atol=1e-9,
                                   err_msg=f"{name} at theta {theta[y, x]:.3f} deg (f = {f:.4f})")
    if angle > 30.0:
        assert np.all(raster[y, x] == 0.0) and np.all(mitsuba[y, x] == 0.0)


def test_whole_spot_image_matches_the_closed_form(make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(SPOT_PLANE)
    expected, hit = oracle.shade_plane(scene)
    from validate.judge import metrics

    for name, image in zip(("raster", "mitsuba"), _render_both(scene), strict=True):
        m = metrics.compute(image, expected, hit)
        assert m.rel_mae < 1e-5, f"{name}: {m}"


HIGHLIGHT = """
[render]
width = 65
height = 65
[camera]
position = [0.0, 2.0, 2.0]
target = [0.0, 0.0, 0.0]
fov = 50.0
[[lights]]
type = "point"
position = [0.0, 2.0, -2.0]
intensity = 4.0
[materials.m]
model = "{model}"
kd = 0.0
ks = 1.0
shininess = {n}
[[objects]]
shape = "plane"
material = "m"
scale = 6.0
"""


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n", [10.0, 100.0, 1000.0])
def test_highlight_peak_at_the_mirror_direction(make_scene, gl_context, mitsuba_variant,
                                                model: str, n: float) -> None:  # type: ignore[no-untyped-def]
    # Camera (0, 2, 2) and light (0, 2, -2) mirror each other in the plane's normal through
    # the origin, which the centre pixel sees exactly: there r.v = n.h = 1 and
    # L = ks * S * I / r^2 with r^2 = 8. The brightest pixel is where lobe * 1/r^2 peaks (the
    # mirror point itself once the lobe is narrow).
    scene = make_scene(HIGHLIGHT.format(model=model, n=n))
    peak = 1.0 / math.pi * 4.0 / 8.0
    expected, _ = oracle.shade_plane(scene)
    assert expected[32, 32, 0] == pytest.approx(peak, rel=1e-12)
    brightest = np.unravel_index(np.argmax(expected[..., 0]), expected.shape[:2])
    if n >= 1000:
        assert brightest == (32, 32)
    for name, image in zip(("raster", "mitsuba"), _render_both(scene), strict=True):
        y, x = np.unravel_index(np.argmax(image[..., 0]), image.shape[:2])
        assert (y, x) == brightest, f"{name}: brightest pixel {(y, x)}, expected {brightest}"
        # at the peak the lobe's gradient is 0: hit-point error does not move it, only the
        # argument's round-off does, amplified by n (oracle.lobe_rtol)
        np.testing.assert_allclose(image[32, 32], peak, rtol=oracle.lobe_rtol(n, FLOAT32),
                                   err_msg=name)
        m_ok = np.abs(image - expected) <= np.maximum(1e-4 * max(1, n / 100) * expected, 1e-7)
        assert m_ok.mean() > 0.999, f"{name}: {1 - m_ok.mean():.4%} of pixels off the closed form"


def test_shininess_zero_is_a_constant_lobe(make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # x^0 = 1 for x >= 0, also where r.v <= 0: the specular term is ks * S * E wherever n.l > 0
    scene = make_scene(HIGHLIGHT.format(model="phong", n=0.0))
    expected, hit = oracle.shade_plane(scene)
    for name, image in zip(("raster", "mitsuba"), _render_both(scene), strict=True):
        assert np.all(np.isfinite(image)), name
        np.testing.assert_allclose(image[hit], expected[hit], rtol=FLOAT32, atol=1e-9,
                                   err_msg=name)


def test_directional_light_travels_along_direction(make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # direction = the direction of travel: light travelling straight down lights the plane's
    # top (n.l = 1): L = kd / pi * E. Light travelling up leaves the top black.
    text = """
[render]
width = 9
height = 9
[camera]
position = [0.0, 3.0, 0.001]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "directional"
direction = [0.0, {dy}, 0.0]
irradiance = 2.0
[materials.m]
kd = 0.5
[[objects]]
shape = "plane"
material = "m"
scale = 10.0
"""
    down = _render_both(make_scene(text.format(dy=-1.0)))
    up = _render_both(make_scene(text.format(dy=1.0)))
    for image in down:
        np.testing.assert_allclose(image[4, 4], 0.5 / math.pi * 2.0, rtol=FLOAT32)
    for image in up:
        assert np.all(image == 0.0)


def test_back_face_is_black_but_occludes_and_two_sided_flips(make_scene, gl_context,
                                                            mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    text = """
[render]
width = 17
height = 17
[camera]
position = [0.0, -2.0, 0.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, 1.0]
fov = 40.0
[[lights]]
type = "point"
position = [0.0, -1.0, 0.0]
intensity = 1.0
[materials.m]
kd = 0.5
two_sided = {two_sided}
[[objects]]
shape = "plane"
material = "m"
scale = 4.0
"""
    one = make_scene(text.format(two_sided="false"))
    two = make_scene(text.format(two_sided="true"))
    for image in _render_both(one):
        assert np.all(image == 0.0)
    expected, hit = oracle.shade_plane(two)
    assert expected[8, 8, 0] == pytest.approx(0.5 / math.pi)
    for image in _render_both(two):
        np.testing.assert_allclose(image[hit], expected[hit], rtol=FLOAT32, atol=1e-9)


def _up_off_the_view_by(position: np.ndarray, target: np.ndarray, angle: float) -> list[float]:
    """An up vector ``angle`` radians from the reversed view direction (legal above ~4.5e-5)."""
    f = (target - position) / np.linalg.norm(target - position)
    perpendicular = np.cross(f, [0.3, 0.5, 0.8])
    perpendicular /= np.linalg.norm(perpendicular)
    return [float(c) for c in -f + angle * perpendicular]


UP_NEARLY_PARALLEL = """
[render]
width = 96
height = 96
[camera]
position = [1.3, 5.1, 2.7]
target = [0.1, 0.2, -0.3]
up = {up}
fov = 40.0
[[lights]]
type = "point"
position = [1.0, 1.5, 1.0]
intensity = 4.0
[materials.m]
kd = [0.8, 0.6, 0.4]
[[objects]]
shape = "plane"
material = "m"
scale = 10.0
"""


@pytest.mark.parametrize("angle", [5e-5, 1e-4, 1e-2])
def test_up_nearly_parallel_to_the_view_rolls_neither_camera(make_scene, gl_context,
                                                             mitsuba_variant, angle: float) -> None:  # type: ignore[no-untyped-def]
    # The camera basis must be DESIGN.md's (right = normalize(f x up)) to float32 rounding of
    # its entries, however close the (legal) up vector is to the view direction: Mitsuba's own
    # look_at, in float32, rolled the reference camera by 7e-4 rad at 5e-5 rad (a fifth of a
    # pixel at this image's edge, a rel_mae of 4e-4 on a lit scene). A plane under a point
    # light has a smooth closed form, so a roll shows as an error growing from the centre.
    position, target = np.array([1.3, 5.1, 2.7]), np.array([0.1, 0.2, -0.3])
    scene = make_scene(UP_NEARLY_PARALLEL.format(up=_up_off_the_view_by(position, target, angle)))
    expected, hit = oracle.shade_plane(scene)
    # away from the plane's edge (a sample there may fall on either side by round-off)
    inside = hit.copy()
    inside[1:-1, 1:-1] &= hit[:-2, 1:-1] & hit[2:, 1:-1] & hit[1:-1, :-2] & hit[1:-1, 2:]
    inside[[0, -1], :] = inside[:, [0, -1]] = False
    assert inside.mean() > 0.5
    for name, image in zip(("raster", "mitsuba"), _render_both(scene), strict=True):
        rel = np.abs(image - expected)[inside] / expected[inside]
        assert rel.max() < FLOAT32, f"{name}: max relative error {rel.max():.2e} at up {angle:g} rad"
