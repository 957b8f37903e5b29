"""Users' own shaders (docs/own-shaders.md): the interface, the run per pass, "not applicable",
compile errors, and the diagnosis of the shipped bug shaders (examples/shaders/bugs/)."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from rt_shading.user_shaders import UserShaderError, check_compiles, load_user_shader
from validate.cli.main import main
from validate.judge.diagnosis import BUGS, diagnose
from validate.reference.sources import DirectReferences
from validate.renderers import UserShaderRaster
from validate.runner import RunSettings, run_scene
from validate.scene.loader import load_scene

pytestmark = pytest.mark.usefixtures("gl_context", "mitsuba_variant")

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "reference_scenes"
SHADERS = ROOT / "examples" / "shaders"
PHONG = SHADERS / "phong.frag"


# Scenes whose tolerance was measured at their own resolution keep it
OWN_SIZE = {"env_mirror_sphere"}
# Scenes too small at 64 x 64 for a diagnosis case: blinn_shininess_ladder's four spheres get 16
# pixels each, too few below the light's horizon for the missing_clamp fit (MIN_PIXELS)
FULL_SIZE = {"blinn_shininess_ladder"}


def small_copy(name: str, folder: Path, size: int = 64) -> Path:
    """A reference scene at a small resolution (same content otherwise), its assets copied
    beside it."""
    src = SCENES / f"{name}.toml"
    if name in OWN_SIZE or name in FULL_SIZE:
        size = 0
    text = src.read_text()
    if size:
        text = re.sub(r"(?m)^width = \d+", f"width = {size}", text)
        text = re.sub(r"(?m)^height = \d+", f"height = {size}", text)
    for asset in re.findall(r'"((?:envmaps|textures|meshes)/[^"]+)"', text):
        (folder / asset).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SCENES / asset, folder / asset)
    out = folder / src.name
    out.write_text(text)
    return out


def run_with(scene_file: Path, fragment: Path, vertex: Path | None = None, **kw):  # type: ignore[no-untyped-def]
    settings = RunSettings(timing_frames=0, deviations=False,
                           renderer=UserShaderRaster(shader=load_user_shader(fragment, vertex)),
                           **kw)
    return run_scene(load_scene(scene_file), settings, DirectReferences())


def run_port(old: str, new: str, scene: str, tmp_path: Path):  # type: ignore[no-untyped-def]
    """phong.frag with ``old`` replaced by ``new`` (a porting bug), run on a small copy of
    ``scene``."""
    source = PHONG.read_text()
    assert old in source
    frag = tmp_path / "port.frag"
    frag.write_text(source.replace(old, new))
    return run_with(small_copy(scene, tmp_path), frag)


# -- the reference implementation against rt_shading ------------------------------------------
@pytest.mark.parametrize("name", ["point_plane_red", "gold_sphere_spot", "directional_sphere_blinn",
                                  "cube_point_phong", "normalmap_brick_sphere", "bumpmap_brick_sphere",
                                  "texture_sphere_point_spot"])
def test_phong_frag_passes_where_rt_shading_passes(name: str, tmp_path: Path) -> None:
    scene_file = small_copy(name, tmp_path)
    mine = run_with(scene_file, PHONG)
    builtin = run_scene(load_scene(scene_file), RunSettings(timing_frames=0, deviations=False),
                        DirectReferences())
    assert builtin.status == "pass", builtin.verdict.reasons
    assert mine.status == "pass", (mine.verdict.reasons, mine.error)
    assert mine.metrics is not None and mine.tolerance is not None
    assert mine.metrics.rel_mae <= mine.tolerance.rel_mae
    assert set(mine.passes) == set(builtin.passes)  # judged pass by pass, like rt_shading


@pytest.mark.parametrize(("name", "status"), [("point_plane_red", "pass"),
                                             ("hard_light_in_plane", "pass"),
                                             ("directional_plane_tilted", "not_applicable"),
                                             ("ambient_sphere_on_plane", "pass"),
                                             ("sphere_highlight", "not_applicable")])
def test_a_minimal_shader_in_another_style_passes_what_it_declares(name: str, status: str,
                                                                   tmp_path: Path) -> None:
    # lambert.frag: no #version line, its own PI macro, its own output name
    r = run_with(small_copy(name, tmp_path, 48), SHADERS / "lambert.frag")
    assert r.status == status, (r.verdict.reasons, r.not_applicable, r.error)


def test_user_frame_carries_the_models_coverage(tmp_path: Path) -> None:
    import rt_shading

    scene = load_scene(small_copy("point_sphere_falloff", tmp_path))
    user = rt_shading.render(scene, rt_shading.RenderOptions(user_shader=load_user_shader(PHONG)))
    model = rt_shading.render(scene)
    np.testing.assert_array_equal(user.interior, model.interior)
    np.testing.assert_array_equal(user.object_ids, model.object_ids)
    # Same formula, float32 both: the frames differ by the order of operations only. A
    # diffuse pixel is a handful of float32 operations: 16 ulps of the frame's maximum covers it
    scale = float(model.rgb[model.interior].max())
    assert np.abs(user.rgb - model.rgb)[model.interior].max() <= 16 * 2.0**-24 * scale


# -- not applicable, bad shaders -------------------------------------------------------------
def test_scene_needing_an_undeclared_feature_is_not_applicable(tmp_path: Path) -> None:
    r = run_with(small_copy("bumpmap_brick_sphere", tmp_path), SHADERS / "lambert.frag")
    assert r.status == "not_applicable" and not r.passed
    # never judged: its verdict is not "pass ... judged by the noise-aware checks"
    assert r.judgement.verdict == "not_applicable"
    assert r.judgement.why == f"not applicable: {r.not_applicable}"
    assert "materials.brick.bump_map needs 'bump_map'" in r.not_applicable
    assert "materials.brick.model needs 'phong'" in r.not_applicable


def test_vertex_lit_objects_are_not_applicable_to_a_fragment_shader(tmp_path: Path) -> None:
    scene_file = small_copy("point_sphere_falloff", tmp_path)
    scene_file.write_text(scene_file.read_text().replace('material = "matte"',
                                                         'material = "matte"\nshading = "gouraud"'))
    r = run_with(scene_file, PHONG)
    assert r.status == "not_applicable"
    assert "objects[0].shading is 'gouraud'" in r.not_applicable


def test_shader_without_a_features_pragma_declares_the_core(tmp_path: Path) -> None:
    frag = tmp_path / "plain.frag"
    frag.write_text(PHONG.read_text().replace("#pragma rt_features", "// no pragma:"))
    assert load_user_shader(frag).features == {"point", "spot", "directional", "ambient", "phong"}
    r = run_with(small_copy("directional_sphere_blinn", tmp_path), frag)
    assert r.status == "not_applicable" and "needs 'blinn'" in r.not_applicable


def test_unknown_feature_names_file_and_line(tmp_path: Path) -> None:
    frag = tmp_path / "f.frag"
    frag.write_text("#version 330 core\n\n#pragma rt_features point shadows\nvoid main() {}\n")
    with pytest.raises(UserShaderError, match=r"f\.frag:3: #pragma rt_features: unknown "
                                              r"feature\(s\) shadows"):
        load_user_shader(frag)


def test_wrong_glsl_version_is_refused(tmp_path: Path) -> None:
    frag = tmp_path / "f.frag"
    frag.write_text("// mine\n#version 410 core\nvoid main() {}\n")
    with pytest.raises(UserShaderError, match=r"f\.frag:2: the interface is GLSL 3\.30"):
        check_compiles(load_user_shader(frag))


def test_comments_before_version_are_allowed_and_lines_stay_the_files(tmp_path: Path) -> None:
    # GLSL allows comments before #version: a licence block, or a comment on its line
    frag = tmp_path / "f.frag"
    body = "out vec4 o;\nvoid main() {\n    o = vec4(1.0);\n}\n"
    frag.write_text("/* my shader\n * MIT licence\n */\n#version 330 core // GLSL 3.30\n" + body)
    check_compiles(load_user_shader(frag))
    frag.write_text("/* licence */\n#version 330 core\nout vec4 o;\nvoid main() {\n"
                    "    o = vec4(nope);\n}\n")
    with pytest.raises(UserShaderError, match=rf"{re.escape(str(frag))}:5:\d+: error"):
        check_compiles(load_user_shader(frag))
    frag.write_text("/* mine */ #version 410 core\n" + body)
    with pytest.raises(UserShaderError, match=r"f\.frag:1: the interface is GLSL 3\.30"):
        check_compiles(load_user_shader(frag))


@pytest.mark.parametrize("outputs", ["", "layout(location = 1) out vec4 o;",
                                     "// out vec4 o;\nvoid f(out vec4 o) { o = vec4(1.0); }"])
def test_shader_without_an_output_at_location_0_stops_the_run_with_exit_2(
        outputs: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # it compiles, but what the suite would read is undefined (garbage, driver-dependent)
    frag = tmp_path / "silent.frag"
    frag.write_text(f"#version 330 core\n{outputs}\nvoid main() {{\n}}\n")
    out = tmp_path / "out"
    code = main(["run", str(small_copy("point_plane_red", tmp_path, 16)), "--shader", str(frag),
                 "--out", str(out), "--no-sweeps", "-q", "--no-cache"])
    err = capsys.readouterr().err
    assert code == 2 and f"{frag}: " in err and "layout(location = 0) out vec4" in err
    assert not out.exists()


def test_compile_error_gives_the_drivers_log_with_file_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frag = tmp_path / "broken.frag"
    frag.write_text("#version 330 core\nout vec4 o;\nvoid main() {\n    o = vec4(nope, 1.0);\n}\n")
    out = tmp_path / "out"
    code = main(["run", str(small_copy("point_plane_red", tmp_path)), "--shader", str(frag),
                 "--out", str(out), "--no-sweeps", "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"{frag}:4:" in err.replace("\n", "") or f"{frag}:4:" in err
    assert "nope" in err and "Traceback" not in err
    assert not out.exists()  # no partial report


def test_vertex_shader_error_names_the_vertex_file(tmp_path: Path) -> None:
    vert = tmp_path / "mine.vert"
    vert.write_text("#version 330 core\nin vec3 in_position;\nvoid main() {\n"
                    "    gl_Position = vec4(in_position, one);\n}\n")
    with pytest.raises(UserShaderError, match=rf"{re.escape(str(vert))}:4:\d+: error"):
        check_compiles(load_user_shader(PHONG, vert))


OWN_VERT = """#version 330 core
in vec3 in_position;
in vec3 in_normal;
uniform mat4 world_from_object;
uniform mat3 world_normal_from_object;
uniform mat4 clip_from_world;
out vec3 wpos;
{normal_out}
void main() {{
    vec4 p = world_from_object * vec4(in_position, 1.0);
    wpos = p.xyz;
    {normal_write}
    gl_Position = clip_from_world * p;
}}
"""
OWN_FRAG = """#version 330 core
in vec3 wpos;
in vec3 {normal};
uniform vec3 kd;
#if NUM_POINT > 0
uniform vec3 point_position_world[NUM_POINT];
uniform vec3 point_intensity[NUM_POINT];
#endif
#if HAS_NORMAL_MAP
flat in vec3 v_dp_du_world;   // read only under a define no scene here sets
#endif
layout(location = 0) out vec4 o;
void main() {{
    vec3 n = normalize({normal});
    vec3 c = vec3(0.0);
#if NUM_POINT > 0
    vec3 d = point_position_world[0] - wpos;
    c = kd / 3.14159265 * point_intensity[0] * max(dot(n, normalize(d)), 0.0) / dot(d, d);
#endif
#if HAS_NORMAL_MAP
    c += v_dp_du_world;
#endif
    o = vec4(c, 1.0);
}}
"""


@pytest.mark.parametrize(("normal_out", "normal_write", "normal", "missing"), [
    ("out vec3 wnrm;", "wnrm = world_normal_from_object * in_normal;", "wnrm", None),
    ("", "", "wnrm", "does not declare"),              # the output forgotten
    ("out vec3 wnrm;", "", "wnrm", "declares but never writes"),
    (None, None, "v_normal_wrld", "does not declare")])  # a typo, with the suite's user.vert
def test_fragment_input_the_vertex_stage_does_not_write_stops_the_run_with_exit_2(
        normal_out: str | None, normal_write: str | None, normal: str, missing: str | None,
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Mesa links such a pair and reads zero (a black image, diagnosed as "light reversed");
    # other drivers refuse to link it: the verdict must not depend on the driver
    frag = tmp_path / "mine.frag"
    frag.write_text(OWN_FRAG.format(normal=normal))
    args = ["--shader", str(frag)]
    if normal_out is not None:
        vert = tmp_path / "mine.vert"
        vert.write_text(OWN_VERT.format(normal_out=normal_out, normal_write=normal_write))
        args += ["--vertex", str(vert)]
    out = tmp_path / "out"
    code = main(["run", str(small_copy("point_plane_red", tmp_path, 16)), *args,
                 "--out", str(out), "--no-sweeps", "-q", "--no-cache"])
    err = capsys.readouterr().err
    if missing is None:  # the complete pair passes (v_dp_du_world is read under a 0 define)
        assert code == 0, err
        return
    assert code == 2, err
    assert f"{frag}:3: the fragment shader reads input '{normal}'" in err and missing in err
    assert "Traceback" not in err and not out.exists()


def test_link_error_names_both_files_and_the_varyings_declarations(tmp_path: Path) -> None:
    # the linker's log names the variable, not a line (Mesa: "vertex shader output `wnrm'
    # declared as type `vec4', but fragment shader input declared as type `vec3'")
    vert = tmp_path / "mine.vert"
    vert.write_text(OWN_VERT.format(normal_out="out vec4 wnrm;",
                                    normal_write="wnrm = vec4(in_normal, 0.0);"))
    frag = tmp_path / "mine.frag"
    frag.write_text(OWN_FRAG.format(normal="wnrm"))
    with pytest.raises(UserShaderError) as err:
        check_compiles(load_user_shader(frag, vert))
    text = str(err.value)
    assert text.startswith(f"{frag} with {vert}: the shader does not compile")
    assert f"{vert}:8: 'wnrm'" in text and f"{frag}:3: 'wnrm'" in text, text


def test_shader_failing_under_a_pass_define_stops_the_run_with_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # compiles with every define 0 (the up-front check), not with the point light's pass
    frag = tmp_path / "late.frag"
    frag.write_text("#version 330 core\nout vec4 o;\nvoid main() {\n#if NUM_POINT > 0\n"
                    "    o = vec4(oops);\n#else\n    o = vec4(0.0);\n#endif\n}\n")
    out = tmp_path / "out"
    code = main(["run", str(small_copy("point_plane_red", tmp_path, 16)), "--shader", str(frag),
                 "--out", str(out), "--no-sweeps", "-q", "--no-cache"])
    err = capsys.readouterr().err
    assert code == 2 and f"{frag}:5:" in err and "NUM_POINT=1" in err
    assert not out.exists()


def test_cli_run_with_shader_reports_not_applicable_and_exits_0(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    small_copy("point_plane_red", scenes, 32)
    small_copy("bumpmap_brick_sphere", scenes, 32)
    out = tmp_path / "out"
    lambert = SHADERS / "lambert.frag"
    code = main(["run", str(scenes), "--shader", str(lambert), "--out", str(out),
                 "--no-sweeps", "--frames", "0", "--no-cache"])
    assert code == 0, capsys.readouterr().err
    data = json.loads((out / "results.json").read_text())
    status = {s["name"]: s["status"] for s in data["scenes"]}
    assert status == {"point_plane_red": "pass", "bumpmap_brick_sphere": "not_applicable"}
    assert data["summary"]["not_applicable"] == 1
    assert data["renderer"]["kind"] == "shader"
    page = (out / "index.html").read_text()
    assert "Not applicable to the renderer under test" in page
    assert f"Renderer under test: shader {lambert}" in page


def test_cli_run_with_a_bug_exits_1_and_reports_the_diagnosis(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = main(["run", str(small_copy("point_plane_red", tmp_path, 32)), "--shader",
                 str(SHADERS / "bugs/missing_inv_pi.frag"), "--out", str(out), "--no-sweeps",
                 "-q", "--no-cache"])
    assert code == 1
    scene = json.loads((out / "results.json").read_text())["scenes"][0]
    assert scene["diagnosis"][0]["bug"] == "missing_inv_pi"
    page = (out / "index.html").read_text()
    assert '<table class="diagnosis">' in page and "missing 1/pi in the diffuse term" in page


# -- the diagnosis --------------------------------------------------------------------------
BUG_CASES = [  # (fragment, vertex, scene, the finding that must come first)
    ("bugs/missing_inv_pi.frag", None, "point_plane_red", "missing_inv_pi"),
    ("bugs/no_falloff.frag", None, "point_plane_red", "no_falloff"),
    ("bugs/missing_cosine.frag", None, "point_sphere_falloff", "missing_cosine"),
    ("bugs/missing_clamp.frag", None, "point_sphere_falloff", "missing_clamp"),
    ("bugs/specular_below_horizon.frag", None, "blinn_shininess_ladder", "missing_clamp"),
    ("bugs/blinn_for_phong.frag", None, "sphere_highlight", "phong_blinn_swapped"),
    # a cube's edge pixels average two faces' normals: left out of the fits (else the raw,
    # shorter normal of normal_not_renormalised fits them better than the truth)
    ("bugs/blinn_for_phong.frag", None, "cube_point_phong", "phong_blinn_swapped"),
    ("bugs/fixed_exponent.frag", None, "sphere_highlight", "wrong_exponent"),
    ("bugs/spot_smoothstep.frag", None, "spot_plane_cone", "spot_ramp"),
    ("bugs/cube_flip_z.frag", None, "env_mirror_sphere", "cube_map_convention"),
    ("phong.frag", "bugs/normals_world_matrix.vert", "nonuniform_scale_ellipsoid",
     "normal_not_inverse_transpose"),
    ("bugs/no_renormalize.frag", None, "sphere_highlight", "normal_not_renormalised"),
    ("bugs/green_inverted.frag", None, "normalmap_brick_sphere", "normal_map_green_inverted"),
    ("bugs/srgb_output.frag", None, "directional_plane_tilted", "srgb_encoded"),
    ("bugs/unclamped_lobe.frag", None, "sphere_highlight", "non_finite"),
    ("bugs/light_reversed.frag", None, "sphere_highlight", "light_reversed"),
    ("bugs/specular_times_cos.frag", None, "sphere_highlight", "specular_times_cos"),
    ("bugs/two_sided_ignored.frag", None, "backfaces_two_sided", "feature_not_implemented"),
    ("bugs/normal_map_ignored.frag", None, "normalmap_brick_sphere", "feature_not_implemented"),
]


def test_bug_shaders_are_phong_frag_with_their_one_bug() -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_bug_shaders",
                                                  ROOT / "tools" / "make_bug_shaders.py")
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    for name in tool.BUGS:  # regenerate with `python tools/make_bug_shaders.py`
        assert (SHADERS / "bugs" / f"{name}.frag").read_text() == tool.bug_source(name), name


def test_every_shipped_bug_shader_has_a_case() -> None:
    shipped = {p.relative_to(SHADERS).as_posix() for p in (SHADERS / "bugs").iterdir()}
    cased = {c[1] or c[0] for c in BUG_CASES}
    assert shipped == cased
    assert len([p for p in shipped if p.endswith(".frag")]) >= 8


@pytest.mark.parametrize(("fragment", "vertex", "scene", "bug"), BUG_CASES,
                         ids=[f"{c[3]}-{c[2]}" for c in BUG_CASES])
def test_bug_shader_fails_and_is_diagnosed_by_name(fragment: str, vertex: str | None, scene: str,
                                                   bug: str, tmp_path: Path) -> None:
    r = run_with(small_copy(scene, tmp_path), SHADERS / fragment,
                 SHADERS / vertex if vertex else None)
    assert r.status == "fail", r.error
    assert r.diagnosis, r.verdict.reasons
    first = r.diagnosis[0]
    assert first["bug"] == bug, [d["summary"] for d in r.diagnosis]
    assert first["likely_bug"] == BUGS[bug][1]
    assert first["residual"] <= 0.5 * first["baseline_residual"]  # the fit explains the error
    assert first["parameters"]
    if fragment in FEATURE:  # the declared feature the shader lacks, named
        assert first["parameters"]["feature"] == FEATURE[fragment]
    if fragment in UNCLAMPED:  # the term left unclamped below the horizon, at slope 1
        term, key = UNCLAMPED[fragment]
        assert first["parameters"]["unclamped_term"] == term
        assert first["parameters"][key] == pytest.approx(1.0, rel=0.01)
    if bug in FITTED:
        # float32 images and pixel-mean geometry: the fit lands within 1 % of the bug's number
        key, value = FITTED[bug]
        assert first["parameters"][key] == pytest.approx(value, rel=0.01)


FEATURE = {"bugs/two_sided_ignored.frag": "two_sided",
           "bugs/normal_map_ignored.frag": "normal_map"}

UNCLAMPED = {  # missing_clamp's bug shaders -> (the term named, its slope's parameter)
    "bugs/missing_clamp.frag": ("diffuse", "slope_against_signed_kd_E_cos_over_pi"),
    "bugs/specular_below_horizon.frag": ("specular", "slope_against_ungated_ks_S_E_lobe"),
}

FITTED = {  # finding -> (parameter, the value the bug shader's own code implies)
    "missing_inv_pi": ("ratio", np.pi),
    "no_falloff": ("exponent_of_r", 2.0),
    "missing_cosine": ("exponent_of_cos", -1.0),
    "wrong_exponent": ("shininess", 32.0),  # fixed_exponent.frag: pow(x, 32)
    "specular_times_cos": ("scale", 1.0),  # the declared lobe times n.l, as it is
}


@pytest.mark.parametrize(("fragment", "scene", "bug"), [
    ("bugs/missing_inv_pi.frag", "cube_point_phong", "missing_inv_pi"),
    ("bugs/no_falloff.frag", "cube_point_phong", "no_falloff"),
    ("bugs/srgb_output.frag", "cube_point_phong", "srgb_encoded"),
    ("bugs/srgb_output.frag", "directional_sphere_blinn", "srgb_encoded")])
def test_a_diffuse_error_on_a_specular_scene_gets_no_lobe_finding(
        fragment: str, scene: str, bug: str, tmp_path: Path) -> None:
    # a very broad lobe (shininess ~ 1) soaked up the diffuse error while the diffuse term was
    # held at kd/pi: a second finding "Phong and Blinn swapped" / "wrong exponent"
    r = run_with(small_copy(scene, tmp_path), SHADERS / fragment)
    found = [d["bug"] for d in r.diagnosis]
    assert found and found[0] == bug, [d["summary"] for d in r.diagnosis]
    assert not {"phong_blinn_swapped", "wrong_exponent"} & set(found), \
        [d["summary"] for d in r.diagnosis]


@pytest.mark.parametrize("scene", sorted({c[2] for c in BUG_CASES}))
def test_correct_shader_is_diagnosed_with_nothing(scene: str, tmp_path: Path) -> None:
    r = run_with(small_copy(scene, tmp_path), PHONG)
    assert r.status == "pass", r.verdict.reasons
    # fit every pass as if it had failed: no model may claim a bug
    every_pass_fails = SimpleNamespace(rel_mae=0.0, max_rel=0.0)
    assert diagnose(r.scene, r.passes, r.interior, every_pass_fails) == []


@pytest.mark.parametrize("scene", ["directional_plane_tilted", "cube_point_phong"])
def test_a_pass_failing_only_by_a_nan_is_diagnosed_as_non_finite_alone(
        scene: str, tmp_path: Path) -> None:
    # the finite pixels agree to round-off: a fitted model there would explain round-off
    from validate.judge import metrics

    r = run_with(small_copy(scene, tmp_path), PHONG)
    assert r.status == "pass", r.verdict.reasons
    p = r.passes["light[0]"]
    test = np.array(p.raster_rgb)
    y, x = np.argwhere(r.interior)[0]
    test[y, x, 0] = np.nan
    p.raster_rgb = test
    p.metrics = metrics.compute(test, p.reference.rgb, r.interior)
    found = diagnose(r.scene, r.passes, r.interior, r.tolerance)
    assert [f["bug"] for f in found] == ["non_finite"], [f["summary"] for f in found]
    assert found[0]["parameters"]["nonfinite_pixels"] == 1


# -- the pytest plugin ------------------------------------------------------------------------
def test_plugin_judges_a_shader_diagnoses_a_bug_and_skips_what_it_lacks(
        pytester: pytest.Pytester) -> None:
    folder = pytester.path
    for name in ("point_plane_red", "bumpmap_brick_sphere"):
        small_copy(name, folder, 32)
    pytester.makepyfile(f"""
        def test_good(rt_validate):
            r = rt_validate("point_plane_red.toml", shader=r"{PHONG}")
            assert r.status == "pass"

        def test_bug(rt_validate):
            rt_validate("point_plane_red.toml", shader=r"{SHADERS / 'bugs/missing_inv_pi.frag'}")

        def test_lacks(rt_validate):
            rt_validate("bumpmap_brick_sphere.toml", shader=r"{SHADERS / 'lambert.frag'}")
    """)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-rs")
    result.assert_outcomes(passed=1, failed=1, skipped=1)
    result.stdout.fnmatch_lines(["*likely: light[[]0[]]: ratio constant at pi*missing 1/pi*",
                                 "*not applicable*needs 'bump_map'*"])


def test_plugin_report_holds_a_shader_checks_in_a_report_of_their_own(
        pytester: pytest.Pytester, tmp_path: Path) -> None:
    """Found by a probe: --rt-report left shader checks out entirely (the report holds
    rt_shading's own checks), so a shader author got none of their scenes, diagnosis or
    images, and the page read "Verdict: PASS" beside a failing shader check. Each shader
    checked gets its report as `validate run --shader` writes it, in DIR/shaders/<name>/; the
    rt_shading report names them, the failure points to the shader's, and neither the
    baseline nor --rt-accept sees the shader's checks."""
    small_copy("point_plane_red", pytester.path, 32)
    bug = SHADERS / "bugs" / "missing_inv_pi.frag"
    pytester.makepyfile(f"""
        def test_model(rt_validate):
            rt_validate("point_plane_red.toml")

        def test_bug(rt_validate):
            rt_validate("point_plane_red.toml", shader=r"{bug}")
    """)
    report = tmp_path / "rep"
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--rt-report", str(report),
                                           "--rt-accept")
    result.assert_outcomes(passed=1, failed=1)
    text = result.stdout.str()
    mine = report / "shaders" / "missing_inv_pi"
    result.stdout.fnmatch_lines([f"*report: {mine / 'index.html'} (written at the end*"])
    assert f"rt_validate: report of 1 scene(s): {report / 'index.html'}" in text
    assert (f"rt_validate: report of shader missing_inv_pi.frag, 1 scene(s), FAIL: "
            f"{mine / 'index.html'}") in text
    # rt_shading's report: its own scene, its verdict, and where the shader's report is
    data = json.loads((report / "results.json").read_text())
    assert [s["name"] for s in data["scenes"]] == ["point_plane_red"]
    assert "renderer" not in data and data["summary"]["verdict"] == "pass"
    assert data["shader_reports"] == [{
        "kind": "shader", "fragment": str(bug), "vertex": None,
        "features": data["shader_reports"][0]["features"], "name": "missing_inv_pi",
        "report": "shaders/missing_inv_pi/index.html", "verdict": "fail", "scenes": 1,
        "passed": 0, "failed": 1, "too_noisy": 0, "not_applicable": 0}]
    page = (report / "index.html").read_text()
    assert 'href="shaders/missing_inv_pi/index.html">shader missing_inv_pi.frag</a>' in page
    # the shader's: as validate run --shader writes it (renderer, diagnosis, images, no
    # baseline comparison)
    shader = json.loads((mine / "results.json").read_text())
    assert shader["renderer"]["kind"] == "shader"
    assert shader["renderer"]["fragment"] == str(bug)
    assert "regression" not in shader and "shader_reports" not in shader
    assert shader["summary"]["verdict"] == "fail"
    (entry,) = shader["scenes"]
    assert entry["name"] == "point_plane_red" and entry["status"] == "fail"
    assert entry["diagnosis"][0]["bug"] == "missing_inv_pi"
    assert (mine / entry["images"]["raster_png"]).is_file()
    assert (mine / entry["images"]["reference_png"]).is_file()
    shader_page = (mine / "index.html").read_text()
    assert "<h1>shader missing_inv_pi.frag against Mitsuba 3</h1>" in shader_page
    # --rt-accept took rt_shading's scene alone
    baseline = json.loads((pytester.path / "baseline.json").read_text())
    assert list(baseline["scenes"]) == ["point_plane_red"]
    assert "accepted 1 scene(s)" in text


def test_plugin_shader_only_session_reports_twice_into_one_folder(
        pytester: pytest.Pytester, tmp_path: Path) -> None:
    """A session of shader checks alone leaves DIR/shaders/ only (no rt_shading report): the
    next session into the same --rt-report replaces it (without -n, under -n 2 each worker's
    DIR/<worker>), a session with rt_shading checks too, and a shader report of an earlier
    session does not linger; two shaders of one file name get a folder each."""
    for name in ("point_plane_red", "bumpmap_brick_sphere"):
        small_copy(name, pytester.path, 32)
    other = pytester.path / "other"
    other.mkdir()
    shutil.copy(PHONG, other / "phong.frag")
    pytester.makepyfile(test_a=f"""
        def test_phong(rt_validate):
            rt_validate("point_plane_red.toml", shader=r"{PHONG}")

        def test_other_phong(rt_validate):
            rt_validate("point_plane_red.toml", shader="other/phong.frag")

        def test_lacks(rt_validate):
            rt_validate("bumpmap_brick_sphere.toml", shader=r"{SHADERS / 'lambert.frag'}")
    """)
    report = tmp_path / "rep"
    common = ["-p", "no:cacheprovider", "--rt-report", str(report)]
    for _ in range(2):
        result = pytester.runpytest_subprocess(*common)
        result.assert_outcomes(passed=2, skipped=1)
        assert result.ret == pytest.ExitCode.OK, result.stdout.str()
        assert sorted(p.name for p in report.iterdir()) == ["shaders"]
        assert sorted(p.name for p in (report / "shaders").iterdir()) == [
            "lambert", "phong", "phong-2"]
        lacks = json.loads((report / "shaders" / "lambert" / "results.json").read_text())
        assert [s["status"] for s in lacks["scenes"]] == ["not_applicable"]
        assert lacks["summary"]["not_applicable"] == 1
        firsts = {json.loads((report / "shaders" / n / "results.json").read_text())[
            "renderer"]["fragment"] for n in ("phong", "phong-2")}
        assert firsts == {str(PHONG), str(other / "phong.frag")}
    # under -n 2, twice: each worker's folder, each replaceable the next time
    for _ in range(2):
        result = pytester.runpytest_subprocess("-n", "2", *common[:2], "--rt-report",
                                               str(tmp_path / "xrep"))
        result.assert_outcomes(passed=2, skipped=1)
        out = result.stdout.str()
        assert result.ret == pytest.ExitCode.OK, out
        written = re.findall(r"rt_validate: report of shader (\S+), \d+ scene\(s\), \S+: "
                             r"(\S+)", out)
        assert sorted(w for w, _ in written) == ["lambert.frag", "phong.frag", "phong.frag"]
        for _, page in written:
            assert Path(page).is_file()
            assert Path(page).parent.parent.parent.parent == tmp_path / "xrep"
        for worker in (tmp_path / "xrep").iterdir():
            assert sorted(p.name for p in worker.iterdir()) == ["shaders"]
    # then a session with an rt_shading check too: the folder of shader reports is replaced
    pytester.makepyfile(test_a=f"""
        def test_model(rt_validate):
            rt_validate("point_plane_red.toml")

        def test_phong(rt_validate):
            rt_validate("point_plane_red.toml", shader=r"{PHONG}")
    """)
    result = pytester.runpytest_subprocess(*common)
    result.assert_outcomes(passed=2)
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert sorted(p.name for p in (report / "shaders").iterdir()) == ["phong"]
    assert (report / "results.json").is_file()
    # and a shader-only one after it
    pytester.makepyfile(test_a=f"""
        def test_lambert(rt_validate):
            rt_validate("point_plane_red.toml", shader=r"{SHADERS / 'lambert.frag'}")
    """)
    result = pytester.runpytest_subprocess(*common)
    result.assert_outcomes(passed=1)
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert sorted(p.name for p in report.iterdir()) == ["shaders"]
    assert sorted(p.name for p in (report / "shaders").iterdir()) == ["lambert"]


def test_cli_render_with_shader_writes_the_users_frame(tmp_path: Path) -> None:
    from validate.scene import imageio

    scene_file = small_copy("point_sphere_falloff", tmp_path, 32)
    mine, model = tmp_path / "mine.exr", tmp_path / "model.exr"
    assert main(["render", str(scene_file), "--renderer", "raster", "--shader", str(PHONG),
                 "--out", str(mine)]) == 0
    assert main(["render", str(scene_file), "--renderer", "raster", "--out", str(model)]) == 0
    a, b = imageio.read_exr_rgb(mine), imageio.read_exr_rgb(model)
    # the same formula in float32 both ways (see test_user_frame_carries_the_models_coverage)
    assert np.abs(a - b).max() <= 16 * 2.0**-24 * float(b.max())
    bugged = tmp_path / "bug.exr"
    assert main(["render", str(scene_file), "--renderer", "raster", "--shader",
                 str(SHADERS / "bugs/missing_inv_pi.frag"), "--out", str(bugged)]) == 0
    lit = b.sum(-1) > 1e-3 * b.max()
    # a diffuse-only scene: the bug multiplies every lit pixel by pi exactly, up to a few float32
    # roundings (6e-8 each) on either side, far inside 1e-5
    np.testing.assert_allclose(imageio.read_exr_rgb(bugged)[lit], np.pi * b[lit], rtol=1e-5)


@pytest.mark.parametrize("scene", ["sphere_highlight", "nonuniform_scale_ellipsoid",
                                   "backfaces_two_sided"])
def test_a_black_image_is_not_diagnosed_as_the_light_reversed(scene: str, tmp_path: Path) -> None:
    # the reversed light reaches a sliver of the sphere in view: a black test was "fitted" by
    # it with residual ~ how dim that sliver is (0.09, 0.04), though nothing is lit where the
    # reference is dark; nor flatly as a feature not implemented (a probe: the one-sided model
    # of the pass lighting only back sides is black, and "fitted" the black test exactly)
    frag = tmp_path / "black.frag"
    frag.write_text("#version 330 core\n#pragma rt_features point spot directional ambient phong two_sided\n"
                    "layout(location = 0) out vec4 o;\n"
                    "void main() { o = vec4(0.0, 0.0, 0.0, 1.0); }\n")
    r = run_with(small_copy(scene, tmp_path), frag)
    assert r.status == "fail"
    assert "light_reversed" not in [d["bug"] for d in r.diagnosis], \
        [d["summary"] for d in r.diagnosis]
    for d in r.diagnosis:
        if d["bug"] == "feature_not_implemented":
            assert "or nothing is written" in d["summary"], d["summary"]


@pytest.mark.parametrize(("declaration", "use", "message"), [
    ("uniform vec4 kd;", "kd.rgb", "uniform 'kd' is declared vec4; the suite sets vec3"),
    ("uniform int kd;", "vec3(float(kd))", "uniform 'kd' is declared int; the suite sets vec3"),
    ("uniform vec3 point_intensity[8];", "point_intensity[7]",
     "uniform 'point_intensity' is declared vec3[8]; the suite sets vec3[1]"),
])
def test_a_uniform_of_another_type_names_file_line_and_types(
        declaration: str, use: str, message: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    frag = tmp_path / "typed.frag"
    frag.write_text("#version 330 core\nlayout(location = 0) out vec4 c;\n" + declaration
                    + "\nvoid main() { c = vec4(" + use + ", 1.0); }\n")
    out = tmp_path / "out"
    code = main(["run", str(small_copy("point_plane_red", tmp_path, 16)), "--shader", str(frag),
                 "--out", str(out), "--cache-dir", str(tmp_path / "cache"), "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert f"{frag}:3: " in err and message in err, err


def test_interface_check_expands_the_shaders_own_macros(tmp_path: Path) -> None:
    """A condition on a macro whose body is an expression is evaluated as that expression:
    taking it as 1 made the check read an input the compiler left out, and refuse a valid
    shader whose vertex stage (rightly) does not write it."""
    from rt_shading.user_shaders import _active_text

    src = ("#define USE_UV (HAS_DIFFUSE_MAP || HAS_NORMAL_MAP)\n#define TWICE USE_UV * 2\n"
           "#if USE_UV\nin vec2 uv;\n#endif\n#if TWICE == 2\nin vec3 t;\n#endif\n"
           "#define F(x) x\n#ifdef F\nin vec3 f;\n#endif\n")
    off = _active_text(src, {"HAS_DIFFUSE_MAP": 0, "HAS_NORMAL_MAP": 0})
    on = _active_text(src, {"HAS_DIFFUSE_MAP": 0, "HAS_NORMAL_MAP": 1})
    assert off is not None and on is not None
    assert "uv" not in off and "in vec3 t" not in off and "in vec3 f" in off
    assert "uv" in on and "in vec3 t" in on
    assert _active_text("#define A A\n#if A\nin vec3 a;\n#endif\n", {}) is None
    assert _active_text("#define G(x) x\n#if G(1)\nin vec3 g;\n#endif\n", {}) is None


def test_comments_on_or_around_the_features_pragma_are_not_features(tmp_path: Path) -> None:
    frag = tmp_path / "f.frag"
    frag.write_text("/*\n#pragma rt_features normal_map\n*/\n"
                    "#pragma rt_features point, blinn /* what it does */ // and more\n"
                    "layout(location = 0) out vec4 c;\nvoid main() { c = vec4(0.0); }\n")
    assert load_user_shader(frag).features == {"point", "blinn"}


def test_a_byte_order_mark_is_not_part_of_the_shader(tmp_path: Path) -> None:
    frag = tmp_path / "bom.frag"
    frag.write_bytes(b"\xef\xbb\xbf#version 330 core\r\nlayout(location = 0) out vec4 c;\r\n"
                     b"void main() { c = vec4(0.0); }\r\n")
    check_compiles(load_user_shader(frag))


def test_two_outputs_without_layout_locations_are_refused(tmp_path: Path) -> None:
    """The linker assigns the locations of outputs without a layout: which one the suite reads
    is the driver's choice (Mesa put the first declared, a debug colour, at 0)."""
    frag = tmp_path / "two.frag"
    frag.write_text("out vec4 debug_colour;\nout vec4 radiance;\n"
                    "void main() { debug_colour = vec4(1.0); radiance = vec4(0.0); }\n")
    with pytest.raises(UserShaderError, match=r"two\.frag: it declares 2 outputs, not all"):
        check_compiles(load_user_shader(frag))
    frag.write_text("layout(location = 1) out vec4 debug_colour;\nout vec4 radiance;\n"
                    "void main() { debug_colour = vec4(1.0); radiance = vec4(0.0); }\n")
    with pytest.raises(UserShaderError, match="not all with a layout location"):
        check_compiles(load_user_shader(frag))


def test_lobe_findings_fit_the_one_specular_material_beside_a_diffuse_one(
        tmp_path: Path) -> None:
    """A glossy ball on a diffuse floor: the lobe is fitted over the ball alone (the floor
    has none), so the n.l in the lobe is found there too."""
    bug = tmp_path / "spec_cos.frag"
    source = (SHADERS / "bugs" / "specular_times_cos.frag").read_text()
    bug.write_text(source)
    r = run_with(small_copy("mixed_lights_sphere_on_plane", tmp_path, 256), bug)
    assert r.status == "fail"
    assert r.diagnosis and r.diagnosis[0]["bug"] == "specular_times_cos", r.diagnosis


@pytest.mark.parametrize(("declaration", "use", "initialized"), [
    ("uniform float exposure;", "vec3(exposure)", "uniform float exposure = 1.0;"),
    ("uniform vec3 camera_pos;", "camera_pos", "uniform vec3 camera_pos = vec3(0.5);"),
    ("uniform sampler2D albedo;", "texture(albedo, vec2(0.5)).rgb", None),  # unbound
])
def test_a_uniform_the_suite_never_sets_is_refused_naming_file_and_line(
        declaration: str, use: str, initialized: str | None, tmp_path: Path) -> None:
    """Found by a probe: such a uniform read 0 in every pass, the scene failed black and
    nothing said why. With an initializer it is a constant, and accepted."""
    frag = tmp_path / "unset.frag"
    head = "#version 330 core\nlayout(location = 0) out vec4 c;\n"
    body = "\nvoid main() { c = vec4(" + use + ", 1.0); }\n"
    frag.write_text(head + declaration + body)
    with pytest.raises(UserShaderError, match=r"unset\.frag:3: uniform '\w+' is not one the "
                                              "suite sets"):
        check_compiles(load_user_shader(frag))
    if initialized is not None:
        frag.write_text(head + initialized + body)
        check_compiles(load_user_shader(frag))


def test_the_interface_uniforms_are_what_the_renderer_sets(tmp_path: Path) -> None:
    """INTERFACE_UNIFORMS (what a user shader may declare) holds every uniform and sampler the
    renderer sets for a user draw over every shipped scene, and nothing it never sets."""
    import dataclasses

    import rt_shading
    import rt_shading.renderer as renderer
    import rt_shading.user_shaders as user_shaders

    seen: set[str] = set()
    check, parts = user_shaders.check_uniforms, user_shaders.draw_parts

    def spy_check(shader, program, uniforms):  # type: ignore[no-untyped-def]
        seen.update(uniforms)
        return check(shader, program, uniforms)

    def spy_parts(*args, **kwargs):  # type: ignore[no-untyped-def]
        result = parts(*args, **kwargs)
        seen.update(name for name, _ in result[4])
        return result

    shader = load_user_shader(SHADERS / "phong.frag")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(renderer, "check_uniforms", spy_check)
        mp.setattr(renderer, "draw_parts", spy_parts)
        for path in sorted((ROOT / "reference_scenes").glob("*.toml")):
            scene = load_scene(path)
            scene = dataclasses.replace(scene, render=dataclasses.replace(
                scene.render, width=8, height=8, ssaa=1))
            rt_shading.render(scene, rt_shading.RenderOptions(user_shader=shader))
    assert seen == set(user_shaders.INTERFACE_UNIFORMS)


def test_extension_directives_after_the_version_line_compile(tmp_path: Path) -> None:
    """``#version 330 core`` then ``#extension`` lines is valid GLSL; the interface's helpers
    come before the user's text, so left in place the directives were "not allowed in the
    middle of a shader". They move in front of the helpers, and their errors keep their line."""
    frag = tmp_path / "ext.frag"
    body = "out vec4 o;\nvoid main() {\n    o = vec4(RT_PI);\n}\n"
    frag.write_text("#version 330 core\n// engine prelude\n"
                    "#extension GL_ARB_separate_shader_objects : enable\n"
                    "#define MY_ONE 1\n#extension GL_ARB_shading_language_420pack : enable\n"
                    + body)
    vert = tmp_path / "ext.vert"
    vert.write_text("#version 330 core\n#extension GL_ARB_separate_shader_objects : enable\n"
                    "in vec3 in_position;\nuniform mat4 clip_from_world;\n"
                    "void main() { gl_Position = clip_from_world * vec4(in_position, 1.0); }\n")
    check_compiles(load_user_shader(frag, vert))
    frag.write_text("#version 330 core\n\n#extension GL_NO_such_thing : require\n" + body)
    with pytest.raises(UserShaderError, match=rf"{re.escape(str(frag))}:3:\d+: error"):
        check_compiles(load_user_shader(frag, vert))


@pytest.mark.parametrize("block", [
    "layout(std140) uniform Material { vec4 tint; float exposure; };",
    "uniform Lights { vec3 point_position_world[1]; vec3 point_intensity[1]; } lights;",
])
def test_a_uniform_block_names_file_and_line(block: str, tmp_path: Path) -> None:
    """The suite binds no buffer to a uniform block: its members (the interface's own names
    inside one too) read 0 in every pass, a black frame with no word of why."""
    frag = tmp_path / "ubo.frag"
    use = "tint * exposure" if "tint" in block else "vec4(lights.point_intensity[0], 1.0)"
    frag.write_text("#version 330 core\nlayout(location = 0) out vec4 c;\n\n" + block
                    + "\nvoid main() { c = " + use + "; }\n")
    with pytest.raises(UserShaderError, match=rf"{re.escape(str(frag))}:4: uniform block"):
        check_compiles(load_user_shader(frag))


@pytest.mark.parametrize(("old", "new", "scene", "bug", "fitted"), [
    # vec3 l = light - p, not normalised: on a plane under a point light r = h / cos, and the
    # missing cosine fitted as well at the factor h (1.2), which that bug does not have
    ("d * inversesqrt(r2), v, kd_eff", "d, v, kd_eff", "point_plane_red",
     "light_not_normalised", {"exponent_of_r": 1.0, "factor": 1.0}),
    ("d * inversesqrt(r2), v, kd_eff", "d, v, kd_eff", "point_sphere_falloff",
     "light_not_normalised", {"exponent_of_r": 1.0, "factor": 1.0}),
    # an engine's attenuation 1 / (1 + r^2): read as a constant factor (ratio 0.74) before
    ("point_intensity[i] / r2", "point_intensity[i] / (1.0 + r2)", "point_plane_red",
     "attenuation_polynomial", {"kc": 1.0, "kq": 1.0}),
    ("point_intensity[i] / r2", "point_intensity[i] / (1.0 + r2)", "point_sphere_falloff",
     "attenuation_polynomial", {"kc": 1.0, "kq": 1.0}),
])
def test_falloff_and_light_vector_ports_are_diagnosed_by_name(
        old: str, new: str, scene: str, bug: str, fitted: dict[str, float],
        tmp_path: Path) -> None:
    r = run_port(old, new, scene, tmp_path)
    assert r.status == "fail", r.error
    found = [d["bug"] for d in r.diagnosis]
    assert found and found[0] == bug, [d["summary"] for d in r.diagnosis]
    assert "missing_cosine" not in found and "constant_factor" != found[0]
    for key, value in fitted.items():
        assert r.diagnosis[0]["parameters"][key] == pytest.approx(value, rel=0.06), key


SRGB_ENCODED_TEXEL = (
    "{ vec3 c = clamp(texture(diffuse_map, v_uv * uv_scale).rgb, 0.0, 1.0); "
    "kd_eff *= mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c)); }")


@pytest.mark.parametrize(("old", "new", "scene", "bug"), [
    # GLSL's reflect takes the incident direction: reflect(l, n) is -r, a highlight at the rim
    # where the light is near the camera (on sphere_highlight -r.v stays below 0 in view: the
    # test is the model without its highlight, which names no bug, and nothing is reported)
    ("dot(reflect(-l, n), v)", "dot(reflect(l, n), v)", "phong_shininess_ladder",
     "phong_reflect_sign"),
    ("dot(reflect(-l, n), v)", "dot(reflect(l, n), v)", "cube_point_phong", "phong_reflect_sign"),
    # a view-space habit: v = normalize(-p) with p in world space. Two spheres beside the origin
    # (around it, as sphere_highlight's, the bug's model is black: nothing tells it apart)
    ("normalize(camera_position_world - v_position_world)", "normalize(-v_position_world)",
     "lecture_materials", "view_from_origin"),
    # the spot's angle in degrees against the cutoff in radians, and the cutoff taken as degrees
    ("(spot_cutoff_rad[i] - rt_acos(cos_theta))",
     "(spot_cutoff_rad[i] - degrees(rt_acos(cos_theta)))", "spot_plane_cone", "spot_angle_units"),
    ("(spot_cutoff_rad[i] - rt_acos(cos_theta))",
     "(radians(spot_cutoff_rad[i]) - rt_acos(cos_theta))", "spot_plane_cone", "spot_angle_units"),
    # the uv convention: v = 0 at the image's bottom (the flip before uv_scale)
    ("kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;",
     "kd_eff *= texture(diffuse_map, vec2(v_uv.x, 1.0 - v_uv.y) * uv_scale).rgb;",
     "texture_sphere_point_spot", "texture_v_flipped"),
    ("kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;",
     "kd_eff *= texture(diffuse_map, vec2(v_uv.x, 1.0 - v_uv.y) * uv_scale).rgb;",
     "texture_plane_point_nearest", "texture_v_flipped"),
    # a linear texel decoded again: read as a constant factor 0.39 before
    ("kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;",
     "kd_eff *= pow(texture(diffuse_map, v_uv * uv_scale).rgb, vec3(2.2));",
     "texture_sphere_point_spot", "diffuse_map_decoded_twice"),
    # a PNG's display values used as linear albedo (what a program reading the file itself
    # does when it forgets the decode): the shader's decoded texel encoded again, exact for
    # nearest lookups, within the bilinear weights' mixing of encoded values otherwise
    ("kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;", SRGB_ENCODED_TEXEL,
     "texture_plane_point_nearest", "diffuse_map_not_decoded"),
    ("kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;", SRGB_ENCODED_TEXEL,
     "texture_plane_spot_bilinear", "diffuse_map_not_decoded"),
    ("2.0 * texture(normal_map, v_uv * uv_scale).rgb - 1.0",
     "texture(normal_map, v_uv * uv_scale).rgb", "normalmap_brick_sphere",
     "normal_map_not_decoded"),
    ("normalize(l + v)", "(l + v)", "directional_sphere_blinn", "half_vector_not_normalised"),
    # at shininess 100 and 1000 (n.(l + v))^n overflows float32: the NaN / Inf finding says so
    ("normalize(l + v)", "(l + v)", "blinn_shininess_ladder", "non_finite"),
])
def test_porting_bugs_are_diagnosed_by_name(old: str, new: str, scene: str, bug: str,
                                            tmp_path: Path) -> None:
    r = run_port(old, new, scene, tmp_path)
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == bug, [d["summary"] for d in r.diagnosis]
    assert first["likely_bug"] == BUGS[bug][1]
    assert first["residual"] <= 0.5 * first["baseline_residual"]
    if bug == "non_finite":
        share = first["parameters"]["share_where_unnormalised_half_vector_pow_overflows"]
        assert share >= 0.9, first["summary"]
    if bug == "spot_angle_units":
        assert "degrees" in first["parameters"]["best_ramp"]


@pytest.mark.parametrize("scene", ["nonuniform_scale_ellipsoid", "hard_extreme_scale"])
def test_vertex_normals_normalised_only_after_interpolation_are_diagnosed(
        scene: str, tmp_path: Path) -> None:
    """The vertex stage's normal left at its length after the inverse transpose (normalised
    only per pixel): under a non-uniform scale the vertices' weights in the interpolation
    change, a small error (rel_mae 7e-4 on the ellipsoid) that no finding named."""
    old = "v_normal_world = unit_or_zero(world_normal_from_object * in_normal);"
    source = (ROOT / "rt_shading" / "shaders" / "user.vert").read_text()
    assert old in source
    vert = tmp_path / "port.vert"
    vert.write_text(source.replace(old, "v_normal_world = world_normal_from_object * in_normal;"))
    r = run_with(small_copy(scene, tmp_path), PHONG, vert)
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == "vertex_normal_not_normalised", [d["summary"] for d in r.diagnosis]
    assert first["residual"] <= 0.1 * first["baseline_residual"]


def test_attenuation_polynomial_not_named_for_a_constant_ratio():
    """A constant ratio (no 1/pi) with some scatter: the attenuation polynomial's three free
    constants fit it a little closer (a misfire seen on real_vase_spot with missing_inv_pi);
    it is named only where it explains what the constant leaves. A true attenuation still is."""
    import math
    from types import SimpleNamespace

    import numpy as np

    from validate.judge.findings_lighting import _ratio_findings

    rng = np.random.default_rng(1)
    r = np.linspace(0.6, 2.4, 400)
    cos = np.full_like(r, 0.7)
    scatter = 0.03 * rng.standard_normal(r.size) + 0.02 * np.sin(7 * r)
    names = [f.bug for f in _ratio_findings("light[0]", math.log(math.pi) + scatter,
                                            SimpleNamespace(r=r), cos)]
    assert "missing_inv_pi" in names and "attenuation_polynomial" not in names, names
    lq = np.log(r**2 / (1.0 + 0.7 * r + 0.4 * r**2))
    names = [f.bug for f in _ratio_findings("light[0]", lq, SimpleNamespace(r=r), cos)]
    assert "attenuation_polynomial" in names, names


def test_a_smooth_darkening_is_not_called_holes(tmp_path: Path) -> None:
    """Found by a probe: the unclamped-lobe bug (a negative lobe darkening the highlight's rim
    smoothly) on a 64-pixel copy of hard_shininess_extremes got `holes` as its only finding:
    nearly every pixel of a small mesh is near a triangle edge, and the model rounds T / R to
    whole samples. A hole pixel's k^2 T / R must lie near a whole count."""
    r = run_with(small_copy("hard_shininess_extremes", tmp_path, 64),
                 SHADERS / "bugs" / "unclamped_lobe.frag")
    assert r.status == "fail"
    assert "holes" not in [d["bug"] for d in r.diagnosis], [d["summary"] for d in r.diagnosis]




def test_a_missing_cosine_and_an_unnormalised_light_on_a_plane_1_m_below_are_alike(
        tmp_path: Path) -> None:
    """Found by a probe: the falloff 1 / r (point lights only) on normalized_blinn_plane, whose
    light[0] is 1 m above the plane: r = 1 / cos there, and missing_cosine (named first) and
    light_not_normalised fitted at the same residual, each at the factor 1, neither saying
    the other fits alike."""
    r = run_port("point_intensity[i] / r2", "point_intensity[i] / sqrt(r2)",
                 "normalized_blinn_plane", tmp_path)
    assert r.status == "fail"
    on_0 = {d["bug"]: d for d in r.diagnosis if d["pass"] == "light[0]"}
    assert on_0["missing_cosine"]["parameters"]["fits_alike"] == "light_not_normalised"
    assert on_0["light_not_normalised"]["parameters"]["fits_alike"] == "missing_cosine"
    # light[1] is 1.2 m above it: the missing cosine's factor 1.2 rules it out there
    on_1 = {d["bug"]: d for d in r.diagnosis if d["pass"] == "light[1]"}
    assert "missing_cosine" not in on_1 and "fits_alike" not in on_1["light_not_normalised"][
        "parameters"]

# a term that breaks at grazing incidence only: sqrt(n.l - 0.01) / sqrt(n.l - 0.01) where
# n.l < 0.01 (NaN on any driver: 0 / 0 where sqrt of a negative is 0, NaN / NaN elsewhere)
GRAZING_NAN = ("vec3 f_cos = kd_eff * (n_dot_l / PI);",
               "float g = sqrt(n_dot_l - 1e-2) / sqrt(n_dot_l - 1e-2);\n"
               "    vec3 f_cos = kd_eff * (n_dot_l / PI) * (n_dot_l < 1e-2 ? g : 1.0);")


# hard_grazing_light: every lit pixel has n.l < 0.01, all of the lobe's region breaks as for an
# unclamped lobe, and the median n.l alone tells the two apart
# point_sphere_falloff: no highlight (no lobe to locate), the terminator in view
@pytest.mark.parametrize(("scene", "share_below"), [("sphere_highlight", 0.5),
                                                    ("hard_grazing_light", 1.01),
                                                    ("point_sphere_falloff", None)])
def test_a_nan_at_grazing_incidence_is_located_there(scene: str, share_below: float | None,
                                                     tmp_path: Path) -> None:
    """Found by a probe: a NaN of the diffuse term where the light grazes (0 < n.l < 0.01) got
    share_where_lobe_base_le_0 = 1 as its only location, which points at an unclamped lobe: a
    light near the horizon has r.v <= 0 under nearly all it lights. The finding now says how
    much of that region is broken (all of it for an unclamped lobe) and the median n.l of
    the broken pixels."""
    r = run_port(*GRAZING_NAN, scene, tmp_path)
    assert r.status == "fail"
    first = r.diagnosis[0]
    assert first["bug"] == "non_finite", [d["summary"] for d in r.diagnosis]
    assert first["parameters"]["median_n_dot_l_where_nonfinite"] < 0.05
    if share_below is not None:
        assert first["parameters"]["share_of_lit_lobe_base_le_0_nonfinite"] < share_below


def test_an_unclamped_lobe_breaks_all_of_its_region(tmp_path: Path) -> None:
    r = run_with(small_copy("sphere_highlight", tmp_path), SHADERS / "bugs" / "unclamped_lobe.frag")
    first = r.diagnosis[0]
    assert first["bug"] == "non_finite"
    assert first["parameters"]["share_of_lit_lobe_base_le_0_nonfinite"] > 0.9
    # across the lit part of the sphere where r.v <= 0 (0.28 here), far from grazing
    assert first["parameters"]["median_n_dot_l_where_nonfinite"] > 0.1

BLOCK_VERT = """#version 330 core
in vec3 in_position;
in vec3 in_normal;
uniform mat4 world_from_object;
uniform mat3 world_normal_from_object;
uniform mat4 clip_from_world;
out VS_OUT {{
    vec3 position;
    {normal_type} normal;
}} vs_out;
void main() {{
    vec4 p = world_from_object * vec4(in_position, 1.0);
    vs_out.position = p.xyz;
    {normal_write}
    gl_Position = clip_from_world * p;
}}
"""
BLOCK_FRAG = """#version 330 core
in VS_OUT {
    vec3 position;
    vec3 normal;
} fs_in;
uniform vec3 kd;
layout(location = 0) out vec4 o;
void main() {
    o = vec4(kd * max(normalize(fs_in.normal).y, 0.0) + 0.0 * fs_in.position, 1.0);
}
"""


@pytest.mark.parametrize(("normal_type", "normal_write", "message"), [
    ("vec3", "vs_out.normal = world_normal_from_object * in_normal;", None),
    # a probe: the block was not checked at all, and Mesa reads the unwritten member as 0
    # (black, NaN where it is normalised: diagnosed as an unguarded pow)
    ("vec3", "", "{frag}:4: the fragment shader reads 'normal' of interface block 'VS_OUT', "
                 "which {vert}:9 declares but never writes"),
    # the linker's log names the block, no line: "definitions of interface block `VS_OUT'
    # do not match"
    ("vec4", "vs_out.normal = vec4(in_normal, 0.0);", "{vert}:7: 'VS_OUT' is declared here"),
])
def test_interface_blocks_are_checked_like_plain_varyings(
        normal_type: str, normal_write: str, message: str | None, tmp_path: Path) -> None:
    vert, frag = tmp_path / "block.vert", tmp_path / "block.frag"
    vert.write_text(BLOCK_VERT.format(normal_type=normal_type, normal_write=normal_write))
    frag.write_text(BLOCK_FRAG)
    shader = load_user_shader(frag, vert)
    if message is None:
        check_compiles(shader)
        return
    with pytest.raises(UserShaderError) as err:
        check_compiles(shader)
    assert message.format(frag=frag, vert=vert) in str(err.value), str(err.value)
    if normal_type == "vec4":
        assert f"{frag}:2: 'VS_OUT' is declared here" in str(err.value), str(err.value)


def test_an_hdr_output_clamped_to_one_is_not_diagnosed_as_srgb(tmp_path: Path) -> None:
    # a probe: every pixel fitted lies above 1 on hard_hdr_bright, where the clipped sRGB curve
    # and a plain clamp are both 1: "srgb_encoded, residual 0" was named for a clamp
    r = run_port("out_radiance = vec4(radiance, 1.0);",
                 "out_radiance = vec4(clamp(radiance, 0.0, 1.0), 1.0);", "hard_hdr_bright",
                 tmp_path)
    assert r.status == "fail"
    found = [d["bug"] for d in r.diagnosis]
    assert found and found[0] == "output_clamped", [d["summary"] for d in r.diagnosis]
    assert "srgb_encoded" not in found
    # a gamma-encoded output on the same scene is still named as such
    (tmp_path / "gamma").mkdir()
    r = run_with(small_copy("hard_hdr_bright", tmp_path / "gamma"),
                 SHADERS / "bugs/srgb_output.frag")
    assert [d["bug"] for d in r.diagnosis][:1] == ["srgb_encoded"], \
        [d["summary"] for d in r.diagnosis]


@pytest.mark.parametrize("scene", ["ambient_sphere", "mixed_lights_sphere_on_plane"])
def test_the_ambient_term_added_twice_is_a_constant_factor(scene: str, tmp_path: Path) -> None:
    # a probe: the ambient pass failed at a ratio of exactly 2 with no finding (the ratio fits
    # ran for the light passes only)
    r = run_port("radiance += ka * ambient_radiance;",
                 "radiance += ka * ambient_radiance;\n        radiance += ka * ambient_radiance;",
                 scene, tmp_path)
    assert r.status == "fail"
    first = r.diagnosis[0] if r.diagnosis else {}
    assert (first.get("bug"), first.get("pass")) == ("constant_factor", "ambient"), \
        [d["summary"] for d in r.diagnosis]
    assert first["parameters"]["ratio"] == pytest.approx(2.0, rel=1e-3)


# Scenes of the probe for the findings below (no reference scene has them): a spot whose
# backward cone meets a ceiling, and a one-sided card seen from its back (black, occluding) in
# front of a lit wall
SPOT_FLOOR_CEILING = """name = "spot_floor_ceiling"
[render]
width = 64
height = 64
ssaa = 2
[camera]
position = [0.0, 1.0, 3.5]
target = [0.0, 1.0, 0.0]
fov = 70.0
[[lights]]
type = "spot"
position = [0.0, 1.0, 0.0]
target = [0.3, 0.0, 0.0]
intensity = 5.0
cutoff_angle = 40.0
beam_width = 30.0
[materials.floor]
kd = 0.7
ks = 0.2
shininess = 20.0
[materials.ceiling]
kd = [0.6, 0.7, 0.8]
[[objects]]
shape = "plane"
material = "floor"
scale = 4.0
[[objects]]
shape = "plane"
material = "ceiling"
position = [0.0, 2.0, 0.0]
rotation = [180.0, 0.0, 0.0]
scale = 4.0
[expect]
shadow = "absent"
"""
BACKFACE_BEFORE_WALL = """name = "backface_before_wall"
[render]
width = 64
height = 64
ssaa = 2
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
fov = 50.0
[[lights]]
type = "point"
position = [0.5, 0.8, 2.0]
intensity = 4.0
[[lights]]
type = "ambient"
radiance = 0.1
[materials.wall]
ka = 0.5
kd = [0.7, 0.6, 0.5]
ks = 0.2
shininess = 10.0
[materials.card]
ka = 0.5
kd = [0.2, 0.6, 0.7]
[[objects]]
shape = "plane"
material = "wall"
position = [0.0, 0.0, -1.0]
rotation = [90.0, 0.0, 0.0]
scale = 4.0
[[objects]]
shape = "plane"
material = "card"
position = [0.0, 0.0, 0.5]
rotation = [-80.0, 20.0, 0.0]
scale = 1.0
[expect]
shadow = "absent"
ambient_occlusion = "ignore"
"""
PROBE_SCENES = {"spot_floor_ceiling": SPOT_FLOOR_CEILING,
                "backface_before_wall": BACKFACE_BEFORE_WALL}


def scene_copy(name: str, folder: Path) -> Path:
    """A reference scene at 64 x 64, or one of PROBE_SCENES."""
    if name in PROBE_SCENES:
        out = folder / f"{name}.toml"
        out.write_text(PROBE_SCENES[name])
        return out
    return small_copy(name, folder)


SPOT_AXIS = ("float cos_theta = dot(-l, spot_axis_world[i]);",
             "float cos_theta = dot(l, spot_axis_world[i]);")
VIEW_REVERSED = ("vec3 v = normalize(camera_position_world - v_position_world);",
                 "vec3 v = normalize(v_position_world - camera_position_world);")
DISCARD = ("    vec3 radiance = vec3(0.0);\n    if (dot(n, v) > 0.0) {",
           "    vec3 radiance = vec3(0.0);\n    if (dot(n, v) <= 0.0) discard;\n    {")
NO_VIEW_GATE = ("    if (dot(n, v) > 0.0) {", "    {")
SPEC = "f_cos += ks * (specular_norm * lobe);"
REFLECT_SIGN = ("dot(reflect(-l, n), v)", "dot(reflect(l, n), v)")


@pytest.mark.parametrize(("edit", "scene", "bug", "params"), [
    # (a) the cone test with the axis' sign flipped: the cone points back from the light. On a
    # scene where it meets something (the ceiling) the model fits; where it meets nothing in
    # view the pass is black, and the finding says a spot not added fits alike (no finding
    # before: on gold_sphere_spot, spot_plane_cone and mixed_lights_sphere_on_plane alike)
    (SPOT_AXIS, "spot_floor_ceiling", "spot_axis_reversed", {"cone_test": "dot(l, axis)"}),
    (SPOT_AXIS, "gold_sphere_spot", "spot_axis_reversed", {"test": "not added at all"}),
    (SPOT_AXIS, "mixed_lights_sphere_on_plane", "spot_axis_reversed", {"test": "black"}),
    # (b) v = p - eye: the n.v test keeps the one-sided card's back (ambient pass: exactly its
    # ka La); a scene whose surfaces all face the camera is black, and said to be
    (VIEW_REVERSED, "backface_before_wall", "view_reversed", {"v": "p - eye"}),
    (VIEW_REVERSED, "backfaces_two_sided", "view_reversed", {"v": "p - eye"}),
    (VIEW_REVERSED, "sphere_highlight", "view_reversed", {"test": "nothing is written"}),
    # (c) discard where n.v <= 0: the wall shows through the card's back (the light pass: not
    # the card's own shading); with the n.v test left out it is the card's own shading
    (DISCARD, "backface_before_wall", "back_facing_not_black", {"shows": "discarded"}),
    (NO_VIEW_GATE, "backface_before_wall", "back_facing_not_black",
     {"shows": "without the n.v > 0 test"}),
    # (d) a constant factor in the specular term alone, the slip it matches named
    ((SPEC, "f_cos += 2.0 * ks * (specular_norm * lobe);"), "sphere_highlight",
     "specular_factor", {"scale": 2.0, "matches": "ks doubled"}),
    ((SPEC, "f_cos += 2.0 * ks * (specular_norm * lobe);"), "directional_sphere_blinn",
     "specular_factor", {"scale": 2.0, "matches": "ks doubled"}),
    ((SPEC, "f_cos += ks * ((shininess + 2.0) / (2.0 * PI) * lobe);"), "sphere_highlight",
     "specular_factor", {"scale": 51.0, "matches": "(n + 2) / (2 pi) applied"}),
    ((SPEC, "f_cos += ks * lobe;"), "directional_sphere_blinn", "specular_factor",
     {"scale": math.pi, "matches": "S (specular_norm) left out"}),
    ((SPEC, "f_cos += ks * lobe;"), "normalized_blinn_plane", "specular_factor",
     {"matches": "S (specular_norm) left out"}),
    # (e) reflect(l, n) where -r.v stays below 0 in view: no highlight at all (no finding
    # before), the reflect sign named beside the specular term not added
    (REFLECT_SIGN, "sphere_highlight", "specular_factor", {"matches": "reflect(l, n)"}),
    (REFLECT_SIGN, "gold_sphere_spot", "specular_factor", {"matches": "reflect(l, n)"}),
])
def test_probe_bugs_without_a_finding_before_are_named(
        edit: tuple[str, str], scene: str, bug: str, params: dict[str, Any],
        tmp_path: Path) -> None:
    source = PHONG.read_text()
    assert source.count(edit[0]) == 1
    frag = tmp_path / "port.frag"
    frag.write_text(source.replace(*edit))
    r = run_with(scene_copy(scene, tmp_path), frag)
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    found = [d for d in r.diagnosis if d["bug"] == bug]
    assert found and found[0]["score"] <= first["score"], [d["summary"] for d in r.diagnosis]
    f = found[0]
    assert f["likely_bug"] == BUGS[bug][1]
    assert f["residual"] <= 0.5 * f["baseline_residual"]
    for key, value in params.items():
        if isinstance(value, str):
            assert value in f["parameters"][key], f["summary"]
        else:
            assert f["parameters"][key] == pytest.approx(value, rel=0.01), f["summary"]
    if bug == "specular_factor":  # the diffuse term is right: nothing about it, nor the lobe
        assert not {"constant_factor", "wrong_exponent", "phong_blinn_swapped",
                    "output_clamped", "srgb_encoded"} & {d["bug"] for d in r.diagnosis}, \
            [d["summary"] for d in r.diagnosis]


@pytest.mark.parametrize("scene", [*sorted(PROBE_SCENES), "normalized_blinn_plane",
                                   "directional_sphere_blinn", "gold_sphere_spot"])
def test_correct_shader_gets_none_of_the_probe_findings(scene: str, tmp_path: Path) -> None:
    r = run_with(scene_copy(scene, tmp_path), PHONG)
    assert r.status == "pass", r.verdict.reasons
    every_pass_fails = SimpleNamespace(rel_mae=0.0, max_rel=0.0)
    assert diagnose(r.scene, r.passes, r.interior, every_pass_fails) == []


# -- a falloff exponent slightly off, uv_scale ignored, two-sided back sides, holes ---------
FALLOFF = ("point_intensity[i] / r2", "point_intensity[i] * pow(r2, -{e})")
DIFFUSE_LOOKUP = "kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;"


@pytest.mark.parametrize(("half_exponent", "scene", "exponent_of_r"), [
    # I / r^2.05 and I / r^1.9: read as constant_factor before (ratio 0.97 / 1.06 on the plane,
    # 0.94 / 1.14 on lecture_materials), p = 2 - the shader's exponent
    ("1.025", "point_plane_red", -0.05), ("0.95", "point_plane_red", 0.1),
    ("1.025", "point_sphere_falloff", -0.05), ("0.95", "lecture_materials", 0.1),
    # a spot on a sphere: r varies by 10 % over the lit pixels, still enough for p = 0.05
    ("1.025", "gold_sphere_spot", -0.05)])
def test_a_falloff_exponent_slightly_off_is_named_with_its_exponent(
        half_exponent: str, scene: str, exponent_of_r: float, tmp_path: Path) -> None:
    source = PHONG.read_text()
    frag = tmp_path / "port.frag"
    frag.write_text(source.replace("/ r2", f"* pow(r2, -{half_exponent})"))
    r = run_with(small_copy(scene, tmp_path), frag)
    assert r.status == "fail", r.error
    found = [d["bug"] for d in r.diagnosis]
    assert found[:1] == ["falloff_exponent"], [d["summary"] for d in r.diagnosis]
    assert "constant_factor" not in found, [d["summary"] for d in r.diagnosis]
    first = r.diagnosis[0]
    assert first["likely_bug"] == BUGS["falloff_exponent"][1]
    assert first["residual"] <= 0.5 * first["baseline_residual"]
    # pixel-mean geometry: within 0.003 of the shader's p; the bug keeps the light's intensity
    assert first["parameters"]["exponent_of_r"] == pytest.approx(exponent_of_r, abs=3e-3)
    assert first["parameters"]["factor"] == pytest.approx(1.0, abs=5e-3)


@pytest.mark.parametrize("scene", ["gold_sphere_spot", "hard_point_light_far"])
def test_a_falloff_exponent_r_cannot_resolve_is_a_constant_said_to_be_either(
        scene: str, tmp_path: Path) -> None:
    # r varies too little over the lit pixels (2.5 to 2.74 m; 9.69 to 9.70 km) for the exponent
    # 2.02 (2.05 far away) to show: a constant ratio, and the finding says it may be the falloff
    half = "1.01" if scene == "gold_sphere_spot" else "1.025"
    frag = tmp_path / "port.frag"
    frag.write_text(PHONG.read_text().replace("/ r2", f"* pow(r2, -{half})"))
    r = run_with(small_copy(scene, tmp_path), frag)
    assert r.status == "fail"
    found = [d["bug"] for d in r.diagnosis]
    assert found[:1] == ["constant_factor"] and "falloff_exponent" not in found, \
        [d["summary"] for d in r.diagnosis]
    exponent = "2.02" if scene == "gold_sphere_spot" else "2.05"
    assert f"1 / r^{exponent}" in r.diagnosis[0]["parameters"]["or_falloff"]
    assert "to tell a constant from a falloff exponent" in r.diagnosis[0]["parameters"]["or_falloff"]


@pytest.mark.parametrize(("scene", "new", "lookup"), [
    # texture(map, v_uv): the map repeats at the wrong rate (no finding before)
    ("texture_sphere_point_spot", "kd_eff *= texture(diffuse_map, v_uv).rgb;", "ignored"),
    ("checker_plane_fine", "kd_eff *= texture(diffuse_map, v_uv).rgb;", "ignored"),
    ("texture_plane_spot_bilinear", "kd_eff *= texture(diffuse_map, v_uv).rgb;", "ignored"),
    ("texture_plane_spot_bilinear",
     "kd_eff *= texture(diffuse_map, v_uv * uv_scale * uv_scale).rgb;", "applied twice"),
])
def test_uv_scale_ignored_in_the_lookup_is_named(scene: str, new: str, lookup: str,
                                                 tmp_path: Path) -> None:
    r = run_port(DIFFUSE_LOOKUP, new, scene, tmp_path)
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == "uv_scale_ignored", [d["summary"] for d in r.diagnosis]
    assert lookup in first["parameters"]["lookup"]
    # rt_shading's model re-rendered: the bug's image to round-off
    assert first["residual"] <= 0.1 * first["baseline_residual"]
    assert {d["bug"] for d in r.diagnosis} == {"uv_scale_ignored"}, \
        [d["summary"] for d in r.diagnosis]


def test_uv_scale_ignored_in_the_normal_map_lookup_is_named(tmp_path: Path) -> None:
    r = run_port("texture(normal_map, v_uv * uv_scale)", "texture(normal_map, v_uv)",
                 "normalmap_brick_sphere", tmp_path)
    assert r.status == "fail"
    assert [d["bug"] for d in r.diagnosis][:1] == ["uv_scale_ignored"], \
        [d["summary"] for d in r.diagnosis]


def test_the_models_shade_a_two_sided_back_side_with_the_flipped_normal(tmp_path: Path) -> None:
    """The diagnosis's geometry turns the normal toward the viewer on two-sided materials, as
    the model does: the delta models were black on a two-sided back side (pass_model's n.v
    test), so a bug there was fitted against the wrong model or not at all."""
    from validate.judge.pixel_geometry import geometry, light_field, pass_model

    scene = load_scene(small_copy("backfaces_two_sided", tmp_path))
    g = geometry(scene)
    two = g.ids == 2  # objects[1], the two-sided plane, seen from its back
    assert two.sum() > 100
    nv = np.einsum("...i,...i", g.normal, g.view)
    assert (nv[two & (g.normal_agreement > 0)] > 0).all()
    r = run_with(small_copy("backfaces_two_sided", tmp_path), PHONG)
    ref = np.asarray(r.passes["light[0]"].reference.rgb, np.float64)
    model = pass_model(scene, g, light_field(scene, 0, g), g.normal)
    inside = two & r.interior & (g.normal_agreement > 0)
    np.testing.assert_allclose(model[inside], ref[inside], rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize(("fragment", "bug"), [
    ("bugs/missing_inv_pi.frag", "missing_inv_pi"),  # named before too (a constant ratio)
    ("bugs/missing_cosine.frag", "missing_cosine"),  # constant_factor 1.9 before
    ("bugs/blinn_for_phong.frag", "phong_blinn_swapped"),  # nothing before
])
def test_bugs_on_a_two_sided_back_side_are_named(fragment: str, bug: str,
                                                 tmp_path: Path) -> None:
    r = run_with(small_copy("backfaces_two_sided", tmp_path), SHADERS / fragment)
    assert r.status == "fail"
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == bug, [d["summary"] for d in r.diagnosis]
    assert first["residual"] <= 0.5 * first["baseline_residual"]


def test_a_missing_highlight_is_not_also_called_holes(tmp_path: Path) -> None:
    # a probe: reflect(l, n) on lecture_materials (no highlight in view) got `holes` as a second
    # finding (4 pixels whose k^2 T / R fell near a whole count, score 0.47): the hole model
    # must explain the error to within the lost samples' departure from the pixel mean
    r = run_port(*REFLECT_SIGN, "lecture_materials", tmp_path)
    assert r.status == "fail"
    found = [d["bug"] for d in r.diagnosis]
    assert found[:1] == ["specular_factor"] and "holes" not in found, \
        [d["summary"] for d in r.diagnosis]


@pytest.mark.parametrize("scene", ["point_plane_red", "point_sphere_falloff", "lecture_materials",
                                   "gold_sphere_spot", "hard_point_light_far",
                                   "texture_sphere_point_spot", "checker_plane_fine",
                                   "texture_plane_spot_bilinear", "normalmap_brick_sphere",
                                   "backfaces_two_sided"])
def test_correct_shader_gets_none_of_the_new_findings(scene: str, tmp_path: Path) -> None:
    r = run_with(small_copy(scene, tmp_path), PHONG)
    assert r.status == "pass", r.verdict.reasons
    every_pass_fails = SimpleNamespace(rel_mae=0.0, max_rel=0.0)
    assert diagnose(r.scene, r.passes, r.interior, every_pass_fails) == []


def test_a_pass_within_its_float32_budgets_is_not_diagnosed(tmp_path: Path) -> None:
    """Found by a probe: the point light's falloff made I / r^2.05 fails its pass; the spot
    pass beside it is right, over the raw bounds only within its ramp's float32 budget (as the
    scene's metrics are judged), and was fitted with a spurious wrong_exponent. Passes are
    diagnosed only where they fail beyond their budgets."""
    r = run_port("point_intensity[i] / r2", "point_intensity[i] * pow(r2, -1.025)",
                 "mixed_lights_sphere_on_plane", tmp_path)
    assert not r.passed
    named = {(f["pass"], f["bug"]) for f in r.diagnosis}
    assert ("light[0]", "falloff_exponent") in named, r.diagnosis
    spot = [i for i, light in enumerate(r.scene.lights) if light.type == "spot"]
    assert spot and not any(f["pass"] == f"light[{spot[0]}]" for f in r.diagnosis), r.diagnosis


# the light's irradiance times pi (the whole light term: the highlight scaled too) and the
# diffuse term alone without its 1/pi (the specular as declared)
WHOLE_LIGHT_TIMES_PI = ("return f_cos * e;", "return f_cos * e * PI;")
DIFFUSE_WITHOUT_INV_PI = ("vec3 f_cos = kd_eff * (n_dot_l / PI);", "vec3 f_cos = kd_eff * n_dot_l;")


@pytest.mark.parametrize(("port", "scene", "term"), [
    (WHOLE_LIGHT_TIMES_PI, "sphere_highlight", "whole light"),
    (DIFFUSE_WITHOUT_INV_PI, "sphere_highlight", "diffuse"),
    (WHOLE_LIGHT_TIMES_PI, "point_plane_red", "cannot tell"),
    (DIFFUSE_WITHOUT_INV_PI, "point_plane_red", "cannot tell"),
])
def test_missing_inv_pi_says_which_term_lacks_it(port: tuple[str, str], scene: str, term: str,
                                                 tmp_path: Path) -> None:
    """Found by a probe: E * PI (the whole light term, the highlight scaled too) was named
    "the diffuse term lacks 1/pi", as a diffuse-only slip is. Where a highlight is in view
    the two models (T = pi R; T = R + (pi - 1) kd/pi E n.l) are told apart; on a diffuse-only
    material they are the same image, and the finding says so."""
    r = run_port(*port, scene, tmp_path)
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == "missing_inv_pi", [d["summary"] for d in r.diagnosis]
    assert first["parameters"]["term"] == term, first["summary"]
    assert term in first["detail"], first["detail"]


def test_no_falloff_with_a_factor_of_pi_says_the_inv_pi_is_missing_too(tmp_path: Path) -> None:
    """Found by a probe: no 1/r^2 and no 1/pi at once fitted no_falloff at the factor pi, and
    the finding named only the falloff."""
    source = PHONG.read_text()
    old_d, new_d = DIFFUSE_WITHOUT_INV_PI
    old_f, new_f = "point_intensity[i] / r2", "point_intensity[i]"
    assert old_d in source and old_f in source
    frag = tmp_path / "port.frag"
    frag.write_text(source.replace(old_d, new_d).replace(old_f, new_f))
    r = run_with(small_copy("point_plane_red", tmp_path), frag)
    assert r.status == "fail", r.error
    first = r.diagnosis[0] if r.diagnosis else {}
    assert first.get("bug") == "no_falloff", [d["summary"] for d in r.diagnosis]
    assert first["parameters"]["factor"] == pytest.approx(math.pi, rel=0.05)
    assert first["parameters"]["and_missing_inv_pi"] is True
    assert "1/pi" in first["detail"]
    # the falloff alone (factor 1) says nothing of 1/pi
    r = run_with(small_copy("point_plane_red", tmp_path), SHADERS / "bugs/no_falloff.frag")
    first = r.diagnosis[0]
    assert first["bug"] == "no_falloff" and "and_missing_inv_pi" not in first["parameters"]
