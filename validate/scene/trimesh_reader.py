"""STL and glTF (``.glb`` / ``.gltf``) meshes through trimesh (PLY has its own reader,
``validate.scene.ply_reader``), into ``validate.scene.meshes``
``MeshData`` (conventions and provenance there; docs/meshes.md)."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np

from validate.scene.meshes import (
    MeshData,
    MeshError,
    MeshInfo,
    check_coordinates,
    decode_text,
    smooth_normals,
    unit_rows,
)

GLB_MAGIC, GLB_JSON, GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942


def _gltf_with_default_materials(data: bytes, kind: str) -> bytes:
    """The glTF with an empty material given to every primitive that has none. trimesh reads a
    primitive's TEXCOORD_0 only when it has a material; glTF's default material is implicit.
    Materials are ignored anyway (the scene file supplies them)."""
    chunks: list[tuple[int, bytes]] = []
    if kind == "glb":
        magic, _version, _length = struct.unpack_from("<III", data, 0)
        if magic != GLB_MAGIC:
            raise ValueError("not a binary glTF (no 'glTF' magic)")
        offset = 12
        while offset + 8 <= len(data):
            length, ctype = struct.unpack_from("<II", data, offset)
            chunks.append((ctype, data[offset + 8:offset + 8 + length]))
            offset += 8 + length
        if not chunks or chunks[0][0] != GLB_JSON:
            raise ValueError("the first GLB chunk is not JSON")
        doc = json.loads(chunks[0][1].decode("utf-8"))
    else:
        doc = json.loads(decode_text(data, "glTF")[0])
    materials = doc.setdefault("materials", [])
    default = None
    for mesh in doc.get("meshes", []):
        for primitive in mesh.get("primitives", []):
            if "material" not in primitive:
                if default is None:
                    default = len(materials)
                    materials.append({"name": "default"})
                primitive["material"] = default
    text = json.dumps(doc).encode("utf-8")
    if kind != "glb":
        return text
    text += b" " * (-len(text) % 4)
    body = b"".join(struct.pack("<II", len(c), t) + c
                    for t, c in [(GLB_JSON, text), *chunks[1:]])
    return struct.pack("<III", GLB_MAGIC, 2, 12 + len(body)) + body


def load(path: Path) -> MeshData:
    """An STL or glTF (.glb / .gltf) mesh: positions, normals and uvs (TEXCOORD_0) where the file
    has them; every mesh of a glTF scene with its node transform applied; glTF materials,
    cameras and lights are ignored (the scene file supplies those)."""
    import trimesh

    name = path.name
    kind = path.suffix.lower().lstrip(".")
    try:
        if kind in ("gltf", "glb"):
            data = _gltf_with_default_materials(path.read_bytes(), kind)
            loaded = trimesh.load(io.BytesIO(data), file_type=kind, process=False,
                                  force="scene",
                                  resolver=trimesh.resolvers.FilePathResolver(str(path)))
        else:
            loaded = trimesh.load(str(path), process=False, force="scene")
    except Exception as err:  # trimesh raises many types for a malformed file
        raise MeshError(f"{name}: cannot read {kind.upper()} file: {type(err).__name__}: "
                        f"{err}") from None
    assert isinstance(loaded, trimesh.Scene)  # force="scene"
    geometries = []
    for node in loaded.graph.nodes_geometry:
        transform, geometry_name = loaded.graph[node]
        geom = loaded.geometry[geometry_name]
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
            geometries.append((np.asarray(transform, np.float64), geom))
    skipped = [g for g in loaded.geometry.values() if not isinstance(g, trimesh.Trimesh)]
    ignored = {"non-triangle geometry (points, lines)": len(skipped)}
    ignored = {k: n for k, n in ignored.items() if n}
    if not geometries:
        raise MeshError(f"{name}: no faces")
    parts_p, parts_n, parts_uv, parts_i = [], [], [], []
    normals_from_file, uvs_from_file = [], []
    base = 0
    for transform, geom in geometries:
        p = np.asarray(geom.vertices, np.float64)
        idx = np.asarray(geom.faces, np.int64)
        # the file's normals, if it had any: trimesh keeps them in its cache (with
        # process=False); a trimesh without that cache reads as "none" and they are computed
        cached = getattr(getattr(geom, "_cache", None), "cache", {}).get("vertex_normals")
        file_normals = kind != "stl" and cached is not None and len(cached) == len(p)
        if kind == "stl":
            # STL stores facets: flat normals, each triangle its own three vertices
            p, idx = p[idx].reshape(-1, 3), np.arange(3 * len(idx)).reshape(-1, 3)
        n = np.asarray(cached, np.float64) if file_normals else smooth_normals(p, idx)
        uv = getattr(geom.visual, "uv", None)
        file_uvs = uv is not None and len(uv) == len(p)
        uv = np.asarray(uv, np.float64)[:, :2].copy() if file_uvs else np.zeros((len(p), 2))
        if file_uvs:
            uv[:, 1] = 1.0 - uv[:, 1]  # trimesh keeps OBJ's convention (v = 0 at the bottom)
        p = p @ transform[:3, :3].T + transform[:3, 3]
        n = n @ np.linalg.inv(transform[:3, :3])  # normals by the inverse transpose
        if np.linalg.det(transform[:3, :3]) < 0:
            idx = idx[:, [0, 2, 1]]
        parts_p.append(p)
        parts_n.append(n)
        parts_uv.append(uv)
        parts_i.append(idx + base)
        base += len(p)
        normals_from_file.append(file_normals)
        uvs_from_file.append(file_uvs)
    positions = np.concatenate(parts_p)
    check_coordinates(name, "position", positions)
    uvs = np.concatenate(parts_uv)
    check_coordinates(name, "uv", uvs)
    normals = np.concatenate(parts_n)
    if not np.isfinite(normals).all():
        raise MeshError(f"{name}: non-finite normal coordinates (NaN or Inf)")
    indices = np.concatenate(parts_i)
    source = ("file" if all(normals_from_file) else
              "computed" if not any(normals_from_file) else "file+computed")
    uv_source = ("file" if all(uvs_from_file) else
                 "none" if not any(uvs_from_file) else "partial")
    info = MeshInfo(kind, "read by trimesh", len(indices),
                    len(indices), source,
                    "none" if source == "file" else
                    "flat per face (STL facets)" if kind == "stl" else
                    "smooth over the mesh (area-weighted)",
                    uv_source, ignored)
    return MeshData(positions, unit_rows(normals), uvs, indices, info)
