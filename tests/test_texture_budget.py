"""The exact lookups' float32 budget (validate.judge.texture_budget): a detailed map minified on
a plane passes as an exact scene; a 1 % error of the raster still fails; the budget is the
model's own image moved by the uv agreement reach, zero where no map is looked up."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rt_shading.renderer
from validate.judge import texture_budget
from validate.runner import RunSettings, run_scene
from validate.scene import imageio

EXACT = RunSettings(timing_frames=0, deviations=False)

SCENE = """
    name = "detailed_map"
    [render]
    width = 64
    height = 48
    [camera]
    position = [0.3, 1.3, 1.6]
    target = [0.0, 0.0, 0.0]
    fov = 50.0
    [[lights]]
    type = "point"
    position = [-0.5, 1.0, 0.8]
    intensity = 2.0
    [materials.m]
    kd = [0.8, 0.75, 0.7]
    ks = 0.2
    shininess = 20.0
    diffuse_map = "noise.png"
    [materials.plain]
    kd = 0.5
    [[objects]]
    shape = "plane"
    material = "m"
    rotation = [0.0, 20.0, 0.0]
    [[objects]]
    shape = "sphere"
    material = "plain"
    position = [0.0, 0.3, 0.0]
    radius = 0.2
    """


@pytest.fixture
def detailed(make_scene, tmp_path: Path):  # type: ignore[no-untyped-def]
    # a random 256 x 256 map, minified about 4 x: neighbouring texels differ by up to the
    # whole range, so the renderers' uv disagreement (a few thousandths of a texel) shows
    rng = np.random.default_rng(7)
    imageio.write_png(tmp_path / "noise.png", rng.integers(0, 256, (256, 256, 3), np.uint8))
    return make_scene(SCENE)


def test_budget_is_zero_where_no_map_is_looked_up(detailed, gl_context) -> None:  # type: ignore[no-untyped-def]
    budget = texture_budget.lookup_budget(detailed)
    assert budget is not None and budget.shape == (48, 64, 3)
    ids = rt_shading.render(detailed, rt_shading.RenderOptions(warmup_frames=0)).object_ids
    sphere = (ids.reshape(48, 1, 64, 1) == 2).all(axis=(1, 3))  # ssaa 1: one sample a pixel
    assert sphere.sum() > 20 and budget[sphere].max() == 0.0
    assert budget[~sphere].max() > 0.0


def test_no_budget_without_exact_lookups(make_scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    imageio.write_png(tmp_path / "noise.png", np.zeros((4, 4, 3), np.uint8))
    native = make_scene(SCENE.replace('diffuse_map = "noise.png"',
                                      'diffuse_map = "noise.png"\n    texture_mode = "native"'))
    assert not texture_budget.exact_lookups(native)
    assert texture_budget.lookup_budget(native) is None


def test_a_detailed_map_passes_as_exact_and_a_one_percent_bug_fails(  # type: ignore[no-untyped-def]
        detailed, gl_context, mitsuba_variant, monkeypatch) -> None:
    honest = run_scene(detailed, EXACT)
    assert honest.passed, honest.verdict.reasons
    uniforms = rt_shading.renderer.material_uniforms

    def brighter(material):  # type: ignore[no-untyped-def]
        u = uniforms(material)
        return {**u, "kd": tuple(1.01 * np.asarray(u["kd"], float))}

    monkeypatch.setattr(rt_shading.renderer, "material_uniforms", brighter)
    buggy = run_scene(detailed, EXACT)
    assert not buggy.passed
    reason = " ".join(buggy.verdict.reasons)
    assert "rel_mae" in reason and "map lookups" in reason, reason
    assert "spot ramps" not in reason, reason  # a point light: only what the budget drew
