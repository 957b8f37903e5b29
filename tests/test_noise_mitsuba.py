"""The noise-aware comparison on real stochastic Mitsuba passes.

Closed form: a Lambertian floor (ka, under an ambient light La) below a sphere of radius R whose
centre c is higher than R. The sphere is then entirely above every floor point's horizon, and
the cosine-weighted share of that point's hemisphere it blocks is its form factor
(R / D)^2 cos(theta), D = |c - x|, theta the angle between the floor normal and c - x. So the
ambient-occlusion pass is exactly ka * La * (1 - (R/D)^2 cos(theta)) on the floor; the test
averages it over an 8 x 8 grid per pixel (the independent sampler spreads samples uniformly
over the pixel, and the box filter averages them), which leaves < 1e-5 relative error.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from validate.judge import noise
from validate.scene.model import Scene
from validate.scene.passes import PassSpec

KA = np.array([0.8, 0.5, 0.2])
CENTRE = np.array([0.0, 1.0, 0.0])
RADIUS = 0.5
AO = PassSpec("ambient_occlusion", "ambient_occlusion", None, "ambient")
EXACT = {"rel_mae_tol": 2e-5, "max_rel_tol": 1e-4}


def floor_scene(make_scene: Callable[..., Scene], size: int = 64, spp: int | None = None,
                extra: str = "", geometry: str = "analytic",
                centre: np.ndarray = CENTRE) -> Scene:
    reference = f"[reference]\nspp = {spp}\n" if spp else ""
    return make_scene(f"""
        name = "ao_floor"
        [render]
        width = {size}
        height = {size}
        [camera]
        position = [0, 3, 3]
        target = [0, 0.3, 0]
        fov = 60
        [[lights]]
        type = "ambient"
        radiance = 1.0
        [materials.m]
        ka = [{KA[0]}, {KA[1]}, {KA[2]}]
        [[objects]]
        shape = "plane"
        material = "m"
        scale = 20
        [[objects]]
        shape = "sphere"
        material = "m"
        position = [{centre[0]}, {centre[1]}, {centre[2]}]
        radius = {RADIUS}
        reference_geometry = "{geometry}"
        {extra}
        {reference}
        """)


def closed_form_ao(scene: Scene, sub: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 3) float64 linear RGB pixel means of the floor's AO, (H, W) bool floor mask)."""
    cam = scene.camera
    eye = np.array(cam.position)
    f = np.array(cam.target) - eye
    f /= np.linalg.norm(f)
    right = np.cross(f, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    w, h = scene.render.width, scene.render.height
    t = np.tan(np.radians(cam.fov) / 2)
    offsets = (np.arange(sub) + 0.5) / sub
    xs = (np.arange(w)[:, None] + offsets).ravel() / w
    ys = (np.arange(h)[:, None] + offsets).ravel() / h
    x, y = np.meshgrid(xs, ys)
    d = f + (2 * x - 1)[..., None] * t * right + (1 - 2 * y)[..., None] * t * (h / w) * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    # camera ray -> floor (y = 0), world space
    dist = -eye[1] / d[..., 1]
    p = eye + dist[..., None] * d
    floor = (dist > 0) & (np.abs(p[..., 0]) < 10) & (np.abs(p[..., 2]) < 10)
    oc = eye - CENTRE
    b = (d * oc).sum(-1)
    sphere = b * b - ((oc**2).sum() - RADIUS**2) > 0
    to_c = CENTRE - p
    dc = np.linalg.norm(to_c, axis=-1)
    occluded = (RADIUS / dc) ** 2 * (to_c[..., 1] / dc)
    ao = (1.0 - occluded).reshape(h, sub, w, sub).mean(axis=(1, 3))
    mask = (floor & ~sphere).reshape(h, sub, w, sub).all(axis=(1, 3))
    return ao[..., None] * KA * scene.ambient_radiance[0], mask


@pytest.fixture
def ao_floor(make_scene, mitsuba_variant):  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba.adapter import render_pass

    scene = floor_scene(make_scene)
    expected, mask = closed_form_ao(scene)
    return scene, expected, mask, render_pass(scene, AO)


def test_closed_form_is_resolved_by_the_pixel_grid(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = floor_scene(make_scene)
    a, mask = closed_form_ao(scene, 8)
    b, _ = closed_form_ao(scene, 16)
    assert mask.sum() > 3000
    assert np.abs(a - b)[mask].max() / a[mask].max() < 1e-5


def test_stochastic_pass_carries_variance_and_noise_sample(ao_floor) -> None:  # type: ignore[no-untyped-def]
    scene, _, mask, ref = ao_floor
    assert ref.stochastic and ref.spp == scene.reference.spp == 256
    assert ref.variance is not None and ref.noise_sample is not None
    assert ref.variance.shape == ref.rgb.shape and ref.variance.dtype == np.float32
    assert np.all(ref.variance >= 0)
    # the noise sample has the reference's own error variance: E[noise^2] = variance
    ratio = float((ref.noise_sample[mask].astype(np.float64) ** 2).sum() / ref.variance[mask].sum())
    assert 0.9 < ratio < 1.1, ratio


def test_variance_estimate_matches_the_spread_over_seeds(make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba.adapter import render_pass

    scene = floor_scene(make_scene, size=32)
    renders = [render_pass(scene, AO, spp=64, seed=100 + 2 * i) for i in range(10)]
    stack = np.stack([r.rgb for r in renders]).astype(np.float64)
    empirical = stack.var(axis=0, ddof=1).sum()
    predicted = np.mean([r.variance.astype(np.float64).sum() for r in renders])
    # 9 dof per pixel over ~700 noisy pixel-channels: the ratio's sd is ~2 %
    assert 0.88 < empirical / predicted < 1.12, (empirical, predicted)


def test_unbiased_reference_passes_against_the_closed_form(ao_floor) -> None:  # type: ignore[no-untyped-def]
    _scene, expected, mask, ref = ao_floor
    c = noise.check("ao", expected, ref.rgb, ref.variance, mask, spp=ref.spp,
                    noise_sample=ref.noise_sample, **EXACT)
    assert c.status == "pass", c.reason
    assert c.converged
    # the excess error of a perfect image is small against the noise floor
    assert abs(c.excess["rel_mae"]) < 0.1 * c.noise_floor["rel_mae"]


def test_one_percent_bias_is_caught_at_the_default_spp(ao_floor) -> None:  # type: ignore[no-untyped-def]
    _scene, expected, mask, ref = ao_floor
    assert ref.spp == 256  # the suite's default [reference] spp
    for scale in (1.01, 0.99):
        c = noise.check("ao", expected * scale, ref.rgb, ref.variance, mask, spp=ref.spp,
                        noise_sample=ref.noise_sample, **EXACT)
        assert c.status == "fail", scale
        assert "global relative bias" in c.reason


def test_too_few_reference_samples_are_reported(make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba.adapter import render_pass

    scene = floor_scene(make_scene, spp=4)
    expected, mask = closed_form_ao(scene)
    ref = render_pass(scene, AO)
    c = noise.check("ao", expected, ref.rgb, ref.variance, mask, spp=ref.spp, **EXACT)
    assert c.status == "too_noisy"
    assert "too few" in c.reason


def test_run_scene_reports_present_occlusion_and_too_noisy_references(
        make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.runner import RunSettings, run_scene

    settings = RunSettings(timing_frames=0)

    def scene(size: int, expect: str, spp: int | None = None,
              centre: np.ndarray = CENTRE) -> Scene:
        # the same tessellated sphere on both sides: an exact scene for the model passes
        return floor_scene(make_scene, size=size, spp=spp, geometry="mesh", centre=centre,
                           extra=f'[expect]\nambient_occlusion = "{expect}"')

    present = run_scene(scene(32, "present"), settings)
    dev = present.deviations["ambient_occlusion"]
    assert dev.noise is not None and dev.status == "pass", dev.reason
    assert present.status == "pass", present.verdict.reasons

    absent = run_scene(scene(32, "absent"), settings)
    assert absent.status == "fail"
    assert any("ambient_occlusion" in r for r in absent.verdict.reasons)

    noisy = run_scene(scene(32, "absent", spp=4), settings)
    # the occlusion is so strong that even 4 samples show it: a clear difference stands
    assert noisy.status == "fail"

    # a sphere behind the camera occludes < 0.5 % of the floor's sky: 4 samples cannot tell
    few = run_scene(scene(8, "absent", spp=4, centre=np.array([0.0, 2.0, 8.0])), settings)
    assert few.status == "too_noisy", (few.verdict.reasons, few.verdict.too_noisy)
    assert not few.passed
    assert "too noisy" in few.verdict.too_noisy[0] and "too few" in few.verdict.too_noisy[0]


class StochasticAmbient:
    """A ReferenceSource whose ``ambient`` MODEL pass is stochastic: Mitsuba's occluded ambient
    pass stands in for it (a future stochastic model pass, e.g. environment lighting), so the
    runner's full-frame noise-aware verdict is exercised."""

    def __init__(self) -> None:
        from validate.reference.sources import DirectReferences

        self.direct = DirectReferences()

    def get(self, scene, spec, *, spp=None):  # type: ignore[no-untyped-def]
        if spec.kind == "ambient":
            ref, cached = self.direct.get(scene, AO, spp=spp)
            assert ref.stochastic
            return ref, cached
        return self.direct.get(scene, spec, spp=spp)


def test_any_stochastic_model_pass_gets_the_noise_aware_verdict(
        make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.runner import RunSettings, run_scene

    settings = RunSettings(timing_frames=0, deviations=False)
    # unoccluded (the sphere is below the floor, out of sight and out of every floor point's
    # sky): the raster's ambient equals the stochastic pass within noise
    far = floor_scene(make_scene, size=32, geometry="mesh", centre=np.array([0.0, -5.0, 0.0]))
    ok = run_scene(far, settings, StochasticAmbient())
    assert ok.passes["ambient"].noise is not None and ok.noise is not None
    assert ok.status == "pass", (ok.verdict.reasons, ok.verdict.too_noisy)
    # occluded: the raster (no occlusion) is now measurably brighter than the stochastic pass
    near = floor_scene(make_scene, size=32, geometry="mesh")
    bad = run_scene(near, settings, StochasticAmbient())
    assert bad.status == "fail"
    assert any("interior" in r and "global relative bias" in r for r in bad.verdict.reasons)
    assert bad.passes["ambient"].noise.status == "fail"


def test_a_stochastic_pass_is_judged_where_the_whole_frame_is(
        make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A stochastic pass samples the whole pixel area, not the k x k grid: each such pass is
    judged, like the whole frame, only on pixels whose 8 neighbours are interior too (the
    interior eroded by one pixel; outside the image counts as outside)."""
    from validate.runner import RunSettings, run_scene

    far = floor_scene(make_scene, size=16, geometry="mesh", centre=np.array([0.0, -5.0, 0.0]))
    result = run_scene(far, RunSettings(timing_frames=0, deviations=False), StochasticAmbient())
    interior = result.interior
    assert interior is not None and interior.sum() > 100
    h, w = interior.shape
    padded = np.pad(interior, 1, constant_values=False)
    core = np.ones_like(interior)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            core &= padded[dy:dy + h, dx:dx + w]
    assert core.sum() < interior.sum()  # the border ring at least
    ambient = result.passes["ambient"].noise
    assert ambient is not None and result.noise is not None
    assert ambient.tested == result.noise.tested == 3 * int(core.sum())
