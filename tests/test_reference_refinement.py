"""The reference's meshes are subdivided where a triangle is much larger than the camera's
distance to its target (validate.reference.mitsuba.adapter.subdivide): Mitsuba's float32 hit on
such a triangle errs by up to ~1e3 eps times its size, the raster's by a few eps times the
coordinates. The subdivision keeps the surface and its interpolated attributes."""

from __future__ import annotations

import numpy as np
import pytest

from validate.reference.mitsuba import adapter
from validate.scene import shapes

EPS32 = 2.0**-24


def _interpolate(mesh: shapes.TriangleMesh, triangle: int, b: np.ndarray) -> np.ndarray:
    """Position, normal and uv (8 values) at barycentrics b (n, 3) of one triangle."""
    idx = mesh.indices[triangle].astype(np.int64)
    attrs = np.concatenate([mesh.positions, mesh.normals, mesh.uvs], axis=1).astype(np.float64)
    return b @ attrs[idx]


def test_subdivision_keeps_the_surface_and_its_attributes() -> None:
    rng = np.random.default_rng(5)
    p = rng.normal(size=(4, 3)).astype(np.float32) * 100
    n = rng.normal(size=(4, 3)).astype(np.float32)
    uv = rng.random((4, 2)).astype(np.float32)
    t = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    mesh = shapes.TriangleMesh(p, n, uv, t)
    fine = adapter.subdivide(mesh, 2)
    assert fine.indices.shape == (2 * 16, 3)
    # each child's corners interpolate its parent's attributes linearly (to float32 rounding
    # of the midpoints: half an ulp of the coordinates, 2^-24 relative, per level)
    for child in range(len(fine.indices)):
        parent = child // 16
        corners = _interpolate(fine, child, np.eye(3))
        pp = mesh.positions[mesh.indices[parent]].astype(np.float64)
        # the child's corners as barycentrics of the parent (least squares in its plane)
        b, *_ = np.linalg.lstsq(np.vstack([pp.T, np.ones(3)]),
                                np.vstack([corners[:, :3].T, np.ones(3)]), rcond=None)
        assert np.all(b > -1e-6) and np.all(b < 1 + 1e-6)
        expected = _interpolate(mesh, parent, b.T)
        scale = np.abs(np.concatenate([p, n, uv], axis=1)).max(axis=0)
        assert np.all(np.abs(corners - expected) <= 8 * EPS32 * scale + 1e-12)
    # the winding (the geometric normal's side) is the parent's for every child
    def face_normals(m: shapes.TriangleMesh) -> np.ndarray:
        q = m.positions.astype(np.float64)[m.indices.astype(np.int64)]
        return np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    parents = np.repeat(face_normals(mesh), 16, axis=0)
    assert np.all(np.einsum("ij,ij->i", face_normals(fine), parents) > 0)
    # crack-free: the two parents' shared edge 0-2 is split at the same vertices from both sides
    on_edge = [i for i, q in enumerate(fine.positions.astype(np.float64))
               if np.linalg.norm(np.cross(q - p[0], p[2] - p[0])) < 1e-3 * np.linalg.norm(p[2] - p[0])**2]
    assert len(on_edge) == 5  # the two corners and 3 midpoints, each once


def test_levels_follow_the_longest_edge_against_the_view_distance() -> None:
    square = shapes.TriangleMesh(
        np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], np.float32) * 300,
        np.tile(np.array([0, 1, 0], np.float32), (4, 1)), np.zeros((4, 2), np.float32),
        np.array([[0, 2, 1], [0, 3, 2]], np.uint32))
    diagonal = 600 * np.sqrt(2)
    assert adapter.refinement_level(square, diagonal) == 0
    assert adapter.refinement_level(square, diagonal / 2) == 1
    assert adapter.refinement_level(square, diagonal / 5) == 3
    assert adapter.refinement_level(square, float("inf")) == 0


SLIVER = """
    [render]
    width = 48
    height = 32
    ssaa = 2
    [camera]
    position = [0.3, 1.5, 2.0]
    target = [0.0, 0.0, 0.0]
    fov = 50.0
    [[lights]]
    type = "point"
    position = [0.5, 1.0, 0.5]
    intensity = 5.0
    [materials.m]
    kd = [0.8, 0.7, 0.6]
    [[objects]]
    shape = "cube"
    material = "m"
    position = [0.0, -0.5, 0.0]
    scale = [1.0, 1.0, 100.0]
    rotation = [0.0, 30.0, 0.0]
    """


def test_a_sliver_cube_is_an_exact_scene_and_its_triangles_keep_their_ids(  # type: ignore[no-untyped-def]
        make_scene, gl_context, mitsuba_variant) -> None:
    """Found by a probe: a cube stretched along z, 2.5 m from the camera. Mitsuba's hit points
    on its long triangles are off by up to ~1e3 eps times their length (stretched 1000 x: max_rel
    7.5e-3 against the raster's exact shading; 100 x, as here: rel_mae 2.6e-5 and max_rel
    2.9e-4, a fail); refined, rel_mae 2.4e-6: it passes as an exact scene. The coverage pass
    still names the cube's own 12 triangles (the crease check compares them with the
    raster's)."""
    from validate.reference.sources import DirectReferences
    from validate.runner import RunSettings, run_scene
    from validate.scene.passes import COVERAGE

    scene = make_scene(SLIVER)
    assert adapter.object_levels(shapes.camera_relative(scene))[0] == 4  # 100 m / 2^4 < 4 d
    result = run_scene(scene, RunSettings(timing_frames=0, deviations=False))
    assert result.passed, result.verdict.reasons
    coverage, _ = DirectReferences().get(scene, COVERAGE)
    ids = np.rint(coverage.rgb[..., 2])
    hit = coverage.rgb[..., 0] > 0
    assert hit.any() and set(np.unique(ids[hit])) <= set(range(12))


def test_refinement_is_off_without_a_view_distance(make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(SLIVER)
    assert adapter.refine_length(scene) == pytest.approx(
        adapter.REFINE_EDGE * np.linalg.norm([0.3, 1.5, 2.0]))
