"""Creases within one object: a sample that the two renderers put on faces either side of a
crease is a coverage disagreement, not an interior pixel (validate.judge.creases)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from validate.judge.creases import across_creases, corner_ids, smoothly_joined
from validate.judge.masks import coverage_masks
from validate.scene import shapes


def _face_of(mesh: shapes.TriangleMesh) -> np.ndarray:
    """(m,) the axis and sign of each triangle's face normal (a cube's face)."""
    n = mesh.normals[np.asarray(mesh.indices)[:, 0]]
    return np.argmax(np.abs(n), axis=1) * 2 + (n[np.arange(len(n)), np.argmax(np.abs(n), 1)] > 0)


def test_a_cubes_faces_are_joined_within_a_face_and_not_across_an_edge() -> None:
    mesh = shapes.cube()
    face = _face_of(mesh)
    m = mesh.triangle_count
    a, b = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    joined = smoothly_joined(mesh, a.ravel(), b.ravel()).reshape(m, m)
    np.testing.assert_array_equal(joined, face[:, None] == face[None, :])


def test_a_smooth_spheres_neighbours_are_joined() -> None:
    # every pair of triangles sharing an edge in position carries the same normals there; the
    # uv seam's pairs (u = 0 against u = 1) only when the uv does not count
    mesh = shapes.sphere(1.0, 16, 8)
    _, located = corner_ids(mesh, with_uv=False)
    pairs = [(i, j) for i in range(len(located)) for j in range(i + 1, len(located))
             if len(set(located[i]) & set(located[j])) == 2]
    a, b = np.array(pairs).T
    assert len(a) > 200
    assert smoothly_joined(mesh, a, b, with_uv=False).all()
    seam = ~smoothly_joined(mesh, a, b, with_uv=True)
    assert 0 < seam.sum() < 0.1 * len(a)


CUBE = """\
[render]
width = {width}
height = {height}
ssaa = {ssaa}
[camera]
position = {camera}
target = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [2.0, 1.0, 2.0]
intensity = 5.0
[materials.m]
kd = [0.5, 0.5, 0.5]
[[objects]]
shape = "cube"
material = "m"
rotation = {rotation}
"""


def _cube_scene(make_scene, width=4, height=2, ssaa=1, camera=(0.0, 0.0, 3.0),  # type: ignore[no-untyped-def]
                rotation=(0.0, 0.0, 0.0)):
    return make_scene(CUBE.format(width=width, height=height, ssaa=ssaa, camera=list(camera),
                                  rotation=list(rotation)))


def test_coverage_masks_leave_out_a_sample_across_a_crease_and_keep_one_across_a_diagonal(
        make_scene) -> None:  # type: ignore[no-untyped-def]
    scene = _cube_scene(make_scene)
    mesh = shapes.object_mesh(scene.objects[0])
    face = _face_of(mesh)
    first = int(np.nonzero(face == face[0])[0][0])
    same_face = int(np.nonzero(face == face[0])[0][1])  # the other half of the same face
    other_face = int(np.nonzero(face != face[0])[0][0])
    raster_triangles = np.full((2, 4), first)
    reference_triangles = raster_triangles.copy()
    reference_triangles[0, 1] = same_face  # across the face's diagonal: the model is continuous
    reference_triangles[1, 2] = other_face  # across a cube edge: it jumps
    ids = np.ones((2, 4), np.int32)
    raster = SimpleNamespace(object_ids=ids, back_side=np.zeros((2, 4), bool),
                             primitive_ids=raster_triangles, interior=np.ones((2, 4), bool),
                             background=np.zeros((2, 4), bool),
                             discontinuity=np.zeros((2, 4), bool))
    coverage = np.stack([ids, np.zeros((2, 4)), reference_triangles], axis=-1).astype(np.float32)
    references = SimpleNamespace(get=lambda scene, spec: (SimpleNamespace(rgb=coverage), True))
    counts: dict[str, int] = {}
    masks = coverage_masks(scene, raster, references, counts)
    expected = np.ones((2, 4), bool)
    expected[1, 2] = False
    np.testing.assert_array_equal(masks.interior, expected)
    assert counts["crease_disagreement"] == 1 and counts["coverage_disagreement"] == 1
    # without the raster's triangles there is nothing to compare: every pixel stays interior
    del raster.primitive_ids
    assert coverage_masks(scene, raster, references, {}).interior.all()
    # the same triangle in both never disagrees
    assert not across_creases(scene, ids, raster_triangles, ids, raster_triangles).any()


def test_both_renderers_number_the_same_triangles(gl_context, mitsuba_variant,  # type: ignore[no-untyped-def]
                                                  make_scene) -> None:
    # The raster's gl_PrimitiveID and Mitsuba's prim_index count the same mesh's triangles in
    # the same order: wherever both see the cube, they name the same face (a face's two
    # triangles may differ at its diagonal, a cube's faces only at its edges)
    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import COVERAGE

    scene = _cube_scene(make_scene, width=48, height=40, ssaa=2, camera=(2.0, 1.5, 3.0),
                        rotation=(10.0, 20.0, 0.0))
    raster = rt_shading.render(scene, rt_shading.RenderOptions(primitive_ids=True))
    np.testing.assert_array_equal(raster.primitive_ids >= 0, raster.object_ids > 0)
    coverage = render_pass(scene, COVERAGE).rgb
    both = (np.rint(coverage[..., 0]) == 1) & (raster.object_ids == 1)
    assert both.sum() > 1000
    face = _face_of(shapes.object_mesh(scene.objects[0]))
    reference_face = face[np.rint(coverage[..., 2][both]).astype(int)]
    raster_face = face[raster.primitive_ids[both]]
    assert len(np.unique(raster_face)) == 3  # three faces in view
    assert (reference_face == raster_face).mean() > 0.99
