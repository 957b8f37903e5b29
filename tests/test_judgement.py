"""The verdict cannot quietly shrink (issue 13): the judged-fraction floor, the edge pixels'
sub-pixel bound, the loader's rules on stated bounds, bound use and the three verdicts."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

import rt_shading
from validate.judge import bounds
from validate.judge import metrics as m
from validate.judge.tolerances import Tolerance, Verdict
from validate.renderers import BuiltinRaster
from validate.runner import RunSettings, run_scene
from validate.scene.classes import JUDGED_FLOORS, scene_class
from validate.scene.errors import SceneError
from validate.scene.loader import load_scene
from validate.scene.model import Scene

from .conftest import REFERENCE_SCENES

EXACT = RunSettings(timing_frames=0, deviations=False)

PLANE = """
[render]
width = 48
height = 32
[camera]
position = [0.0, 2.0, 2.0]
target = [0.0, 0.0, 0.0]
fov = 50.0
[[lights]]
type = "point"
position = [0.3, 1.0, 0.4]
intensity = 2.0
[materials.m]
kd = [0.6, 0.4, 0.2]
[[objects]]
shape = "plane"
material = "m"
"""


def _small(name: str) -> Scene:
    scene = load_scene(REFERENCE_SCENES / f"{name}.toml")
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, width=64,
                                                                 height=48))


def _flag_every_third_pixel(render: Callable[..., rt_shading.RasterImage]
                            ) -> Callable[..., rt_shading.RasterImage]:
    """The injected bug: the raster flags every third pixel as near a discontinuity."""
    def buggy(scene, options=None):  # type: ignore[no-untyped-def]
        img = render(scene, options)
        h, w = img.interior.shape
        third = (np.arange(h * w).reshape(h, w) % 3) == 0
        covered = ~img.background
        return dataclasses.replace(
            img, interior=img.interior & ~third, flagged=img.flagged | (third & covered),
            discontinuity=img.discontinuity | (third & covered & img.interior))
    return buggy


def test_a_bug_flagging_every_third_pixel_fails_the_floor(gl_context, mitsuba_variant,
                                                           monkeypatch) -> None:  # type: ignore[no-untyped-def]
    scene = _small("point_plane_red")
    assert scene_class(scene) == "exact"
    honest = run_scene(scene, EXACT)
    assert honest.passed, honest.verdict.reasons
    assert honest.judged is not None and honest.judged.value >= JUDGED_FLOORS["exact"]
    monkeypatch.setattr(rt_shading, "render", _flag_every_third_pixel(rt_shading.render))
    buggy = run_scene(scene, EXACT)
    assert buggy.judged is not None
    # the metrics over what is left are as good as before: only the floor can catch this bug
    assert buggy.metrics is not None and buggy.metrics.rel_mae <= 2e-5
    assert buggy.judged.value == pytest.approx(2 / 3, abs=0.02), buggy.judged
    assert not buggy.passed and buggy.judgement.verdict == "fail"
    reason = " ".join(buggy.verdict.reasons)
    assert "judged fraction" in reason and "near_discontinuity" in reason, reason
    assert buggy.judged.excluded["near_discontinuity"] >= buggy.judged.covered // 3 - 1


def test_the_excluded_pixels_are_counted_by_every_reason_the_masks_hold() -> None:
    counts = {"covered": 100, "interior": 70, "judged_edges": 10, "near_discontinuity": 12,
              "saturated": 0, "intersection": 5, "silhouette": 30,
              "coverage_disagreement": 3, "mixed_coverage": 12}
    scene = load_scene(REFERENCE_SCENES / "point_plane_red.toml")
    jf = bounds.judged_fraction(scene, counts)
    assert jf.value == pytest.approx(0.8) and jf.judged == 80
    # a reason added later (issue 17's "intersection") is counted without being named here
    assert jf.excluded == {"near_discontinuity": 12, "saturated": 0, "intersection": 5,
                           "coverage_disagreement": 3}
    assert not jf.ok and "near_discontinuity 12" in jf.reason()
    assert "camera.near" not in jf.reason()
    # where most are surfaces within the depth budget, the message says what shrinks it
    jf = bounds.judged_fraction(scene, {**counts, "near_discontinuity": 0, "intersection": 17})
    assert not jf.ok and jf.reason().index("intersection 17") < jf.reason().index("camera.near")


def _edge_images() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A lit square (value 1) on black, its edge pixels at half coverage (value 0.5)."""
    ref = np.zeros((8, 8, 3))
    ref[2:6, 2:6] = 1.0
    edges = np.zeros((8, 8), bool)
    edges[1, 1:7] = edges[6, 1:7] = edges[1:7, 1] = edges[1:7, 6] = True
    ref[edges] = 0.5
    interior = np.zeros((8, 8), bool)
    interior[2:6, 2:6] = True
    return ref, edges, interior


def test_edge_pixels_fail_beyond_their_sub_pixel_bound() -> None:
    scene = load_scene(REFERENCE_SCENES / "point_plane_red.toml")
    ref, edges, interior = _edge_images()
    displacement = 1e-4  # px: the order of sample_displacement_px for these scenes
    budget = bounds.edge_budget(scene, ref, displacement)
    assert bounds.check_edges(ref, ref, edges, interior, budget).max_rel_excess == 0.0
    # within the sample displacement times the edge contrast (0.5 per pixel): passes
    test = ref.copy()
    test[1, 3] += 0.5 * 0.5 * displacement
    assert bounds.check_edges(test, ref, edges, interior, budget).max_rel_excess == 0.0
    # 1 % off on one edge pixel: far beyond the bound (1e-4 x contrast)
    test = ref.copy()
    test[1, 3] *= 1.01
    check = bounds.check_edges(test, ref, edges, interior, budget)
    assert check.max_rel_excess == pytest.approx(0.01, rel=0.05) and check.pixel == (3, 1)


def _metrics(rel_mae: float, max_rel: float) -> m.Metrics:
    return m.Metrics(100, rel_mae, max_rel, None, None, 0.0, 100.0, 1.0, 0, 0)


def test_three_verdicts(make_scene) -> None:  # type: ignore[no-untyped-def]
    exact = make_scene(PLANE)
    tol = Tolerance(2e-5, 1e-4, "exact", "default")
    for rel_mae, expected in ((1e-6, "pass"), (1.7e-5, "warn")):
        use = bounds.bound_use(exact, tol, _metrics(rel_mae, 1e-6), None)
        j = bounds.scene_verdict(exact, Verdict(), use, _metrics(rel_mae, 1e-6), None, None)
        assert j.verdict == expected, j
    failed = Verdict()
    failed.fail("interior: rel_mae 1 > 2e-5")
    assert bounds.scene_verdict(exact, failed, None, None, None, None).verdict == "fail"
    noisy = Verdict()
    noisy.undecided("too noisy")
    assert bounds.scene_verdict(exact, noisy, None, None, None, None).verdict == "fail"
    approx = load_scene(REFERENCE_SCENES / "env_mirror_sphere.toml")
    stated = Tolerance(0.01, 3.4, "scene", "scene")
    use = bounds.bound_use(approx, stated, _metrics(1e-3, 0.1), None)
    j = bounds.scene_verdict(approx, Verdict(), use, _metrics(1e-3, 0.1), None, None)
    assert j.verdict == "warn" and "relaxed bounds" in j.why
    # 10x and 34x the current error: both stated bounds are loose
    assert use is not None and len(use.loose) == 2


def test_an_exact_scene_raising_its_bounds_needs_a_derivation(make_scene) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SceneError, match=r"expect\.derivation: an exact scene raises"):
        make_scene(PLANE + "[expect]\nmax_rel = 1e-3\n")
    scene = make_scene(PLANE + '[expect]\nmax_rel = 1e-3\nderivation = "4 u / (n.l)"\n')
    assert scene.expect.max_rel == 1e-3
    # lowering a bound needs nothing; an approximation states its bounds by measurement
    make_scene(PLANE + "[expect]\nmax_rel = 1e-5\n")


def test_a_floor_needs_its_why_and_a_measurement_its_provenance(make_scene) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SceneError, match=r"expect\.judged_fraction_why: must say why"):
        make_scene(PLANE + "[expect]\njudged_fraction = 0.5\n")
    with pytest.raises(SceneError, match=r"expect\.measured\.date: must be an ISO date"):
        make_scene(PLANE + '[expect.measured]\nrel_mae = 1e-3\ndate = "last week"\n'
                   'provenance = "llvmpipe"\n')
    with pytest.raises(SceneError, match=r"expect\.measured\.provenance"):
        make_scene(PLANE + '[expect.measured]\nrel_mae = 1e-3\ndate = "2026-12-13"\n')
    scene = make_scene(PLANE + '[expect]\njudged_fraction = 0.5\njudged_fraction_why = "x"\n'
                       '[expect.measured]\nmax_rel = 2.0\ndate = "2026-12-13"\n'
                       'provenance = "llvmpipe, validate run"\n')
    assert scene.expect.measured is not None and scene.expect.measured.max_rel == 2.0
    assert scene.expect.judged_fraction == 0.5


def test_the_overview_shows_class_bound_use_and_why(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from .runfolder import Synthetic, make_run

    warn = {"verdict": "warn", "class": "approximation",
            "verdict_why": "passes only under the approximation's relaxed bounds",
            "bound_use": {"rel_mae": 0.67, "max_rel": 0.2, "use": 0.67, "source": "scene",
                          "basis": "measured", "loose": ["max_rel bound 3.4 is 5 x the error"]},
            "judged_fraction": {"value": 0.97}}
    scenes = [Synthetic("approx", lambda r: r, True, extra=warn),
              Synthetic("plain", lambda r: r, True)]
    html = (make_run(tmp_path / "run", scenes) / "index.html").read_text()
    row = html[html.index(">approx</a>"):]
    row = row[:row.index("</tr>")]
    assert 'class="warn"' in row and ">approximation<" in row
    assert 'aria-label="67 % of the bound"' in row and 'width="40.2"' in row  # 0.67 of 60 px
    assert "loose" in row and "relaxed bounds" in row and "97.0%" in row
    plain = html[html.index(">plain</a>"):]
    plain = plain[:plain.index("</tr>")]
    assert 'class="pass"' in plain and "usebar" not in plain  # an old results.json: no bar


def _step_sky(height: int = 33, width: int = 64) -> np.ndarray:
    """A lat-long map with a smooth gradient, a sharp horizon step and a bright spot."""
    v = np.linspace(0.0, 1.0, height)[:, None, None]
    u = (np.arange(width) + 0.5)[None, :, None] / width
    sky = 0.2 + 0.5 * v + 0.1 * np.sin(2 * np.pi * u) * np.ones((1, 1, 3))
    sky = np.where(v > 0.5, sky * 0.1, sky)
    sky[8:10, 20:22] = 5.0
    return sky.astype(np.float32)


def test_the_cube_map_model_bounds_the_resampling_error_and_a_wrong_cube_breaks_it() -> None:
    from rt_shading.cubemaps import cube_faces_from_latlong
    from validate.judge.models import cube_oscillation
    from validate.scene import environments

    latlong = _step_sky()
    size = 16
    faces = cube_faces_from_latlong(latlong, size)
    rng = np.random.default_rng(7)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    exact = environments.sample_latlong(latlong, d)
    bound = cube_oscillation(latlong, size, d)
    error = np.abs(environments.sample_cube(faces, d) - exact)
    # within the model everywhere (float32 faces: a few ulp of the value beside it)
    assert np.all(error <= bound + 1e-6 * np.abs(exact) + 1e-7), float((error - bound).max())
    assert float(error.sum() / bound.sum()) < 1.0
    # a cube built one texel off (an indexing bug) leaves the model somewhere
    shifted = np.roll(faces, 1, axis=2)
    wrong = np.abs(environments.sample_cube(shifted, d) - exact)
    assert np.any(wrong > bound + 1e-6 * np.abs(exact) + 1e-7)


def test_a_light_in_the_surface_plane_is_named_when_its_cut_flags_every_pixel(
        make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A point light exactly in a specular plane's plane puts every sample on the n.l = 0 cut
    of the specular term (the reference's ray hit points land either side of it by round-off),
    so nothing can be judged exactly and the floor fails; the failure says which light does it
    (found by a probe: it named only "near_discontinuity"). The directional light flags none."""
    scene = make_scene("""
        name = "light_in_plane_specular"
        [render]
        width = 32
        height = 24
        [camera]
        position = [0.0, 2.0, 2.5]
        target = [0.0, 0.0, 0.0]
        [[lights]]
        type = "point"
        position = [2.5, 0.0, 0.5]
        intensity = 50.0
        [[lights]]
        type = "directional"
        direction = [0.3, -1.0, -0.2]
        irradiance = 2.0
        [materials.m]
        kd = [0.8, 0.7, 0.6]
        ks = [0.5, 0.5, 0.5]
        shininess = 20.0
        [[objects]]
        shape = "plane"
        material = "m"
        scale = 3.0
        """)
    result = run_scene(scene, EXACT)
    assert not result.passed
    reason = " ".join(result.verdict.reasons)
    flagged = result.mask_counts["near_discontinuity"]
    assert flagged == result.mask_counts["covered"] > 0, result.mask_counts
    assert f"light[0] (point) {flagged}" in reason and "light[1] (directional) 0" in reason, reason


def test_a_stochastic_scenes_bound_use_is_beyond_its_references_noise(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a scene judged against a noisy reference passed with "max_rel uses
    211 % of its bound": the use was taken from the raw max_rel, whose noise the noise-aware
    check allows for. The use is that of the error beyond the reference's own noise."""
    from validate.judge.noise import NoiseCheck
    from validate.runner import SceneResult

    scene = make_scene(PLANE)
    tol = Tolerance(rel_mae=0.5, max_rel=100.0, why="stated", source="scene")
    metrics = m.Metrics(pixels=100, rel_mae=0.3, max_rel=212.0, max_rel_pixel=(1, 1),
                        max_rel_values=(1.0, 2.0), rmse=0.1, psnr=20.0, peak=1.0,
                        nonfinite_test=0, nonfinite_reference=0)
    noise = NoiseCheck(name="interior", mode="equal", status="pass", reason="", spp=256,
                       metrics={"rel_mae": 0.3, "max_rel": 212.0},
                       noise_floor={"rel_mae": 0.1, "max_rel": 180.0},
                       excess={"rel_mae": 0.2, "max_rel": 32.0})
    result = SceneResult(scene, Verdict(), tol, metrics=metrics, noise=noise)
    use = result.bound_use
    assert use is not None
    assert use.max_rel == pytest.approx(0.32) and use.rel_mae == pytest.approx(0.4)
    assert result.judgement.verdict == "pass", result.judgement


def test_a_black_reference_is_a_warning_not_a_pass(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a camera outside a box whose lights are all inside saw only unlit
    walls; both renderers wrote 0, rel_mae and max_rel were 0 / 0 = 0 and the scene passed
    "using 0 %" with every pixel judged. A reference black over the whole interior is a
    warning naming it."""
    scene = make_scene(PLANE.replace("position = [0.3, 1.0, 0.4]", "position = [0.3, -1.0, 0.4]"))
    result = run_scene(scene, EXACT)
    assert result.passed and result.metrics is not None and result.metrics.peak == 0.0
    judgement = result.judgement
    assert judgement.verdict == "warn" and "reference is black" in judgement.why, judgement
    # a lit scene is judged as before
    assert run_scene(make_scene(PLANE), EXACT).judgement.verdict == "pass"


def test_bound_use_counts_the_edges_and_the_background(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe (flat and Gouraud spheres, stated max_rel 100): the edge pixels used 89 %
    of max_rel (they are judged against it) while the verdict said "uses 53 %" and a bound the
    edges nearly fill was not a warning. The edges' and the background's use count as well."""
    exact = make_scene(PLANE)
    tol = Tolerance(2e-5, 1e-4, "exact", "default")
    interior = _metrics(1e-6, 1e-6)
    edges = bounds.EdgeCheck(pixels=40, max_rel_excess=0.9e-4, pixel=(3, 1))
    use = bounds.bound_use(exact, tol, interior, None, edges=edges)
    assert use is not None and use.edges == pytest.approx(0.9) and use.use == pytest.approx(0.9)
    j = bounds.scene_verdict(exact, Verdict(), use, interior, None, None)
    assert j.verdict == "warn" and "edges' max_rel uses 90%" in j.why, j
    # no edges over the bound: the interior's use alone, a pass
    use = bounds.bound_use(exact, tol, interior, None, edges=bounds.EdgeCheck(40, 0.0, None))
    assert use is not None and use.use == pytest.approx(0.05)
    assert bounds.scene_verdict(exact, Verdict(), use, interior, None, None).verdict == "pass"
    # the background against its own bounds
    approx = load_scene(REFERENCE_SCENES / "env_mirror_sphere.toml")
    stated = Tolerance(0.01, 3.4, "scene", "scene")
    use = bounds.bound_use(approx, stated, _metrics(1e-3, 0.1), None,
                           background=_metrics(0.03, 17.0),
                           background_tol=Tolerance(0.06, 18.0, "scene", "scene"))
    assert use is not None and use.background == pytest.approx(17.0 / 18.0)
    j = bounds.scene_verdict(approx, Verdict(), use, _metrics(1e-3, 0.1), None, None)
    assert j.verdict == "warn" and "the background uses 94%" in j.why, j
    # a stated max_rel that the edges nearly fill is not loose
    use = bounds.bound_use(approx, stated, _metrics(1e-3, 0.1), None,
                           edges=bounds.EdgeCheck(10, 3.0, (0, 0)))
    assert use is not None and not any(s.startswith("max_rel") for s in use.loose), use.loose


def test_the_floor_failure_names_the_flags_no_light_sets(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe (a floor receding 80 m from a camera 1.7 m up): the grazing views
    (|n.v| < 0.05) were the flagged pixels, yet the reason said only that each light's own pass
    flags all of them, as if both lights' cuts crossed the floor. The light-independent flags
    are counted apart."""
    scene = make_scene("""
        name = "grazing_floor"
        [render]
        width = 32
        height = 24
        [camera]
        position = [0.0, 0.05, 0.0]
        target = [0.0, 0.0, -3.0]
        far = 200.0
        [[lights]]
        type = "directional"
        direction = [0.3, -1.0, -0.2]
        irradiance = 2.0
        [materials.m]
        kd = 0.6
        [[objects]]
        shape = "plane"
        material = "m"
        position = [0.0, 0.0, -40.0]
        scale = 80.0
        """)
    result = run_scene(scene, EXACT)
    assert not result.passed
    reason = " ".join(result.verdict.reasons)
    flagged = result.mask_counts["near_discontinuity"]
    assert flagged > 0.1 * result.mask_counts["covered"], result.mask_counts
    assert f"{flagged} flagged without any light (grazing views" in reason, reason
    assert f"light[0] (directional) {flagged}" in reason, reason


def test_an_approximate_scene_without_bounds_says_what_it_measured(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a flat-shaded scene without [expect] bounds failed with only "give
    expect.rel_mae and expect.max_rel"; its author took the printed interior max_rel as the
    bound and the next run failed on the edge pixels (max_rel 125 against 90), which
    expect.max_rel bounds too. The reasons now give both measurements."""
    scene = make_scene(PLANE.replace('shape = "plane"', 'shape = "sphere"')
                       .replace("height = 32", "height = 32\nssaa = 2")
                       + 'shading = "flat"\nradius = 0.5\nsegments = 12\nrings = 6\n')
    result = run_scene(scene, EXACT)
    assert not result.passed
    reasons = result.verdict.reasons
    assert any("without bounds" in r and "measured here: rel_mae" in r for r in reasons), reasons
    assert any(r.startswith("edges:") and "expect.max_rel bounds it too" in r
               for r in reasons), reasons


def test_a_scene_with_nothing_in_view_says_so(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a camera looking away from every object failed with only "no interior
    pixels to compare"; nothing was checked, so failing is right, and the reason says why."""
    scene = make_scene(PLANE.replace("target = [0.0, 0.0, 0.0]", "target = [0.0, 4.0, 4.0]"))
    result = run_scene(scene, EXACT)
    assert not result.passed
    assert result.mask_counts["covered"] == 0
    assert any("no interior pixels" in r and "nothing in view" in r
               for r in result.verdict.reasons), result.verdict.reasons
    # an object in view: no such words
    seen = run_scene(make_scene(PLANE), EXACT)
    assert not any("nothing in view" in r for r in seen.verdict.reasons)


DIM = """
[render]
width = 48
height = 48
ssaa = 2
[camera]
position = [0.0, 2.0, 2.5]
target = [0.0, 0.0, 0.0]
fov = 50.0
[[lights]]
type = "point"
position = [0.5, 1.5, 0.5]
intensity = INTENSITY
[materials.m]
kd = [0.8, 0.7, 0.6]
ks = 0.3
shininess = 20.0
[[objects]]
shape = "plane"
material = "m"
scale = 3.0
"""


def test_radiance_near_float32_underflow_is_judged_beyond_its_flush_to_zero(make_scene) -> None:  # type: ignore[no-untyped-def]
    """Found by a probe: a point light of 1e-36 W/sr puts the dim corner's radiance below
    float32's smallest normal number (1.2e-38), where either renderer may flush it to zero
    (the raster kept 155 subnormal pixels, Mitsuba 1): with the metric's floor tau P itself
    subnormal, a flushed pixel read a relative error of 80 and an exact scene failed with both
    renderers within 1e-3 of the float64 closed form. The error is judged beyond
    FLT_MIN_NORMAL per summed term; a missing 1/pi still fails there."""
    from rt_shading.user_shaders import load_user_shader
    from validate.judge import tolerances
    from validate.renderers import UserShaderRaster

    scene = make_scene(DIM.replace("INTENSITY", "1e-36"))
    honest = run_scene(scene, EXACT)
    assert honest.passed, honest.verdict.reasons
    assert "subnormal values" in honest.amplifiers
    assert tolerances.underflow_budget(scene) == 4 * 2.0**-126  # (approx: abs 1e-12 took any)
    buggy = run_scene(scene, RunSettings(timing_frames=0, deviations=False, renderer=UserShaderRaster(
        shader=load_user_shader(REFERENCE_SCENES.parent / "examples/shaders/bugs/missing_inv_pi.frag"))))
    assert not buggy.passed
    # radiance far above 1e-38: the budget plays no part
    bright = run_scene(make_scene(DIM.replace("INTENSITY", "2.0")), EXACT)
    assert bright.passed and "subnormal values" not in bright.amplifiers


# -- mutation-tested closed forms: floors, looseness, the approximation's warning, edges, masks --
def test_the_judged_floors_are_the_documented_ones() -> None:
    """docs/scene-format.md: 0.9 for exact scenes, 0.8 for approximations; at the floor passes."""
    exact = load_scene(REFERENCE_SCENES / "point_plane_red.toml")
    approx = load_scene(REFERENCE_SCENES / "env_mirror_sphere.toml")
    assert (scene_class(exact), scene_class(approx)) == ("exact", "approximation")
    for scene, floor in ((exact, 90), (approx, 80)):
        at = bounds.judged_fraction(scene, {"covered": 1000, "interior": 10 * floor - 5,
                                            "judged_edges": 5})
        below = bounds.judged_fraction(scene, {"covered": 1000, "interior": 10 * floor - 6,
                                               "judged_edges": 5})
        assert at.ok and not below.ok, (scene.name, at, below)


def test_a_stated_bound_is_loose_beyond_twice_the_error(make_scene) -> None:  # type: ignore[no-untyped-def]
    """LOOSE = 2: a stated bound more than 2x the judged error is reported loose."""
    approx = load_scene(REFERENCE_SCENES / "env_mirror_sphere.toml")
    stated = Tolerance(0.01, 3.4, "scene", "scene")
    # rel_mae at 40 % of its bound (2.5x): loose; at 60 % (1.67x): not
    assert approx.expect.rel_mae is not None
    for share, loose in ((0.4, True), (0.6, False)):
        metrics = _metrics(share * stated.rel_mae, 0.9 * stated.max_rel)
        use = bounds.bound_use(approx, stated, metrics, None)
        assert use is not None
        assert any(s.startswith("rel_mae") for s in use.loose) is loose, (share, use.loose)


def test_an_approximation_just_over_the_exact_tier_is_a_warning() -> None:
    """An approximation passing its stated bounds but over the exact scenes' rel_mae of 2e-5
    (here 1.5x it) passes only under its relaxed bounds: a warning."""
    approx = load_scene(REFERENCE_SCENES / "env_mirror_sphere.toml")
    stated = Tolerance(0.01, 3.4, "scene", "scene")
    metrics = _metrics(3e-5, 1e-6)
    use = bounds.bound_use(approx, stated, metrics, None)
    j = bounds.scene_verdict(approx, Verdict(), use, metrics, None, None)
    assert j.verdict == "warn" and "relaxed bounds" in j.why and "rel_mae 3e-05 > 2e-05" in j.why, j
    inside = _metrics(1.5e-5, 1e-6)
    use = bounds.bound_use(approx, stated, inside, None)
    assert bounds.scene_verdict(approx, Verdict(), use, inside, None, None).verdict == "pass"


def test_the_edge_excess_is_the_error_beyond_the_gradient_budget() -> None:
    """edge_budget = displacement x the full image gradient (the larger one-sided difference
    along each axis, combined in quadrature); check_edges reports (|t - r| - budget) / max(|r|,
    tau P), P over the edges and the interior."""
    scene = load_scene(REFERENCE_SCENES / "point_plane_red.toml")
    ref, edges, interior = _edge_images()
    d = 1e-3
    budget = bounds.edge_budget(scene, ref, d)
    # (1, 3): 0.5 between 0 above and 1 below, 0.5 on both sides: gradient 0.5
    assert budget[1, 3, 0] == pytest.approx(0.5 * d, rel=1e-12)
    # the corner (1, 1): 0.5 against 0 across both axes: sqrt(0.5^2 + 0.5^2)
    assert budget[1, 1, 0] == pytest.approx(math.sqrt(0.5) * d, rel=1e-12)
    test = ref.copy()
    test[1, 3] += 1.5 * d  # three times its budget
    check = bounds.check_edges(test, ref, edges, interior, budget)
    assert check.pixel == (3, 1)
    assert check.max_rel_excess == pytest.approx((1.5 * d - 0.5 * d) / 0.5, rel=1e-9)
    # P comes from the edges too: an edge pixel of 10 sets the floor tau P = 1e-2
    ref2 = np.zeros((8, 8, 3))
    ref2[interior] = 1.0
    ref2[1, 1] = 10.0
    test2 = ref2.copy()
    test2[1, 5] = 5e-3  # beside a reference of 0
    check = bounds.check_edges(test2, ref2, edges, interior, np.zeros_like(ref2))
    assert check.pixel == (5, 1) and check.max_rel_excess == pytest.approx(0.5, rel=1e-12)


class _Raster:
    """The parts of a RasterImage the masks read, at ssaa 1 unless object_ids is larger."""

    def __init__(self, background, interior, object_ids):  # type: ignore[no-untyped-def]
        self.background = np.asarray(background, bool)
        self.interior = np.asarray(interior, bool)
        self.object_ids = np.asarray(object_ids, np.int32)


def _eroded(mask: np.ndarray, outside: bool) -> np.ndarray:
    """The pixels of ``mask`` whose 8 neighbours are in it (outside the image: ``outside``),
    pixel by pixel."""
    h, w = mask.shape
    out = np.zeros_like(mask)
    for y in range(h):
        for x in range(w):
            out[y, x] = mask[y, x] and all(
                (mask[y + dy, x + dx] if 0 <= y + dy < h and 0 <= x + dx < w else outside)
                for dy in (-1, 0, 1) for dx in (-1, 0, 1))
    return out


def test_the_masks_erode_by_exactly_one_pixel_with_8_neighbours() -> None:
    from validate.judge.masks import background_mask, erode, interior_core

    # one object pixel at (3, 3) of a 7 x 7 background: its 3 x 3 block leaves the background
    background = np.ones((7, 7), bool)
    background[3, 3] = False
    raster = _Raster(background, ~background, (~background).astype(np.int32))
    got = background_mask(raster)
    want = np.ones((7, 7), bool)
    want[2:5, 2:5] = False  # the diagonal neighbours too; the image border stays
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got, _eroded(background, True))
    # erode: outside the image is outside the mask
    np.testing.assert_array_equal(erode(np.ones((4, 5), bool)), _eroded(np.ones((4, 5), bool), False))
    assert erode(np.ones((4, 5), bool)).sum() == 2 * 3
    # interior_core: interior everywhere but (3, 3); objects 1 (columns 0-2) and 2 (3-6)
    interior = np.ones((7, 7), bool)
    interior[3, 3] = False
    ids = np.where(np.arange(7)[None, :] < 3, 1, 2).repeat(7, axis=0)
    core = interior_core(_Raster(np.zeros((7, 7), bool), interior, ids))
    want = _eroded(interior, True)
    want[:, 2:4] = False  # a neighbour on the other object
    np.testing.assert_array_equal(core, want)
    assert core[0, 0] and core[6, 6] and not core[2, 4] and not core[4, 2]


def test_coverage_disagreement_by_side_or_by_one_sample_leaves_a_pixel_unjudged() -> None:
    """A pixel is interior only where every one of its k x k samples sees the same object on
    the same side in both renderers."""
    from types import SimpleNamespace

    from validate.judge.masks import coverage_masks

    k, h, w = 2, 3, 3
    scene = SimpleNamespace(render=SimpleNamespace(ssaa=k, height=h, width=w))
    raster = SimpleNamespace(
        object_ids=np.ones((k * h, k * w), np.int32), back_side=np.zeros((k * h, k * w), bool),
        interior=np.ones((h, w), bool), background=np.zeros((h, w), bool),
        discontinuity=np.zeros((h, w), bool))
    cov = np.zeros((k * h, k * w, 3), np.float32)
    cov[..., 0] = 1.0
    cov[0, 0, 1] = 1.0  # pixel (0, 0): one sample on the back side in Mitsuba
    cov[2, 3, 0] = 2.0  # pixel (1, 1): one of its four samples on another object
    references = SimpleNamespace(get=lambda scene, spec: (SimpleNamespace(rgb=cov), True))
    counts: dict[str, int] = {}
    masks = coverage_masks(scene, raster, references, counts)  # type: ignore[arg-type]
    want = np.ones((h, w), bool)
    want[0, 0] = want[1, 1] = False
    np.testing.assert_array_equal(masks.interior, want)
    assert not masks.edges[0, 0] and not masks.edges[1, 1]
    assert masks.disagreeing[1, 1] == 0.25 and masks.disagreeing[0, 0] == 0.25
    assert counts["coverage_disagreement"] == 2


# -- mutation-tested (round 2): the runner's own checks, each against a chosen error ----------
class _Perturbed(BuiltinRaster):
    """rt_shading's raster, its full frame then altered by ``alter(image) -> image`` (the
    bug a test injects where the judgement must see it)."""

    def __init__(self, alter: Callable[[rt_shading.RasterImage], rt_shading.RasterImage]) -> None:
        super().__init__()
        self.alter = alter

    def full_frame(self, scene, timing_frames, warmup_frames):  # type: ignore[no-untyped-def]
        return self.alter(super().full_frame(scene, timing_frames, warmup_frames))


def _scaled(factor: float, where: Callable[[rt_shading.RasterImage], np.ndarray]
            ) -> Callable[[rt_shading.RasterImage], rt_shading.RasterImage]:
    """Multiply the pixels ``where(image)`` selects by ``factor`` (a relative error of
    factor - 1 there, and nowhere else)."""
    def alter(img):  # type: ignore[no-untyped-def]
        rgb = np.asarray(img.rgb, np.float64).copy()
        rgb[where(img)] *= factor
        return dataclasses.replace(img, rgb=rgb.astype(np.float32))
    return alter


def _seam(img: rt_shading.RasterImage) -> np.ndarray:
    """(H, W) the pixels whose 2 x 2 samples show two objects and no background."""
    h, w = img.background.shape
    ids = np.asarray(img.object_ids).reshape(h, 2, w, 2)
    return (ids.min(axis=(1, 3)) != ids.max(axis=(1, 3))) & (ids.min(axis=(1, 3)) > 0)


def _with(renderer) -> RunSettings:  # type: ignore[no-untyped-def]
    return RunSettings(timing_frames=0, deviations=False, renderer=renderer)


# Two planes of one material side by side, their seam x = 0 crossing the view at a slant: the
# pixels on it are edge pixels (samples on both planes). Under a directional light the image is
# one constant, kd E / pi, so their gradient budget is 0 and an error put there is what is left.
SEAM = """
name = "seam"
[render]
width = 48
height = 48
ssaa = 2
[camera]
position = [0.4, 2.0, 2.0]
target = [0.0, 0.0, 0.0]
fov = 40.0
[[lights]]
type = "directional"
direction = [0.2, -1.0, -0.3]
irradiance = 3.0
[materials.m]
kd = [0.8, 0.6, 0.4]
[[objects]]
shape = "plane"
material = "m"
position = [-0.75, 0.0, 0.0]
scale = [1.5, 1.0, 4.0]
[[objects]]
shape = "plane"
material = "m"
position = [0.75, 0.0, 0.0]
scale = [1.5, 1.0, 4.0]
"""


def test_edge_pixels_are_judged_against_max_rel_itself(make_scene, gl_context,  # type: ignore[no-untyped-def]
                                                       mitsuba_variant) -> None:
    """docs/scene-format.md: what is left of an edge pixel's error beyond its sub-pixel bound
    must stay within max_rel (1e-4 here). The seam's edge pixels made 1.5e-4 too bright fail
    (their bound is 0: all of it is left); 0.5e-4 passes."""
    scene = make_scene(SEAM)
    honest = run_scene(scene, EXACT)
    assert honest.passed, honest.verdict.reasons
    assert honest.edges is not None and honest.edges.pixels >= 20, honest.edges
    assert honest.tolerance is not None and honest.tolerance.max_rel == 1e-4
    over = run_scene(scene, _with(_Perturbed(_scaled(1.0 + 1.5e-4, _seam))))
    assert not over.passed
    assert over.edges is not None
    assert over.edges.max_rel_excess == pytest.approx(1.5e-4, rel=0.01), over.edges
    assert [r for r in over.verdict.reasons if r.startswith("edges:")], over.verdict.reasons
    assert not [r for r in over.verdict.reasons if r.startswith("interior")], over.verdict.reasons
    under = run_scene(scene, _with(_Perturbed(_scaled(1.0 + 0.5e-4, _seam))))
    assert under.passed, under.verdict.reasons


def test_an_f16_frames_edge_pixels_are_judged_beyond_its_half_float_rounding(
        make_scene, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A half-float colour buffer rounds each value by up to one ulp, 2^-10 (9.8e-4) of it: far
    above max_rel 1e-4. Under a point light 1.5 m above the seam (values varying across it, so
    they round differently) the gradient budget there is a few 1e-5 and cannot absorb that. The
    edge pixels are judged beyond the rounding as the interior is (framebuffer_budget), so an
    honest f16 frame passes with its seam judged."""
    scene = make_scene(SEAM.replace("ssaa = 2", 'ssaa = 2\nframebuffer = "f16"')
                       .replace('type = "directional"\ndirection = [0.2, -1.0, -0.3]\nirradiance = 3.0',
                                'type = "point"\nposition = [0.3, 1.5, 0.5]\nintensity = 3.0'))
    result = run_scene(scene, EXACT)
    assert result.passed, result.verdict.reasons
    assert result.edges is not None and result.edges.pixels >= 40
    assert result.mask_counts["judged_edges"] == result.edges.pixels


def test_nan_samples_replaced_by_the_raster_fail_the_scene(make_scene, gl_context,  # type: ignore[no-untyped-def]
                                                          mitsuba_variant) -> None:
    """rt_shading replaces a NaN sample by 0 and counts it (meta["nan_replaced_samples"]): a
    bug in the raster, which fails the scene even where the replaced value looks right."""
    scene = make_scene(PLANE)

    def nan_replaced(img):  # type: ignore[no-untyped-def]
        return dataclasses.replace(img, meta={**img.meta, "nan_replaced_samples": 3})

    result = run_scene(scene, _with(_Perturbed(nan_replaced)))
    assert not result.passed
    assert any("3 samples produced NaN" in r for r in result.verdict.reasons), result.verdict.reasons
    assert run_scene(scene, EXACT).passed


# A mirror sphere in a constant environment: the cube map's resampling of a constant is exact,
# so both renderers agree to float32 (every pixel 0.5) and an error put in is the whole error.
GREY_ENV = """
name = "grey_env"
[render]
width = 32
height = 32
[camera]
position = [0.0, 0.3, 3.0]
target = [0.0, 0.0, 0.0]
fov = 40.0
[materials.mirror]
kd = 0.0
kr = 1.0
[[objects]]
shape = "sphere"
material = "mirror"
segments = 32
rings = 16
[environment]
map = "grey.exr"
cube_size = 16
{mipmaps}
[expect]
rel_mae = {rel_mae}
max_rel = {max_rel}
background_rel_mae = {bg_rel_mae}
background_max_rel = {bg_max_rel}
derivation = "a constant environment: the cube map's resampling is exact, float32 only"
"""


@pytest.fixture
def grey_env(make_scene, tmp_path):  # type: ignore[no-untyped-def]
    from validate.scene import imageio

    imageio.write_exr(tmp_path / "grey.exr", np.full((9, 16, 3), 0.5, np.float32))

    def make(mipmaps: bool = False, rel_mae: float = 0.5, max_rel: float = 50.0,
             bg_rel_mae: float = 0.5, bg_max_rel: float = 50.0) -> Scene:
        return make_scene(GREY_ENV.format(mipmaps="mipmaps = true" if mipmaps else "",
                                          rel_mae=rel_mae, max_rel=max_rel,
                                          bg_rel_mae=bg_rel_mae, bg_max_rel=bg_max_rel))
    return make


def _everywhere(img: rt_shading.RasterImage) -> np.ndarray:
    return np.ones(img.background.shape, bool)


def _background(img: rt_shading.RasterImage) -> np.ndarray:
    return np.asarray(img.background, bool)


def test_the_error_model_check_holds_every_pixel_to_the_exact_max_rel(grey_env, gl_context,  # type: ignore[no-untyped-def]
                                                                      mitsuba_variant) -> None:
    """docs/scene-format.md: where an approximation has an error model, every interior and
    background pixel lies within the model's bound plus its float32 budget to the exact scenes'
    max_rel (1e-4), whatever its stated bounds (here 0.5 and 50). In a constant environment the
    cube-map model's bound is 0: a frame 5e-4 too bright fails there, 5e-5 passes."""
    scene = grey_env()
    honest = run_scene(scene, EXACT)
    assert honest.passed, honest.verdict.reasons
    over = run_scene(scene, _with(_Perturbed(_scaled(1.0 + 5e-4, _everywhere))))
    assert not over.passed
    for region in ("interior", "background"):
        assert any(r.startswith(f"{region}: max_rel") and "model's bound > 0.0001" in r
                   for r in over.verdict.reasons), over.verdict.reasons
        assert over.model is not None
        assert over.model[region]["max_rel_excess"] == pytest.approx(5e-4, rel=1e-3)
    assert run_scene(scene, _with(_Perturbed(_scaled(1.0 + 5e-5, _everywhere)))).passed
    assert honest.model is not None and honest.model["max_rel"] == 1e-4


def test_the_background_is_judged_by_its_own_bounds(grey_env, gl_context,  # type: ignore[no-untyped-def]
                                                    mitsuba_variant) -> None:
    """[expect] background_rel_mae / background_max_rel bound the background pixels, not the
    scene's rel_mae / max_rel (mipmapped: no error model, so only these bounds judge it). The
    background 0.5 % too bright passes under background bounds 0.5 / 50 with scene bounds of
    1e-4, and fails under background bounds 1e-3 with scene bounds 0.5 / 50."""
    bright = _with(_Perturbed(_scaled(1.005, _background)))
    loose_bg = run_scene(grey_env(mipmaps=True, rel_mae=1e-4, max_rel=1e-4), bright)
    assert loose_bg.model is None
    assert loose_bg.background is not None
    assert loose_bg.background.max_rel == pytest.approx(5e-3, rel=1e-3)
    assert loose_bg.passed, loose_bg.verdict.reasons
    tight_bg = run_scene(grey_env(mipmaps=True, bg_rel_mae=1e-3, bg_max_rel=1e-3), bright)
    assert not tight_bg.passed
    assert [r for r in tight_bg.verdict.reasons
            if r.startswith("background: rel_mae") and r.endswith("> 0.001")]
    assert [r for r in tight_bg.verdict.reasons
            if r.startswith("background: max_rel") and "> 0.001" in r]


@pytest.mark.parametrize(("rel_mae", "fails"), [(5e-5, True), (1.5e-5, False)])
def test_the_lat_long_baseline_must_meet_the_exact_rel_mae(grey_env, gl_context, mitsuba_variant,  # type: ignore[no-untyped-def]
                                                           monkeypatch, rel_mae, fails) -> None:
    """The lat-long baseline does Mitsuba's lookups: its rel_mae must stay within the exact
    scenes' 2e-5 (docs/scene-format.md), or the two lookups' conventions differ. A baseline
    reading 5e-5 (2.5 x) fails naming it; 1.5e-5 passes."""
    from validate.judge import lookups

    real = lookups.environment_diagnostics

    def baseline_off(*args, **kwargs):  # type: ignore[no-untyped-def]
        out = real(*args, **kwargs)
        out["reflection"]["latlong_baseline"] = {**out["reflection"]["latlong_baseline"],
                                                 "rel_mae": rel_mae}
        return out

    monkeypatch.setattr(lookups, "environment_diagnostics", baseline_off)
    result = run_scene(grey_env(), EXACT)
    named = [r for r in result.verdict.reasons
             if r.startswith("reflection: the lat-long baseline differs")]
    assert bool(named) is fails and result.passed is not fails, result.verdict.reasons


def test_the_run_verdict_ranks_error_fail_regressed_too_noisy_pass() -> None:
    """validate.runner.run_verdict's documented order and DESIGN's exit codes: error (2) over
    fail (1) over regressed (1) over too_noisy (3) over pass (0)."""
    from types import SimpleNamespace

    from validate.runner import run_verdict

    def res(status: str, error: str = ""):  # type: ignore[no-untyped-def]
        return SimpleNamespace(status=status, error=error)

    noisy, ok = res("too_noisy"), res("pass")
    assert run_verdict([ok]) == ("pass", 0)
    assert run_verdict([ok, noisy]) == ("too_noisy", 3)
    assert run_verdict([ok, noisy], regressed=1) == ("regressed", 1)
    assert run_verdict([res("fail"), noisy], regressed=1) == ("fail", 1)
    assert run_verdict([ok], sweeps_failed=1, regressed=1) == ("fail", 1)
    assert run_verdict([res("fail", "boom"), noisy], regressed=1) == ("error", 2)
    assert run_verdict([ok], scene_errors=1) == ("error", 2)


def test_a_supersampled_reference_and_mipmapped_lookups_make_an_approximation(  # type: ignore[no-untyped-def]
        make_scene, tmp_path) -> None:
    """docs/scene-format.md: an exact scene has per-pixel shading, exact nearest or bilinear
    lookups and the raster's sample grid; a supersampled reference ([reference] supersample),
    a trilinear or anisotropic map and a mipmapped cube map each make an approximation."""
    from validate.scene import imageio
    from validate.scene.classes import approximations

    assert scene_class(make_scene(PLANE)) == "exact"
    supersampled = make_scene(PLANE + "[reference]\nsupersample = 4\n")
    assert scene_class(supersampled) == "approximation"
    assert any("supersampled" in a for a in approximations(supersampled))
    imageio.write_png(tmp_path / "map.png", np.full((4, 4, 3), 128, np.uint8))
    for filt, cls in (("nearest", "exact"), ("bilinear", "exact"),
                      ("trilinear", "approximation"), ("anisotropic", "approximation")):
        used = make_scene(PLANE.replace('kd = [0.6, 0.4, 0.2]',
                                        f'kd = [0.6, 0.4, 0.2]\ndiffuse_map = "map.png"\n'
                                        f'texture_filter = "{filt}"'))
        assert scene_class(used) == cls, (filt, approximations(used))
        if cls == "approximation":
            assert any(f"exact/{filt} texture path" in a for a in approximations(used))
    imageio.write_exr(tmp_path / "sky.exr", np.full((9, 16, 3), 0.5, np.float32))
    env = PLANE + '[environment]\nmap = "sky.exr"\ncube_size = 16\n'
    plain = approximations(make_scene(env))
    mipmapped = approximations(make_scene(env + "mipmaps = true\n"))
    assert not any("mipmap" in a for a in plain)
    assert [a for a in mipmapped if a not in plain] == [
        "environment: mipmapped cube-map lookups (Mitsuba's envmap has no mipmaps)"]
