"""Mesh files as other tools write them (validate.scene.meshes): every OBJ edge case of issue 17,
accepted or refused with file:line, computed normals, PLY and glTF. The files are written by the
tests themselves; expected values are closed forms (areas, unit normals, the file's own uvs)."""

from __future__ import annotations

import base64
import json
import re
import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from validate.scene import meshes, shapes
from validate.scene.errors import SceneError

QUAD = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


def _area(d: meshes.MeshData) -> float:
    p = d.positions[d.indices]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def _winding_agrees(d: meshes.MeshData) -> bool:
    p = d.positions[d.indices]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return bool((np.einsum("ij,ij->i", fn, d.normals[d.indices].sum(axis=1)) > 0).all())


# (file name, bytes, triangles or None when refused, message part when refused)
ACCEPTED = [
    ("positions_only_quad.obj", QUAD + "f 1 2 3 4\n", 2),
    ("v_vn.obj", TRI + "vn 0 0 1\nf 1//1 2//1 3//1\n", 1),
    ("v_vt.obj", TRI + "vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n", 1),
    ("v_vt_vn.obj", TRI + "vt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1\n", 1),
    ("negative_indices.obj", TRI + "f -3 -2 -1\n", 1),
    ("concave_pentagon.obj", "v 0 0 0\nv 2 0 0\nv 2 2 0\nv 1 0.5 0\nv 0 2 0\nf 1 2 3 4 5\n", 3),
    ("lines_points_mixed.obj", QUAD + "l 1 2 3\np 4\nf 1 2 3\nl 3 4\n", 1),
    ("mtllib_usemtl_anywhere.obj", "usemtl a\n" + QUAD + "mtllib m.mtl\nf 1 2 3\nusemtl b\n"
     "f 1 3 4\nmtllib other.mtl\n", 2),
    ("crlf.obj", (QUAD + "f 1 2 3 4\n").replace("\n", "\r\n"), 2),
    ("no_final_newline.obj", QUAD + "f 1 2 3 4", 2),
    ("very_long_line.obj", "# " + "x" * 200_000 + "\n" + QUAD + "f " + " ".join(
        ["1", "2", "3", "4"]) + " " * 10_000 + "\n", 2),
    ("runs_of_spaces_tabs.obj", "v   0\t0  0\nv 1 0 0\nv\t\t1 1 0\nv 0 1 0\nf  1   2\t3 4  \n", 2),
    ("latin1_comment_and_name.obj", b"# caf\xe9 \xe6\xf8\xe5\nusemtl M\xe6t\n" + QUAD.encode()
     + b"f 1 2 3 4\n", 2),
    ("cp1252_name.obj", b"o Mod\x93ell\x94\n" + QUAD.encode() + b"f 1 2 3 4\n", 2),
    ("utf8_bom.obj", b"\xef\xbb\xbf" + QUAD.encode() + b"f 1 2 3 4\n", 2),
    ("utf16_bom.obj", ("# utf-16\n" + QUAD + "f 1 2 3 4\n").encode("utf-16"), 2),
    ("line_continuation.obj", QUAD + "f 1 2 \\\n 3 4\n", 2),
    ("vertex_colours_and_w.obj", "v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 1.0\nf 1 2 3\n", 1),
    ("smoothing_groups.obj", "s 1\n" + QUAD + "v 0 0 1\nf 1 2 3\nf 1 4 5\n", 2),
]
REFUSED = [
    ("out_of_range.obj", TRI + "f 1 2 4\n", "out_of_range.obj:4: position index 4 out of range"),
    ("index_zero.obj", TRI + "f 0 1 2\n", "index_zero.obj:4: position index 0"),
    ("uv_out_of_range.obj", TRI + "vt 0 0\nf 1/2 2/1 3/1\n", "uv_out_of_range.obj:5: uv index 2"),
    ("two_corners.obj", TRI + "f 1 2\n", "two_corners.obj:4: a face needs at least 3 corners"),
    ("no_faces.obj", "# nothing\nv 0 0 0\n", "no_faces.obj:2: no faces"),
    ("only_lines_points.obj", TRI + "l 1 2\np 3\n", "(only 1 lines, 1 points"),
    ("bad_number.obj", "v 0 0 x\n", "bad_number.obj:1: cannot parse 'v 0 0 x'"),
    ("too_few_numbers.obj", "v 0 0\n", "too_few_numbers.obj:1: v needs 3 to 7 numbers"),
    ("bad_corner.obj", TRI + "f 1/1/1/1 2 3\n", "bad_corner.obj:4: bad face corner"),
    ("utf16_no_bom.obj", ("# x\n" + QUAD + "f 1 2 3\n").encode("utf-16-le"), "NUL bytes"),
    ("broken_utf16.obj", b"\xff\xfe" + "v 0 0 0\n".encode("utf-16-le") + b"\x00\xd8",
     "not valid UTF-16"),
    ("nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite position"),
    ("huge.obj", "v 1e9 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "float32-safe limit"),
]


def _write(tmp_path: Path, name: str, content: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(content, str):
        path.write_bytes(content.encode())  # exactly these bytes, no newline translation
    else:
        path.write_bytes(content)
    return path


@pytest.mark.parametrize("name, content, triangles", ACCEPTED, ids=[c[0] for c in ACCEPTED])
def test_obj_accepted(tmp_path: Path, name: str, content: str | bytes, triangles: int) -> None:
    d = shapes.read_mesh(_write(tmp_path, name, content))
    assert d.indices.shape == (triangles, 3)
    np.testing.assert_allclose(np.linalg.norm(d.normals, axis=1), 1.0, atol=1e-12)
    assert _winding_agrees(d)
    print(f"{name}: accepted, {meshes.describe(d.info)}")


@pytest.mark.parametrize("name, content, message", REFUSED, ids=[c[0] for c in REFUSED])
def test_obj_refused(tmp_path: Path, name: str, content: str | bytes, message: str) -> None:
    with pytest.raises(meshes.MeshError) as err:
        shapes.read_mesh(_write(tmp_path, name, content))
    assert message in str(err.value)
    print(f"{name}: refused: {err.value}")


def test_concave_polygon_is_ear_clipped(tmp_path: Path) -> None:
    # A fan from corner 0 would cover area outside the polygon; ear clipping keeps the area.
    d = shapes.read_mesh(_write(tmp_path, "c.obj", ACCEPTED[5][1]))
    shoelace = 0.5 * abs(sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(
        [(0, 0), (2, 0), (2, 2), (1, 0.5), (0, 2)],
        [(2, 0), (2, 2), (1, 0.5), (0, 2), (0, 0)], strict=True)))
    assert _area(d) == pytest.approx(shoelace, rel=1e-12)


def test_ignored_statements_are_counted(tmp_path: Path) -> None:
    d = shapes.read_mesh(_write(tmp_path, "m.obj", ACCEPTED[6][1]))
    assert d.info.ignored == {"lines": 2, "points": 1}
    d = shapes.read_mesh(_write(tmp_path, "n.obj", ACCEPTED[7][1]))
    assert d.info.ignored == {"usemtl": 2, "mtllib": 2}


def test_normals_smooth_in_groups_flat_outside(tmp_path: Path) -> None:
    # Two triangles of area 1/2 at a right angle sharing the edge (0,0,0)-(0,1,0): (1 2 3) in
    # z = 0 (normal +Z by its winding) and (1 3 4) in x = 0 (normal +X); in one smoothing group
    # their shared corners get the area-weighted mean, outside any group each keeps its own.
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
    smooth = shapes.read_mesh(_write(tmp_path, "s.obj", "s 1\n" + text + "f 1 2 3\nf 1 3 4\n"))
    flat = shapes.read_mesh(_write(tmp_path, "f.obj", "s off\n" + text + "f 1 2 3\nf 1 3 4\n"))
    mixed = shapes.read_mesh(_write(tmp_path, "m.obj", text + "s 1\nf 1 2 3\ns 2\nf 1 3 4\n"))
    n1, n2 = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    mean = (n1 + n2) / np.linalg.norm(n1 + n2)
    origin = np.all(smooth.positions == 0, axis=1)
    assert origin.sum() == 1  # one shared vertex in the group
    np.testing.assert_allclose(smooth.normals[origin][0], mean, atol=1e-15)
    assert np.all(flat.positions == 0, axis=1).sum() == 2  # one per face
    np.testing.assert_allclose(sorted(map(tuple, flat.normals[np.all(flat.positions == 0, 1)])),
                               sorted([tuple(n1), tuple(n2)]), atol=1e-15)
    assert np.all(mixed.positions == 0, axis=1).sum() == 2  # different groups: not averaged
    assert "smooth in smoothing groups" in smooth.info.normals_computed
    assert "flat per face" in flat.info.normals_computed
    assert smooth.info.normals == "computed"


def test_file_normals_are_kept_and_obj_v_flipped(tmp_path: Path) -> None:
    d = shapes.read_mesh(_write(tmp_path, "q.obj", QUAD + "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                           "vn 0 0 5\nf 1/1/1 2/2/1 3/3/1 4/4/1\n"))
    np.testing.assert_array_equal(d.normals, np.tile([0.0, 0.0, 1.0], (4, 1)))
    np.testing.assert_array_equal(d.uvs[:, 1], 1.0 - d.positions[:, 1])  # v flipped
    assert d.info.normals == "file" and d.info.uvs == "file"


def test_same_mesh_for_both_renderers(tmp_path: Path) -> None:
    path = _write(tmp_path, "q.obj", QUAD + "f 1 2 3 4\n")
    assert shapes.load_mesh(path) is shapes.load_mesh(path)  # one cached, read-only object
    assert not shapes.load_mesh(path).positions.flags.writeable


PLY = """\
ply
format ascii 1.0
comment written by a test
element vertex 4
property float x
property float y
property float z
{extra}element face 1
property list uchar int vertex_indices
end_header
{rows}4 0 1 2 3
"""


def test_ply_with_normals_and_uvs(tmp_path: Path) -> None:
    extra = "property float nx\nproperty float ny\nproperty float nz\nproperty float s\n" \
            "property float t\n"
    rows = "0 0 0 0 0 1 0 0\n1 0 0 0 0 1 1 0\n1 1 0 0 0 1 1 1\n0 1 0 0 0 1 0 1\n"
    d = shapes.read_mesh(_write(tmp_path, "q.ply", PLY.format(extra=extra, rows=rows)))
    assert d.indices.shape == (2, 3) and _area(d) == pytest.approx(1.0)
    np.testing.assert_array_equal(d.normals, np.tile([0.0, 0.0, 1.0], (4, 1)))
    np.testing.assert_allclose(d.uvs[:, 1], 1.0 - d.positions[:, 1])  # t = 0 at the bottom
    assert d.info.normals == "file" and d.info.uvs == "file"


def test_ply_positions_only_gets_smooth_normals(tmp_path: Path) -> None:
    rows = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
    d = shapes.read_mesh(_write(tmp_path, "p.ply", PLY.format(extra="", rows=rows)))
    np.testing.assert_allclose(d.normals, np.tile([0.0, 0.0, 1.0], (4, 1)), atol=1e-15)
    assert d.info.normals == "computed" and d.info.uvs == "none"


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_ply_ascii_reads_with_any_line_end(tmp_path: Path, newline: str) -> None:
    # a lone CR (classic Mac OS) was refused as "no end_header": Python's (?m)^ knows only LF
    rows = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
    text = PLY.format(extra="", rows=rows).replace("\n", newline)
    path = tmp_path / "p.ply"
    path.write_bytes(text.encode("ascii"))
    d = shapes.read_mesh(path)
    np.testing.assert_array_equal(d.positions, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])


def _gltf(uvs: bool, material: bool) -> dict:  # type: ignore[type-arg]
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    n = np.array([[0, 0, 1]] * 3, np.float32)
    uv = np.array([[0.25, 0.0], [1.0, 0.0], [0.0, 0.75]], np.float32)  # (0, 0) = top-left
    idx = np.array([0, 1, 2], np.uint16)
    blob = p.tobytes() + n.tobytes() + uv.tobytes() + idx.tobytes() + b"\0\0"
    attributes = {"POSITION": 0, "NORMAL": 1, **({"TEXCOORD_0": 2} if uvs else {})}
    primitive = {"attributes": attributes, "indices": 3, **({"material": 0} if material else {})}
    views = [(0, 36), (36, 36), (72, 24), (96, 6)]
    return {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": [0.0, 0.0, 2.0], "scale": [2.0, 2.0, 2.0]}],
        "meshes": [{"primitives": [primitive]}],
        **({"materials": [{"name": "ignored"}]} if material else {}),
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(blob).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": o, "byteLength": n_} for o, n_ in views],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC2"},
            {"bufferView": 3, "componentType": 5123, "count": 3, "type": "SCALAR"}],
    }


@pytest.mark.parametrize("material", [False, True])
def test_gltf_positions_normals_uvs_and_node_transform(tmp_path: Path, material: bool) -> None:
    d = shapes.read_mesh(_write(tmp_path, "t.gltf", json.dumps(_gltf(True, material))))
    np.testing.assert_allclose(d.positions, [[0, 0, 2], [2, 0, 2], [0, 2, 2]])
    np.testing.assert_allclose(d.normals, np.tile([0.0, 0.0, 1.0], (3, 1)), atol=1e-15)
    # glTF's (0, 0) is the top-left already: the uvs are the file's, unflipped
    np.testing.assert_allclose(d.uvs, [[0.25, 0.0], [1.0, 0.0], [0.0, 0.75]])
    assert d.info.uvs == "file"


def test_glb_binary_container(tmp_path: Path) -> None:
    doc = _gltf(True, False)
    blob = base64.b64decode(doc["buffers"][0].pop("uri").split(",", 1)[1])
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = (struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(blob), 0x004E4942) + blob)
    data = struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body
    d = shapes.read_mesh(_write(tmp_path, "t.glb", data))
    assert d.indices.shape == (1, 3) and d.info.uvs == "file"
    np.testing.assert_allclose(d.uvs, [[0.25, 0.0], [1.0, 0.0], [0.0, 0.75]])


def test_broken_glb_and_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(meshes.MeshError, match=r"t\.glb: cannot read GLB file"):
        shapes.read_mesh(_write(tmp_path, "t.glb", b"not a glb at all"))
    with pytest.raises(meshes.MeshError, match=r"unsupported mesh type '\.fbx'"):
        shapes.read_mesh(_write(tmp_path, "t.fbx", b"Kaydara FBX Binary"))


def test_stl_facets_get_flat_normals(tmp_path: Path) -> None:
    # two facets at a right angle sharing an edge: flat normals, no averaging across the edge
    facet = " facet normal 0 0 0\n  outer loop\n{}  endloop\n endfacet\n"
    corners = [[(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 0, 0), (0, 1, 0), (0, 0, 1)]]
    text = "solid t\n" + "".join(facet.format("".join(
        f"   vertex {x} {y} {z}\n" for x, y, z in tri)) for tri in corners) + "endsolid t\n"
    d = shapes.read_mesh(_write(tmp_path, "t.stl", text))
    assert d.indices.shape == (2, 3) and d.info.normals == "computed"
    np.testing.assert_allclose(d.normals[d.indices[0]], np.tile([0.0, 0.0, 1.0], (3, 1)))
    np.testing.assert_allclose(d.normals[d.indices[1]], np.tile([1.0, 0.0, 0.0], (3, 1)))


SCENE = """\
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [0.0, 0.0, 3.0]
intensity = 1.0
[materials.m]
kd = 0.5
{map}
[[objects]]
shape = "mesh"
material = "m"
path = "{mesh}"
"""


def test_missing_uvs_allowed_unless_a_map_needs_them(tmp_path: Path, make_scene) -> None:  # type: ignore[no-untyped-def]
    from PIL import Image

    _write(tmp_path, "quad.obj", QUAD + "f 1 2 3 4\n")
    Image.new("RGB", (2, 2)).save(tmp_path / "tex.png")
    scene = make_scene(SCENE.format(map="", mesh="quad.obj"))
    assert scene.objects[0].path is not None
    with pytest.raises(SceneError) as err:
        make_scene(SCENE.format(map='diffuse_map = "tex.png"', mesh="quad.obj"), name="bad.toml")
    text = str(err.value)
    assert "bad.toml: objects[0].path" in text and "materials.m.diffuse_map needs them" in text


def test_scene_names_the_mesh_file_line(tmp_path: Path, make_scene) -> None:  # type: ignore[no-untyped-def]
    _write(tmp_path, "broken.obj", TRI + "f 1 2 9\n")
    with pytest.raises(SceneError) as err:
        make_scene(SCENE.format(map="", mesh="broken.obj"), name="s.toml")
    assert "s.toml: objects[0].path" in str(err.value)
    assert "broken.obj:4: position index 9 out of range" in str(err.value)



# -- the shipped real models (tools/make_meshes.py) ----------------------------------------
ROOT = Path(__file__).resolve().parent.parent
MESHES = ROOT / "reference_scenes" / "meshes"


def _make_meshes():  # type: ignore[no-untyped-def]
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_meshes", ROOT / "tools" / "make_meshes.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_real_model_meshes_regenerate_bit_for_bit() -> None:
    make_meshes = _make_meshes()
    for name, recipe in make_meshes.FILES.items():
        assert (MESHES / name).read_bytes() == recipe().encode("ascii"), (
            f"{name} differs from tools/make_meshes.py: rerun it")


def test_real_models_are_what_the_scenes_claim() -> None:
    vase = shapes.read_mesh(MESHES / "teapot_like_vase.obj")
    assert vase.info.uvs == "none" and vase.info.normals == "computed"
    assert "smooth in smoothing groups" in vase.info.normals_computed
    assert "flat per face" in vase.info.normals_computed
    assert vase.info.ignored["lines"] == 1 and _winding_agrees(vase)
    figure = shapes.read_mesh(MESHES / "figure_interpenetrating.obj")
    assert figure.info.uvs == "file" and figure.info.normals == "file"
    assert _winding_agrees(figure)


def test_gltf_and_obj_of_one_model_render_alike_and_pass(tmp_path: Path) -> None:
    # The shipped figure written as GLB by trimesh (a writer independent of our reader): both
    # files must give the raster the same picture, and the GLB scene must pass against Mitsuba.
    import dataclasses

    import trimesh

    import rt_shading
    from validate.runner import RunSettings, run_scene
    from validate.scene.loader import load_scene

    d = shapes.read_mesh(MESHES / "figure_interpenetrating.obj")
    uv = d.uvs.copy()
    uv[:, 1] = 1.0 - uv[:, 1]  # trimesh keeps OBJ's convention; its writer flips to glTF's
    mesh = trimesh.Trimesh(d.positions, d.indices, vertex_normals=d.normals, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv))
    (tmp_path / "figure.glb").write_bytes(trimesh.exchange.gltf.export_glb(
        trimesh.Scene(mesh), include_normals=True))
    scene = load_scene(ROOT / "reference_scenes" / "real_figure_point.toml")
    small = dataclasses.replace(scene.render, width=48, height=48)
    obj_scene = dataclasses.replace(scene, render=small)
    glb_scene = dataclasses.replace(obj_scene, objects=(dataclasses.replace(
        scene.objects[0], path=tmp_path / "figure.glb"),))
    info = shapes.mesh_info(tmp_path / "figure.glb")
    assert info.normals == "file" and info.uvs == "file"
    # the GLB stores 1 - v in float32 and the reader flips it twice: one float32 ulp at 1
    np.testing.assert_allclose(shapes.load_mesh(tmp_path / "figure.glb").uvs,
                               shapes.load_mesh(MESHES / "figure_interpenetrating.obj").uvs,
                               rtol=0, atol=2.0**-23)
    a = rt_shading.render(obj_scene).rgb
    b = rt_shading.render(glb_scene).rgb
    # float32 storage of the same float64 arrays on both paths: equal to a few ulp
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6 * float(a.max()))
    result = run_scene(glb_scene, RunSettings(timing_frames=0, deviations=False))
    assert result.passed, result.verdict.reasons


@pytest.mark.parametrize("binary", [False, True])
def test_concave_ply_polygon_is_ear_clipped(tmp_path: Path, binary: bool) -> None:
    # A C-shaped octagon (area 2.5) whose corner 0 lies on the notch: trimesh's fan from it
    # covers the notch and overlaps itself (|area| 5.5); the PLY reader ear-clips it as OBJ's.
    c = [(1, -0.5), (-0.5, -0.5), (-0.5, 0.5), (1, 0.5), (1, 1), (-1, 1), (-1, -1), (1, -1)]
    head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
            "element vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n").encode()
    if binary:
        body = b"".join(struct.pack("<3f", x, y, 0.0) for x, y in c)
        body += struct.pack("<B8i", 8, *range(8))
    else:
        body = ("".join(f"{x} {y} 0\n" for x, y in c) + "8 0 1 2 3 4 5 6 7\n").encode()
    path = tmp_path / "c.ply"
    path.write_bytes(head + body)
    d = shapes.read_mesh(path)
    p, t = d.positions, d.indices
    signed = 0.5 * np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])[:, 2]
    assert len(t) == 6 and np.all(signed > 0)  # counter-clockwise seen from +z, as the file
    assert np.abs(signed).sum() == pytest.approx(2.5, rel=1e-12)


def test_only_cr_lf_end_obj_lines(tmp_path: Path) -> None:
    # A comment holding byte 0x85 (cp1252's ellipsis, NEL when read as Latin-1), a form feed or
    # U+2028 stays a comment: nothing after it is parsed, and the line numbers stay the file's.
    quad = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
    for comment in (b"# made by tool\x85 v 5 5 5", b"# page\x0cbreak",
                    "# a\u2028v 5 5 5".encode()):
        path = tmp_path / "c.obj"
        path.write_bytes(comment + b"\n" + quad + b"f 1 2 3 4\n")
        d = shapes.read_mesh(path)
        assert len(d.positions) == 4 and d.info.ignored == {}
        path.write_bytes(comment + b"\n" + quad + b"f 1 2 9\n")
        with pytest.raises(meshes.MeshError, match=r"c\.obj:6: position index 9 out of range "
                                                    r"\(the file has 4 positions"):
            shapes.read_mesh(path)


# -- PLY as Blender, MeshLab and hand-written exporters write it (validate.scene.ply_reader) -----
# Five vertices; a quad, a triangle and a convex pentagon: mixed corner counts, as Blender's
# binary PLY export writes n-gons. trimesh's binary reader took every face's count from the
# first face and refused the file ("PLY is unexpected length!") or misread it.
PLY_V = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.5, 1.5, 0.0),
         (2.0, 0.0, 0.0), (2.0, 1.0, 0.0)]
PLY_F = [[0, 1, 2, 3], [3, 2, 4], [1, 5, 6, 2, 4]]
_CODES = {"uchar": "B", "int": "i", "uint": "I", "float": "f", "double": "d", "ushort": "H"}


def _ply(fmt: str, vprops: Sequence[tuple[str, str]], rows: Sequence[tuple[float, ...]],
         fprops: Sequence[tuple[str, ...]], frows: Sequence[tuple[object, ...]],
         comments: str = "comment made by hand\nobj_info a line of info\n") -> bytes:
    """A PLY file: vprops (type, name); fprops ("list", count type, item type, name) or
    (type, name); frows hold a list for each list property."""
    head = f"ply\nformat {fmt} 1.0\n{comments}element vertex {len(rows)}\n"
    head += "".join(f"property {t} {n}\n" for t, n in vprops)
    head += f"element face {len(frows)}\n"
    head += "".join(f"property list {p[1]} {p[2]} {p[3]}\n" if p[0] == "list"
                    else f"property {p[0]} {p[1]}\n" for p in fprops) + "end_header\n"
    if fmt == "ascii":
        body = "".join(" ".join(map(str, r)) + "\n" for r in rows)
        for r in frows:
            body += " ".join(" ".join(map(str, [len(x), *x])) if p[0] == "list" else str(x)  # type: ignore[arg-type, misc]
                             for p, x in zip(fprops, r, strict=True)) + "\n"
        return (head + body).encode()
    e = "<" if fmt == "binary_little_endian" else ">"
    data = b"".join(struct.pack(e + "".join(_CODES[t] for t, _ in vprops), *r) for r in rows)
    for r in frows:
        for p, x in zip(fprops, r, strict=True):
            if p[0] == "list":
                data += struct.pack(e + _CODES[p[1]] + _CODES[p[2]] * len(x), len(x), *x)  # type: ignore[arg-type, misc]
            else:
                data += struct.pack(e + _CODES[p[0]], x)
    return head.encode() + data


PLY_FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]
XYZ = [("float", "x"), ("float", "y"), ("float", "z")]
INDICES = [("list", "uchar", "int", "vertex_indices")]


@pytest.mark.parametrize("fmt", PLY_FORMATS)
def test_ply_mixed_polygons_every_format(tmp_path: Path, fmt: str) -> None:
    # and extra properties in any order (MeshLab's colour, quality), double coordinates, an int
    # list count with uint indices named vertex_index, a face scalar before the list
    vprops = [("uchar", "red"), ("double", "z"), ("float", "quality"), ("double", "x"),
              ("uchar", "green"), ("float", "y"), ("uchar", "blue")]
    rows = [(200, z, 0.5, x, 100, y, 50) for x, y, z in PLY_V]
    fprops = [("int", "flags"), ("list", "int", "uint", "vertex_index"), ("uchar", "red")]
    path = _write(tmp_path, "m.ply", _ply(fmt, vprops, rows, fprops,
                                          [(7, f, 9) for f in PLY_F]))
    d = shapes.read_mesh(path)
    assert d.info.faces == 3 and d.info.triangles == 2 + 1 + 3 == len(d.indices)
    assert _area(d) == pytest.approx(1.0 + 0.25 + 1.0 + 0.25, rel=1e-12)
    np.testing.assert_allclose(d.normals, np.tile([0.0, 0.0, 1.0], (len(d.normals), 1)))
    assert _winding_agrees(d)
    ascii_ = shapes.read_mesh(_write(tmp_path, "a.ply", _ply("ascii", XYZ, PLY_V, INDICES,
                                                             [(f,) for f in PLY_F])))
    np.testing.assert_array_equal(d.positions[d.indices], ascii_.positions[ascii_.indices])
    assert d.info.ignored == {"vertex property 'red'": 7, "vertex property 'quality'": 7,
                              "vertex property 'green'": 7, "vertex property 'blue'": 7,
                              "face property 'flags'": 3, "face property 'red'": 3}


@pytest.mark.parametrize("fmt", PLY_FORMATS)
def test_ply_normals_uvs_and_wedge_uvs(tmp_path: Path, fmt: str) -> None:
    vprops = [*XYZ, ("float", "nx"), ("float", "ny"), ("float", "nz"), ("float", "s"),
              ("float", "t")]
    rows = [(x, y, z, 0.0, 0.0, 2.0, x / 2, y / 2) for x, y, z in PLY_V]
    d = shapes.read_mesh(_write(tmp_path, "b.ply", _ply(fmt, vprops, rows, INDICES,
                                                        [(f,) for f in PLY_F])))
    assert d.info.normals == "file" and d.info.uvs == "file"
    np.testing.assert_array_equal(d.normals, np.tile([0.0, 0.0, 1.0], (len(PLY_V), 1)))
    np.testing.assert_allclose(d.uvs, np.array([[x / 2, 1 - y / 2] for x, y, _ in PLY_V]))
    # MeshLab's per-corner uvs: a face list `texcoord` of 2 values per corner; the quad's corner
    # at vertex 2 has another uv than the triangle's there, so that vertex is split
    wedge: list[list[float]] = [[0, 0, 1, 0, 1, 1, 0, 1], [0, 1, 0.5, 0.5, 0.5, 1.5], [0, 0, 1, 0, 1, 1, 0, 1, 0.5, 2]]
    fprops = [*INDICES, ("list", "uchar", "float", "texcoord")]
    w = shapes.read_mesh(_write(tmp_path, "w.ply", _ply(fmt, XYZ, PLY_V, fprops,
                                                        list(zip(PLY_F, wedge, strict=True)))))
    assert w.info.uvs == "file" and w.info.faces == 3
    for f, (poly, tc) in enumerate(zip(PLY_F, wedge, strict=True)):
        for c, vertex in enumerate(poly):  # every corner of the face carries its own uv
            at = np.all(w.positions == PLY_V[vertex], axis=1) & np.all(
                w.uvs == [tc[2 * c], 1 - tc[2 * c + 1]], axis=1)
            assert at.any(), (f, c)
    np.testing.assert_allclose(w.normals, np.tile([0.0, 0.0, 1.0], (len(w.normals), 1)))


def _refusals() -> list[tuple[str, bytes, str]]:
    good = [(f,) for f in PLY_F]
    out = []
    for fmt in PLY_FORMATS:
        short = fmt.split("_")[1] if "_" in fmt else fmt
        ok = _ply(fmt, XYZ, PLY_V, INDICES, good)
        out += [
            (f"oor_{short}", _ply(fmt, XYZ, PLY_V, INDICES, [([0, 1, 9],), *good]),
             "face 0: vertex index 9 out of range (the file has 7 vertices"),
            (f"negative_{short}", _ply(fmt, XYZ, PLY_V, INDICES, [*good, ([0, 1, -1],)]),
             "face 3: vertex index -1 out of range"),
            (f"two_corners_{short}", _ply(fmt, XYZ, PLY_V, INDICES, [*good, ([0, 1],)]),
             "face 3: a face needs at least 3 corners, got 2"),
            (f"no_faces_{short}", _ply(fmt, XYZ, PLY_V, INDICES, []), "no faces"),
        ]
        if fmt != "ascii":
            out += [(f"truncated_faces_{short}", ok[:-5],
                     "the file ends inside element 'face' 2 of 3"),
                    (f"truncated_vertices_{short}", ok[:ok.index(b"end_header\n") + 11 + 30],
                     "the file ends inside element 'vertex' 2 of 7"),
                    (f"trailing_{short}", ok + b"\x01\x02", "2 bytes after the last element")]
    text = _ply("ascii", XYZ, PLY_V, INDICES, good).decode()
    out += [
        ("truncated_ascii", text.rsplit("\n", 2)[0].encode() + b"\n",
         "the file ends at element 'face' 2 of 3"),
        ("extra_value_ascii", text.replace("3 3 2 4\n", "3 3 2 4 8\n").encode(),
         "line 20: element 'face' 1 (of 3): 1 values more"),
        ("bad_number_ascii", text.replace("0.5 1.5 0.0", "0.5 1,5 0.0").encode(),
         "line 16: element 'vertex' 4 (of 7): 'y' '1,5' is not a number"),
        ("extra_row_ascii", (text + "3 0 1 2\n").encode(), "data after the last element"),
        ("no_end_header", text.replace("end_header", "end_head").encode(), "no 'end_header'"),
        ("not_ply", b"solid x\n", "not a PLY file"),
        ("bad_format", text.replace("ascii 1.0", "binary 1.0").encode(), "header line 2: format"),
        ("float_count", text.replace("list uchar int", "list float int").encode(),
         "header line 10: 'property list COUNT_TYPE ITEM_TYPE NAME' needs an integer count"),
        ("no_index_list", text.replace("vertex_indices", "corners").encode(),
         "no list property vertex_indices or vertex_index"),
    ]
    return out


PLY_REFUSED = _refusals()


@pytest.mark.parametrize("name, content, message", PLY_REFUSED, ids=[c[0] for c in PLY_REFUSED])
def test_ply_refused_naming_element_and_row(tmp_path: Path, name: str, content: bytes,
                                           message: str) -> None:
    # before: silently read (a truncated ascii body lost its last face; a negative index went
    # to the renderers), IndexError tracebacks, or trimesh's "PLY is unexpected length!"
    with pytest.raises(meshes.MeshError) as err:
        shapes.read_mesh(_write(tmp_path, f"{name}.ply", content))
    assert str(err.value).startswith(f"{name}.ply: ") and message in str(err.value)


def test_scene_with_broken_ply_names_scene_key_and_face(tmp_path: Path, make_scene) -> None:
    _write(tmp_path, "broken.ply", _ply("binary_little_endian", XYZ, PLY_V, INDICES,
                                        [([0, 1, 9],)]))
    with pytest.raises(SceneError) as err:
        make_scene(SCENE.format(map="", mesh="broken.ply"), name="s.toml")
    assert "s.toml: objects[0].path" in str(err.value)
    assert "broken.ply: face 0: vertex index 9 out of range" in str(err.value)


# -- OBJ: numbers as C reads them; zero normals on faces that cover pixels -----------------------
@pytest.mark.parametrize("text, message", [
    ("v 1_0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "n.obj:1: cannot parse 'v 1_0 0 0'"),
    ("v \u0661 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "n.obj:1: cannot parse"),
    (TRI + "f \uff11 2 3\n", "n.obj:4: bad position index"),
    (TRI + "f 1_0 2 3\n", "n.obj:4: bad position index '1_0'"),
    (TRI + "vt 0 0\nf 1/\u0661 2/1 3/1\n", "n.obj:5: bad uv index"),
])
def test_obj_numbers_python_would_take(tmp_path: Path, text: str, message: str) -> None:
    # float('1_0') is 10.0 and int('\u0661') is 1 in Python: no OBJ reader takes them
    with pytest.raises(meshes.MeshError, match=re.escape(message)):
        shapes.read_mesh(_write(tmp_path, "n.obj", text))
    ok = shapes.read_mesh(_write(tmp_path, "ok.obj", "v 0e0 +1.E+00 -.5\nv 1e+02 0 0\n"
                                 "v 0 1E2 0\nf 1 2 3\n"))
    np.testing.assert_array_equal(ok.positions[ok.indices[0]],
                                  [[0.0, 1.0, -0.5], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0]])


@pytest.mark.parametrize("name, text, message", [
    ("bowtie.obj", "v 0 0 0\nv 1 1 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 4\n",
     "bowtie.obj:5: a face of non-zero area gets a zero computed normal at a corner: the "
     "polygon's "
     "corners enclose no net area"),
    ("double.obj", "s 1\n" + QUAD + "f 1 2 3 4\nf 1 4 3 2\n",
     "double.obj:6: a face of non-zero area gets a zero computed normal at a corner: the "
     "area-weighted normals of the faces around it cancel"),
])
def test_zero_computed_normals_on_visible_faces_refused(tmp_path: Path, name: str, text: str,
                                                        message: str) -> None:
    # before: loaded with (0, 0, 0) normals; the scene then failed with "no interior pixels"
    # (every sample flagged at the n.v = 0 cut), naming no cause
    with pytest.raises(meshes.MeshError, match=re.escape(message)):
        shapes.read_mesh(_write(tmp_path, name, text))
    # a zero normal the FILE gives is its data: kept (hard_degenerate_mesh: black on both
    # sides, flagged as grazing)
    kept = shapes.read_mesh(_write(tmp_path, "z.obj", TRI + "vn 0 0 0\nf 1//1 2//1 3//1\n"))
    assert kept.info.normals == "file" and not np.linalg.norm(kept.normals, axis=1).any()


def test_degenerate_faces_keep_loading(tmp_path: Path) -> None:
    # zero-area faces (a repeated corner, collinear corners) cover no pixel: their zero
    # normals are harmless, and exporters write such faces
    d = shapes.read_mesh(_write(tmp_path, "d.obj", QUAD + "v 2 0 0\nf 1 2 2 3 4\nf 1 2 5\n"))
    assert d.info.faces == 2 and _area(d) == pytest.approx(1.0)
    double = _ply("ascii", XYZ, PLY_V, INDICES, [([0, 1, 2, 3],), ([0, 3, 2, 1],)])
    with pytest.raises(meshes.MeshError, match=r"d\.ply: face 0: a face of non-zero area gets "
                                               r"a zero computed normal .* cancel"):
        shapes.read_mesh(_write(tmp_path, "d.ply", double))
