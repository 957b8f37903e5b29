"""The exact lookups' float32 budget (validate.judge.texture_budget): a detailed map minified on
a plane passes as an exact scene; a 1 % error of the raster still fails; the budget is the
model's own image moved by the uv agreement reach, zero where no map is looked up."""

from __future__ import annotations

import math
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


# -- mutation-tested (round 2): the budget's size from the uv reach, closed form -----------------
# A plane 3 m wide seen straight down from 2 m, 33 px across 1 m of it, one texel of a 99 texel
# map per pixel: every pixel centre sits on a texel centre (column i on texel i + 33), the
# bilinear interpolant's kinks. The map repeats 0.8, 0.2, 0.2 along u (constant along v), so
# each texel's slopes to its left and right neighbours are, per texel (0.6 T per unit u):
#   i % 3 == 0 (0.8): -0.6 | +0.6    i % 3 == 1 (0.2): -0.6 | 0    i % 3 == 2 (0.2): 0 | +0.6
# A uv move by the reach r = UV_AGREEMENT / n.v (spread 1: 1/3 uv per metre at 2 m) along +u or
# -u changes the image by at most 0.6 T r, reached on the side whose slope is 0.6: that is the
# budget at every pixel, whichever side a texel's steep neighbour is on. Radiance = the map
# (kd 1, a directional light of irradiance pi straight down).
ALIGNED = """
    name = "texel_centres"
    [render]
    width = 33
    height = 33
    [camera]
    position = [0.0, 2.0, 0.0]
    target = [0.0, 0.0, 0.0]
    up = [0.0, 0.0, -1.0]
    fov = FOV
    [[lights]]
    type = "directional"
    direction = [0.0, -1.0, 0.0]
    irradiance = 3.141592653589793
    [materials.m]
    kd = 1.0
    diffuse_map = "kinks.exr"
    [[objects]]
    shape = "plane"
    material = "m"
    scale = 3.0
    """.replace("FOV", repr(2.0 * math.degrees(math.atan(0.25))))


def test_the_budget_is_the_largest_one_sided_change_over_the_uv_reach(  # type: ignore[no-untyped-def]
        make_scene, tmp_path: Path, gl_context) -> None:
    from rt_shading.textures import UV_AGREEMENT

    texels = 99
    row = np.array([0.8, 0.2, 0.2])[np.arange(texels) % 3]
    image = np.broadcast_to(row[None, :, None], (3, texels, 3))  # 3 equal rows, grey
    imageio.write_exr(tmp_path / "kinks.exr", image.astype(np.float32))
    scene = make_scene(ALIGNED)
    budget = texture_budget.lookup_budget(scene)
    assert budget is not None and budget.shape == (33, 33, 3)
    # n.v at each pixel centre (DESIGN.md's camera: tan(fov / 2) = 0.25, a square image)
    c = (2.0 * (np.arange(33) + 0.5) / 33 - 1.0) * 0.25
    n_dot_v = 1.0 / np.sqrt(1.0 + c[:, None] ** 2 + c[None, :] ** 2)
    expected = 0.6 * texels * UV_AGREEMENT / n_dot_v
    ratio = budget[..., 0] / expected
    for k in range(3):  # every kind of texel, the steep side to the left, both or the right
        column = ratio[:, np.arange(33) % 3 == k]
        assert 0.8 < float(np.median(column)) < 1.2, (k, np.median(column))
        assert float(np.mean((column > 0.6) & (column < 1.4))) > 0.9, (k, column)
