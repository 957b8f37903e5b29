"""Scene format v1: defaults, and every invalid input is a SceneError naming the file and key."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from validate.errors import AssetError, SceneError
from validate.scene.loader import load_scene
from validate.scene.model import AmbientLight, DirectionalLight, PointLight, SpotLight

MINIMAL = """
[camera]
position = [0.0, 1.0, 4.0]
target = [0.0, 0.0, 0.0]

[[lights]]
type = "point"
position = [0.0, 2.0, 0.0]
intensity = 1.0

[materials.m]

[[objects]]
shape = "plane"
material = "m"
"""


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_defaults(tmp_path: Path) -> None:
    scene = load_scene(write(tmp_path, MINIMAL, "my_scene.toml"))
    assert scene.name == "my_scene"  # the file stem
    assert (scene.render.width, scene.render.height, scene.render.ssaa) == (256, 256, 1)
    assert scene.camera.up == (0.0, 1.0, 0.0)
    assert scene.camera.fov == 45.0
    assert (scene.camera.near, scene.camera.far) == (0.01, 100.0)
    m = scene.materials["m"]
    assert m.model == "phong"
    assert m.ka == (0.0, 0.0, 0.0) and m.kd == (0.5, 0.5, 0.5) and m.ks == (0.0, 0.0, 0.0)
    assert m.shininess == 1.0 and not m.normalized and not m.two_sided
    assert m.texture_filter == "bilinear" and m.bump_scale == 1.0
    obj = scene.objects[0]
    assert obj.position == (0.0, 0.0, 0.0) and obj.scale == (1.0, 1.0, 1.0)
    assert obj.shading == "phong" and obj.uv_scale == (1.0, 1.0)
    assert scene.environment is None


def test_all_light_types_and_conversions(tmp_path: Path) -> None:
    scene = load_scene(write(tmp_path, MINIMAL + """
[[lights]]
type = "spot"
position = [0.0, 2.0, 0.0]
target = [0.0, 0.0, 0.0]
intensity = [1.0, 2.0, 3.0]
cutoff_angle = 40.0

[[lights]]
type = "directional"
direction = [0.0, -2.0, 0.0]
irradiance = 2

[[lights]]
type = "ambient"
radiance = 0.25
"""))
    point, spot, sun, sky = scene.lights
    assert isinstance(point, PointLight) and point.intensity == (1.0, 1.0, 1.0)
    assert isinstance(spot, SpotLight) and spot.beam_width == pytest.approx(30.0)
    assert isinstance(sun, DirectionalLight) and sun.direction == (0.0, -1.0, 0.0)  # normalized
    assert isinstance(sky, AmbientLight) and scene.ambient_radiance == (0.25, 0.25, 0.25)


def test_sphere_keys_and_uniform_scale(tmp_path: Path) -> None:
    scene = load_scene(write(tmp_path, MINIMAL.replace('shape = "plane"', """shape = "sphere"
radius = 2.0
segments = 16
rings = 8
scale = 3.0
reference_geometry = "analytic"
""")))
    obj = scene.objects[0]
    assert (obj.radius, obj.segments, obj.rings, obj.scale) == (2.0, 16, 8, (3.0, 3.0, 3.0))


BAD_CASES = [
    # (description, replacement applied to MINIMAL or appended text, expected key, message part)
    ("unknown top-level key", ("", "colour = 1\n"), "colour", "unknown key"),
    ("unknown camera key", ("[camera]", "[camera]\nzoom = 2"), "camera.zoom", "unknown key"),
    ("missing camera target", ("target = [0.0, 0.0, 0.0]\n", ""), "camera.target", "is required"),
    ("fov out of range", ("[camera]", "[camera]\nfov = 180.0"), "camera.fov", "(0, 180)"),
    ("near >= far", ("[camera]", "[camera]\nnear = 5.0\nfar = 1.0"), "camera.far", "> near"),
    ("up parallel to view", ("[camera]", "[camera]\nup = [0.0, -1.0, -4.0]"), "camera.up",
     "parallel"),
    ("camera position == target", ("position = [0.0, 1.0, 4.0]", "position = [0.0, 0.0, 0.0]"),
     "camera.target", "must differ"),
    ("wrong type", ('intensity = 1.0', 'intensity = "bright"'), "lights[0].intensity",
     "number or a list"),
    ("negative intensity", ('intensity = 1.0', 'intensity = -1.0'), "lights[0].intensity", ">= 0"),
    ("nan", ('intensity = 1.0', 'intensity = nan'), "lights[0].intensity", "finite"),
    ("inf", ('intensity = 1.0', 'intensity = inf'), "lights[0].intensity", "finite"),
    ("bad light type", ('type = "point"', 'type = "area"'), "lights[0].type", "one of"),
    ("boolean as number", ("[materials.m]", "[materials.m]\nshininess = true"),
     "materials.m.shininess", "must be a number"),
    ("negative shininess", ("[materials.m]", "[materials.m]\nshininess = -1.0"),
     "materials.m.shininess", ">= 0"),
    ("vec3 too short", ('position = [0.0, 2.0, 0.0]', 'position = [0.0, 2.0]'),
     "lights[0].position", "3 numbers"),
    ("unknown material", ('material = "m"', 'material = "gold"'), "objects[0].material",
     "no material named 'gold'"),
    ("sphere key on a plane", ('shape = "plane"', 'shape = "plane"\nsegments = 8'),
     "objects[0].segments", "sphere key"),
    ("segments too small", ('shape = "plane"', 'shape = "sphere"\nsegments = 2'),
     "objects[0].segments", "[3, "),
    ("zero scale", ('shape = "plane"', 'shape = "plane"\nscale = [1.0, 0.0, 1.0]'),
     "objects[0].scale", "non-zero"),
    ("analytic with non-uniform scale",
     ('shape = "plane"', 'shape = "sphere"\nreference_geometry = "analytic"\nscale = [1.0, 2.0, 1.0]'),
     "objects[0].reference_geometry", "uniform scale"),
    ("no objects", ("", "objects = []\n"), "objects", ""),
    ("huge resolution", ("", "[render]\nwidth = 100000\n"), "render.width", "[1, 8192]"),
    ("too many samples", ("", "[render]\nwidth = 8192\nheight = 8192\nssaa = 16\n"),
     "render.ssaa", "exceeds the limit"),
    ("spot target == position",
     ('type = "point"\nposition = [0.0, 2.0, 0.0]',
      'type = "spot"\nposition = [0.0, 2.0, 0.0]\ntarget = [0.0, 2.0, 0.0]'),
     "lights[0].target", "must differ"),
    ("zero direction",
     ('type = "point"\nposition = [0.0, 2.0, 0.0]\nintensity = 1.0',
      'type = "directional"\ndirection = [0.0, 0.0, 0.0]\nirradiance = 1.0'),
     "lights[0].direction", "non-zero"),
    ("expect with unknown key", ("", "[expect]\nmax_error = 1.0\n"), "expect.max_error",
     "unknown key"),
    # tomllib reads integers of any size: one beyond float range is an error, not a traceback
    ("integer beyond float range", ('intensity = 1.0', 'intensity = 1' + '0' * 400),
     "lights[0].intensity", "finite"),
    ("integer beyond float range in a vector",
     ('position = [0.0, 2.0, 0.0]', 'position = [-1' + '0' * 400 + ', 2.0, 0.0]'),
     "lights[0].position", "finite"),
    ("integer beyond float range as a scale", ('shape = "plane"', 'shape = "plane"\nscale = 1' + '0' * 400),
     "objects[0].scale", "finite"),
]


@pytest.mark.parametrize("case", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_input_names_file_and_key(tmp_path: Path, case) -> None:  # type: ignore[no-untyped-def]
    _, (old, new), key, message = case
    if old == "":
        base = MINIMAL
        if new.startswith("objects"):  # replaces the [[objects]] block
            base = MINIMAL.replace('[[objects]]\nshape = "plane"\nmaterial = "m"\n', "")
        text = new + base
    else:
        assert old in MINIMAL, old
        text = MINIMAL.replace(old, new, 1)
    path = write(tmp_path, text, "bad_scene.toml")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    err = info.value
    assert err.file == str(path)
    assert err.key == key, str(err)
    assert message in err.message, str(err)
    assert str(err).startswith(f"{path}: {key}: ")


def test_spot_cutoff_message_matches_the_spec_example(tmp_path: Path) -> None:
    text = MINIMAL + """
[[lights]]
type = "spot"
position = [0.0, 2.0, 0.0]
target = [0.0, 0.0, 0.0]
intensity = 1.0
cutoff_angle = 120
"""
    path = write(tmp_path, text, "spot_cone.toml")
    with pytest.raises(SceneError, match=r"spot_cone\.toml: lights\[1\]\.cutoff_angle: must be in "
                                         r"\(0, 90\], got 120"):
        load_scene(path)


def test_beam_width_must_not_exceed_cutoff(tmp_path: Path) -> None:
    text = MINIMAL + """
[[lights]]
type = "spot"
position = [0.0, 2.0, 0.0]
target = [0.0, 0.0, 0.0]
intensity = 1.0
cutoff_angle = 20
beam_width = 25
"""
    with pytest.raises(SceneError, match=r"lights\[1\]\.beam_width: must be in \(0, cutoff_angle"):
        load_scene(write(tmp_path, text))


def test_toml_syntax_error_names_line_and_column(tmp_path: Path) -> None:
    path = write(tmp_path, "[camera\nposition = [0, 1, 2]\n")
    with pytest.raises(SceneError, match=r"TOML syntax error: .*line 1, column"):
        load_scene(path)


def test_missing_scene_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="scene file not found"):
        load_scene(tmp_path / "nope.toml")


@pytest.mark.parametrize("value, why", [
    ("'/etc/passwd'", "absolute path"),
    ("'../outside.png'", "leaves the scene's folder with '..'"),
])
def test_asset_paths_must_stay_in_the_scene_folder(tmp_path: Path, value: str, why: str) -> None:
    (tmp_path / "outside.png").write_bytes(b"")
    folder = tmp_path / "scenes"
    folder.mkdir()
    text = MINIMAL.replace("[materials.m]", f"[materials.m]\ndiffuse_map = {value}")
    with pytest.raises(SceneError, match=why.replace("(", r"\(").replace(")", r"\)")) as info:
        load_scene(write(folder, text))
    assert info.value.key == "materials.m.diffuse_map"


def test_asset_symlink_leaving_the_folder_is_rejected(tmp_path: Path) -> None:
    outside = tmp_path / "secret.png"
    outside.write_bytes(b"x")
    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "link.png").symlink_to(outside)
    text = MINIMAL.replace("[materials.m]", "[materials.m]\ndiffuse_map = 'link.png'")
    with pytest.raises(SceneError, match="through a symlink"):
        load_scene(write(folder, text))


def test_missing_and_unreadable_assets(tmp_path: Path) -> None:
    text = MINIMAL.replace("[materials.m]", "[materials.m]\ndiffuse_map = 'missing.png'")
    with pytest.raises(AssetError, match=r"file not found: 'missing\.png'"):
        load_scene(write(tmp_path, text))
    (tmp_path / "garbage.png").write_bytes(b"this is not a png")
    text = MINIMAL.replace("[materials.m]", "[materials.m]\ndiffuse_map = 'garbage.png'")
    with pytest.raises(AssetError, match=r"materials\.m\.diffuse_map: 'garbage\.png': not a "
                                         r"readable image"):
        load_scene(write(tmp_path, text))


def test_normal_and_bump_maps_are_exclusive(tmp_path: Path) -> None:
    import numpy as np

    from validate.scene.imageio import write_png

    write_png(tmp_path / "n.png", np.full((4, 4, 3), 128, np.uint8))
    text = MINIMAL.replace("[materials.m]",
                           "[materials.m]\nnormal_map = 'n.png'\nbump_map = 'n.png'")
    with pytest.raises(SceneError, match="exclusive"):
        load_scene(write(tmp_path, text))


def test_every_value_knows_its_key(tmp_path: Path) -> None:
    scene = load_scene(write(tmp_path, MINIMAL))
    assert scene.lights[0].key == "lights[0]"
    assert scene.objects[0].key == "objects[0]"
    assert scene.materials["m"].key == "materials.m"
    assert scene.where("lights[0].intensity").endswith("scene.toml: lights[0].intensity")


def test_reference_scenes_all_load() -> None:
    from tests.conftest import reference_scene_files

    for path in reference_scene_files():
        scene = load_scene(path)
        assert scene.description, f"{path.name} needs a description of what it checks"
        assert math.isfinite(scene.camera.fov)


def test_utf8_byte_order_mark_and_crlf_are_accepted(tmp_path: Path) -> None:
    """Windows editors save UTF-8 with a BOM and CRLF line ends: the same scene."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + textwrap.dedent(MINIMAL).replace("\n", "\r\n").encode())
    scene = load_scene(path)
    assert scene.name == "bom"
    assert scene.lights[0].position == (0.0, 2.0, 0.0)


def test_a_folder_leaves_out_hidden_files(tmp_path: Path) -> None:
    """A scene folder copied from macOS has an AppleDouble "._a.toml" beside every a.toml (not
    UTF-8): it is not a scene, as the shell's DIR/*.toml leaves it out; named, it still loads."""
    from validate.scene.loader import scene_files
    from validate.sweeps.spec import discover

    write(tmp_path, MINIMAL, "a.toml")
    (tmp_path / "._a.toml").write_bytes(b"\x00\x05\x16\x07\x00\x02\x00\x00Mac OS X\xb0")
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "._s.toml").write_bytes(b"\x00\x05\x16\x07")
    assert scene_files([tmp_path]) == [tmp_path / "a.toml"]
    assert discover([tmp_path]) == []
    assert scene_files([tmp_path / "._a.toml"]) == [tmp_path / "._a.toml"]


@pytest.mark.parametrize("written", ['"2024-05-01"', "2024-05-01"])
def test_measured_date_as_a_string_or_a_toml_date(tmp_path: Path, written: str) -> None:
    text = MINIMAL + f"""
[expect]
rel_mae = 1e-3
max_rel = 1e-2
derivation = "a probe's stand-in"
[expect.measured]
rel_mae = 4e-4
date = {written}
provenance = "probe"
"""
    scene = load_scene(write(tmp_path, text))
    assert scene.expect.measured is not None
    assert scene.expect.measured.date == "2024-05-01"


def test_a_huge_value_is_named_in_exponent_form(tmp_path: Path) -> None:
    text = MINIMAL.replace('shape = "plane"', 'shape = "sphere"\nradius = 1e300')
    with pytest.raises(SceneError) as info:
        load_scene(write(tmp_path, text))
    assert info.value.key == "objects[0].radius"
    assert info.value.message.endswith("got 1e+300"), str(info.value)


def test_scene_folders_differ_beyond_letter_case() -> None:
    """Two scenes named "Sphere" and "sphere" (unique names) get folders that differ on a
    case-insensitive disk too (macOS, Windows): else one scene's images overwrite the other's."""
    from validate.report.results import _safe_dirname

    taken: set[str] = set()
    names = [_safe_dirname(n, taken) for n in ("Sphere", "sphere", "SPHERE", "a/b", "a_b")]
    assert len({n.casefold() for n in names}) == len(names), names
    assert names[0] == "Sphere"
