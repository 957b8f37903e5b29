"""Bad input never corrupts or crashes (issue 8): every malformed scene file or asset is one
clear SceneError naming the file and the key (TOML syntax errors: line and column), and through
the CLI a non-zero exit with that message and no partial output: the previous report is left
byte for byte as it was.

tests/test_scene_loader.py covers the key-by-key rules of the format; this module covers broken
files, broken assets and the documented float32-safe limits, and runs each through `validate
run`. The property-based test is tests/test_scene_properties.py.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from validate.cli.main import main
from validate.errors import AssetError, SceneError
from validate.scene import imageio
from validate.scene.loader import load_scene

SCENE = """
name = "{name}"
[render]
width = 8
height = 6
[camera]
position = [0.0, 1.0, 4.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [0.0, 2.0, 0.0]
intensity = 1.0
[materials.m]
{material}
[[objects]]
{object}
"""
PLANE = 'shape = "plane"\nmaterial = "m"\nscale = 3.0'


def scene_text(name: str = "bad", material: str = "", obj: str = PLANE) -> str:
    return textwrap.dedent(SCENE.format(name=name, material=material, object=obj))


# -- assets, written into the scene's folder by each case ---------------------------------
def _exr(folder: Path, name: str, data: np.ndarray | None = None) -> None:
    imageio.write_exr(folder / name, np.ones((4, 4, 3), np.float32) if data is None else data)


def truncated_exr(folder: Path) -> None:
    _exr(folder, "good.exr")
    data = (folder / "good.exr").read_bytes()
    (folder / "tex.exr").write_bytes(data[: len(data) // 2])


def exr_without_rgb(folder: Path) -> None:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Z": np.ones((4, 4), np.float32)}) as f:
        f.write(str(folder / "tex.exr"))


def exr_with_nan(folder: Path) -> None:
    data = np.ones((4, 4, 3), np.float32)
    data[1, 2, 0] = np.nan
    data[3, 3, 2] = np.inf
    _exr(folder, "tex.exr", data)


def truncated_png(folder: Path) -> None:
    imageio.write_png(folder / "good.png", np.full((4, 4, 3), 128, np.uint8))
    (folder / "tex.png").write_bytes((folder / "good.png").read_bytes()[:40])


def empty_png(folder: Path) -> None:
    (folder / "tex.png").write_bytes(b"")


def directory_png(folder: Path) -> None:
    (folder / "tex.png").mkdir()


def dangling_symlink(folder: Path) -> None:
    (folder / "tex.png").symlink_to(folder / "deleted.png")


def two_channel_png(folder: Path) -> None:
    from PIL import Image

    Image.fromarray(np.zeros((4, 4, 2), np.uint8), mode="LA").save(folder / "tex.png")


def _obj(text: str) -> Callable[[Path], None]:
    def write(folder: Path) -> None:
        (folder / "mesh.obj").write_bytes(text.encode("latin-1"))

    return write


TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 0 1\nvt 0 0\nvn 0 1 0\n"
DIFFUSE = 'diffuse_map = "tex.{ext}"'
MESH = 'shape = "mesh"\nmaterial = "m"\npath = "mesh.obj"'

ASSET_CASES = [
    # (id, writer, material line, object block, key, message part)
    ("truncated-exr", truncated_exr, DIFFUSE.format(ext="exr"), PLANE,
     "materials.m.diffuse_map", "not a readable EXR file"),
    ("exr-wrong-channels", exr_without_rgb, DIFFUSE.format(ext="exr"), PLANE,
     "materials.m.diffuse_map", "no R, G, B channels (has ['Z'])"),
    ("exr-nan-texels", exr_with_nan, DIFFUSE.format(ext="exr"), PLANE,
     "materials.m.diffuse_map", "2 non-finite values"),
    ("truncated-png", truncated_png, DIFFUSE.format(ext="png"), PLANE,
     "materials.m.diffuse_map", "not a readable image"),
    ("empty-png", empty_png, DIFFUSE.format(ext="png"), PLANE,
     "materials.m.diffuse_map", "not a readable image"),
    ("png-two-channels", two_channel_png, DIFFUSE.format(ext="png"), PLANE,
     "materials.m.diffuse_map", "needs 1, 3 or 4 channels, got 2"),
    ("asset-is-a-directory", directory_png, DIFFUSE.format(ext="png"), PLANE,
     "materials.m.diffuse_map", "not a file"),
    ("dangling-symlink", dangling_symlink, DIFFUSE.format(ext="png"), PLANE,
     "materials.m.diffuse_map", "file not found"),
    ("obj-index-out-of-range", _obj(TRIANGLE + "f 1/1/1 2/1/1 9/1/1\n"), "", MESH,
     "objects[0].path", "mesh.obj:6: position index 9 out of range"),
    ("obj-nan", _obj(TRIANGLE.replace("v 0 0 1", "v 0 0 nan") + "f 1/1/1 2/1/1 3/1/1\n"), "",
     MESH, "objects[0].path", "non-finite position coordinates"),
    ("obj-huge", _obj(TRIANGLE.replace("v 0 0 1", "v 0 0 1e30") + "f 1/1/1 2/1/1 3/1/1\n"), "",
     MESH, "objects[0].path", "beyond the documented float32-safe limit"),
    ("obj-two-corner-face", _obj("v 0 0 0\nv 1 0 0\nv 0 0 1\nvt 0 0\nf 1/1 2/1\n"), "",
     MESH, "objects[0].path", "mesh.obj:5: a face needs at least 3 corners"),
    ("obj-no-faces", _obj(TRIANGLE), "", MESH, "objects[0].path", "no faces"),
    ("obj-binary", _obj("\x00\xff\xfe\x01 not text"), "", MESH, "objects[0].path",
     "contains NUL bytes: a binary file"),
    ("obj-bad-number", _obj(TRIANGLE.replace("v 1 0 0", "v 1 zero 0") + "f 1/1/1 2/1/1 3/1/1\n"),
     "", MESH, "objects[0].path", "mesh.obj:2: cannot parse 'v 1 zero 0'"),
]


@pytest.mark.parametrize("case", ASSET_CASES, ids=[c[0] for c in ASSET_CASES])
def test_broken_assets_name_file_and_key(tmp_path: Path, case) -> None:  # type: ignore[no-untyped-def]
    _, write, material, obj, key, message = case
    write(tmp_path)
    path = tmp_path / "bad.toml"
    path.write_text(scene_text(material=material, obj=obj))
    with pytest.raises(AssetError) as info:
        load_scene(path)
    assert info.value.file == str(path) and info.value.key == key, str(info.value)
    assert message in info.value.message, str(info.value)


def test_unreadable_asset_and_scene_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Permission errors (simulated: the suite may run as root, who reads anything)
    imageio.write_png(tmp_path / "tex.png", np.full((4, 4, 3), 9, np.uint8))
    path = tmp_path / "bad.toml"
    path.write_text(scene_text(material=DIFFUSE.format(ext="png")))
    from PIL import Image

    def denied(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise PermissionError(13, "Permission denied")

    with monkeypatch.context() as mp:
        mp.setattr(Image, "open", denied)
        with pytest.raises(AssetError, match=r"materials\.m\.diffuse_map: 'tex\.png': not a "
                                             r"readable image \(.*Permission denied"):
            load_scene(path)
    with monkeypatch.context() as mp:
        mp.setattr(Path, "read_bytes", denied)
        with pytest.raises(SceneError, match=r"cannot read scene file: Permission denied"):
            load_scene(path)


@pytest.mark.parametrize("text, line, column", [
    ("[camera\nposition = [0, 1, 2]\n", 1, 8),
    ("name = 'a'\nname = 'b'\n", 2, 11),
    ('name = "unterminated\n', 1, 21),
    ("[[lights]]\n[lights]\n", 2, 8),
    ("[camera]\nposition = [0, 1,\n", 3, 1),  # at the end of the file
    ("x = 1\n= 2\n", 2, 1),
])
def test_toml_syntax_errors_name_line_and_column(tmp_path: Path, text: str, line: int,
                                                 column: int) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value).startswith(f"{path}: TOML syntax error: ")
    assert f"line {line}, column {column}" in str(info.value), str(info.value)


@pytest.mark.parametrize("data, message", [
    (b"", "camera: is required"),
    (b"\xff\xfe\x00garbage", r"not UTF-8 text \(byte 0\)"),
    (b"\x00\x01\x02", "TOML syntax error"),
    (b"name = 1979-05-27\n", "name: must be a string, got date"),
])
def test_empty_binary_and_non_utf8_scene_files(tmp_path: Path, data: bytes, message: str) -> None:
    path = tmp_path / "odd.toml"
    path.write_bytes(data)
    with pytest.raises(SceneError, match=message):
        load_scene(path)


def test_a_directory_is_not_a_scene_file(tmp_path: Path) -> None:
    folder = tmp_path / "looks_like.toml"
    folder.mkdir()
    with pytest.raises(SceneError, match="cannot read scene file"):
        load_scene(folder)


LIMIT_CASES = [
    # (id, replacement of a line of the valid scene, key, message part)
    ("huge position", ("position = [0.0, 2.0, 0.0]", "position = [0.0, 2e7, 0.0]"),
     "lights[0].position", "float32-safe limit"),
    ("huge intensity", ("intensity = 1.0", "intensity = 1e16"), "lights[0].intensity",
     "float32-safe limit"),
    ("huge kd", ("[materials.m]\n", "[materials.m]\nkd = [1e20, 0, 0]\n"), "materials.m.kd",
     "float32-safe limit"),
    ("huge shininess", ("[materials.m]\n", "[materials.m]\nshininess = 1e7\n"),
     "materials.m.shininess", "float32-safe limit"),
    ("huge scale", ("scale = 3.0", "scale = [1.0, 1e9, 1.0]"),
     "objects[0].scale", "float32-safe limit"),
    ("huge uv_scale", ('material = "m"', 'material = "m"\nuv_scale = [1e4, 1.0]'),
     "objects[0].uv_scale", "float32-safe limit"),
    ("tiny near", ("[camera]\n", "[camera]\nnear = 1e-9\n"), "camera.near", "documented limit"),
    ("tiny fov", ("[camera]\n", "[camera]\nfov = 1e-6\n"), "camera.fov", "documented limit"),
    ("huge far", ("[camera]\n", "[camera]\nfar = 1e9\n"), "camera.far", "float32-safe limit"),
    ("huge up", ("[camera]\n", "[camera]\nup = [0.0, 1e300, 0.0]\n"), "camera.up",
     "float32-safe limit"),
]


@pytest.mark.parametrize("case", LIMIT_CASES, ids=[c[0] for c in LIMIT_CASES])
def test_float32_safe_limits(tmp_path: Path, case) -> None:  # type: ignore[no-untyped-def]
    _, (old, new), key, message = case
    text = scene_text()
    assert old in text, old
    path = tmp_path / "limits.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.key == key and message in info.value.message, str(info.value)


def test_values_at_the_limits_are_accepted(tmp_path: Path) -> None:
    text = scene_text(material="kd = 1e15\nshininess = 1e6").replace(
        "intensity = 1.0", "intensity = 1e15").replace(
        "position = [0.0, 2.0, 0.0]", "position = [0.0, 1e6, 0.0]")
    text = text.replace("[camera]\n", "[camera]\nnear = 1e-6\nfar = 1e6\nfov = 1e-3\n")
    path = tmp_path / "edge.toml"
    path.write_text(text)
    scene = load_scene(path)
    assert scene.camera.near == 1e-6 and scene.materials["m"].shininess == 1e6


# -- through the CLI: exit 2, one message naming file and key, the old report intact -------
GOOD = scene_text(name="good")


@pytest.fixture(scope="module")
def previous_report(tmp_path_factory: pytest.TempPathFactory, gl_context, mitsuba_variant
                    ) -> tuple[Path, bytes]:  # type: ignore[no-untyped-def]
    root = tmp_path_factory.mktemp("cli")
    (root / "good").mkdir()
    (root / "good" / "good.toml").write_text(GOOD)
    out = root / "report"
    assert main(["run", str(root / "good"), "--out", str(out), "--frames", "0", "-q"]) == 0
    return out, (out / "results.json").read_bytes()


def _listing(folder: Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(folder)), p.stat().st_size) for p in folder.rglob("*"))


CLI_CASES = [(c[0], c[1], scene_text(material=c[2], obj=c[3]), c[4]) for c in ASSET_CASES] + [
    ("toml-syntax", None, "[camera\nposition = [0, 1, 2]\n", "TOML syntax error"),
    ("unknown-key", None, scene_text() + "colour = 1\n", "colour: unknown key"),
    ("nan", None, scene_text().replace("intensity = 1.0", "intensity = nan"),
     "lights[0].intensity: must be finite"),
    ("huge-resolution", None, scene_text().replace("width = 8", "width = 100000"),
     "render.width: must be in [1, 8192]"),
    ("too-many-samples", None, scene_text().replace(
        "width = 8\nheight = 6", "width = 8192\nheight = 8192\nssaa = 16"),
     "render.ssaa: width * height * ssaa^2"),
    ("absolute-asset", None, scene_text(material='diffuse_map = "/etc/hostname"'),
     "materials.m.diffuse_map: must be relative"),
    ("dotdot-asset", None, scene_text(material='diffuse_map = "../outside.png"'),
     "materials.m.diffuse_map: '../outside.png' leaves the scene's folder"),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input_exits_2_and_keeps_the_previous_report(tmp_path: Path, previous_report,
                                                             capsys, case) -> None:  # type: ignore[no-untyped-def]
    out, before = previous_report
    listing = _listing(out)
    _, write, text, message = case
    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "good.toml").write_text(GOOD)
    if write is not None:
        write(folder)
    (folder / "zz_bad.toml").write_text(text)  # sorted last: the good one loads first
    capsys.readouterr()
    assert main(["run", str(folder), "--out", str(out), "--frames", "0", "-q"]) == 2
    err = capsys.readouterr().err
    assert f"{folder / 'zz_bad.toml'}: " in err and message in err, err
    assert len([line for line in err.splitlines() if "error:" in line]) == 1
    # nothing was rendered or written: the old report is intact, no staging folder is left
    assert (out / "results.json").read_bytes() == before
    assert _listing(out) == listing
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".report.")]


def test_cli_bad_scene_for_render_and_scenes(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "bad.toml"
    path.write_text(scene_text().replace("intensity = 1.0", "intensity = -3"))
    target = tmp_path / "never.exr"
    for argv in (["render", str(path), "--renderer", "raster", "--out", str(target)],
                 ["render", str(path), "--renderer", "mitsuba", "--out", str(target)],
                 ["scenes", str(path)]):
        assert main(argv) == 2
        assert "bad.toml: lights[0].intensity: must be >= 0, got -3" in capsys.readouterr().err
    assert not target.exists()


def test_vertex_lit_shading_with_per_pixel_maps_is_bad_input(tmp_path: Path) -> None:
    # found by the property tests: the renderer cannot draw it, so the loader must refuse it
    imageio.write_png(tmp_path / "n.png", np.full((4, 4, 3), (128, 128, 255), np.uint8))
    path = tmp_path / "bad.toml"
    path.write_text(scene_text(material='normal_map = "n.png"', obj=PLANE + '\nshading = "gouraud"'))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.key == "objects[0].shading"
    assert "'gouraud' shading evaluates the model per vertex and cannot use" in info.value.message


# -- images given to `validate compare` -------------------------------------------------------
@pytest.fixture
def compare_images(tmp_path: Path) -> dict[str, Path]:
    import OpenEXR

    ref = np.full((8, 8, 3), 0.5, np.float32)
    files = {"ref": tmp_path / "ref.exr"}
    imageio.write_exr(files["ref"], ref)
    data = files["ref"].read_bytes()
    files["truncated"] = tmp_path / "truncated.exr"
    files["truncated"].write_bytes(data[: len(data) // 2])
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    files["rg"] = tmp_path / "rg.exr"
    with OpenEXR.File(header, {"R": ref[..., 0].copy(), "G": ref[..., 1].copy()}) as f:
        f.write(str(files["rg"]))
    files["depth"] = tmp_path / "depth.exr"
    with OpenEXR.File(header, {"Z": ref[..., 0].copy()}) as f:
        f.write(str(files["depth"]))
    bad = ref.copy()
    bad[1, 1, 0] = np.nan
    bad[2, 3] = np.inf
    bad[4, 4, 2] = -np.inf
    files["nan"] = tmp_path / "nan.exr"
    imageio.write_exr(files["nan"], bad)
    files["png"] = tmp_path / "ref.png"
    imageio.write_png(files["png"], imageio.to_srgb8(ref))
    files["truncated_png"] = tmp_path / "truncated.png"
    files["truncated_png"].write_bytes(files["png"].read_bytes()[:30])
    return files


@pytest.mark.parametrize("which, message", [
    ("truncated", "truncated.exr: not a readable EXR file"),
    ("truncated_png", "truncated.png: not a readable image"),
    ("rg", "rg.exr: EXR has no R, G, B or Y channels (has ['G', 'R'])"),
    ("depth", "depth.exr: EXR has no R, G, B or Y channels (has ['Z'])"),
])
def test_compare_unreadable_images_exit_4(compare_images: dict[str, Path], capsys, which: str,
                                          message: str) -> None:  # type: ignore[no-untyped-def]
    import json

    for argv in ([compare_images["ref"], compare_images[which]],
                 [compare_images[which], compare_images["ref"]]):
        assert main(["compare", *map(str, argv)]) == 4
        assert message in capsys.readouterr().err
    assert main(["compare", str(compare_images["ref"]), str(compare_images[which]), "--json"]) == 4
    assert json.loads(capsys.readouterr().out)["verdict"] == "error"


@pytest.mark.parametrize("nan_side", ["test", "reference", "both"])
def test_compare_reports_nonfinite_pixels_and_fails(compare_images: dict[str, Path], capsys,
                                                    nan_side: str) -> None:  # type: ignore[no-untyped-def]
    # NaN and Inf pixels are counted, reported and fail the comparison, whatever the
    # thresholds: never averaged into (or silently out of) the metrics
    import json

    ref = compare_images["nan" if nan_side in ("reference", "both") else "ref"]
    test = compare_images["nan" if nan_side in ("test", "both") else "ref"]
    generous = ["--fail", "1e30", "--warn", "1e30", "--fail-percent", "100", "--warn-percent", "100"]
    assert main(["compare", str(ref), str(test), *generous]) == 2
    out, err = capsys.readouterr()
    assert "warning" not in err  # no numpy warnings from the non-finite arithmetic
    assert "5 non-finite values" in out or "non-finite values" in out
    assert main(["compare", str(ref), str(test), "--json", *generous]) == 2

    def reject(constant: str) -> None:
        raise AssertionError(f"non-standard JSON constant {constant}")

    data = json.loads(capsys.readouterr().out, parse_constant=reject)
    assert data["verdict"] == "fail"
    metrics = data["metrics"]
    expected = {"test": (0, 5), "reference": (5, 0), "both": (5, 5)}[nan_side]
    assert (metrics["nonfinite_reference"], metrics["nonfinite_test"]) == expected
    assert any("non-finite" in reason for reason in data["reasons"])
    # the finite pixels' metrics stay finite numbers
    assert metrics["rel_mae"] is not None and metrics["max_rel"] is not None
