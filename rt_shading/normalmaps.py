"""Tangent frames for normal and bump mapping, and the vertex data that carries them.

Mitsuba's shading frame (``SurfaceInteraction::initialize_sh_frame``) is
    s = normalize(dp_du - n (n . dp_du)),  t = n x s
with dp_du CONSTANT over a triangle (the inverse of its uv map) and n the interpolated vertex
normal. The raster reproduces it exactly by drawing perturbed materials from an UNINDEXED copy of
the mesh whose three corners of each triangle carry that triangle's dp_du, dp_dv and geometric
normal (``flat`` varyings in the shader). The usual real-time alternative, per-vertex tangents
(``tangent_frame = "vertex"``: the triangles' dp_du accumulated at the vertices, made orthogonal
to the vertex normal and interpolated), rides along in the same vertex data; the difference is
measured, not assumed.

All arrays here are object space (lengths in metres, uv unitless): the vertex shader takes
dp_du and dp_dv to world space with the object's linear transform (they are tangent vectors)
and the geometric normal with its inverse transpose.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import moderngl
import numpy as np

from rt_shading.gpu_cache import ResourceCache, release_object
from validate.scene import assets, shapes
from validate.scene.model import Material, SceneObject


@dataclass(frozen=True)
class TriangleFrames:
    """Per-triangle differential geometry of a mesh (m triangles), float64 object space.

    dp_du, dp_dv : (m, 3) dp/du and dp/dv of each triangle's affine uv map (metres per unit uv);
                   (0, 0, 0) where the uv map is degenerate (zero uv area)
    face_normal  : (m, 3) unit cross(p1 - p0, p2 - p0) (Mitsuba's ``si.n``)
    """

    dp_du: np.ndarray
    dp_dv: np.ndarray
    face_normal: np.ndarray


def triangle_frames(mesh: shapes.TriangleMesh) -> TriangleFrames:
    """dp_du and dp_dv exactly as Mitsuba's mesh intersection computes them
    (dp_du = (duv1.y dp0 - duv0.y dp1) / det, dp_dv = (duv0.x dp1 - duv1.x dp0) / det)."""
    p = mesh.positions.astype(np.float64)[mesh.indices]  # (m, 3 corners, 3)
    uv = mesh.uvs.astype(np.float64)[mesh.indices]  # (m, 3 corners, 2)
    dp0, dp1 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    duv0, duv1 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = duv0[:, 0] * duv1[:, 1] - duv0[:, 1] * duv1[:, 0]
    valid = det != 0.0
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=valid)[:, None]
    dp_du = (duv1[:, 1:2] * dp0 - duv0[:, 1:2] * dp1) * inv
    dp_dv = (duv0[:, 0:1] * dp1 - duv1[:, 0:1] * dp0) * inv
    n = np.cross(dp0, dp1)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    face_normal = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    return TriangleFrames(dp_du, dp_dv, face_normal)


def vertex_tangents(mesh: shapes.TriangleMesh, frames: TriangleFrames | None = None
                    ) -> np.ndarray:
    """(n, 3) float64 unit per-vertex tangents: the unit dp_du of the triangles around each
    vertex, weighted by triangle area, made orthogonal to the vertex normal (Gram-Schmidt).
    Where that leaves nothing (no valid uv map around the vertex), any unit vector orthogonal to
    the normal."""
    frames = frames or triangle_frames(mesh)
    p = mesh.positions.astype(np.float64)[mesh.indices]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    length = np.linalg.norm(frames.dp_du, axis=1, keepdims=True)
    unit = np.divide(frames.dp_du, length, out=np.zeros_like(frames.dp_du), where=length > 0)
    acc = np.zeros((mesh.positions.shape[0], 3))
    for corner in range(3):
        np.add.at(acc, mesh.indices[:, corner], unit * area[:, None])
    n = mesh.normals.astype(np.float64)
    acc -= n * np.einsum("ij,ij->i", n, acc)[:, None]
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    fallback = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    fallback /= np.maximum(np.linalg.norm(fallback, axis=1, keepdims=True), 1e-300)
    ok = length[:, 0] > 1e-12
    return np.where(ok[:, None], acc / np.where(ok, length[:, 0], 1.0)[:, None], fallback)


# Attribute layout of the unindexed tangent mesh (one row per triangle corner).
ATTRIBUTES = ("in_position", "in_normal", "in_uv", "in_dp_du", "in_dp_dv", "in_face_normal",
              "in_tangent", "in_barycentric")
LAYOUT = "3f 3f 2f 3f 3f 3f 3f 3f"


def tangent_vertices(mesh: shapes.TriangleMesh) -> np.ndarray:
    """(3m, 23) float32 unindexed corners: position, normal, uv (as the indexed mesh), then the
    triangle's dp_du, dp_dv and geometric normal (the same at its 3 corners), the corner's
    per-vertex tangent and its barycentric coordinates ((1,0,0), (0,1,0), (0,0,1): the shader
    knows how close a sample is to the triangle's edges, where the per-triangle frame jumps).
    Object space."""
    frames = triangle_frames(mesh)
    tangents = vertex_tangents(mesh, frames)
    idx = mesh.indices.reshape(-1)
    per_triangle = np.hstack([frames.dp_du, frames.dp_dv, frames.face_normal])
    rows = np.hstack([
        mesh.positions[idx], mesh.normals[idx], mesh.uvs[idx],
        np.repeat(per_triangle, 3, axis=0), tangents[idx],
        np.tile(np.eye(3), (mesh.triangle_count, 1)),
    ])
    return np.ascontiguousarray(rows, np.float32)


class GpuTangentMesh:
    """The unindexed tangent mesh of one TriangleMesh on the GPU (same interface as the
    renderer's indexed mesh: ``vao(ctx, program)``)."""

    def __init__(self, ctx: moderngl.Context, mesh: shapes.TriangleMesh) -> None:
        self.mesh = mesh  # keeps the cache key (id) alive
        self.vbo = ctx.buffer(tangent_vertices(mesh).tobytes())
        self.vaos: dict[int, moderngl.VertexArray] = {}

    def vao(self, ctx: moderngl.Context, program: moderngl.Program) -> moderngl.VertexArray:
        vao = self.vaos.get(id(program))
        if vao is None:
            vao = ctx.vertex_array(program, [(self.vbo, LAYOUT, *ATTRIBUTES)], skip_errors=True)
            self.vaos[id(program)] = vao
        return vao

    def release(self) -> None:
        self.vbo.release()
        for vao in self.vaos.values():
            vao.release()


_cache: ResourceCache[GpuTangentMesh] = ResourceCache("tangent meshes", 32, release_object)


def gpu_tangent_mesh(ctx: moderngl.Context, mesh: shapes.TriangleMesh) -> GpuTangentMesh:
    return _cache.get(id(mesh), lambda: GpuTangentMesh(ctx, mesh), owner=mesh)


def decode_normal(texel_rgb8: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 normal-map texels -> (..., 3) float64 unit tangent-space normals, the
    shader's decode: m = 2 c - 1 with c = texel / 255, then normalized (x along s ~ +u, y along
    t = n x s, i.e. toward decreasing v, z along n)."""
    m = 2.0 * (np.asarray(texel_rgb8, np.float64) / 255.0) - 1.0
    return m / np.linalg.norm(m, axis=-1, keepdims=True)


# -- how fast a perturbed normal turns ------------------------------------------------------
@functools.lru_cache(maxsize=32)
def _normal_map_step(path: str, size: int, mtime: int) -> float:
    del size, mtime  # cache key only
    m = 2.0 * np.asarray(assets.load_data_texture(path), np.float64)[..., :3] - 1.0
    m /= np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-30)
    worst = 0.0
    for axis in (0, 1):
        cos = np.clip(np.sum(m * np.roll(m, -1, axis=axis), axis=-1), -1.0, 1.0)
        worst = max(worst, float(np.arccos(cos).max()))
    return worst


@functools.lru_cache(maxsize=32)
def _height_second_difference(path: str, size: int, mtime: int) -> float:
    del size, mtime
    h = np.asarray(assets.load_data_texture(path), np.float64)[..., 0]
    worst = 0.0
    for axis in (0, 1):
        d = np.roll(h, -1, axis=axis) - h
        worst = max(worst, float(np.abs(np.roll(d, -1, axis=0) - d).max()),
                    float(np.abs(np.roll(d, -1, axis=1) - d).max()))
    return worst


def _key(path: Path) -> tuple[str, int, int]:
    st = os.stat(path)
    return (str(path), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _shortest_tangent(obj: SceneObject) -> float:
    """The shortest world-space dp/du or dp/dv over the object's triangles (metres per uv)."""
    linear = shapes.world_from_object(obj)[:3, :3]
    frames = triangle_frames(shapes.object_mesh(obj))
    lengths = np.concatenate([np.linalg.norm(frames.dp_du @ linear.T, axis=1),
                              np.linalg.norm(frames.dp_dv @ linear.T, axis=1)])
    valid = lengths[lengths > 0]
    return float(valid.min()) if valid.size else float("inf")


def normal_step(material: Material, obj: SceneObject) -> float:
    """How many radians the perturbed normal can turn per texel of lookup motion (an upper
    bound, for the discontinuity marks of the shader):
    - normal map: the largest angle between neighbouring decoded normals;
    - bump map: the bilinear gradient changes by at most W s D2 per texel (D2: the largest
      second or mixed difference of the heights, s: uv_scale), times bump_scale, which turns
      the normal by at most that over the shortest world dp/du or dp/dv of the mesh."""
    if material.normal_map is not None:
        return _normal_map_step(*_key(material.normal_map))
    if material.bump_map is None:
        return 0.0
    h, w = assets.load_data_texture(material.bump_map).shape[:2]
    d2 = _height_second_difference(*_key(material.bump_map))
    texels = max(w * abs(obj.uv_scale[0]), h * abs(obj.uv_scale[1]))
    return abs(material.bump_scale) * texels * d2 / _shortest_tangent(obj)
