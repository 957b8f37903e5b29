"""Numerical stability on hard cases (issue 8), one test group per case.

Each case has a scene in reference_scenes/hard_*.toml that the runner must pass
(tests/test_reference_scenes.py); here the same scenes (or one-key variants of them) are checked
against closed forms (tests/oracle.py, float64) at ssaa 1 on both renderers, every output is
finite, and where the model cannot be matched the documented deviation is asserted: its size
against the bound derived in the scene's [expect] note, and that it is real (the exact-scene
bound would not hold). docs/numerical-notes.md explains each bound.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests import oracle
from tests.conftest import REFERENCE_SCENES
from validate.judge import metrics as m
from validate.judge import tolerances as compare
from validate.runner import RunSettings, run_scene
from validate.scene.loader import load_scene
from validate.scene.model import DirectionalLight, Expectation, PointLight, Scene

U32 = 2.0**-24  # float32 unit round-off
FLOAT32 = oracle.FLOAT32  # derived in tests/oracle.py
EXACT = RunSettings(timing_frames=0, deviations=False)


def _load(name: str, **render) -> Scene:  # type: ignore[no-untyped-def]
    scene = load_scene(REFERENCE_SCENES / f"{name}.toml")
    if render:
        scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, **render))
    return scene


def _raster(scene: Scene, lights: tuple[int, ...] | None = None):  # type: ignore[no-untyped-def]
    import rt_shading

    return rt_shading.render(scene, rt_shading.RenderOptions(
        lights=lights, ambient=lights is None))


def _mitsuba(scene: Scene, lights: tuple[int, ...] | None = None) -> np.ndarray:
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    passes = [p for p in model_passes(scene)
              if lights is None or (p.light_index is not None and p.light_index in lights)]
    return np.asarray(sum(render_pass(scene, p).rgb.astype(np.float64) for p in passes))


def _assert_float32_close(scene: Scene, image: np.ndarray, expected: np.ndarray,
                          mask: np.ndarray, name: str, rtol: float = FLOAT32) -> None:
    """``image`` matches the float64 closed form on ``mask`` to float32's bound, built as the
    runner's budget is: ``rtol`` relative (the model's arithmetic) plus where each sample's
    surface point may sit (rasterizer snapping, float32 hit points) times the image's gradient."""
    from rt_shading.context import gl_info

    bits = int(gl_info()["subpixel_bits"])
    budget = compare.float32_budget(scene, expected, mask,
                                    compare.sample_displacement_px(scene, bits))
    allowed = rtol * np.abs(expected) + budget + 1e-12
    err = np.abs(np.asarray(image, np.float64) - expected)
    over = mask[..., None] & (err > allowed)
    assert not over.any(), (f"{name}: {int(over.sum())} values beyond the float32 bound, worst "
                            f"{float(np.max(np.where(over, err / allowed, 0))):.3g} x the bound")


def _rel(image: np.ndarray, expected: np.ndarray, mask: np.ndarray) -> float:
    """max over ``mask`` of |image - expected| / max(|expected|, tau P) (DESIGN.md's metric)."""
    return m.compute(image, expected, mask).max_rel


# -- grazing light: n.l -> 0+ ------------------------------------------------------------------
def _grazing_direction(cos_nl: float) -> tuple[float, float, float]:
    """Direction of travel whose l makes n.l = cos_nl with the plane rotated 20 deg about Z."""
    a = math.radians(20.0)
    n = np.array([-math.sin(a), math.cos(a), 0.0])
    t = 0.6 * np.array([math.cos(a), math.sin(a), 0.0]) + np.array([0.0, 0.0, 0.8])
    to_light = math.sqrt(1.0 - cos_nl**2) * t + cos_nl * n  # t is a unit tangent: |l| = 1
    assert abs(to_light @ n - cos_nl) < 1e-16 and abs(to_light @ to_light - 1.0) < 1e-15
    d = -to_light
    return (float(d[0]), float(d[1]), float(d[2]))


@pytest.mark.parametrize("cos_nl", [1e-2, 1e-3, 1e-4, 1e-5])
def test_grazing_light_error_is_one_roundoff_of_n_dot_l(gl_context, mitsuba_variant,
                                                        cos_nl: float) -> None:  # type: ignore[no-untyped-def]
    # Each renderer's n.l is a float32 dot product of O(1) components: absolute error about u,
    # relative error u / (n.l). Both stay within 2 u / (n.l) of the float64 closed form.
    scene = _load("hard_grazing_light", width=24, height=24, ssaa=1)
    light = dataclasses.replace(scene.lights[0], direction=_grazing_direction(cos_nl))
    assert isinstance(light, DirectionalLight)
    scene = dataclasses.replace(scene, lights=(light,))
    expected, hit = oracle.shade_plane(scene)
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
    mask = hit & raster.interior
    bound = 2 * U32 / cos_nl + FLOAT32
    for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
        err = _rel(image, expected, mask)
        assert err <= bound, f"{name}: max_rel {err:.3g} vs closed form > {bound:.3g}"
    between = _rel(raster.rgb, mitsuba, mask)
    assert between <= 4 * U32 / cos_nl + 2 * FLOAT32
    if cos_nl <= 1e-5:
        # the deviation is real: the exact-scene bound cannot hold this close to grazing
        assert between > compare.EXACT_MAX_REL, between


# -- a light exactly in the surface plane ---------------------------------------------------
def test_light_in_the_plane_adds_exactly_nothing(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = _load("hard_light_in_plane", ssaa=1)
    raster = _raster(scene, lights=(0,))
    mitsuba = _mitsuba(scene, lights=(0,))
    assert np.all(raster.rgb == 0.0) and np.all(mitsuba == 0.0)
    # ... and only the directional light shows, equal to the closed form
    expected, _ = oracle.shade_plane(scene)
    full = _raster(scene)
    np.testing.assert_allclose(full.rgb[full.interior], expected[full.interior], rtol=FLOAT32)


@pytest.mark.parametrize("rotated", [False, True])
def test_light_in_the_plane_with_specular_is_an_edge_everywhere(gl_context, mitsuba_variant,
                                                                rotated: bool) -> None:  # type: ignore[no-untyped-def]
    # With ks > 0 the model jumps at n.l = 0 (the specular term is cut there). Unrotated, the
    # plane's points are exactly at y = 0 and n.l = 0 exactly: black. Rotated, the light is in
    # the plane only in float64: float32 n.l is +-1e-8, and each sample may fall on either side
    # of the cut, in either renderer. Every such sample is flagged; all values are finite.
    scene = _load("hard_light_in_plane", ssaa=1)
    material = dataclasses.replace(scene.materials["m"], ks=(0.3, 0.3, 0.3), shininess=5.0)
    obj = scene.objects[0]
    light = scene.lights[0]
    assert isinstance(light, PointLight)
    if rotated:
        obj = dataclasses.replace(obj, rotation=(0.0, 0.0, 20.0))
        a = math.radians(20.0)
        tangent = np.array([math.cos(a), math.sin(a), 0.0])  # in the rotated plane
        light = dataclasses.replace(light, position=tuple(2.5 * tangent + [0.0, 0.0, 0.5]))
    scene = dataclasses.replace(scene, materials={"m": material}, objects=(obj,),
                                lights=(light,))
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
    on_plane = ~raster.background
    assert on_plane.sum() > 100
    assert not raster.interior.any(), "samples on the specular cut must all be edge samples"
    assert np.all(raster.discontinuity[on_plane] | raster.silhouette[on_plane])
    if not rotated:
        assert np.all(raster.rgb == 0.0) and np.all(mitsuba == 0.0)
    else:
        # diffuse is kd/pi E n.l with |n.l| ~ u: negligible; the specular term is on or off
        # (E <= I / 1 m^2: the plane's nearest point is 1 m from the light), and round-off
        # switches it on at some samples and off at others, differently in each renderer
        e = 50.0 / 1.0**2
        spec = 0.3 / math.pi * e
        for image in (raster.rgb, mitsuba):
            assert np.all(image <= spec * (1 + 1e-3) + 0.8 / math.pi * e * 1e-6)
            lit = np.any(image > 0.0, axis=-1) & on_plane
            assert 0 < lit.sum() < on_plane.sum()


# -- a light behind the surface ---------------------------------------------------------------
def test_light_behind_adds_nothing_even_two_sided(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = _load("hard_light_behind", ssaa=1)
    assert scene.materials["two_sided"].two_sided
    raster = _raster(scene, lights=(0,))
    mitsuba = _mitsuba(scene, lights=(0,))
    assert np.all(raster.rgb == 0.0) and np.all(mitsuba == 0.0)
    for i in (0, 1):
        expected, hit = oracle.shade_plane(scene, i, lights=(0,))
        assert np.all(expected[hit] == 0.0)


def test_seen_from_behind_with_the_light_behind(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The camera below the planes, on the light's side: the one-sided plane shows its back (black,
    # still occluding), the two-sided one flips n toward the viewer and is lit by that light.
    scene = _load("hard_light_behind", ssaa=1)
    camera = dataclasses.replace(scene.camera, position=(0.0, -2.5, 2.0))
    scene = dataclasses.replace(scene, camera=camera)
    raster = _raster(scene, lights=(0,))
    mitsuba = _mitsuba(scene, lights=(0,))
    one, hit_one = oracle.shade_plane(scene, 0, lights=(0,))
    two, hit_two = oracle.shade_plane(scene, 1, lights=(0,))
    assert np.all(one == 0.0) and two[hit_two].max() > 0.1
    for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
        assert np.all(image[hit_one & raster.interior] == 0.0), name
        mask = hit_two & raster.interior
        _assert_float32_close(scene, image, two, mask, name)


# -- a point light very close: r -> 0 --------------------------------------------------------
def _close(scale: float) -> Scene:
    scene = _load("hard_point_light_close", ssaa=1)
    obj = dataclasses.replace(scene.objects[0], scale=(scale,) * 3)
    return dataclasses.replace(scene, objects=(obj,), expect=Expectation(key="expect"))


def test_close_light_error_comes_from_the_coordinates_resolution(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The light is h = 1e-4 above the plane. Interpolated from vertices at 0.5 m, the shading
    # point is known to ~1 ulp of 0.5 per renderer: f = kd/pi I h / r^3 changes by 1.5 / h per
    # metre at most, so beyond where the sample sits in the image (each renderer's sample
    # displacement times the gradient: compare.float32_budget) each renderer stays within
    # 1.5 * 2 ulp(0.5) / h of the closed form; a plane 100 x smaller leaves only round-off.
    from rt_shading.context import gl_info

    h = 1e-4
    bits = int(gl_info()["subpixel_bits"])
    for scale in (1.0, 0.01):
        scene = _close(scale)
        expected, hit = oracle.shade_plane(scene)
        raster = _raster(scene)
        mitsuba = _mitsuba(scene)
        assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
        budget = compare.float32_budget(scene, expected, hit,
                                        compare.sample_displacement_px(scene, bits))
        ulp = 2.0**-24 * (0.5 * scale) * 2
        bound = 1.5 * 2 * ulp / h + FLOAT32
        for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
            err, where = compare.excess_error(image, expected, hit, budget)
            assert err <= bound, f"scale {scale} {name}: {err:.3g} > {bound:.3g} at {where}"
    # Each renderer stays within that bound, so the scene's stated bounds hold; with the plane
    # shrunk to 1 cm (the same view, coordinates 100 x finer) the scene is exact. (Until the
    # reference's meshes were subdivided, the 1 m plane also failed the exact bound, max_rel
    # excess 3.1e-4: most of that was Mitsuba's float32 hit on triangles 150 x larger than the
    # view distance, validate.reference.mitsuba.adapter.subdivide, not the coordinates.)
    big = run_scene(_close(1.0), EXACT)
    small = run_scene(_close(0.01), EXACT)
    assert small.passed, small.verdict.reasons
    documented = load_scene(REFERENCE_SCENES / "hard_point_light_close.toml").expect
    assert documented.max_rel is not None and big.metrics is not None
    assert big.metrics.max_rel <= documented.max_rel


# -- a point light very far: r = 1e4 -----------------------------------------------------------
def test_far_light_matches_the_closed_form(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = _load("hard_point_light_far", ssaa=1)
    expected, hit = oracle.shade_plane(scene)  # the floor, both lights (the sphere occludes
    raster = _raster(scene)                     # part of it: compare where the floor is seen)
    mitsuba = _mitsuba(scene)
    floor = hit & (raster.object_ids == 1) & raster.interior
    assert floor.sum() > 500
    # E = I / r^2 = 1e8 / ~1e8: about 1 W/m^2, from numbers near float32's 1e8
    assert 0.2 < expected[floor].mean() < 2.0
    for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
        np.testing.assert_allclose(image[floor], expected[floor], rtol=1e-5, err_msg=name)


# -- shininess 0, 1, 1e3, 1e4 at the mirror direction ----------------------------------------
def test_shininess_extremes_match_the_closed_form(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = _load("hard_shininess_extremes", ssaa=1)
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
    from rt_shading.context import gl_info

    bits = int(gl_info()["subpixel_bits"])
    for i, obj in enumerate(scene.objects):
        n = scene.material_of(obj).shininess
        expected, hit = oracle.shade_plane(scene, i)
        mask = hit & raster.interior
        peak = expected[mask].max()
        # The float32 bound, as the runner's budget builds it: the lobe argument's round-off
        # times x^n's condition number n (oracle.lobe_rtol), plus where the sample's surface
        # point may sit (rasterizer snapping, float32 hit points) times the image's gradient
        budget = compare.float32_budget(scene, expected, mask,
                                        compare.sample_displacement_px(scene, bits))
        allowed = oracle.lobe_rtol(n, FLOAT32) * np.abs(expected) + budget + 1e-6 * peak
        for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
            err = np.abs(image - expected)
            over = mask[..., None] & (err > allowed)
            assert not over.any(), (
                f"{obj.material} {name}: {int(over.sum())} values beyond the float32 bound, worst "
                f"{float(np.max(np.where(over, err / allowed, 0))):.3g} x the bound")
        # the brightest pixel of each plane is where the closed form peaks (its mirror point)
        flat = np.where(mask, expected[..., 0], -1.0)
        want = np.unravel_index(np.argmax(flat), flat.shape)
        for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
            got = np.unravel_index(np.argmax(np.where(mask, image[..., 0], -1.0)), flat.shape)
            if n >= 1e3:
                assert got == want, f"{obj.material} {name}: peak at {got}, expected {want}"


# -- spot edges on pixel centres -------------------------------------------------------------
def test_spot_edges_on_pixel_centres(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = _load("hard_spot_edges_on_pixels")
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    expected, _ = oracle.shade_plane(scene)
    spot_a, spot_b = scene.lights
    # Spot A's ramp is continuous at both edges: the pixels whose centres sit on them match the
    # closed form to the ramp's float32 bound (the slope times the cos error)
    floor = compare.spot_floor(spot_a) * m.TAU * expected.max()
    row = 32
    for i in (32 - 10, 32 - 6, 32 + 6, 32 + 10):
        for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
            np.testing.assert_allclose(image[row, i], expected[row, i], atol=floor + 1e-7,
                                       err_msg=f"{name} pixel ({i}, {row})")
    # Spot B's hard edge (beam = cutoff) passes exactly through the centres of four pixels:
    # the model jumps there, so the raster flags them, and each renderer is on one side or the
    # other: 0, or the full value of the lit side
    inside = _raster(dataclasses.replace(scene, lights=(spot_b,))).rgb
    centre = (12, 32)  # (row, column) of spot B's axis
    lit_value = float(inside[centre][0])
    assert lit_value > 0.1
    edge = [(12, 32 - 8), (12, 32 + 8), (12 - 8, 32), (12 + 8, 32)]
    only_b = dataclasses.replace(scene, lights=(spot_b,))
    rb = _raster(only_b)
    mb = _mitsuba(only_b)
    for y, x in edge:
        assert raster.discontinuity[y, x] and not raster.interior[y, x], (x, y)
        for name, image in (("raster", rb.rgb), ("mitsuba", mb)):
            value = float(image[y, x, 0])
            full = float(oracle.shade_plane(dataclasses.replace(
                only_b, lights=(dataclasses.replace(spot_b, cutoff_angle=spot_b.cutoff_angle + 1,
                                                    beam_width=spot_b.beam_width + 1),)))[0][y, x, 0])
            assert value == 0.0 or abs(value - full) <= FLOAT32 * full, (name, x, y, value, full)


# -- a crease through pixel centres ------------------------------------------------------------
CREASE_SCENE = """\
[render]
width = 65
height = 49
ssaa = 1
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
fov = 40.0
[[lights]]
type = "point"
position = [2.5, 1.0, 2.0]
intensity = 10.0
[materials.m]
kd = [0.6, 0.5, 0.4]
[[objects]]
shape = "cube"
material = "m"
rotation = [0.0, 45.0, 0.0]
"""


def test_crease_through_pixel_centres_is_a_coverage_disagreement(gl_context, mitsuba_variant,  # type: ignore[no-untyped-def]
                                                                 make_scene) -> None:
    # The cube's front vertical edge projects onto the centre column (x = 32.5 px of an odd
    # width, ssaa 1: the pixel centres): the normal jumps there between a lit and an unlit face,
    # so each renderer shows one face or the other, by round-off (measured on one machine:
    # Mitsuba shows the black face at one of these rows, the raster at none). Each renderer
    # says which triangle it shows; a pixel where they name faces either side of the crease is
    # left out of the judged pixels (validate.judge.creases), one where they agree is judged,
    # and the exact scene passes.
    import rt_shading
    from validate.judge.creases import smoothly_joined
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene import shapes
    from validate.scene.passes import COVERAGE

    scene = make_scene(CREASE_SCENE)
    raster = rt_shading.render(scene, rt_shading.RenderOptions(primitive_ids=True))
    column = 32
    rows = np.nonzero(raster.object_ids[:, column] > 0)[0]
    assert len(rows) > 10
    # the two faces differ: one is lit, the other black
    lit = raster.rgb[rows, column + 2, 0]
    unlit = raster.rgb[rows, column - 2, 0]
    assert lit.min() > 0.1 and unlit.max() == 0.0
    coverage = render_pass(scene, COVERAGE).rgb
    theirs = np.rint(coverage[rows, column, 2]).astype(np.int64)
    ours = raster.primitive_ids[rows, column]
    mesh = shapes.object_mesh(scene.objects[0])
    across = ~smoothly_joined(mesh, ours, theirs)
    result = run_scene(scene)
    assert result.verdict.passed, result.verdict.reasons
    assert not result.interior[rows[across], column].any()
    assert result.interior[rows[~across], column].all()


# -- degenerate triangles, unnormalized and zero normals ---------------------------------------
def _mesh_variant(tmp_path: Path, text: str) -> Scene:
    (tmp_path / "meshes").mkdir(exist_ok=True)
    (tmp_path / "meshes" / "degenerate_patch.obj").write_text(text)
    scene_text = (REFERENCE_SCENES / "hard_degenerate_mesh.toml").read_text()
    (tmp_path / "variant.toml").write_text(scene_text)
    return load_scene(tmp_path / "variant.toml")


def test_degenerate_faces_are_invisible_in_both(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    original = (REFERENCE_SCENES / "meshes" / "degenerate_patch.obj").read_text()
    faces = [line for line in original.splitlines() if line.startswith("f ")]
    assert len(faces) == 53
    # the last three faces are the degenerate ones (tools/make_hard_case_assets.py)
    kept = "\n".join(line for line in original.splitlines() if line not in faces[-3:])
    with_them = load_scene(REFERENCE_SCENES / "hard_degenerate_mesh.toml")
    without = _mesh_variant(tmp_path, kept + "\n")
    for render in (lambda s: _raster(s).rgb, _mitsuba):
        a, b = render(with_them), render(without)
        assert np.all(np.isfinite(a))
        np.testing.assert_array_equal(a, b)


def test_unnormalized_normals_render_as_their_unit_versions(tmp_path: Path, gl_context,
                                                            mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.scene import shapes

    scene = load_scene(REFERENCE_SCENES / "hard_degenerate_mesh.toml")
    mesh = shapes.object_mesh(scene.objects[0])
    lengths = np.linalg.norm(mesh.normals.astype(np.float64), axis=1)
    # normalized on load (as Mitsuba's obj plugin does); zero normals stay zero
    assert np.all((np.abs(lengths - 1.0) < 1e-6) | (lengths == 0.0))
    # rewriting the file with explicitly unit normals changes nothing in either renderer
    lines = []
    for line in (REFERENCE_SCENES / "meshes" / "degenerate_patch.obj").read_text().splitlines():
        if line.startswith("vn "):
            n = np.array([float(x) for x in line.split()[1:]])
            length = np.linalg.norm(n)
            n = n / length if length > 0 else n
            line = "vn " + " ".join(f"{x:.17g}" for x in n)
        lines.append(line)
    unit = _mesh_variant(tmp_path, "\n".join(lines) + "\n")
    np.testing.assert_allclose(_raster(unit).rgb, _raster(scene).rgb, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(_mitsuba(unit), _mitsuba(scene), rtol=1e-6, atol=1e-9)


def test_zero_normals_are_black_and_edges_in_both(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The cell with zero normals at every corner: n = 0, n.v = 0, every term zero. Mitsuba's
    # shading frame is NaN there and its BSDFs' cos > 0 tests are false: also exactly 0, no NaN.
    scene = load_scene(REFERENCE_SCENES / "hard_degenerate_mesh.toml")
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
    from validate.scene import shapes

    mesh = shapes.object_mesh(scene.objects[0])
    zero_faces = np.flatnonzero(np.all(np.linalg.norm(mesh.normals[mesh.indices], axis=2) == 0,
                                       axis=1))
    assert len(zero_faces) == 2
    # pixels fully inside the zero cell: the cell spans x, z in [-0.2, 0.2] (grid cell (2, 2))
    black = (raster.object_ids.reshape(raster.rgb.shape[0], 2, raster.rgb.shape[1], 2) == 1
             ).all(axis=(1, 3)) & np.all(raster.rgb == 0.0, axis=-1) & ~raster.interior
    assert black.sum() >= 30
    assert np.all(mitsuba[black] == 0.0)


def test_mitsuba_obj_plugin_rejects_zero_normals(mitsuba_variant) -> None:
    # Why the adapter hands Mitsuba the mesh itself rather than the file: Mitsuba's obj plugin
    # normalizes each vn on load and refuses the NaN a zero one gives.
    import mitsuba as mi

    with pytest.raises(RuntimeError, match="invalid vertex normal data"):
        mi.load_dict({"type": "obj",
                      "filename": str(REFERENCE_SCENES / "meshes" / "degenerate_patch.obj")})


# -- extreme non-uniform scale ---------------------------------------------------------------
@pytest.mark.parametrize("thin", [1e-3, 1e-6])
def test_extreme_scale_is_exact(gl_context, mitsuba_variant, thin: float) -> None:  # type: ignore[no-untyped-def]
    # Squashed to 1e-3 the disc and the slab are exact scenes. At 1e-6 their two faces are
    # closer than the 24-bit depth buffer resolves (about z^2 / (near 2^24) = 5e-5 m here): which
    # face a raster sample keeps is decided by round-off (z-fighting), while Mitsuba's ray hits
    # the near one. Those pixels are edges (coverage disagreement, or two surfaces within the
    # depth budget): no pixel is left to judge, and the judged-fraction floor fails the scene.
    scene = _load("hard_extreme_scale")
    disc, slab = scene.objects
    scene = dataclasses.replace(scene, objects=(
        dataclasses.replace(disc, scale=(1.0, thin, 1.0)),
        dataclasses.replace(slab, scale=(thin, 1.0, 1.0))))
    result = run_scene(scene, EXACT)
    assert np.all(np.isfinite(result.raster.rgb))
    counts = result.mask_counts
    if thin >= 1e-3:
        assert result.passed, result.verdict.reasons
        assert counts["coverage_disagreement"] == 0 and counts["interior"] > 1500
    else:
        # The two faces lie closer than the depth budget everywhere (rt_shading.layers): every
        # covered pixel is an edge pixel (z-fighting shows as coverage disagreement where the
        # raster kept the back face, as reason "intersection" where it happened to keep the
        # front one), so nothing is left to judge, and the verdict says so.
        assert counts["coverage_disagreement"] > 100 and counts["intersection"] > 300
        assert counts["interior"] == 0
        assert not result.passed
        assert any("judged fraction" in r for r in result.verdict.reasons), result.verdict.reasons


# -- f16 framebuffer -------------------------------------------------------------------------
def _f16_neighbours(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The half floats just below and just above each (non-negative, in range) float32 value."""
    x = np.asarray(x, np.float32)
    near = x.astype(np.float16)
    below = np.where(near.astype(np.float32) > x, np.nextafter(near, np.float16(0)), near)
    above = np.where(below.astype(np.float32) < x, np.nextafter(below, np.float16(np.inf)), below)
    return below.astype(np.float32), above.astype(np.float32)


def test_f16_framebuffer_rounds_each_sample_once(gl_context) -> None:  # type: ignore[no-untyped-def]
    # At ssaa 1 the f16 image must be, per pixel channel, one of the two half floats around the
    # f32 image (the same shader; the colour buffer format is the only difference)
    f32 = _raster(_load("hard_f16_framebuffer", ssaa=1, framebuffer="f32")).rgb
    f16 = _raster(_load("hard_f16_framebuffer", ssaa=1, framebuffer="f16")).rgb
    assert f32.max() > 1e4 and np.all(np.isfinite(f16))
    below, above = _f16_neighbours(f32)
    assert np.all((f16 == below) | (f16 == above))
    toward_zero = np.mean(f16 == below)
    # llvmpipe truncates (every value rounds down); round-to-nearest would pick ~half above
    assert toward_zero == 1.0 or 0.3 < toward_zero < 0.7, toward_zero
    # ... so the error is below one half-float ulp: 2^-10 of the value (normal range)
    normal = f32 >= 2.0**-14
    assert np.all(np.abs(f16 - f32)[normal] <= compare.F16_REL * f32[normal])


def test_f16_scene_needs_and_meets_its_tolerance(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    result = run_scene(_load("hard_f16_framebuffer"), EXACT)
    assert result.passed, result.verdict.reasons
    assert result.tolerance is not None and result.metrics is not None
    assert result.tolerance.rel_mae == pytest.approx(compare.EXACT_REL_MAE + compare.F16_REL)
    # half-float rounding is a real deviation: beyond the float32 bound
    assert result.metrics.rel_mae > compare.EXACT_REL_MAE
    assert result.metrics.max_rel > compare.EXACT_MAX_REL


def test_f16_saturation_is_clamped_flagged_and_fails_the_scene(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # 30 x the intensity: the brightest pixels exceed 65504. The raster clamps them (finite),
    # flags them out of the interior and the runner says so; Mitsuba (float32) is unaffected.
    scene = _load("hard_f16_framebuffer", width=32, height=32)
    light = dataclasses.replace(scene.lights[0], intensity=(450.0 * 30,) * 3)
    scene = dataclasses.replace(scene, lights=(light,))
    raster = _raster(scene)
    assert np.all(np.isfinite(raster.rgb)) and raster.rgb.max() <= 65504.0
    assert raster.saturated.any() and not (raster.saturated & raster.interior).any()
    assert raster.meta["clamped_samples"] > 0 and raster.meta["nan_replaced_samples"] == 0
    result = run_scene(scene, EXACT)
    assert not result.passed
    assert result.mask_counts["saturated"] == int(raster.saturated.sum())
    assert any("65504" in reason for reason in result.verdict.reasons), result.verdict.reasons


# -- the Phong lobe's cut at r.v = 0 with a fractional shininess ----------------------------
def _phong_cut_scene(folder: Path, shininess: float) -> Scene:
    """A ks-only plane under a directional light l = (sin a, cos a, 0), seen from the direction
    (cos a, sin a, 0): r = (-sin a, cos a, 0) is the camera's up' and is perpendicular to its
    forward and right axes, so r.v = 0 exactly (in exact arithmetic) along the centre row of an
    image of odd height; float32 puts it at +-round-off there, on either side in either
    renderer."""
    a = math.radians(30.0)
    (folder / "cut.toml").write_text(textwrap.dedent(f"""\
        [render]
        width = 33
        height = 33
        [camera]
        position = [{3 * math.cos(a)!r}, {3 * math.sin(a)!r}, 0.0]
        target = [0.0, 0.0, 0.0]
        fov = 30.0
        [[lights]]
        type = "directional"
        direction = [{-math.sin(a)!r}, {-math.cos(a)!r}, 0.0]
        irradiance = 1.0
        [materials.m]
        kd = 0.0
        ks = 1.0
        shininess = {shininess!r}
        [[objects]]
        shape = "plane"
        material = "m"
        scale = 4.0
        """))
    return load_scene(folder / "cut.toml")


@pytest.mark.parametrize("shininess", [0.001, 0.1, 0.5])
def test_fractional_shininess_cut_is_flagged(tmp_path: Path, gl_context, mitsuba_variant,
                                             shininess: float) -> None:  # type: ignore[no-untyped-def]
    # For 0 < n < 1, x^n rises from 0 to (1e-5)^n within the shader's cosine reach of x = 0 (a
    # step of 0.99 at n = 0.001): a discontinuity to float32. Before the raster flagged it, the
    # centre row was interior and the runner failed the scene by max_rel 985 at n = 0.001.
    scene = _phong_cut_scene(tmp_path, shininess)
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
    centre = np.zeros_like(raster.interior)
    centre[16, :] = True
    on_plane = ~raster.background
    assert (centre & on_plane).sum() == 33
    assert not (raster.interior & centre).any(), "samples on the lobe's cut must be edge samples"
    # every other row is at least one pixel (about 0.016 in r.v) from the cut: still interior,
    # and the two renderers agree there to the exact scenes' bound
    assert (raster.interior & ~centre).sum() == (on_plane & ~centre).sum()
    mask = raster.interior
    assert m.relative_error(raster.rgb, mitsuba, mask)[0][mask].max() <= compare.EXACT_MAX_REL
    result = run_scene(scene, EXACT)
    assert result.passed, result.verdict.reasons


# -- very bright HDR values through every metric -------------------------------------------
def test_hdr_scene_is_exact_and_its_metrics_are_scale_free(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    result = run_scene(_load("hard_hdr_bright"), EXACT)
    assert result.passed, result.verdict.reasons
    assert result.metrics is not None and result.metrics.peak > 1e4
    raster, reference = result.raster.rgb, result.reference_rgb
    interior = result.interior
    assert reference is not None and interior is not None
    base = m.compute(raster, reference, interior)
    for scale in (2.0**-13, 2.0**13):  # powers of two scale float32 images exactly
        scaled = m.compute(raster * np.float32(scale), reference * np.float32(scale), interior)
        assert scaled.rel_mae == pytest.approx(base.rel_mae, rel=1e-12)
        assert scaled.max_rel == pytest.approx(base.max_rel, rel=1e-12)
        assert scaled.rmse == pytest.approx(base.rmse * scale, rel=1e-12)
        assert scaled.psnr == pytest.approx(base.psnr, abs=1e-9)


@pytest.mark.parametrize("level", [1.0, 1e4, 3e38])
def test_every_metric_is_finite_and_scale_free_up_to_float32_max(level: float) -> None:
    # A ramp image with one 1e-3 error, at brightness `level`: relative metrics are the same at
    # every level, rmse scales with it and psnr does not; nothing overflows (float64 inside)
    from validate.judge import falsecolor
    from validate.report.results import dumps

    rng = np.random.default_rng(8)
    ref1 = rng.uniform(0.1, 1.0, size=(6, 7, 3))
    test1 = ref1.copy()
    test1[2, 3, 1] *= 1.001
    ref = (ref1 * level).astype(np.float32)
    test = (test1 * level).astype(np.float32)
    mask = np.ones((6, 7), bool)
    metrics = m.compute(test, ref, mask)
    assert metrics.max_rel == pytest.approx(1e-3, rel=1e-3)
    assert metrics.max_rel_pixel == (3, 2)
    assert metrics.rel_mae == pytest.approx(1e-3 / (6 * 7 * 3), rel=1e-3)
    assert math.isfinite(metrics.rmse) and math.isfinite(metrics.psnr)
    assert metrics.rmse == pytest.approx(ref1[2, 3, 1] * 1e-3 * level / math.sqrt(6 * 7 * 3),
                                         rel=1e-3)
    expected_psnr = 20 * math.log10(ref1.max() / (ref1[2, 3, 1] * 1e-3 / math.sqrt(6 * 7 * 3)))
    assert metrics.psnr == pytest.approx(expected_psnr, abs=1e-3)
    # the budget and the error beyond it scale the same way
    from validate.scene.model import Camera, RenderSettings

    scene = Scene(file="x", path=None, name="x", render=RenderSettings("render", 7, 6, 1),
                  camera=Camera("camera", (0, 0, 1), (0, 0, 0)), lights=(), materials={},
                  objects=())
    budget = compare.float32_budget(scene, ref, mask, 1e-3)
    assert np.all(np.isfinite(budget))
    excess, where = compare.excess_error(test, ref, mask, budget)
    assert math.isfinite(excess) and where == (3, 2)
    dev = compare.deviation("d", "m", ref, test, mask, "present", None)
    assert dev.fraction == 0.0 and math.isfinite(dev.mean_signed)
    # JSON stays strict, the display encoding saturates, the heatmap is finite
    dumps({"metrics": metrics.to_dict()})
    srgb = falsecolor.relative_error_image(test, ref, mask)
    assert srgb.dtype == np.uint8
    from validate.scene import imageio

    with np.errstate(all="raise"):
        display = imageio.to_srgb8(ref)
    if level >= 1e4:
        assert np.all(display == 255)  # clipped for display, never wrapped around


def test_hdr_and_nonfinite_values_through_results_json(tmp_path: Path, gl_context,
                                                       mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # A bright scene and the singular one below go through results.json: strict JSON, every
    # number finite or null with a reason. Whatever the reference returns at r = 0 (a library's
    # choice, not asserted), what is counted is what the image holds, and a count fails.
    import json

    from validate.report.results import write_run

    results = [run_scene(_load("hard_hdr_bright", width=24, height=24), EXACT),
               run_scene(_vertex_r0_scene(tmp_path), EXACT)]
    path = write_run(tmp_path / "report", results, EXACT)

    def reject(constant: str) -> None:
        raise AssertionError(f"non-standard JSON constant {constant}")

    data = json.loads(path.read_text(), parse_constant=reject)
    bright, singular = data["scenes"]
    assert bright["passed"] and bright["metrics"]["peak"] > 1e4
    reference = results[1].reference_rgb
    assert reference is not None
    count = int((~np.isfinite(reference)).sum())
    assert singular["metrics"]["nonfinite_reference"] == count
    if count:
        assert not singular["passed"]
        assert any("non-finite" in r for r in singular["reasons"])


# -- a light exactly on a surface point: r = 0 -------------------------------------------
VERTEX_FAN_OBJ = """# four triangles around a vertex at the origin; every coordinate and every product of two
# coordinates is exact in float32, so a ray along the axis meets the vertex exactly
v 0 0 0
v -1 0 -1
v 1 0 -1
v 1 0 1
v -1 0 1
vt 0.5 0.5
vt 0 1
vt 1 1
vt 1 0
vt 0 0
vn 0 1 0
f 1/1/1 3/3/1 2/2/1
f 1/1/1 4/4/1 3/3/1
f 1/1/1 5/5/1 4/4/1
f 1/1/1 2/2/1 5/5/1
"""


def _vertex_r0_scene(folder: Path) -> Scene:
    """A point light exactly on a mesh vertex, the centre pixel's sample exactly on it.

    Every machine hits this case: the camera looks straight down the +Y axis from (0, 2, 0)
    with an odd image width, so the centre sample's film coordinate is exactly 0.5 and its ray
    is exactly (0, -1, 0) through the origin (products of zeros); the ray meets the vertex
    exactly, with barycentric coordinates exactly (1, 0, 0), in float32 on any ISA, so both
    renderers shade a point exactly at the light (r = 0). A second light above keeps the rest
    of the image lit."""
    (folder / "meshes").mkdir(exist_ok=True)
    (folder / "meshes" / "fan.obj").write_text(VERTEX_FAN_OBJ)
    (folder / "r0.toml").write_text(textwrap.dedent("""
        name = "hard_light_on_vertex"
        [render]
        width = 33
        height = 33
        [camera]
        position = [0.0, 2.0, 0.0]
        target = [0.0, 0.0, 0.0]
        up = [0.0, 0.0, -1.0]
        fov = 40.0
        [[lights]]
        type = "point"
        position = [0.0, 0.0, 0.0]
        intensity = 1.0
        [[lights]]
        type = "point"
        position = [0.0, 1.0, 0.0]
        intensity = 1.0
        [materials.m]
        kd = 0.5
        ks = 0.5
        shininess = 10.0
        [[objects]]
        shape = "mesh"
        path = "meshes/fan.obj"
        material = "m"
        """))
    return load_scene(folder / "r0.toml")


def test_light_on_a_vertex_is_flagged_and_never_averaged(tmp_path: Path, gl_context,
                                                         mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The invariants, whatever either library returns exactly at r = 0 (its NaN, or a 0, is not
    # asserted): the raster stays finite and flags the sample; any non-finite reference value
    # lies only on flagged (non-interior) pixels; the comparison counts every non-finite value
    # the reference holds, and a count fails the scene with a named reason.
    scene = _vertex_r0_scene(tmp_path)
    raster = _raster(scene)
    assert np.all(np.isfinite(raster.rgb))
    assert not raster.interior[16, 16] and raster.discontinuity[16, 16]
    # the singular light adds nothing at its own point in the raster (0, never NaN or inf)
    only = _raster(scene, lights=(0,))
    assert np.all(np.isfinite(only.rgb)) and np.all(only.rgb[16, 16] == 0.0)
    mitsuba = _mitsuba(scene, lights=(0,))
    bad = np.any(~np.isfinite(mitsuba), axis=-1)
    assert not np.any(raster.interior & bad), "a non-finite reference pixel was judged"
    result = run_scene(scene, EXACT)
    assert result.metrics is not None and result.reference_rgb is not None
    count = int((~np.isfinite(result.reference_rgb)).sum())
    assert result.metrics.nonfinite_reference == count
    if count:
        assert not result.passed
        assert any("non-finite" in reason for reason in result.verdict.reasons)
    else:  # the flagged pixel is an edge pixel: the rest of the scene is exact
        assert result.passed, result.verdict.reasons


# -- resources: many renders in one process ---------------------------------------------------
def test_many_renders_in_one_process_keep_their_vertex_arrays(gl_context) -> None:  # type: ignore[no-untyped-def]
    # Regression: the GPU mesh cache used to release every vertex array when it filled up,
    # including those of draws already built for the current frame ('InvalidObject').
    import rt_shading
    from rt_shading import renderer

    scene = _load("hard_shininess_extremes", width=16, height=8, ssaa=1)
    for _ in range(renderer.MAX_CACHED_MESHES // len(scene.objects) + 3):
        image = rt_shading.render(scene)
        assert np.all(np.isfinite(image.rgb))


# -- reflectances above 1 ----------------------------------------------------------------
def test_reflectances_above_one_render_on_both_sides(make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The model allows any ka, kd >= 0; Mitsuba's rgb reflectance refuses values above 1, so
    # the adapter passes them as an exact constant texture (found by the property test)
    scene = make_scene("""
[render]
width = 9
height = 9
[camera]
position = [0.0, 3.0, 0.001]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "directional"
direction = [0.0, -1.0, 0.0]
irradiance = 2.0
[[lights]]
type = "ambient"
radiance = 0.5
[materials.m]
kd = [2.0, 0.5, 7.0]
ka = [3.0, 1.0, 0.25]
[[objects]]
shape = "plane"
material = "m"
scale = 10.0
""")
    expected = np.array([2.0, 0.5, 7.0]) / math.pi * 2.0 + np.array([3.0, 1.0, 0.25]) * 0.5
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    for name, image in (("raster", raster.rgb), ("mitsuba", mitsuba)):
        np.testing.assert_allclose(image[4, 4], expected, rtol=FLOAT32, err_msg=name)


# -- zero-area uv triangles and a zero normal-map texel (normal maps, issue 3) ---------------
def _cell_mask(scene: Scene, obj_index: int, cell: tuple[int, int], margin: float = 0.05
               ) -> np.ndarray:
    """(H, W) pixels (ssaa 1) whose centre ray hits object ``obj_index`` of the uv-degenerate
    quad (object space y = 0, cells of 1 x 1 from -1) inside grid cell ``cell`` = (i, j)."""
    from validate.scene import shapes

    obj = scene.objects[obj_index]
    m = shapes.world_from_object(obj)
    normal = np.linalg.inv(m[:3, :3]).T @ [0.0, 1.0, 0.0]
    o = np.asarray(scene.camera.position, float)
    d = oracle.camera_rays(scene)
    t = ((m[:3, 3] - o) @ normal) / (d @ normal)
    p = o + t[..., None] * d
    local = (p - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    i, j = cell
    x0, z0 = -1.0 + i, -1.0 + j
    return ((t > 0) & (local[..., 0] > x0 + margin) & (local[..., 0] < x0 + 1 - margin)
            & (local[..., 2] > z0 + margin) & (local[..., 2] < z0 + 1 - margin))


@pytest.mark.parametrize("obj_index", [0, 1], ids=["normal-map", "bump-map"])
def test_zero_uv_area_uses_mitsubas_fallback_frame(gl_context, mitsuba_variant,
                                                   obj_index: int) -> None:  # type: ignore[no-untyped-def]
    # Cell (0, 0) has one uv at all corners: det = 0, dp_du undefined. Mitsuba 3.9.1 sets
    # dp_du, dp_dv = coordinate_system(si.n) there (src/render/mesh.cpp); the raster detects its
    # zero dp_du and builds the same basis (normalmaps.glsl, degenerate_uv_basis). Those samples
    # are edges for the runner (a zero uv Jacobian gives them no uv reach), so they are checked
    # here directly: the same values in both, and not the flat normal's (the map does tilt).
    scene = _load("hard_zero_uv_area", ssaa=1)
    only = dataclasses.replace(scene, objects=(dataclasses.replace(
        scene.objects[obj_index], index=0),))
    mask = _cell_mask(only, 0, (0, 0))
    assert mask.sum() > 60
    raster = _raster(only)
    mitsuba = _mitsuba(only)
    assert np.all(raster.object_ids.reshape(mask.shape)[mask] == 1)
    np.testing.assert_allclose(raster.rgb[mask], mitsuba[mask], rtol=1e-5, atol=1e-7)
    material = only.materials[only.objects[0].material]
    flat = dataclasses.replace(only, materials={material.name: dataclasses.replace(
        material, normal_map=None, bump_map=None)})
    flat_rgb = _raster(flat).rgb
    assert np.abs(raster.rgb[mask] - flat_rgb[mask]).max() > 0.01 * flat_rgb[mask].max()


def test_nearly_collinear_uvs_under_a_bump_map_are_ill_conditioned(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # Cell (1, 1)'s uvs lie on the line u = v only to float32 precision: det ~ 7e-9, dp_du and
    # dp_dv ~ 7e7 long and parallel to 3e-8 rad. A normal map needs only dp_du's direction,
    # which is well defined: both renderers agree there. A bump map crosses dp_du with dp_dv:
    # cancellation makes its normal round-off in each renderer, so the raster flags those
    # samples (sin(angle) < 1e-2) and they are edges, not compared.
    scene = _load("hard_zero_uv_area", ssaa=1)
    for obj_index, comparable in ((0, True), (1, False)):
        only = dataclasses.replace(scene, objects=(dataclasses.replace(
            scene.objects[obj_index], index=0),))
        mask = _cell_mask(only, 0, (1, 1))
        assert mask.sum() > 60
        raster = _raster(only)
        assert np.all(np.isfinite(raster.rgb))
        if comparable:
            mitsuba = _mitsuba(only)
            np.testing.assert_allclose(raster.rgb[mask], mitsuba[mask], rtol=1e-5, atol=1e-7)
        else:
            assert not raster.interior[mask].any()
            assert raster.discontinuity[mask].all()


def test_zero_normal_map_texel_is_black_in_both(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # 2 c - 1 = 0: the perturbed normal has no direction. The raster's m = 0 gives n.v = 0:
    # every term zero, and the samples are flagged (flip_invalid's v.m = 0 cut). Mitsuba's
    # normalmap frame is NaN there and its BSDF's cos > 0 tests are false: also exactly 0, no
    # NaN. Outside that quarter the scene is exact (the runner passes it).
    scene = _load("hard_zero_normal_texel", ssaa=1)
    raster = _raster(scene)
    mitsuba = _mitsuba(scene)
    assert np.all(np.isfinite(raster.rgb)) and np.all(np.isfinite(mitsuba))
    # texels (0..1, 0..1) of the 4 x 4 map: u, v < 0.5, i.e. object x, z < 0 on the plane
    rays = oracle.camera_rays(scene)
    o = np.asarray(scene.camera.position, float)
    t = -o[1] / rays[..., 1]
    p = o + t[..., None] * rays
    quarter = (p[..., 0] < -0.05) & (p[..., 2] < -0.05) & (p[..., 0] > -0.95) & (p[..., 2] > -0.95)
    assert quarter.sum() > 100
    assert np.all(raster.rgb[quarter] == 0.0) and np.all(mitsuba[quarter] == 0.0)
    assert not raster.interior[quarter].any()
    lit = (p[..., 0] > 0.05) & (p[..., 2] > 0.05) & (np.abs(p[..., 0]) < 0.95) & (p[..., 2] < 0.95)
    assert (raster.rgb[lit] > 0).all()


def test_nonfinite_pixels_through_every_metric_without_warnings() -> None:
    # NaN and Inf in either image, or both at the same pixel: counted, excluded from the
    # sums, and computed with no floating-point warning (warnings are errors in this suite)
    from validate.scene.model import Camera, RenderSettings

    ref = np.full((4, 5, 3), 0.5, np.float32)
    test = ref.copy()
    ref[0, 0] = np.inf
    test[0, 0] = np.inf
    test[1, 1, 1] = np.nan
    ref[2, 2, 2] = -np.inf
    mask = np.ones((4, 5), bool)
    metrics = m.compute(test, ref, mask)
    assert (metrics.nonfinite_test, metrics.nonfinite_reference) == (4, 4)
    assert metrics.rel_mae == 0.0 and metrics.max_rel == 0.0 and metrics.rmse == 0.0
    scene = Scene(file="x", path=None, name="x", render=RenderSettings("render", 5, 4, 1),
                  camera=Camera("camera", (0, 0, 1), (0, 0, 0)), lights=(), materials={},
                  objects=())
    budget = compare.float32_budget(scene, ref, mask, 1e-3)
    excess, _ = compare.excess_error(test, ref, mask, budget)
    assert math.isfinite(excess)
    dev = compare.deviation("d", "m", ref, test, mask, "absent", None)
    assert math.isfinite(dev.mean_signed) and dev.metrics.nonfinite == 8
    verdict = compare.Verdict()
    compare.check_metrics("interior", metrics, compare.Tolerance(1.0, 1.0, "t", "scene"), verdict)
    assert not verdict.passed and "non-finite" in verdict.reasons[0]


# -- cube-map lookups exactly on face edges and corners (cube maps, issue 4) ----------------
def _background_error(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(relative error of the raster's background pass against Mitsuba's (H, W), background
    mask (H, W)) at ssaa 1: each pixel one lookup along its centre ray."""
    result = run_scene(scene, EXACT)
    bg = result.passes["background"]
    ras, ref = bg.raster_rgb.astype(np.float64), bg.reference.rgb.astype(np.float64)
    assert np.all(np.isfinite(ras)) and np.all(np.isfinite(ref))
    rel = np.abs(ras - ref).max(-1) / np.maximum(np.abs(ref).max(-1), m.TAU * ref.max())
    return rel, result.raster.background


def test_cube_lookups_on_a_face_edge_and_a_corner(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    import rt_shading

    scene = _load("hard_cube_edges_corners")
    assert scene.render.ssaa == 1
    # the construction: the centre ray is the corner direction, the centre column's rays lie
    # on the +X/+Y edge (x = y to the round-off of interpolating them over the background
    # triangle: which face the major-axis tie picks is decided by that), every value finite
    d = rt_shading.render(scene, rt_shading.RenderOptions(
        lights=(), ambient=False, reflection=False, background=True,
        environment_lookup="direction")).rgb
    np.testing.assert_allclose(d[32, 32], np.full(3, 1 / math.sqrt(3)), rtol=1e-6)
    column = d[:, 32]
    # (an absolute error: interpolated from O(1) vertex directions, a few ulps of 1)
    assert np.all(np.abs(column[:, 0] - column[:, 1]) <= 8 * 2.0**-24)
    raster = _raster(scene)
    assert np.all(np.isfinite(raster.rgb))
    rel, background = _background_error(scene)
    # no seam: the corner pixel and the edge column stay within the scene's stated bound
    expect = scene.expect
    assert rel[32, 32] <= rel[background].max()
    assert rel[:, 32][background[:, 32]].max() <= expect.background_max_rel


def test_seamless_filtering_is_first_order_on_edges_second_order_inside(gl_context,
                                                                        mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The documented deviation: on a face edge the cube map's error (against Mitsuba's lat-long
    # lookup) halves per doubling of cube_size; inside a face it falls at least 3.5x (the
    # bilinear interpolant's second order). Measured on llvmpipe: edge max 9.3e-4, 4.8e-4,
    # 2.4e-4, 1.2e-4 at 64 .. 512; off-edge median 7e-5, 1.6e-5, 1.4e-6, 3e-7.
    base = _load("hard_cube_edges_corners")
    assert base.environment is not None
    edge_max, inside_median = [], []
    for n in (64, 128, 256, 512):
        scene = dataclasses.replace(base, environment=dataclasses.replace(
            base.environment, cube_size=n))
        rel, background = _background_error(scene)
        edge = rel[:, 32][background[:, 32]]
        cols = [26, 27, 37, 38]  # 5 and 6 columns off the edge
        inside = rel[:, cols][background[:, cols]]
        edge_max.append(edge.max())
        inside_median.append(np.median(inside))
    for i in range(3):
        assert 1.7 <= edge_max[i] / edge_max[i + 1] <= 2.3, edge_max
        assert inside_median[i] / inside_median[i + 1] >= 3.5, inside_median
    assert all(e > 5 * m_ for e, m_ in zip(edge_max, inside_median, strict=True))


def test_reflection_weight_above_one_renders_on_both_sides(gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # kr = 2 (a gain, valid in the model): Mitsuba's conductor refuses an rgb reflectance
    # above 1 too; the adapter's exact constant texture carries it (found by the property test)
    scene = _load("hard_cube_edges_corners", width=17, height=17)
    material = dataclasses.replace(scene.materials["mirror"], kr=(2.0, 2.0, 2.0))
    doubled = dataclasses.replace(scene, materials={"mirror": material})
    one = run_scene(scene, EXACT).passes["reflection"]
    two = run_scene(doubled, EXACT).passes["reflection"]
    for result in (one, two):
        assert np.all(np.isfinite(result.reference.rgb))
    np.testing.assert_allclose(two.reference.rgb, 2.0 * one.reference.rgb, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(two.raster_rgb, 2.0 * one.raster_rgb, rtol=1e-6, atol=1e-9)
