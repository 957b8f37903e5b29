"""Samples that the two renderers put on opposite sides of a crease of one object.

Where a mesh's shading normal (or uv) jumps across an edge, a cube's edges, the faces of an
OBJ outside a smoothing group, a uv seam, the model jumps there too: a sample that lies on
such an edge to within round-off may be shaded on one face by the raster and on the other by
Mitsuba, and its error is then the contrast of the two faces, not a defect of either renderer
(as at a silhouette). Both renderers say which triangle each sample shows (the raster's
``RasterImage.primitive_ids``, Mitsuba's ``prim_index`` in the coverage pass), and a sample
whose two triangles are not joined smoothly is a coverage disagreement
(``validate.judge.masks.coverage_masks``), left out of the judged pixels as a silhouette's
disagreeing samples are.

Two triangles are joined smoothly where every corner they share in position also carries
the same normal in both, and the same uv where the object's material reads a map (the
vertices welded by exact equality of those attributes):
along the shared edge, or at the shared vertex, both renderers interpolate the same corner
values, so the model is continuous there and which of the two a sample lands on does not
matter. Anything else, a shared edge with one or two corners split (a crease, a uv seam), or
no shared corner at all, is a crease to this check.
"""

from __future__ import annotations

import numpy as np

from validate.scene import shapes
from validate.scene.model import Scene


def corner_ids(mesh: shapes.TriangleMesh, with_uv: bool) -> tuple[np.ndarray, np.ndarray]:
    """((m, 3) int64, (m, 3) int64): each triangle's corners as welded vertices, (position,
    normal and, ``with_uv``, uv) equal, and as located vertices, position equal."""
    indices = np.asarray(mesh.indices)
    welded = [mesh.positions, mesh.normals] + ([mesh.uvs] if with_uv else [])
    out = []
    for attributes in (welded, [mesh.positions]):
        rows = np.hstack(attributes).astype(np.float64)
        _, ids = np.unique(rows, axis=0, return_inverse=True)
        out.append(np.asarray(ids).reshape(-1)[indices])
    return out[0], out[1]


def _shared(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n,) int: how many of each row of x's corners appear among the row of y's."""
    return (x[:, :, None] == y[:, None, :]).any(axis=2).sum(axis=1)


def smoothly_joined(mesh: shapes.TriangleMesh, a: np.ndarray, b: np.ndarray,
                    with_uv: bool = True) -> np.ndarray:
    """(n,) bool: triangles a[i] and b[i] of ``mesh`` are the same, or share at least one
    corner in position and carry the same normal (and, ``with_uv``, uv) at every corner they
    share."""
    welded, located = corner_ids(mesh, with_uv)
    shared_position = _shared(located[a], located[b])
    return (a == b) | ((shared_position > 0) & (_shared(welded[a], welded[b]) == shared_position))


def across_creases(scene: Scene, object_ids: np.ndarray, raster_triangles: np.ndarray,
                   reference_ids: np.ndarray, reference_triangles: np.ndarray) -> np.ndarray:
    """(kH, kW) bool: samples where both renderers hit the same object, on two triangles that
    are not joined smoothly (``smoothly_joined``). Objects the reference renders as an analytic shape (no
    triangles) have no creases to disagree about."""
    out = np.zeros(object_ids.shape, bool)
    differ = ((object_ids == reference_ids) & (object_ids > 0)
              & (raster_triangles >= 0) & (reference_triangles >= 0)
              & (raster_triangles != reference_triangles))
    for index in np.unique(object_ids[differ]):
        obj = scene.objects[int(index) - 1]
        if obj.analytic_reference:
            continue
        mesh = shapes.object_mesh(obj)
        here = differ & (object_ids == index)
        a, b = raster_triangles[here], reference_triangles[here]
        valid = (a < mesh.triangle_count) & (b < mesh.triangle_count)
        crossing = np.ones(a.shape, bool)  # a triangle index outside the mesh: not the same
        crossing[valid] = ~smoothly_joined(mesh, a[valid], b[valid],
                                           with_uv=scene.material_of(obj).has_maps)
        out[here] = crossing
    return out
