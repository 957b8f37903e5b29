"""The analytic sphere the Mitsuba adapter builds for ``reference_geometry = "analytic"``: Mitsuba's
``sphere`` (poles on local +-Z) rotated -90 degrees about X must land exactly where the scene's
sphere is, with DESIGN.md's uv layout u = atan2(-z, x) / 2pi, v = acos(y / r) / pi (object space,
poles on +-Y). Checked with Mitsuba's own position and uv AOVs at the pixel centres."""

from __future__ import annotations

import math

import numpy as np

from tests.oracle import camera_rays as pixel_rays
from validate.scene import shapes

SCENE = """
[render]
width = 48
height = 48

[camera]
position = [0.4, 1.1, 4.0]
target = [0.2, -0.1, 0.3]
fov = 45.0

[materials.m]
kd = 0.5

[[objects]]
shape = "sphere"
material = "m"
radius = 1.25
scale = 0.8
position = [0.2, -0.1, 0.3]
rotation = [20.0, 35.0, 10.0]
reference_geometry = "analytic"
"""


def test_analytic_sphere_position_and_uv_layout(make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(SCENE)
    obj = scene.objects[0]
    import mitsuba as mi

    from validate.reference.mitsuba.adapter import object_shape, sensor_dict, stratified_sampler

    mi_scene = mi.load_dict({
        "type": "scene",
        "sensor": sensor_dict(scene, stratified_sampler(scene)),
        "integrator": {"type": "aov", "aovs": "uv:uv,p:position"},
        "object_0": object_shape(obj, {"type": "diffuse"}),
    })
    mi.render(mi_scene)
    bitmap = mi_scene.sensors()[0].film().bitmap()
    layers = {name: np.asarray(b) for name, b in bitmap.split()}
    uv = layers["uv"][..., :2].astype(np.float64)
    p = layers["p"][..., :3].astype(np.float64)

    # The analytic hits of the pixel-centre rays with the scene's sphere (world space)
    world_from_object = shapes.world_from_object(obj)
    centre = world_from_object[:3, 3]
    radius_world = obj.radius * obj.scale[0]
    origin = np.asarray(scene.camera.position, np.float64)
    d = pixel_rays(scene)
    oc = origin - centre
    b = d @ oc
    disc = b * b - (oc @ oc - radius_world**2)
    t = -b - np.sqrt(np.where(disc > 0, disc, np.nan))
    hit = origin + t[..., None] * d
    # pixels well inside the silhouette (AOVs of edge pixels blend with the background)
    inside = disc > 0.05 * radius_world**2
    assert inside.sum() > 600
    np.testing.assert_allclose(p[inside], hit[inside], atol=2e-5 * radius_world)

    # DESIGN.md's uv of those points, in object space
    p_obj = (hit - centre) @ np.linalg.inv(world_from_object[:3, :3]).T
    x, y, z = p_obj[..., 0], p_obj[..., 1], p_obj[..., 2]
    u = np.mod(np.arctan2(-z, x) / (2 * math.pi), 1.0)
    v = np.arccos(np.clip(y / obj.radius, -1, 1)) / math.pi
    away_from_seam = inside & (np.abs(u - 0.5) < 0.49)
    assert away_from_seam.sum() > 500
    np.testing.assert_allclose(uv[..., 0][away_from_seam], u[away_from_seam], atol=1e-5)
    np.testing.assert_allclose(uv[..., 1][inside], v[inside], atol=1e-5)
    # the test can fail: the uv of the unrotated Mitsuba sphere (poles on Z) is different
    v_unrotated = np.arccos(np.clip(z / obj.radius, -1, 1)) / math.pi
    assert np.abs(uv[..., 1][inside] - v_unrotated[inside]).max() > 0.1


def test_mirrored_analytic_sphere_keeps_its_normals_outward(make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """scale = [-1, 1, 1] is uniform in magnitude, so the loader accepts it; Mitsuba's sphere
    turns its normals inward under a to_world of negative determinant (every pixel of such a
    scene was a coverage disagreement), the raster's mirrored mesh keeps them outward."""
    import mitsuba as mi

    from validate.reference.mitsuba.adapter import object_shape

    for scale in ("[-0.8, 0.8, 0.8]", "-0.8", "[-0.8, -0.8, 0.8]"):
        scene = make_scene(SCENE.replace("scale = 0.8", f"scale = {scale}"))
        obj = scene.objects[0]
        mi_scene = mi.load_dict({"type": "scene",
                                 "object_0": object_shape(obj, {"type": "diffuse"})})
        centre = np.asarray(obj.position)
        origin = centre + np.array([0.3, 0.4, 5.0])
        si = mi_scene.ray_intersect(mi.Ray3f(origin.tolist(), (centre - origin).tolist()))
        assert bool(np.asarray(si.is_valid()).all())
        outward = np.asarray(si.p).ravel() - centre
        assert float(np.dot(np.asarray(si.n).ravel(), outward)) > 0.0, scale
        assert float(np.dot(np.asarray(si.sh_frame.n).ravel(), outward)) > 0.0, scale
