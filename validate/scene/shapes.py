"""Triangle meshes of the scene's shapes and the object transform, identical for both renderers.

Object-space conventions (DESIGN.md):
- ``plane``: the square [-0.5, 0.5]^2 in XZ, normal +Y, u = x + 0.5, v = z + 0.5.
- ``sphere``: radius r at the origin, poles on +-Y, u = atan2(-z, x) / 2pi wrapped to [0, 1),
  v = acos(y / r) / pi (the seam column is duplicated with u = 1, pole vertices sit at the
  middle u of their triangle).
- ``cube``: [-0.5, 0.5]^3; each face maps to [0, 1]^2 as seen from outside the cube with u to the
  right and v downward; "up" is +Y on the four side faces, -Z on the top (+Y) face (as the plane)
  and +Z on the bottom (-Y) face.
- ``mesh``: an OBJ, PLY or glTF file read by ``validate.scene.meshes`` (missing normals computed,
  missing uvs zero; OBJ's and PLY's v, 0 at the bottom, is flipped to v = 1 - v, as Mitsuba's obj
  plugin does by default).
Triangles wind counter-clockwise around their vertex normals (cross(p1 - p0, p2 - p0) points to
the side the normals face).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from validate.scene import meshes
from validate.scene.model import Scene, SceneObject

MAX_OBJ_COORDINATE = meshes.MAX_COORDINATE
MeshError = meshes.MeshError


@dataclass(frozen=True)
class TriangleMesh:
    """An indexed triangle mesh.

    positions : (n, 3) float32, object or world space (metres)
    normals   : (n, 3) float32, unit length, or zero where an OBJ file gives a zero normal
    uvs       : (n, 2) float32, (0, 0) = top-left of a texture image
    indices   : (m, 3) uint32, counter-clockwise around the normals
    """

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    indices: np.ndarray

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])

    def face_normals(self) -> np.ndarray:
        """(m, 3) float32 unit geometric normals cross(p1 - p0, p2 - p0) (zero if degenerate)."""
        p = self.positions.astype(np.float64)[self.indices]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0).astype(np.float32)


def _frozen(a: np.ndarray, dtype: type) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=dtype)
    a.flags.writeable = False
    return a


def _mesh(p: np.ndarray, n: np.ndarray, uv: np.ndarray, idx: np.ndarray) -> TriangleMesh:
    return TriangleMesh(
        _frozen(p, np.float32), _frozen(n, np.float32), _frozen(uv, np.float32),
        _frozen(idx, np.uint32),
    )


def plane() -> TriangleMesh:
    p = np.array([[-0.5, 0, -0.5], [0.5, 0, -0.5], [0.5, 0, 0.5], [-0.5, 0, 0.5]], np.float64)
    n = np.tile([0.0, 1.0, 0.0], (4, 1))
    uv = p[:, [0, 2]] + 0.5
    # counter-clockwise seen from +Y: cross(p1 - p0, p2 - p0) = +Y
    idx = np.array([[0, 2, 1], [0, 3, 2]])
    return _mesh(p, n, uv, idx)


@functools.lru_cache(maxsize=32)
def sphere(radius: float, segments: int, rings: int) -> TriangleMesh:
    """UV sphere: ``rings`` latitude bands (poles on +-Y), ``segments`` longitude sectors."""
    positions: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    uvs: list[np.ndarray] = []
    j = np.arange(segments + 1)
    phi = 2.0 * np.pi * j / segments
    rows: list[np.ndarray] = []  # vertex indices of each ring of the grid
    count = 0
    for i in range(rings + 1):
        theta = np.pi * i / rings
        if i in (0, rings):
            # One pole vertex per sector, at the sector's middle u.
            u = (np.arange(segments) + 0.5) / segments
            y = 1.0 if i == 0 else -1.0
            d = np.tile([0.0, y, 0.0], (segments, 1))
        else:
            u = j / segments
            s = math.sin(theta)
            d = np.stack([s * np.cos(phi), np.full_like(phi, math.cos(theta)), -s * np.sin(phi)],
                         axis=1)
        v = np.full(u.shape, i / rings)
        positions.append(d * radius)
        normals.append(d)
        uvs.append(np.stack([u, v], axis=1))
        rows.append(np.arange(count, count + len(u)))
        count += len(u)
    tris: list[np.ndarray] = []
    sectors = np.arange(segments)
    for i in range(rings):
        top, bottom = rows[i], rows[i + 1]
        if i == 0:
            # pole fan: pole, lower-left, lower-right
            tris.append(np.stack([top[sectors], bottom[sectors], bottom[sectors + 1]], axis=1))
        elif i == rings - 1:
            tris.append(np.stack([top[sectors], bottom[sectors], top[sectors + 1]], axis=1))
        else:
            a, b = top[sectors], top[sectors + 1]
            c, d_ = bottom[sectors], bottom[sectors + 1]
            tris.append(np.stack([a, c, d_], axis=1))
            tris.append(np.stack([a, d_, b], axis=1))
    p = np.concatenate(positions)
    n = np.concatenate(normals)
    uv = np.concatenate(uvs)
    idx = np.concatenate(tris)
    return _orient(_mesh(p, n, uv, idx))


# (normal, right, down) of each cube face as seen from outside; u along right, v along down.
_CUBE_FACES = (
    ((1, 0, 0), (0, 0, -1), (0, -1, 0)),
    ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
    ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
    ((0, 0, 1), (1, 0, 0), (0, -1, 0)),
    ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
)


@functools.lru_cache(maxsize=1)
def cube() -> TriangleMesh:
    positions, normals, uvs, tris = [], [], [], []
    corners_uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
    for f, (n, r, d) in enumerate(_CUBE_FACES):
        n_, r_, d_ = (np.array(x, np.float64) for x in (n, r, d))
        for u, v in corners_uv:
            positions.append(0.5 * n_ + (u - 0.5) * r_ + (v - 0.5) * d_)
            normals.append(n_)
            uvs.append((u, v))
        base = 4 * f
        tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return _orient(_mesh(np.array(positions), np.array(normals), np.array(uvs), np.array(tris)))


def _orient(mesh: TriangleMesh) -> TriangleMesh:
    """Rewind triangles whose geometric normal opposes their vertex normals."""
    fn = mesh.face_normals()
    vn = mesh.normals[mesh.indices].sum(axis=1)
    flip = np.einsum("ij,ij->i", fn, vn) < 0
    if not flip.any():
        return mesh
    idx = mesh.indices.copy()
    idx[flip] = idx[flip][:, [0, 2, 1]]
    return _mesh(mesh.positions, mesh.normals, mesh.uvs, idx)


# -- mesh files (validate.scene.meshes: OBJ, PLY, glTF) ---------------------------------------
@functools.lru_cache(maxsize=16)
def _load_mesh_cached(path: str, size: int, mtime: int) -> tuple[TriangleMesh, meshes.MeshInfo]:
    del size, mtime  # part of the cache key only
    data = read_mesh(Path(path))
    return _mesh(data.positions, data.normals, data.uvs, data.indices), data.info


def _mesh_key(path: str | os.PathLike[str]) -> tuple[str, int, int]:
    st = os.stat(path)
    return str(Path(path).resolve()), st.st_size, st.st_mtime_ns


def read_mesh(path: Path) -> meshes.MeshData:
    """Read a mesh file by its suffix (``meshes.MESH_SUFFIXES``): OBJ and PLY with the
    project's own parsers (``validate.scene.meshes``, ``validate.scene.ply_reader``), STL and
    glTF through trimesh (``validate.scene.trimesh_reader``)."""
    suffix = path.suffix.lower()
    if suffix == ".obj":
        return meshes.load_obj(path)
    if suffix == ".ply":
        from validate.scene import ply_reader

        return ply_reader.load_ply(path)
    if suffix in (".stl", ".glb", ".gltf"):
        from validate.scene import trimesh_reader

        return trimesh_reader.load(path)
    raise meshes.MeshError(f"{path.name}: unsupported mesh type {suffix!r} "
                           f"(use {', '.join(meshes.MESH_SUFFIXES)})")


def load_mesh(path: str | os.PathLike[str]) -> TriangleMesh:
    """The triangle mesh of a mesh file (cached per path, size and modification time): the
    one both renderers draw."""
    return _load_mesh_cached(*_mesh_key(path))[0]


def mesh_info(path: str | os.PathLike[str]) -> meshes.MeshInfo:
    """How a mesh file was read: normals from the file or computed, uvs, ignored statements."""
    return _load_mesh_cached(*_mesh_key(path))[1]


load_obj = load_mesh  # the name before PLY and glTF


def object_mesh(obj: SceneObject) -> TriangleMesh:
    """The object-space triangle mesh of a scene object."""
    if obj.shape == "plane":
        return plane()
    if obj.shape == "cube":
        return cube()
    if obj.shape == "sphere":
        return sphere(obj.radius, obj.segments, obj.rings)
    assert obj.path is not None
    return load_mesh(obj.path)


# -- transforms -----------------------------------------------------------------------------
def rotation_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], np.float64)


def rotation_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], np.float64)


def rotation_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float64)


def world_from_object(obj: SceneObject) -> np.ndarray:
    """4x4 float64: translate(position) * Rz * Ry * Rx * scale (scale first, X, Y, Z, move)."""
    rx, ry, rz = obj.rotation
    m = np.eye(4)
    m[:3, :3] = rotation_z(rz) @ rotation_y(ry) @ rotation_x(rx) @ np.diag(obj.scale)
    m[:3, 3] = obj.position
    return m


# Fields of the camera, the lights and the objects that are points in world space (a rigid
# translation moves them; directions, rotations and scales stay)
_POINT_FIELDS = ("position", "target")


def _translated(item: object, offset: np.ndarray) -> object:
    moved = {f.name: tuple(float(x) for x in np.asarray(getattr(item, f.name), np.float64)
                           - offset)
             for f in dataclasses.fields(item) if f.name in _POINT_FIELDS}  # type: ignore[arg-type]
    return dataclasses.replace(item, **moved) if moved else item  # type: ignore[type-var]


def view_point(scene: Scene) -> np.ndarray:
    """(3,) float64: what the camera looks at, for precision's sake: its target, or the position
    of the object nearest the eye where that is nearer than the target (a camera 3 m from a
    sphere whose target lies 1000 m beyond it sees the sphere)."""
    camera = np.asarray(scene.camera.position, np.float64)
    best = np.asarray(scene.camera.target, np.float64)
    for obj in scene.objects:
        p = np.asarray(obj.position, np.float64)
        if np.linalg.norm(p - camera) < np.linalg.norm(best - camera):
            best = p
    return best


def rebase_offset(scene: Scene) -> np.ndarray:
    """(3,) float64: the translation ``camera_relative`` removes: what the camera looks at
    (``view_point``: its target, or a nearer object's position) rounded, per axis, to a
    multiple of the step G = 2^(floor(log2 s) - 4), s the size of the view there
    (``view_size``: d, the camera's distance to that point, or the view's extent at d where a
    narrow fov makes it smaller; G is s/32 to s/16). A target or a camera nearer the origin
    than the camera-target distance, with the view point within ``NARROW_VIEW_RATIO`` s of the
    origin, as in every shipped scene, gives 0: the scene is left as it is. Otherwise the point
    ends within G/2 per axis of the origin, and since the offset is a multiple of a power of
    two at least as large as the coordinates' own float32 steps (for any coordinate below
    2^19 s),
    subtracting it rounds nothing a float32 coordinate held exactly (x - o is exact for float32
    x and o multiples of ulp(x), with |x - o| <= |x|).

    What is seen, not the camera: the hit points and the geometry need float32's resolution
    (their errors move the shading point), the eye much less (its error tilts the view vector
    by ulp / d). Measured on a 0.6 m sphere 100 m from the camera and 2300 m from the origin
    (a probe's scene): rel_mae 6.5e-7 with the sphere at the origin, 7.6e-6 with the camera
    there, 6.8e-5 (an exact scene's fail) where an earlier camera-centred offset on a grid of
    128 left the sphere 240 m out; and on a sphere 3 m from the camera whose target was 1000 m
    beyond it, 4e4 m from the origin: rel_mae 1.1e-4 (fail) centred on the target, 1.8e-6 at
    the origin; a 1 mm sphere 1000 m from a camera at the origin with a 0.001 degree fov was left
    where it was (the camera is nearer the origin than its target), its vertices rounded to
    6e-5 m, 6 % of its radius: both renderers 2 % from the closed form, rel_mae 1.4e-2 between
    them (a probe's scene)."""
    camera = np.asarray(scene.camera.position, np.float64)
    target = np.asarray(scene.camera.target, np.float64)
    distance = float(np.linalg.norm(target - camera))
    if not (distance > 0.0 and math.isfinite(distance)):
        return np.zeros(3)
    seen = view_point(scene)
    near = float(np.linalg.norm(seen - camera))
    size = view_size(scene, near if near > 0.0 else distance)
    if not (min(float(np.linalg.norm(target)), float(np.linalg.norm(camera))) > distance
            or float(np.linalg.norm(seen)) > NARROW_VIEW_RATIO * size):
        return np.zeros(3)
    step = 2.0 ** (math.floor(math.log2(size)) - 4)
    return np.round(seen / step) * step


# A view point farther from the origin than this many times the view's size there is moved
# even with the camera at the origin: float32 steps there exceed 2^-20 of what is seen.
NARROW_VIEW_RATIO = 16.0


def view_size(scene: Scene, distance: float) -> float:
    """The size of what the camera sees at ``distance``: the distance itself, or the view's
    smaller extent there, 2 distance tan(fov / 2) min(1, H / W), where that is smaller (a
    narrow view: a 0.001 degree camera 1000 m from a 1 mm sphere sees 1.7 cm, and the
    precision the geometry needs scales with that, not with the distance)."""
    spread = 2.0 * math.tan(math.radians(scene.camera.fov) / 2.0) * min(
        1.0, scene.render.height / scene.render.width)
    return distance * min(1.0, spread)


def camera_relative(scene: Scene) -> Scene:
    """``scene`` translated by -``rebase_offset(scene)`` (in float64): moved so that what the
    camera looks at is near the origin, every point of the scene with it. DESIGN.md's model
    depends on differences of points only, so the image is the same; but both renderers compute in
    float32, whose resolution at a coordinate x is about x * 6e-8 (4 mm at 5e4 m), and near the
    origin what the camera sees is resolved finely (camera-relative rendering). Measured on a
    sphere and a cube 5e4 m from the origin, 3 m from the camera: rel_mae 7.4e-3 and max_rel 0.5
    between the two renderers in absolute coordinates, 4.3e-7 and 3.0e-5 moved. The same scene
    when the offset is 0."""
    offset = rebase_offset(scene)
    if not offset.any():
        return scene
    return dataclasses.replace(
        scene,
        camera=_translated(scene.camera, offset),  # type: ignore[arg-type]
        lights=tuple(_translated(light, offset) for light in scene.lights),  # type: ignore[misc]
        objects=tuple(_translated(obj, offset) for obj in scene.objects),  # type: ignore[misc]
    )


def normal_matrix(world_from_obj: np.ndarray) -> np.ndarray:
    """3x3 float64 inverse transpose of the linear part (normals under non-uniform scale)."""
    return np.linalg.inv(world_from_obj[:3, :3]).T


def to_world(mesh: TriangleMesh, world_from_obj: np.ndarray) -> TriangleMesh:
    """The mesh in world space: positions transformed, normals by the inverse transpose and
    renormalized (zero normals stay zero), computed in float64 and stored as float32."""
    p = mesh.positions.astype(np.float64) @ world_from_obj[:3, :3].T + world_from_obj[:3, 3]
    n = mesh.normals.astype(np.float64) @ normal_matrix(world_from_obj).T
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    idx = mesh.indices
    if np.linalg.det(world_from_obj[:3, :3]) < 0:
        idx = idx[:, [0, 2, 1]]  # a mirroring transform flips the winding
    return _mesh(p, n, mesh.uvs, idx)
