"""PLY meshes (ascii, binary little and big endian), read here into ``validate.scene.meshes``
``MeshData`` (conventions and provenance there; docs/meshes.md).

Why not trimesh's reader: its binary parser takes every face's corner count from the first
face, so a binary PLY mixing triangles, quads and n-gons (Blender's and MeshLab's default
export) is refused as "unexpected length", or, where the byte counts happen to add up, read as
garbage; its ascii parser drops short or truncated face rows without a word, keeps negative
indices and lets an index out of range through to a raw IndexError. This reader follows the
format (http://paulbourke.net/dataformats/ply/): a header of ``element`` and ``property``
lines, then every element's rows in the order declared; any property order, any scalar type,
list counts of any integer type, ``comment`` and ``obj_info`` lines, and extra properties and
elements (counted as ignored). Every refusal names the file, the element and the row (and the
header or ascii line).

Read: ``x y z``; ``nx ny nz`` (all three, else computed smooth over the mesh); uvs from the
vertex pairs ``u v``, ``s t``, ``texture_u texture_v`` or ``texture_s texture_t``, or from a
face's ``texcoord`` list of 2 values per corner (MeshLab's per-wedge uvs; corners with another
uv are split, normals are still computed over the shared positions); faces from
``vertex_indices`` or ``vertex_index``. v = 0 is the bottom of the image and is flipped.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from validate.scene.meshes import (
    MeshData,
    MeshError,
    MeshInfo,
    check_coordinates,
    check_normals,
    smooth_normals,
    triangulate,
    unit_rows,
)

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4",
          "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_UV_NAMES = (("u", "v"), ("s", "t"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_INDEX_NAMES = ("vertex_indices", "vertex_index")
MAX_HEADER = 1 << 20  # bytes: a header longer than this is not a PLY header
# end_header at a line start: after \n, \r\n or a lone \r (classic Mac OS line ends; Python's
# (?m)^ knows only \n)
_END_HEADER = re.compile(rb"(?<=[\r\n])end_header[ \t]*(?:\r\n|\r|\n|\Z)")
_ASCII_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|"
                           r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


class _Property:
    def __init__(self, name: str, dtype: str, count_dtype: str | None) -> None:
        self.name = name
        self.dtype = dtype  # numpy kind+size, e.g. "f4"
        self.count_dtype = count_dtype  # list properties: the count's type, else None


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name = name
        self.count = count
        self.properties: list[_Property] = []
        self.data: dict[str, Any] = {}  # scalar: (count,) array; list: list of arrays


def _header(name: str, data: bytes) -> tuple[str | None, list[_Element], int]:
    """(byte order or None for ascii, elements, offset of the body)."""
    if not data.startswith(b"ply") or data[3:4] not in (b"\n", b"\r"):
        raise MeshError(f"{name}: not a PLY file (it does not start with a 'ply' line)")
    end = _END_HEADER.search(data, 0, MAX_HEADER)
    if end is None:
        raise MeshError(f"{name}: the PLY header has no 'end_header' line")
    start, body = end.start(), end.end()
    try:
        text = data[:start].decode("ascii")
    except UnicodeDecodeError:
        text = data[:start].decode("latin-1")
    order: str | None = None
    have_format = False
    elements: list[_Element] = []
    for number, line in enumerate(re.split(r"\r\n|\r|\n", text)[1:], 2):
        words = line.split()
        where = f"{name}: header line {number}"
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _FORMATS:
                raise MeshError(f"{where}: format must be ascii, binary_little_endian or "
                                f"binary_big_endian, got {line.strip()!r}")
            if words[2] not in ("1.0", "1"):
                raise MeshError(f"{where}: PLY version {words[2]!r} is not 1.0")
            order, have_format = _FORMATS[words[1]], True
        elif words[0] == "element":
            if len(words) != 3 or not re.fullmatch(r"[0-9]+", words[2]):
                raise MeshError(f"{where}: 'element NAME COUNT' expected, got {line.strip()!r}")
            elements.append(_Element(words[1], int(words[2])))
        elif words[0] == "property":
            if not elements:
                raise MeshError(f"{where}: a property before any element")
            if len(words) == 5 and words[1] == "list":
                count_t, item_t = _TYPES.get(words[2]), _TYPES.get(words[3])
                if count_t is None or item_t is None or count_t[0] == "f":
                    raise MeshError(f"{where}: 'property list COUNT_TYPE ITEM_TYPE NAME' needs "
                                    f"an integer count type and a known item type, got "
                                    f"{line.strip()!r}")
                elements[-1].properties.append(_Property(words[4], item_t, count_t))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1].properties.append(_Property(words[2], _TYPES[words[1]], None))
            else:
                raise MeshError(f"{where}: 'property TYPE NAME' with TYPE one of "
                                f"{', '.join(sorted(_TYPES))}, got {line.strip()!r}")
        else:
            raise MeshError(f"{where}: unknown header line {line.strip()[:60]!r}")
    if not have_format:
        raise MeshError(f"{name}: the PLY header has no 'format' line")
    return order, elements, body


def _read_ascii(name: str, data: bytes, body: int, elements: list[_Element]) -> None:
    text = data[body:].decode("latin-1")
    lines = re.split(r"\r\n|\r|\n", text)
    header_lines = len(re.split(r"\r\n|\r|\n", data[:body].decode("latin-1"))) - 1
    row = 0  # index into lines
    for element in elements:
        scalars = {p.name: np.empty(element.count, np.float64 if p.dtype[0] == "f" else np.int64)
                   for p in element.properties if p.count_dtype is None}
        lists: dict[str, list[np.ndarray]] = {p.name: [] for p in element.properties
                                               if p.count_dtype is not None}
        for i in range(element.count):
            while row < len(lines) and not lines[row].strip():
                row += 1
            where = (f"{name}: line {header_lines + row + 1}: element '{element.name}' "
                     f"{i} (of {element.count})")
            if row >= len(lines):
                raise MeshError(f"{name}: the file ends at element '{element.name}' {i} of "
                                f"{element.count} the header declares (truncated?)")
            tokens = lines[row].split()
            row += 1
            at = 0
            for p in element.properties:
                if p.count_dtype is not None:
                    if at >= len(tokens):
                        raise MeshError(f"{where}: too few values (no count for list "
                                        f"'{p.name}')")
                    n = _ascii_int(tokens[at], where, f"the count of list '{p.name}'")
                    if n < 0 or at + 1 + n > len(tokens):
                        raise MeshError(f"{where}: list '{p.name}' says {tokens[at]} values, "
                                        f"the row has {len(tokens) - at - 1} after it")
                    values = tokens[at + 1:at + 1 + n]
                    lists[p.name].append(np.array(
                        [_ascii_value(t, p.dtype, where, p.name) for t in values],
                        np.float64 if p.dtype[0] == "f" else np.int64))
                    at += 1 + n
                else:
                    if at >= len(tokens):
                        raise MeshError(f"{where}: too few values (no '{p.name}'; "
                                        f"{len(tokens)} values in the row)")
                    scalars[p.name][i] = _ascii_value(tokens[at], p.dtype, where, p.name)
                    at += 1
            if at != len(tokens):
                raise MeshError(f"{where}: {len(tokens) - at} values more than the header's "
                                "properties")
        element.data = {**scalars, **lists}
    while row < len(lines) and not lines[row].strip():
        row += 1
    if row < len(lines):
        raise MeshError(f"{name}: line {header_lines + row + 1}: data after the last element "
                        "the header declares")


def _ascii_int(token: str, where: str, what: str) -> int:
    if not re.fullmatch(r"[+-]?[0-9]+", token):
        raise MeshError(f"{where}: {what} {token[:30]!r} is not an integer")
    return int(token)


def _ascii_value(token: str, dtype: str, where: str, prop: str) -> float:
    if dtype[0] != "f":
        return _ascii_int(token, where, f"'{prop}'")
    if not _ASCII_NUMBER.fullmatch(token):
        raise MeshError(f"{where}: '{prop}' {token[:30]!r} is not a number")
    return float(token)


def _read_binary(name: str, data: bytes, body: int, order: str,
                 elements: list[_Element]) -> None:
    offset = body
    for element in elements:
        has_list = any(p.count_dtype is not None for p in element.properties)
        if not has_list:
            dtype = np.dtype([(f"p{k}", order + p.dtype)
                              for k, p in enumerate(element.properties)])
            size = dtype.itemsize * element.count
            if offset + size > len(data):
                got = (len(data) - offset) // max(dtype.itemsize, 1)
                raise MeshError(f"{name}: the file ends inside element '{element.name}' {got} "
                                f"of {element.count} the header declares (truncated: "
                                f"{offset + size - len(data)} bytes missing)")
            rows = np.frombuffer(data, dtype, element.count, offset)
            element.data = {p.name: rows[f"p{k}"].astype(
                np.float64 if p.dtype[0] == "f" else np.int64)
                for k, p in enumerate(element.properties)}
            offset += size
            continue
        offset = _read_binary_lists(name, data, offset, order, element)
    rest = data[offset:]
    if rest.strip(b" \t\r\n\x00"):
        raise MeshError(f"{name}: {len(rest)} bytes after the last element the header declares "
                        "(the header's counts or types do not match the body)")


def _read_binary_lists(name: str, data: bytes, offset: int, order: str,
                       element: _Element) -> int:
    """Rows with list properties: every row's counts read in turn (vectorized per run of rows
    while the counts stay the same)."""
    props = element.properties
    values: dict[str, list[np.ndarray]] = {p.name: [] for p in props}
    i = 0
    n_total = element.count
    while i < n_total:
        # the layout of row i: counts read one by one
        at = offset
        layout: list[tuple[_Property, int]] = []
        for p in props:
            if p.count_dtype is not None:
                ct = np.dtype(order + p.count_dtype)
                if at + ct.itemsize > len(data):
                    raise MeshError(f"{name}: the file ends inside element '{element.name}' "
                                    f"{i} of {n_total} the header declares (truncated)")
                n = int(np.frombuffer(data, ct, 1, at)[0])
                if n < 0:
                    raise MeshError(f"{name}: element '{element.name}' {i}: list '{p.name}' "
                                    f"has a negative count {n}")
                at += ct.itemsize + n * np.dtype(p.dtype).itemsize
                layout.append((p, n))
            else:
                at += np.dtype(p.dtype).itemsize
                layout.append((p, 0))
        fields: list[tuple[Any, ...]] = []
        for k, (p, n) in enumerate(layout):
            if p.count_dtype is not None:
                fields.append((f"c{k}", order + p.count_dtype))
                if n:
                    fields.append((f"p{k}", order + p.dtype, (n,)))
            else:
                fields.append((f"p{k}", order + p.dtype))
        dtype = np.dtype(fields)
        # how many rows from i on share this layout: read as many as fit and check their counts
        fit = min(n_total - i, (len(data) - offset) // dtype.itemsize)
        if fit == 0:
            raise MeshError(f"{name}: the file ends inside element '{element.name}' {i} of "
                            f"{n_total} the header declares (truncated)")
        rows = np.frombuffer(data, dtype, fit, offset)
        same = np.ones(fit, bool)
        for k, (p, n) in enumerate(layout):
            if p.count_dtype is not None:
                same &= rows[f"c{k}"] == n
        run = fit if same.all() else int(np.argmin(same))
        run = max(run, 1)
        for k, (p, n) in enumerate(layout):
            kind = np.float64 if p.dtype[0] == "f" else np.int64
            if p.count_dtype is not None:
                block = (rows[f"p{k}"][:run].astype(kind) if n else np.zeros((run, 0), kind))
                values[p.name].extend(block)
            else:
                values[p.name].append(rows[f"p{k}"][:run].astype(kind))
        offset += run * dtype.itemsize
        i += run
    element.data = {}
    for p in props:
        if p.count_dtype is not None:
            element.data[p.name] = values[p.name]
        else:
            element.data[p.name] = (np.concatenate(values[p.name]) if values[p.name]
                                    else np.zeros(0))
    return offset


def load_ply(path: Path) -> MeshData:
    """Parse a PLY file (module docstring: what is read, computed and ignored)."""
    name = path.name
    try:
        data = path.read_bytes()
    except OSError as err:
        raise MeshError(f"cannot read PLY file {name}: {err.strerror or err}") from None
    order, elements, body = _header(name, data)
    if order is None:
        _read_ascii(name, data, body, elements)
    else:
        _read_binary(name, data, body, order, elements)
    by_name = {e.name: e for e in elements}
    vertex, face = by_name.get("vertex"), by_name.get("face")
    ignored: dict[str, int] = {}
    for e in elements:
        if e.name not in ("vertex", "face") and e.count:
            ignored[f"element '{e.name}'"] = e.count
    if vertex is None or not all(c in vertex.data for c in "xyz"):
        raise MeshError(f"{name}: no 'vertex' element with properties x, y and z")
    for c in "xyz":
        if not isinstance(vertex.data[c], np.ndarray):
            raise MeshError(f"{name}: vertex property '{c}' is a list, not a number")
    if face is None or face.count == 0:
        raise MeshError(f"{name}: no faces" + (" (no 'face' element)" if face is None else ""))
    index_name = next((k for k in _INDEX_NAMES if k in face.data
                       and isinstance(face.data[k], list)), None)
    if index_name is None:
        raise MeshError(f"{name}: the face element has no list property vertex_indices or "
                        "vertex_index")
    if any(np.dtype(p.dtype).kind == "f" for p in face.properties if p.name == index_name):
        raise MeshError(f"{name}: face list '{index_name}' has a float type; indices are "
                        "integers")
    positions = np.stack([vertex.data[c] for c in "xyz"], axis=1).astype(np.float64)
    check_coordinates(name, "position", positions)
    nv = len(positions)
    polygons: list[np.ndarray] = face.data[index_name]
    for f, poly in enumerate(polygons):
        if len(poly) < 3:
            raise MeshError(f"{name}: face {f}: a face needs at least 3 corners, got "
                            f"{len(poly)}")
        if poly.min() < 0 or poly.max() >= nv:
            bad = int(poly[(poly < 0) | (poly >= nv)][0])
            raise MeshError(f"{name}: face {f}: vertex index {bad} out of range (the file has "
                            f"{nv} vertices, indices 0 to {nv - 1})")
    used = {"x", "y", "z"}
    normals_from_file = all(c in vertex.data and isinstance(vertex.data[c], np.ndarray)
                            for c in ("nx", "ny", "nz"))
    uv_vertex = next(((a, b) for a, b in _UV_NAMES if a in vertex.data and b in vertex.data
                      and isinstance(vertex.data[a], np.ndarray)
                      and isinstance(vertex.data[b], np.ndarray)), None)
    raw_wedge = face.data.get("texcoord")  # a list property, or a scalar of that name
    wedge: list[np.ndarray] = raw_wedge if isinstance(raw_wedge, list) else []
    wedge_uvs = uv_vertex is None and isinstance(raw_wedge, list)
    if wedge_uvs:
        for f, (poly, tc) in enumerate(zip(polygons, wedge, strict=True)):
            if len(tc) != 2 * len(poly):
                raise MeshError(f"{name}: face {f}: texcoord has {len(tc)} values for "
                                f"{len(poly)} corners (2 per corner)")
    # triangles over the file's vertices (ear clipping as OBJ's)
    tri_list: list[np.ndarray] = []
    corner_of: list[np.ndarray] = []  # per triangle: the corner numbers within its face
    face_of: list[np.ndarray] = []
    sizes = np.array([len(p) for p in polygons])
    tris = sizes == 3
    if tris.any():
        t = np.array([polygons[f] for f in np.flatnonzero(tris)], np.int64).reshape(-1, 3)
        tri_list.append(t)
        corner_of.append(np.tile([0, 1, 2], (len(t), 1)))
        face_of.append(np.flatnonzero(tris))
    for f in map(int, np.flatnonzero(~tris)):
        poly = polygons[f]
        local = np.array(triangulate(positions[poly]), np.int64).reshape(-1, 3)
        tri_list.append(poly[local])
        corner_of.append(local)
        face_of.append(np.full(len(local), f))
    order_ = np.argsort(np.concatenate(face_of), kind="stable")
    indices = np.concatenate(tri_list)[order_]
    corners = np.concatenate(corner_of)[order_]
    faces_of = np.concatenate(face_of)[order_]
    if normals_from_file:
        normals = np.stack([vertex.data[c] for c in ("nx", "ny", "nz")], axis=1)
        if not np.isfinite(normals).all():
            raise MeshError(f"{name}: non-finite normal coordinates (NaN or Inf)")
        normals = unit_rows(normals.astype(np.float64))
        used |= {"nx", "ny", "nz"}
    else:
        normals = smooth_normals(positions, indices)
    if not normals_from_file:
        check_normals(positions, normals, indices, lambda t: f"{name}: face {int(faces_of[t])}",
                      lambda t: "smooth")
    if uv_vertex is not None:
        uvs = np.stack([vertex.data[uv_vertex[0]], vertex.data[uv_vertex[1]]],
                       axis=1).astype(np.float64)
        used |= set(uv_vertex)
    else:
        uvs = np.zeros((nv, 2))
    if wedge_uvs:
        # every triangle corner gets the face corner's uv; corners sharing (vertex, uv) merge
        per_face = [np.asarray(w, np.float64).reshape(-1, 2) for w in wedge]
        corner_uv = np.stack([np.stack([per_face[int(f)][c] for c in cs])
                              for f, cs in zip(faces_of, corners, strict=True)]) \
            if len(indices) else np.zeros((0, 3, 2))
        keys = np.concatenate([indices.reshape(-1, 1).astype(np.float64),
                               corner_uv.reshape(-1, 2)], axis=1)
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        src = unique[:, 0].astype(np.int64)
        positions, normals, uvs = positions[src], normals[src], unique[:, 1:].copy()
        indices = inverse.reshape(-1, 3).astype(np.int64)
    check_coordinates(name, "uv", uvs)
    has_uvs = uv_vertex is not None or wedge_uvs
    if has_uvs:
        uvs[:, 1] = 1.0 - uvs[:, 1]  # PLY v = 0 is the bottom of the image (as OBJ)
    for e in (vertex, face):
        for p in e.properties:
            if e is vertex and p.name in used:
                continue
            if e is face and (p.name == index_name or (p.name == "texcoord" and wedge_uvs)):
                continue
            ignored[f"{e.name} property '{p.name}'"] = e.count
    info = MeshInfo("ply", "binary " + ("little" if order == "<" else "big") + " endian"
                    if order else "ascii", len(polygons), len(indices),
                    "file" if normals_from_file else "computed",
                    "none" if normals_from_file else "smooth over the mesh (area-weighted)",
                    "file" if has_uvs else "none", ignored)
    return MeshData(positions, normals, uvs, indices, info)
