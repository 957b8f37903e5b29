"""Far from the origin: both renderers draw the scene moved near the origin
(validate.scene.shapes.camera_relative), so float32 resolves what the camera sees."""

from __future__ import annotations

import numpy as np
import pytest

from validate.scene import shapes

FAR = """\
[render]
width = 48
height = 32
ssaa = 2
[camera]
position = [50000.0, 1.0, -30003.0]
target = [50000.0, 0.0, -30000.0]
fov = 50.0
[[lights]]
type = "point"
position = [50001.5, 2.0, -29998.5]
intensity = 10.0
[[lights]]
type = "spot"
position = [49998.0, 3.0, -29999.0]
target = [50000.0, 0.0, -30000.0]
intensity = 20.0
cutoff_angle = 30.0
beam_width = 20.0
[materials.m]
kd = [0.6, 0.6, 0.8]
ks = 0.3
shininess = 25.0
[[objects]]
shape = "sphere"
material = "m"
position = [49999.4, 0.0, -30000.0]
radius = 0.5
[[objects]]
shape = "cube"
material = "m"
position = [50000.6, 0.0, -30000.0]
rotation = [0.0, 30.0, 0.0]
scale = 0.8
"""


def test_a_scene_near_the_origin_is_left_as_it_is(make_scene) -> None:  # type: ignore[no-untyped-def]
    # the camera nearer the origin than to its target: no offset (every shipped scene)
    scene = make_scene(FAR.replace("50000.0, 1.0, -30003.0", "0.5, 1.0, -3.0"))
    assert not shapes.rebase_offset(scene).any()
    assert shapes.camera_relative(scene) is scene


def test_the_offset_is_a_power_of_two_multiple_and_moves_every_point(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(FAR)
    offset = shapes.rebase_offset(scene)
    # distance camera -> target: sqrt(1 + 9) = 3.16, so G = 4: 50000 and -30000 are multiples
    np.testing.assert_array_equal(offset, [50000.0, 0.0, -30000.0])
    moved = shapes.camera_relative(scene)
    assert moved.camera.position == (0.0, 1.0, -3.0) and moved.camera.target == (0.0, 0.0, 0.0)
    assert moved.lights[1].target == (0.0, 0.0, 0.0)
    assert moved.objects[1].position == pytest.approx((0.6, 0.0, 0.0), abs=1e-11)
    # directions, rotations, scales and everything else stay
    assert moved.objects[1].rotation == scene.objects[1].rotation
    assert moved.camera.up == scene.camera.up and moved.camera.fov == scene.camera.fov
    assert shapes.camera_relative(moved) is moved  # idempotent
    # a float32 coordinate that was exact stays exact (the offset is a multiple of its step)
    x = np.float32(50001.5)
    assert np.float32(float(x) - offset[0]) == np.float32(1.5)


def test_far_from_the_origin_the_renderers_agree_as_near_it(  # type: ignore[no-untyped-def]
        make_scene, gl_context, mitsuba_variant) -> None:
    # In absolute coordinates float32 resolves 4 mm here: the renderers' geometry differed by
    # that (measured: rel_mae 7.4e-3, max_rel 0.5, a fail). Moved, the scene is an exact one.
    import rt_shading
    from validate.runner import RunSettings, run_scene

    scene = make_scene(FAR)
    result = run_scene(scene, RunSettings(timing_frames=0))
    assert result.verdict.passed, result.verdict.reasons
    assert result.metrics.rel_mae < 2e-5
    # the diagnostic position pass still gives world positions (the offset added back)
    positions = rt_shading.render(scene, rt_shading.RenderOptions(shader="position"))
    sphere = (positions.object_ids.reshape(32, 2, 48, 2) == 1).all(axis=(1, 3))  # whole pixels
    p = positions.rgb[sphere].astype(np.float64)
    # float32 at 5e4 m: steps of 4 mm; the facets lie within r (1 - cos(pi / 32)) = 2.4 mm
    # of the sphere: within 1 cm of it in all
    distance = np.linalg.norm(p - np.array(scene.objects[0].position), axis=1)
    assert sphere.sum() > 50 and np.all(np.abs(distance - 0.5) < 0.01)


NARROW_FAR = """\
[render]
width = 64
height = 48
[camera]
position = [1000.0, 500.0, -2000.0]
target = [1000.0, 500.0, -2100.0]
fov = 0.8
near = 1.0
far = 1000.0
[[lights]]
type = "point"
position = [1001.0, 501.0, -2098.0]
intensity = 3.0
[materials.m]
kd = 0.7
ks = 0.3
shininess = 20.0
[[objects]]
shape = "sphere"
material = "m"
position = [1000.0, 500.0, -2100.0]
radius = 0.6
"""


def test_what_the_camera_looks_at_is_moved_to_the_origin(make_scene, gl_context,  # type: ignore[no-untyped-def]
                                                         mitsuba_variant) -> None:
    """Found by a probe: a 0.6 m sphere 100 m from a narrow camera, 2300 m from the origin.
    A camera-centred offset on a grid of 128 left the sphere 240 m out, where float32 steps
    (1.5e-5 m) are 2.5e-5 of its radius, and the exact scene failed rel_mae (6.8e-5). The
    offset is the target's, to a step of d/32 .. d/16 (d = 100: 4 m): the sphere lands at the
    origin and the scene passes as an exact one."""
    from validate.runner import RunSettings, run_scene

    scene = make_scene(NARROW_FAR)
    np.testing.assert_array_equal(shapes.rebase_offset(scene), [1000.0, 500.0, -2100.0])
    moved = shapes.camera_relative(scene)
    assert moved.objects[0].position == (0.0, 0.0, 0.0)
    assert moved.camera.position == (0.0, 0.0, 100.0)
    result = run_scene(scene, RunSettings(timing_frames=0))
    assert result.verdict.passed, result.verdict.reasons


def test_an_object_nearer_than_the_target_is_what_is_moved_to_the_origin(  # type: ignore[no-untyped-def]
        make_scene, gl_context, mitsuba_variant) -> None:
    """Found by a probe: a 0.6 m sphere 3 m from the camera whose target lies 1000 m beyond it,
    4e4 m from the origin. Centred on the target, the sphere stayed 1000 m out (rel_mae 1.1e-4,
    a fail); the view point is the nearer object's position (a step of d/32 .. d/16, d = 3 m)."""
    from validate.runner import RunSettings, run_scene

    scene = make_scene(NARROW_FAR.replace("position = [1000.0, 500.0, -2000.0]",
                                          "position = [30000.0, 1.0, 30000.0]")
                       .replace("target = [1000.0, 500.0, -2100.0]",
                                "target = [30000.0, 1.0, 29000.0]")
                       .replace("fov = 0.8", "fov = 45.0")
                       .replace("position = [1001.0, 501.0, -2098.0]",
                                "position = [30001.0, 3.0, 29998.0]")
                       .replace("position = [1000.0, 500.0, -2100.0]",
                                "position = [30000.0, 1.0, 29997.0]"))
    np.testing.assert_array_equal(shapes.view_point(scene), [30000.0, 1.0, 29997.0])
    moved = shapes.camera_relative(scene)
    assert moved.objects[0].position == (0.0, 0.0, 0.0)
    result = run_scene(scene, RunSettings(timing_frames=0))
    assert result.verdict.passed, result.verdict.reasons


NARROW_FROM_ORIGIN = """\
[render]
width = 64
height = 64
[camera]
position = [0.0, 0.0, 0.0]
target = [0.0, 0.0, -1000.0]
fov = 0.005
near = 990.0
far = 1010.0
[[lights]]
type = "point"
position = [0.02, 0.03, -999.97]
intensity = 1e-3
[materials.m]
kd = [0.8, 0.7, 0.6]
[[objects]]
shape = "sphere"
material = "m"
position = [0.0, 0.0, -1000.0]
radius = 0.01
"""


def test_a_narrow_view_from_the_origin_is_moved_to_what_it_sees(  # type: ignore[no-untyped-def]
        make_scene, gl_context, mitsuba_variant) -> None:
    """Found by a probe: a camera AT the origin, fov 0.005 degrees, a 1 cm sphere 1000 m away.
    The camera being nearer the origin than its target, the scene was left where it was, its
    vertices rounded to float32 steps of 6e-5 m (0.6 % of the radius): rel_mae 2.6e-3, max_rel 0.11 between
    the renderers (an exact scene's fail, both renderers off the closed form). What matters is
    the size of what is seen (8.7 cm here), not the camera's distance: the sphere is moved to
    the origin, with a step of 1/16 .. 1/32 of that size."""
    from validate.runner import RunSettings, run_scene

    scene = make_scene(NARROW_FROM_ORIGIN)
    size = shapes.view_size(scene, 1000.0)
    assert size == pytest.approx(2000.0 * np.tan(np.radians(0.0025)))
    np.testing.assert_array_equal(shapes.rebase_offset(scene), [0.0, 0.0, -1000.0])
    moved = shapes.camera_relative(scene)
    assert moved.objects[0].position == (0.0, 0.0, 0.0)
    assert moved.camera.position == (0.0, 0.0, 1000.0)
    result = run_scene(scene, RunSettings(timing_frames=0))
    assert result.metrics.rel_mae < 2e-5, result.metrics
    assert result.verdict.passed, result.verdict.reasons
