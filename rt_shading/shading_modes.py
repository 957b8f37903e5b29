"""Flat, Gouraud and per-pixel (Phong) shading: the programs and vertex data each mode uses.

DESIGN.md defines the three modes; only ``phong`` has an exact Mitsuba counterpart:

- ``phong``: everything per sample (``surface.vert`` + ``surface.frag``), on the indexed mesh.
- ``gouraud``: the model evaluated at each vertex with the vertex normal (``gouraud.vert``), the
  radiance interpolated perspective-correctly (GL's ``smooth``) across the triangle
  (``gouraud.frag``), on the indexed mesh. The n.v <= 0 and ``two_sided`` rules apply at the vertex.
- ``flat``: one evaluation per triangle with the triangle's geometric normal, l and v taken at the
  triangle's centroid (``flat.vert`` + ``flat.frag``). It draws an unindexed copy of the mesh
  (``flat_vertex_data``) whose three corners of a triangle carry the same object-space centroid
  and face normal, so the value is the same at the three corners and GL's ``flat`` varying gives
  it to every fragment of the triangle. (A geometry shader would evaluate literally once per
  triangle; the unindexed mesh is what real-time renderers ship and keeps the vertex path the
  same as Gouraud's, so their timings compare.)

With a diffuse map the vertex-lit modes interpolate the diffuse term per unit kd separately from
the rest and multiply it by kd * map per fragment (the model is linear in kd), looked up with the
material's filter like the per-pixel mode (``textures.glsl``'s ``sample_map``). Normal and bump maps
perturb a per-pixel normal and cube-map reflection looks up a per-pixel direction: the vertex-lit
modes do not implement them and say so (``check_supported``).
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from rt_shading.errors import RtShadingError
from rt_shading.gpu_cache import ResourceCache, release_object
from validate.scene import shapes
from validate.scene.model import Material, SceneObject, ShadingMode

# (vertex shader, fragment shader) per mode
PROGRAM_FILES: dict[ShadingMode, tuple[str, str]] = {
    "phong": ("surface.vert", "surface.frag"),
    "gouraud": ("gouraud.vert", "gouraud.frag"),
    "flat": ("flat.vert", "flat.frag"),
}


class UnsupportedShadingError(RtShadingError):
    """A material feature that the object's shading mode cannot evaluate."""


def program_files(mode: ShadingMode) -> dict[str, str]:
    """``vertex`` and ``fragment`` arguments of ``ProgramKey`` for ``mode``."""
    vertex, fragment = PROGRAM_FILES[mode]
    return {"vertex": vertex, "fragment": fragment}


def check_supported(obj: SceneObject, material: Material, where: str) -> None:
    """Raise ``UnsupportedShadingError`` naming ``where`` (``file: objects[i].shading``) when the
    object's material needs a per-pixel feature its vertex-lit shading mode cannot evaluate."""
    if obj.shading == "phong":
        return
    needs = []
    if material.normal_map is not None:
        needs.append("normal_map")
    if material.bump_map is not None:
        needs.append("bump_map")
    if material.has_reflection:
        needs.append("kr (cube-map reflection)")
    if needs:
        raise UnsupportedShadingError(
            f"{where}: {obj.shading!r} shading evaluates the model per "
            f"{'triangle' if obj.shading == 'flat' else 'vertex'} and cannot use "
            f"{material.key}'s {', '.join(needs)}; use shading = \"phong\"")


def flat_vertex_data(mesh: shapes.TriangleMesh) -> np.ndarray:
    """The unindexed vertex stream of flat shading.

    Returns (3m, 11) float32, object space, three rows per triangle in the mesh's winding order:
    columns 0:3 the corner's position, 3:6 the triangle's unit geometric normal oriented to the
    side its vertex normals face, 6:8 the corner's uv, 8:11 the triangle's centroid. A degenerate
    triangle gets a zero normal (and renders black: its n.v is 0).
    """
    corners = mesh.positions.astype(np.float64)[mesh.indices]  # (m, 3, 3)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    facing = mesh.normals.astype(np.float64)[mesh.indices].sum(axis=1)
    normal *= np.where(np.einsum("ij,ij->i", normal, facing) < 0.0, -1.0, 1.0)[:, None]
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    centroid = corners.mean(axis=1)
    m = mesh.indices.shape[0]
    out = np.empty((m, 3, 11), np.float64)
    out[..., 0:3] = corners
    out[..., 3:6] = normal[:, None, :]
    out[..., 6:8] = mesh.uvs.astype(np.float64)[mesh.indices]
    out[..., 8:11] = centroid[:, None, :]
    return out.reshape(3 * m, 11).astype(np.float32)


@dataclass
class _FlatGpuMesh:
    mesh: shapes.TriangleMesh  # keeps the cache key (id) alive
    vbo: moderngl.Buffer
    vaos: dict[int, moderngl.VertexArray]

    def release(self) -> None:
        for vao in self.vaos.values():
            vao.release()
        self.vbo.release()


_flat_meshes: ResourceCache[_FlatGpuMesh] = ResourceCache("flat meshes", 64, release_object)


def flat_vertex_array(ctx: moderngl.Context, mesh: shapes.TriangleMesh,
                      program: moderngl.Program) -> tuple[moderngl.VertexArray, int]:
    """(vertex array of ``mesh``'s flat-shading stream for ``program``, its size in bytes)."""
    gpu = _flat_meshes.get(
        id(mesh), lambda: _FlatGpuMesh(mesh, ctx.buffer(flat_vertex_data(mesh).tobytes()), {}),
        owner=mesh)
    vao = gpu.vaos.get(id(program))
    if vao is None:
        vao = ctx.vertex_array(
            program,
            [(gpu.vbo, "3f 3f 2f 3f", "in_position", "in_normal", "in_uv", "in_face_centroid")],
            skip_errors=True,
        )
        gpu.vaos[id(program)] = vao
    return vao, gpu.vbo.size
