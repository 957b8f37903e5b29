"""The ambient-occlusion pass converges to the right answer, not just to itself: on a plane under
a sphere resting on it, the unoccluded share of the cosine-weighted hemisphere at distance d
from the sphere's centre is 1 - cos(theta) (R/d)^2 = 1 - (R/d)^3 (the sphere is entirely above
every plane point's horizon, and cos(theta) = R/d because the centre is at height R), so the
pass must equal ka La (1 - (R/d)^3), averaged over each pixel, within its Monte Carlo noise. This
is what the reference-convergence sweep (ao_convergence) converges to."""

from __future__ import annotations

import numpy as np

from tests.oracle import camera_rays as pixel_rays
from validate.scene.passes import deviation_passes

SCENE = """
[render]
width = 40
height = 40

[camera]
position = [0.4, 1.2, 2.2]
target = [0.0, 0.2, 0.0]
fov = 55.0

[[lights]]
type = "ambient"
radiance = 1.0

[materials.clay]
ka = 0.8
kd = 0.0

[[objects]]
shape = "plane"
material = "clay"
scale = 6.0

[[objects]]
shape = "sphere"
material = "clay"
radius = 0.5
position = [0.0, 0.5, 0.0]
reference_geometry = "analytic"

[reference]
spp = 1024
"""
SUB = 4  # 4 x 4 points per pixel average the closed form over the pixel (jittered samples)


def _closed_form(scene, power: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(H, W) ka La (1 - (R/d)^power) averaged over each pixel's footprint on the plane."""
    from dataclasses import replace

    ka, la = scene.materials["clay"].ka[0], scene.ambient_radiance[0]
    centre = np.asarray(scene.objects[1].position)
    radius = scene.objects[1].radius
    w, h = scene.render.width, scene.render.height
    fine = replace(scene, render=replace(scene.render, width=w * SUB, height=h * SUB))
    d = pixel_rays(fine)
    o = np.asarray(scene.camera.position)
    t = -o[1] / d[..., 1]
    p = o + t[..., None] * d
    dist = np.linalg.norm(p - centre, axis=-1)
    ao = ka * la * (1.0 - (radius / dist) ** power)
    return ao.reshape(h, SUB, w, SUB).mean(axis=(1, 3))


def test_ambient_occlusion_pass_matches_the_closed_form(make_scene, gl_context,
                                                        mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from scipy import ndimage

    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass

    scene = make_scene(SCENE)
    (spec,) = [s for s in deviation_passes(scene) if s.name == "ambient_occlusion"]
    image = render_pass(scene, spec)
    est = image.rgb[..., 0].astype(np.float64)
    n = image.spp
    raster = rt_shading.render(scene)
    # plane pixels away from the (mesh or analytic) sphere silhouette
    sphere = ndimage.binary_dilation(raster.object_ids == 2, iterations=2)  # ssaa 1: per pixel
    plane = raster.interior & (raster.object_ids == 1) & ~sphere
    ka_la = 0.8
    exact = _closed_form(scene, 3.0)
    p = exact / ka_la
    sigma = ka_la * np.sqrt(p * (1 - p) / n)  # each sample is ka La or 0 (Bernoulli)
    sel = plane & (n * p * (1 - p) >= 10)  # where the normal approximation holds
    assert sel.sum() > 300
    z = (est - exact)[sel] / sigma[sel]
    # ~n independent standard normals: mean(z^2) = 1 +- sqrt(2/n), mean(z) = 0 +- 1/sqrt(n)
    assert 0.8 < float(np.mean(z * z)) < 1.25, float(np.mean(z * z))
    assert abs(float(np.mean(z))) < 0.2, float(np.mean(z))
    # the test can fail: the form factor without the cosine (R/d)^2 is far outside the noise
    wrong = _closed_form(scene, 2.0)
    z_wrong = (est - wrong)[sel] / sigma[sel]
    assert float(np.mean(z_wrong * z_wrong)) > 10
