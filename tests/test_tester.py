"""Tests of the tester: deliberate convention mistakes, injected into the raster (or, for
emitter_samples, into the reference), must raise the measured error at least 100x above the
scene's threshold. "Measured error" is what the verdict judges: rel_mae against its bound and
max_rel beyond the per-pixel precision budget against its bound; the larger ratio counts."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from validate.judge import metrics as m
from validate.judge import tolerances as compare
from validate.runner import RunSettings, SceneResult, run_scene
from validate.scene.loader import load_scene

ROOT = Path(__file__).resolve().parent.parent
REQUIRED_RATIO = 100.0


def _baseline(name: str) -> SceneResult:
    result = run_scene(load_scene(ROOT / "reference_scenes" / f"{name}.toml"),
                       RunSettings(timing_frames=0, deviations=False))
    assert result.passed, result.verdict.reasons  # the honest renderer passes
    return result


def _error_ratio(result: SceneResult, raster_rgb: np.ndarray, reference: np.ndarray | None = None
                 ) -> float:
    scene = result.scene
    ref = result.reference_rgb if reference is None else reference
    interior = result.interior
    tol = result.tolerance
    assert tol is not None and interior is not None and ref is not None
    metrics = m.compute(raster_rgb, ref, interior)
    bits = str(result.raster.meta.get("subpixel_bits", ""))
    budget = compare.float32_budget(
        scene, ref, interior, compare.sample_displacement_px(scene, int(bits) if bits else None))
    excess, _ = compare.excess_error(raster_rgb, ref, interior, budget)
    ratio = max(metrics.rel_mae / tol.rel_mae, excess / tol.max_rel)
    print(f"{scene.name}: rel_mae {metrics.rel_mae:.3g} (bound {tol.rel_mae:.3g}), max_rel beyond "
          f"budget {excess:.3g} (bound {tol.max_rel:.3g}): {ratio:.3g} x the threshold")
    return ratio


def _render_with(scene, patch: Callable[[pytest.MonkeyPatch], None], options=None):  # type: ignore[no-untyped-def]
    import rt_shading
    from rt_shading import programs

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(programs.programs, "_programs", {})  # recompile with the patched source
        patch(mp)
        return rt_shading.render(scene, options).rgb


def _patch_shader(old: str, new: str) -> Callable[[pytest.MonkeyPatch], None]:
    from rt_shading import programs

    original = programs.shader_source

    def patched(name: str) -> str:
        text = original(name)
        return text.replace(old, new)

    def apply(mp: pytest.MonkeyPatch) -> None:
        assert old in original("surface.frag"), f"injection target not found: {old!r}"
        assert new not in original("surface.frag")
        mp.setattr(programs, "shader_source", patched)

    return apply


@pytest.fixture(scope="module")
def wide_scene(gl_context, mitsuba_variant) -> SceneResult:  # type: ignore[no-untyped-def]
    return _baseline("lecture_materials")  # 320 x 192: vertical != horizontal fov


@pytest.fixture(scope="module")
def spot_scene(gl_context, mitsuba_variant) -> SceneResult:  # type: ignore[no-untyped-def]
    return _baseline("spot_plane_cone")


def test_vertical_fov(wide_scene: SceneResult) -> None:
    from rt_shading import cameras

    original = cameras.clip_from_camera

    def vertical_fov(camera, width, height):  # type: ignore[no-untyped-def]
        # the mistake: `fov` taken as the VERTICAL field of view, so tan(fov/2) applies to y
        # and x gets tan(fov/2) * W/H: the two scale factors swap
        clip = original(camera, width, height).copy()
        clip[0, 0], clip[1, 1] = clip[1, 1], clip[0, 0]
        return clip

    rgb = _render_with(wide_scene.scene, lambda mp: mp.setattr(cameras, "clip_from_camera",
                                                               vertical_fov))
    assert _error_ratio(wide_scene, rgb) >= REQUIRED_RATIO


def test_missing_one_over_pi(wide_scene: SceneResult) -> None:
    rgb = _render_with(wide_scene.scene, _patch_shader("kd_eff * (n_dot_l / PI)",
                                                       "kd_eff * n_dot_l"))
    assert _error_ratio(wide_scene, rgb) >= REQUIRED_RATIO


def test_image_flipped_vertically(wide_scene: SceneResult) -> None:
    flipped = np.flipud(wide_scene.raster.rgb)
    assert _error_ratio(wide_scene, flipped) >= REQUIRED_RATIO


def test_half_pixel_offset(wide_scene: SceneResult) -> None:
    import rt_shading

    rgb = rt_shading.render(wide_scene.scene,
                            rt_shading.RenderOptions(subpixel_offset=(0.5, 0.0))).rgb
    assert _error_ratio(wide_scene, rgb) >= REQUIRED_RATIO


def test_gaussian_reconstruction_filter(wide_scene: SceneResult) -> None:
    # Mitsuba's default filter: Gaussian, stddev 0.5 px, radius 2 px
    from scipy.ndimage import gaussian_filter

    blurred = np.stack([gaussian_filter(wide_scene.raster.rgb[..., c], sigma=0.5, truncate=4.0)
                        for c in range(3)], axis=-1)
    assert _error_ratio(wide_scene, blurred) >= REQUIRED_RATIO


def test_emitter_samples_two_on_the_reference(spot_scene: SceneResult) -> None:
    import mitsuba as mi

    from validate.reference.mitsuba import adapter
    from validate.scene.passes import deviation_passes

    scene = spot_scene.scene
    spec = next(p for p in deviation_passes(scene) if p.kind == "shadow")
    d, spp, seed, _ = adapter.scene_dict(scene, spec)
    d["integrator"]["emitter_samples"] = 2  # Mitsuba issue #1861: N x too bright
    wrong = np.array(mi.render(mi.load_dict(d), spp=spp, seed=seed), np.float32)[..., :3]
    assert _error_ratio(spot_scene, spot_scene.raster.rgb, wrong) >= REQUIRED_RATIO


def test_cosine_power_spot_ramp(spot_scene: SceneResult) -> None:
    # The fixed-function OpenGL spot: (cos theta)^exponent inside the cone, not Mitsuba's ramp
    rgb = _render_with(spot_scene.scene, _patch_shader(
        "(spot_cutoff_rad[i] - acos_accurate(cos_theta)) * spot_inv_transition_rad[i]",
        "pow(cos_theta, 10.0)"))
    assert _error_ratio(spot_scene, rgb) >= REQUIRED_RATIO


def test_the_honest_renderer_is_far_below_the_threshold(wide_scene: SceneResult,
                                                        spot_scene: SceneResult) -> None:
    for result in (wide_scene, spot_scene):
        assert _error_ratio(result, result.raster.rgb) <= 1.0
