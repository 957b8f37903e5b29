"""Meshes and transforms: the uv, normal and winding conventions of DESIGN.md."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from validate.scene import shapes
from validate.scene.model import SceneObject


def _winding_agrees(mesh: shapes.TriangleMesh) -> bool:
    fn = mesh.face_normals()
    vn = mesh.normals[mesh.indices].sum(axis=1)
    return bool(np.all(np.einsum("ij,ij->i", fn, vn) > 0))


def test_plane_uv_and_normal() -> None:
    mesh = shapes.plane()
    p, uv = mesh.positions, mesh.uvs
    assert np.all(p[:, 1] == 0.0)
    np.testing.assert_array_equal(uv[:, 0], p[:, 0] + 0.5)
    np.testing.assert_array_equal(uv[:, 1], p[:, 2] + 0.5)
    assert np.all(mesh.normals == (0.0, 1.0, 0.0))
    assert _winding_agrees(mesh) and mesh.triangle_count == 2


@pytest.mark.parametrize("segments, rings", [(3, 2), (8, 4), (64, 32)])
def test_sphere_uv_convention(segments: int, rings: int) -> None:
    mesh = shapes.sphere(1.5, segments, rings)
    p, n, uv = (a.astype(np.float64) for a in (mesh.positions, mesh.normals, mesh.uvs))
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.5, rtol=1e-6)
    np.testing.assert_allclose(n, p / 1.5, atol=1e-6)
    # v = acos(y / r) / pi everywhere
    np.testing.assert_allclose(uv[:, 1], np.arccos(np.clip(p[:, 1] / 1.5, -1, 1)) / math.pi,
                               atol=1e-6)
    # u = atan2(-z, x) / 2 pi wrapped to [0, 1), except the duplicated seam column (u = 1)
    # and the pole vertices (no defined u)
    body = np.abs(p[:, 1]) < 1.5 * (1 - 1e-6)
    u = np.mod(np.arctan2(-p[:, 2], p[:, 0]) / (2 * math.pi), 1.0)
    seam = body & np.isclose(uv[:, 0], 1.0)
    np.testing.assert_allclose(uv[body & ~seam, 0], u[body & ~seam], atol=1e-6)
    assert np.allclose(u[seam], 0.0, atol=1e-6) or np.allclose(u[seam], 1.0, atol=1e-6)
    assert _winding_agrees(mesh)
    assert mesh.triangle_count == segments * 2 * (rings - 1)


def test_sphere_pole_is_plus_y_at_v0() -> None:
    mesh = shapes.sphere(1.0, 16, 8)
    top = mesh.uvs[:, 1] == 0.0
    assert np.allclose(mesh.positions[top], (0, 1, 0))


def test_cube_faces_seen_from_outside() -> None:
    mesh = shapes.cube()
    assert mesh.triangle_count == 12 and _winding_agrees(mesh)
    p, n, uv = mesh.positions, mesh.normals, mesh.uvs
    assert np.all(np.abs(p) == 0.5)
    for normal, right, down in shapes._CUBE_FACES:
        face = np.all(n == normal, axis=1)
        assert face.sum() == 4
        # u grows along `right`, v along `down`, both over [0, 1]
        np.testing.assert_allclose(uv[face, 0], p[face] @ np.array(right) + 0.5)
        np.testing.assert_allclose(uv[face, 1], p[face] @ np.array(down) + 0.5)
        # right x down = -normal for a right-handed view from outside (u right, v down)
        assert np.allclose(np.cross(right, down), -np.array(normal))
    top = np.all(n == (0, 1, 0), axis=1)
    np.testing.assert_allclose(uv[top], p[top][:, [0, 2]] + 0.5)  # as the plane


def _obj(**kw) -> SceneObject:  # type: ignore[no-untyped-def]
    return SceneObject(key="objects[0]", index=0, shape="plane", material="m", **kw)


def test_rotation_order_x_then_y_then_z() -> None:
    # DESIGN.md / conformance c1: [90, 90, 30] takes the +Y normal to (cos 30, sin 30, 0)
    m = shapes.world_from_object(_obj(rotation=(90.0, 90.0, 30.0)))
    n = shapes.normal_matrix(m) @ np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(n, (math.cos(math.radians(30)), math.sin(math.radians(30)), 0),
                               atol=1e-12)


def test_scale_first_then_rotate_then_translate() -> None:
    m = shapes.world_from_object(_obj(position=(1.0, 2.0, 3.0), rotation=(0.0, 0.0, 90.0),
                                      scale=(2.0, 1.0, 1.0)))
    # x scaled by 2 to (2, 0, 0), rotated 90 deg about Z to (0, 2, 0), moved
    np.testing.assert_allclose(m @ [1.0, 0.0, 0.0, 1.0], [1.0, 4.0, 3.0, 1.0], atol=1e-12)


def test_nonuniform_scale_normals_use_the_inverse_transpose() -> None:
    # An ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 has normal ~ (x/a^2, y/b^2, z/c^2)
    a, b, c = 2.0, 0.5, 1.0
    mesh = shapes.to_world(shapes.sphere(1.0, 32, 16), shapes.world_from_object(
        _obj(scale=(a, b, c))))
    p = mesh.positions.astype(np.float64)
    expected = p / np.array([a * a, b * b, c * c])
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(mesh.normals, expected, atol=1e-5)


def test_mirroring_transform_keeps_the_winding_consistent() -> None:
    mesh = shapes.to_world(shapes.cube(), shapes.world_from_object(_obj(scale=(-1.0, 1.0, 1.0))))
    assert _winding_agrees(mesh)


def test_obj_loader_flips_v_and_triangulates(tmp_path: Path) -> None:
    path = tmp_path / "quad.obj"
    path.write_text("""# a quad as one polygon, negative indices for the normal
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
f 1/1/-1 2/2/-1 3/3/-1 4/4/-1
""")
    mesh = shapes.load_obj(path)
    assert mesh.triangle_count == 2
    # OBJ v = 0 is the bottom of the image: (0, 0) becomes v = 1
    np.testing.assert_allclose(mesh.uvs[mesh.positions[:, 1] == 0, 1], 1.0)
    np.testing.assert_allclose(mesh.uvs[mesh.positions[:, 1] == 1, 1], 0.0)


@pytest.mark.parametrize("text, message", [
    ("v 0 0 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1\n", "out of range"),
    ("v 0 0 x\n", "cannot parse"),
    ("# empty\n", "no faces"),
])
def test_obj_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(shapes.MeshError, match=message):
        shapes.load_obj(path)
