"""Reflection mapping and environment backgrounds, raster against Mitsuba: the diagnostic
baseline (same lookups in the lat-long map), cube-map resampling, face-orientation faults,
passes, invariants and the parallax deviation. Small images (48-64 px) throughout."""

from __future__ import annotations

import itertools
import shutil
import textwrap
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rt_shading.passes import raster_options_for
from tests.conftest import REFERENCE_SCENES
from validate.judge import metrics as m
from validate.judge.masks import background_mask, pass_mask
from validate.runner import RunSettings, run_scene
from validate.scene import imageio
from validate.scene.loader import load_scene
from validate.scene.model import Scene
from validate.scene.passes import PassSpec, deviation_passes, model_passes

REFLECTION = PassSpec("reflection", "reflection")
BACKGROUND = PassSpec("background", "background")
BASELINE_MAX_REL = 1e-4  # the acceptance: same lookups, anything more is a convention bug

MIRROR_SPHERE = """
    [render]
    width = {size}
    height = {size}
    ssaa = 2
    [camera]
    position = [0.0, 0.4, 3.2]
    target = [0.0, 0.0, 0.0]
    fov = 50.0
    [materials.mirror]
    kd = 0.0
    kr = {kr}
    [[objects]]
    shape = "{shape}"
    material = "mirror"
    {object_extra}
    [environment]
    {environment}
"""


@pytest.fixture
def env_scene(tmp_path: Path) -> Callable[..., Scene]:
    """Write a scene next to copies of the reference envmaps (assets stay in its folder)."""
    shutil.copytree(REFERENCE_SCENES / "envmaps", tmp_path / "envmaps")
    counter = {"n": 0}

    def make(text: str | None = None, *, size: int = 48, kr: str = "1.0", shape: str = "sphere",
             object_extra: str = "", environment: str = 'map = "envmaps/gradient.exr"') -> Scene:
        counter["n"] += 1
        if text is None:
            text = MIRROR_SPHERE.format(size=size, kr=kr, shape=shape, object_extra=object_extra,
                                        environment=environment)
        path = tmp_path / f"scene{counter['n']}.toml"
        path.write_text(textwrap.dedent(text))
        return load_scene(path)

    return make


def render(scene: Scene, spec: PassSpec, lookup: str = "cube"):  # type: ignore[no-untyped-def]
    import rt_shading

    return rt_shading.render(scene, raster_options_for(spec, lookup))


def reference(scene: Scene, spec: PassSpec) -> np.ndarray:
    from validate.reference.mitsuba.adapter import render_pass

    return render_pass(scene, spec).rgb


CUBE_OBJECT = 'rotation = [45.0, -35.26, 0.0]\n    scale = 1.2'


# -- the diagnostic baseline ---------------------------------------------------------------
@pytest.mark.parametrize("shape", ["sphere", "cube"])
def test_baseline_matches_mitsuba_on_a_smooth_environment(env_scene, gl_context, mitsuba_variant,
                                                          shape) -> None:  # type: ignore[no-untyped-def]
    """Mirror interiors and background pixels, lat-long lookups on both sides: max_rel <= 1e-4
    on the smooth gradient environment (no texel holds a step, so float32 direction and
    coordinate differences stay far below it)."""
    scene = env_scene(shape=shape, object_extra=CUBE_OBJECT if shape == "cube" else "",
                      size=64)
    for spec in (REFLECTION, BACKGROUND):
        raster = render(scene, spec, "latlong")
        mask = pass_mask(spec, raster)
        assert mask.sum() > 500
        got = m.compute(raster.rgb, reference(scene, spec), mask)
        assert got.max_rel <= BASELINE_MAX_REL, (
            f"{shape} {spec.name}: baseline max_rel {got.max_rel:.3g} at {got.max_rel_pixel} "
            f"(reference, raster) = {got.max_rel_values}")


def test_baseline_residual_on_a_sharp_environment_is_float32(env_scene, gl_context,
                                                             mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """On the sharp marker sky the baseline exceeds 1e-4 on a few samples. Per sample, split
    baseline - Mitsuba (validate.judge.lookups): each side's lookup agrees with the float64
    convention at its own direction within the float32 lookup bound, so what is left is the
    two renderers' float32 direction difference, read at texels that hold a step."""
    from validate.judge.lookups import lookup_attribution

    scene = env_scene(environment='map = "envmaps/sky_markers.exr"', size=48)
    for spec in (REFLECTION, BACKGROUND):
        a = lookup_attribution(scene, spec)
        s = a.summary()
        assert a.samples > 1000, s
        assert s["lookup_excess_over_bound"] <= 0.0, s
        assert s["angle_median_rad"] <= 8 * 2.0**-24, s  # a few ulp
        np.testing.assert_allclose(a.total, a.direction + a.lookup_raster - a.lookup_mitsuba,
                                   atol=1e-6)
        assert s["fraction_total_over_1e-4"] < 0.01, s


# -- cube-map resampling -------------------------------------------------------------------
def test_cube_error_falls_with_cube_size(env_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """The sharp sky on a mirror sphere: rel_mae against Mitsuba falls monotonically with
    cube_size (the full 32..1024 sweep is benchmarks/cubemap_resolution.py)."""
    errors = []
    for n in (16, 32, 64):
        scene = env_scene(environment=f'map = "envmaps/sky_markers.exr"\n    cube_size = {n}')
        if not errors:
            ref = {s.name: reference(scene, s) for s in (REFLECTION, BACKGROUND)}
        total = 0.0
        for spec in (REFLECTION, BACKGROUND):
            raster = render(scene, spec)
            total += m.compute(raster.rgb, ref[spec.name], pass_mask(spec, raster)).rel_mae
        errors.append(total)
    assert all(a > b for a, b in itertools.pairwise(errors)), errors


def _faces_scene(env_scene, faces: np.ndarray, folder: Path, shape: str) -> Scene:  # type: ignore[no-untyped-def]
    names = ("px", "nx", "py", "ny", "pz", "nz")
    for name, face in zip(names, faces, strict=True):
        imageio.write_exr(folder / f"{name}.exr", face)
    rel = folder.name
    listed = ", ".join(f'"{rel}/{n}.exr"' for n in names)
    return env_scene(shape=shape, object_extra=CUBE_OBJECT if shape == "cube" else "",
                     environment=f"faces = [{listed}]")


def _face_region(scene: Scene, spec: PassSpec, faces: tuple[int, ...]) -> np.ndarray:
    """(H, W) bool: pixels all of whose k x k samples look the environment up in ``faces``
    (from the raster's own lookup directions, rendered per sample)."""
    import rt_shading
    from validate.scene import environments

    k = scene.render.ssaa
    hi = replace(scene, render=replace(scene.render, width=scene.render.width * k,
                                       height=scene.render.height * k, ssaa=1))
    d = rt_shading.render(hi, replace(raster_options_for(spec), environment_lookup="direction")).rgb
    face, _, _ = environments.face_st_from_direction(d.reshape(-1, 3).astype(np.float64))
    inside = np.isin(face, faces) & (np.abs(d).sum(axis=-1).ravel() > 0)
    h, w = scene.render.height, scene.render.width
    return inside.reshape(h, k, w, k).all(axis=(1, 3))


def _region_error(scene: Scene, refs: dict[str, np.ndarray], region: dict[str, np.ndarray]) -> float:
    """rel_mae of reflection and background together, over their masks within ``region``."""
    total, pixels = 0.0, 0
    for spec in (REFLECTION, BACKGROUND):
        raster = render(scene, spec)
        mask = pass_mask(spec, raster) & region[spec.name]
        got = m.compute(raster.rgb, refs[spec.name], mask)
        total += got.rel_mae * got.pixels
        pixels += got.pixels
    return total / max(pixels, 1)


@pytest.mark.parametrize(("envmap", "size"), [("gradient.exr", 32), ("sky_markers.exr", 256)])
@pytest.mark.parametrize("shape", ["sphere", "cube"])
def test_a_rotated_or_swapped_face_raises_the_error_tenfold(env_scene, gl_context, mitsuba_variant,
                                                             tmp_path, envmap, size, shape) -> None:  # type: ignore[no-untyped-def]
    """Fault injection on the raster side only: the reference is Mitsuba with the lat-long map,
    the raster uses the six faces converted from it - as converted, one face turned 90 degrees,
    or two faces swapped. Over the pixels that look up the faulty faces, each fault must raise
    the error at least 10x."""
    from rt_shading import cubemaps
    from validate.scene import assets

    map_scene = env_scene(shape=shape, object_extra=CUBE_OBJECT if shape == "cube" else "",
                          environment=f'map = "envmaps/{envmap}"\n    cube_size = {size}')
    refs = {s.name: reference(map_scene, s) for s in (REFLECTION, BACKGROUND)}
    faces = cubemaps.cube_faces_from_latlong(
        assets.load_environment(tmp_path / "envmaps" / envmap), size)
    folder = tmp_path / "faces_ok"
    folder.mkdir()
    correct_scene = _faces_scene(env_scene, faces, folder, shape)
    everywhere = {s.name: np.ones(refs[s.name].shape[:2], bool) for s in (REFLECTION, BACKGROUND)}
    # the faces path reproduces the map path (the same faces, uploaded as given)
    assert _region_error(correct_scene, refs, everywhere) == pytest.approx(
        _region_error(map_scene, refs, everywhere), rel=1e-6)
    faults: list[tuple[str, tuple[int, ...], np.ndarray]] = []
    # sky: the pole faces hold a label and a radial gradient, so a quarter turn shows little
    for f in range(6) if envmap == "gradient.exr" else (0, 1, 4, 5):
        bad = faces.copy()
        bad[f] = np.rot90(faces[f])
        faults.append((f"face {f} rotated", (f,), bad))
    for a, b in ((0, 1), (0, 2), (4, 5)):
        bad = faces.copy()
        bad[[a, b]] = faces[[b, a]]
        faults.append((f"faces {a} and {b} swapped", (a, b), bad))
    checked = []
    for i, (name, which, bad) in enumerate(faults):
        region = {s.name: _face_region(map_scene, s, which) for s in (REFLECTION, BACKGROUND)}
        if sum(int(r.sum()) for r in region.values()) < 50:
            continue  # this view does not show that face (the cube's three mirrors, say)
        folder = tmp_path / f"faces_bad{i}"
        folder.mkdir()
        correct = _region_error(correct_scene, refs, region)
        err = _region_error(_faces_scene(env_scene, bad, folder, shape), refs, region)
        assert err >= 10 * correct, f"{envmap} {shape}: {name}: {err:.3g} vs correct {correct:.3g}"
        checked.append(name)
    # the sphere and the background see every face; the cube's mirrors and background most
    assert len(checked) >= (len(faults) if shape == "sphere" else len(faults) - 3), checked


# -- invariants ----------------------------------------------------------------------------
def test_reflection_is_linear_in_kr_and_scale(env_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    one = render(env_scene(kr="1.0"), REFLECTION).rgb
    tinted = render(env_scene(kr="[0.5, 0.25, 2.0]"), REFLECTION).rgb
    np.testing.assert_array_equal(tinted, one * np.array([0.5, 0.25, 2.0], np.float32))
    doubled = env_scene(environment='map = "envmaps/gradient.exr"\n    scale = 2.0')
    np.testing.assert_array_equal(render(doubled, REFLECTION).rgb, 2 * one)
    base_bg = render(env_scene(), BACKGROUND).rgb
    np.testing.assert_array_equal(render(doubled, BACKGROUND).rgb, 2 * base_bg)


def test_full_frame_is_the_sum_of_the_passes(env_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    import rt_shading

    text = MIRROR_SPHERE.format(size=48, kr="0.6", shape="sphere", object_extra="",
                                environment='map = "envmaps/gradient.exr"')
    text = text.replace("kd = 0.0", "kd = 0.3\n    ks = 0.4\n    shininess = 20.0")
    text += '\n    [[lights]]\n    type = "point"\n    position = [1.0, 2.0, 3.0]\n    intensity = 5.0\n'
    scene = env_scene(text)
    full = rt_shading.render(scene).rgb
    total = sum(rt_shading.render(scene, raster_options_for(s)).rgb for s in model_passes(scene))
    np.testing.assert_allclose(full, total, rtol=1e-6, atol=1e-7)


def test_the_background_is_the_environment_and_objects_cover_it(env_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    """Background pass: environment where nothing is hit, 0 on objects; without an environment
    the background stays black."""
    import rt_shading

    scene = env_scene()
    bg = render(scene, BACKGROUND)
    assert np.all(bg.rgb[bg.interior] == 0.0)
    assert np.all(bg.rgb[bg.background] > 0.0)
    no_env = replace(scene, environment=None)
    assert np.all(rt_shading.render(no_env).rgb[bg.background] == 0.0)


def test_kr_without_an_environment_reflects_nothing(env_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    import rt_shading
    from validate.judge import tolerances as compare

    scene = replace(env_scene(kr="1.0"), environment=None)
    assert [p.name for p in model_passes(scene)] == []
    assert compare.approximations(scene) == []
    assert np.all(rt_shading.render(scene).rgb == 0.0)


def test_back_faces_are_black_unless_two_sided(env_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A mirror plane seen from below: one-sided, n.v <= 0 makes the reflection 0 (Mitsuba's
    conductor is black from the back too); two_sided flips n toward the viewer on both sides."""
    text = """
    [render]
    width = 48
    height = 48
    ssaa = 2
    [camera]
    position = [0.3, -1.5, 1.0]
    target = [0.0, 0.0, 0.0]
    [materials.mirror]
    kd = 0.0
    kr = 1.0
    two_sided = {two_sided}
    [[objects]]
    shape = "plane"
    material = "mirror"
    scale = 2.0
    [environment]
    map = "envmaps/gradient.exr"
    """
    one_sided = env_scene(text.format(two_sided="false"))
    raster = render(one_sided, REFLECTION, "latlong")
    assert raster.interior.sum() > 500
    assert np.all(raster.rgb[raster.interior] == 0.0)
    assert np.all(reference(one_sided, REFLECTION)[raster.interior] == 0.0)
    two_sided = env_scene(text.format(two_sided="true"))
    raster = render(two_sided, REFLECTION, "latlong")
    assert np.all(raster.rgb[raster.interior] > 0.0)
    got = m.compute(raster.rgb, reference(two_sided, REFLECTION), raster.interior)
    assert got.max_rel <= BASELINE_MAX_REL, got


# -- passes and the parallax deviation -----------------------------------------------------
def test_environment_passes(env_scene) -> None:  # type: ignore[no-untyped-def]
    scene = env_scene()
    assert [p.name for p in model_passes(scene)] == ["reflection", "background"]
    assert [(p.name, p.model_pass) for p in deviation_passes(scene)] == [("parallax", "reflection")]
    matte = env_scene(kr="0.0")
    assert [p.name for p in model_passes(matte)] == ["background"]
    assert deviation_passes(matte) == []


def test_parallax_is_absent_for_a_flat_mirror_and_present_beside_a_neighbour(
        env_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A convex polyhedral mirror never sees itself: the path-traced reflection IS the
    environment at infinity. A second mirror next to a sphere appears in it."""
    cube = env_scene(shape="cube", object_extra=CUBE_OBJECT)
    result = run_scene(cube, RunSettings(timing_frames=0))
    dev = result.deviations["parallax"]
    assert dev.metrics.max_rel == 0.0, dev.to_dict()
    text = MIRROR_SPHERE.format(size=48, kr="1.0", shape="sphere", object_extra="radius = 0.7",
                                environment='map = "envmaps/gradient.exr"')
    text += ('\n    [[objects]]\n    shape = "sphere"\n    material = "mirror"\n'
             '    radius = 0.3\n    position = [0.75, 0.5, 0.7]\n')
    pair = env_scene(text)
    result = run_scene(pair, RunSettings(timing_frames=0))
    assert result.deviations["parallax"].fraction > 0.01


# -- results -------------------------------------------------------------------------------
def test_run_scene_reports_the_environment_diagnostics(env_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = env_scene(environment='map = "envmaps/gradient.exr"\n    cube_size = 64')
    result = run_scene(scene, RunSettings(timing_frames=0))
    e = result.environment
    assert e is not None and e["cube_size"] == 64 and e["source"] == "map"
    assert e["environment_texture_bytes"] == 6 * 64 * 64 * 12
    for name in ("reflection", "background"):
        assert set(e[name]) == {"cube", "latlong_baseline"}
        assert e[name]["latlong_baseline"]["max_rel"] <= BASELINE_MAX_REL
    assert result.background is not None and result.background.pixels == int(
        background_mask(result.raster).sum())


def test_mipmaps_blur_only_where_reflections_minify(env_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    """With mipmaps the mirror sphere's rim (strong minification) is filtered and its centre is
    not; the texture holds the full chain."""
    import rt_shading

    env = 'map = "envmaps/sky_markers.exr"\n    cube_size = 16'  # texels larger than centre pixels
    plain = rt_shading.render(env_scene(environment=env, size=64), raster_options_for(REFLECTION))
    mips = rt_shading.render(env_scene(environment=env + "\n    mipmaps = true", size=64),
                             raster_options_for(REFLECTION))
    from rt_shading import cubemaps

    assert mips.meta["environment_texture_bytes"] == cubemaps.texture_bytes(16, mipmaps=True)
    diff = np.abs(mips.rgb - plain.rgb).max(axis=-1)
    ys, xs = np.nonzero(plain.interior)
    cy, cx = ys.mean(), xs.mean()
    r = np.hypot(ys - cy, xs - cx)
    rim = diff[ys, xs][r > 0.8 * r.max()]
    centre = diff[ys, xs][r < 0.3 * r.max()]
    assert rim.mean() > 10 * max(centre.mean(), 1e-7), (rim.mean(), centre.mean())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["env_mirror_sphere", "env_mirror_cube"])
def test_cube_error_falls_monotonically_from_32_to_1024(gl_context, mitsuba_variant, name) -> None:  # type: ignore[no-untyped-def]
    """The acceptance sweep (benchmarks/cubemap_resolution.py, without timings): mirror sphere
    and cube in the sharp sky, mipmaps off; reflection and background rel_mae both fall at every
    doubling of cube_size from 32 to 1024 and stay above the lat-long baseline's floor."""
    scene = load_scene(REFERENCE_SCENES / f"{name}.toml")
    assert scene.environment is not None and not scene.environment.mipmaps
    refs = {s.name: reference(scene, s) for s in (REFLECTION, BACKGROUND)}
    floor = {s.name: m.compute(render(scene, s, "latlong").rgb, refs[s.name],
                               pass_mask(s, render(scene, s, "latlong"))).rel_mae
             for s in (REFLECTION, BACKGROUND)}
    for spec in (REFLECTION, BACKGROUND):
        errors = []
        for n in (32, 64, 128, 256, 512, 1024):
            sized = replace(scene, environment=replace(scene.environment, cube_size=n))
            raster = render(sized, spec)
            errors.append(m.compute(raster.rgb, refs[spec.name], pass_mask(spec, raster)).rel_mae)
        assert all(a > b for a, b in itertools.pairwise(errors)), (spec.name, errors)
        assert errors[-1] > floor[spec.name], (spec.name, errors, floor)


def test_normal_mapped_mirror_matches_mitsuba(env_scene, gl_context, mitsuba_variant, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A uniform normal map tilting the mirror's normal 40 degrees toward +u (red): the raster
    reflects about the perturbed normal and drops directions below the unperturbed surface (the
    double cutoff of Mitsuba's normalmap around a conductor). Baseline against Mitsuba: the
    smooth map's bound of 1e-4, both where the mirror reflects and where the cutoff blacks it."""
    import math

    tilt = math.radians(40.0)
    normal = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    imageio.write_png(tmp_path / "tilt.png", np.tile(np.round((normal + 1) * 0.5 * 255).astype(
        np.uint8), (4, 4, 1)))
    text = """
    [render]
    width = 64
    height = 48
    ssaa = 2
    [camera]
    position = [0.0, 0.5, 2.0]
    target = [0.0, 0.0, 0.0]
    [materials.mirror]
    kd = 0.0
    kr = 1.0
    normal_map = "{map}"
    [[objects]]
    shape = "plane"
    material = "mirror"
    scale = 3.0
    [environment]
    map = "envmaps/gradient.exr"
    """
    scene = env_scene(text.format(map="tilt.png"))
    raster = render(scene, REFLECTION, "latlong")
    mask = pass_mask(REFLECTION, raster)
    ref = reference(scene, REFLECTION)
    got = m.compute(raster.rgb, ref, mask)
    assert got.max_rel <= BASELINE_MAX_REL, got
    lit = mask & np.all(raster.rgb > 0, axis=-1)
    cut = mask & np.all(raster.rgb == 0, axis=-1)
    assert lit.sum() > 200 and cut.sum() > 200, (lit.sum(), cut.sum())
    assert np.all(ref[cut] == 0.0)
    flat = render(env_scene(text.replace('normal_map = "{map}"\n', "")), REFLECTION, "latlong")
    assert np.abs(flat.rgb - raster.rgb)[lit].max() > 0.05  # the map does tilt the mirror


def test_a_flipped_cube_lookup_is_diagnosed_under_loose_bounds(tmp_path: Path) -> None:
    """A scene whose `[expect]` bounds are loose is failed by the per-pixel resampling model
    alone (validate.judge.models); its diagnosis only looked at passes beyond the stated
    bounds, so a flipped cube lookup failed with no finding at all."""
    import re

    from tests.test_own_shaders import SHADERS, run_with, small_copy

    scene_file = small_copy("env_mirror_sphere", tmp_path, 48)
    text = scene_file.read_text()
    for key, value in (("rel_mae", "0.9"), ("max_rel", "1000"), ("background_rel_mae", "0.9"),
                       ("background_max_rel", "1000")):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text, count=1)
    scene_file.write_text(text)
    r = run_with(scene_file, SHADERS / "bugs/cube_flip_z.frag")
    assert r.status == "fail"
    assert r.metrics.rel_mae <= 0.9  # within the stated bound: the model alone fails it
    assert any("cubemap_resampling model" in reason for reason in r.verdict.reasons)
    assert r.diagnosis and r.diagnosis[0]["bug"] == "cube_map_convention", r.verdict.reasons


def test_a_black_environment_has_a_zero_model_bound(tmp_path: Path) -> None:
    """environment.scale = 0: the model's bound and the reference are 0, and its mean
    relative bound was 0 / 0 (NaN in results.json, a RuntimeWarning on the console)."""
    import warnings

    from tests.test_own_shaders import small_copy

    scene_file = small_copy("env_mirror_sphere", tmp_path, 32)
    scene_file.write_text(scene_file.read_text().replace(
        'cube_size = 256', 'cube_size = 32\nscale = 0.0'))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = run_scene(load_scene(scene_file), RunSettings(timing_frames=0, deviations=False))
    assert r.model is not None and r.status != "fail", r.verdict.reasons
    for region in ("interior", "background"):
        assert r.model[region]["rel_mae_bound"] == 0.0 and not r.model[region]["failed"]
