"""Mesh files as they come from other tools: OBJ (parsed here), PLY (``validate.scene.ply_reader``),
STL and glTF (through trimesh).

Every format ends as one ``MeshData``: corner-indexed float64 arrays plus ``MeshInfo`` (what was
read, what was computed, what was ignored). ``validate.scene.shapes`` turns it into the one
``TriangleMesh`` both renderers draw, so positions, normals, uvs and the triangulation are the
same on both sides.

Why OBJ has its own parser (docs/meshes.md): the scene format promises errors naming
``file:line``, smoothing groups decide the computed normals, concave polygons must be
triangulated correctly (ear clipping, not a fan) and the counts of ignored statements go into
the scene's provenance. Generic loaders (trimesh's included) report none of that. PLY has its
own reader too (``validate.scene.ply_reader``: trimesh's misreads binary files of mixed polygon
sizes and lets bad indices through); STL and glTF go through trimesh
(``validate.scene.trimesh_reader``; ``validate.scene.shapes.read_mesh`` picks the reader).

Conventions (DESIGN.md): uv (0, 0) is the top-left of the image. OBJ and PLY store v = 0 at the
bottom and are flipped (v = 1 - v, as Mitsuba's obj plugin); glTF stores (0, 0) at the top-left
already (trimesh flips it to the OBJ convention on load, and it is flipped back here).
Normals: those in the file are used (normalized in float64). Missing ones are computed from
the triangles: smooth (area-weighted mean of the face normals around a position) within an OBJ
smoothing group, flat per face outside any group (``s off`` / ``s 0``, or no ``s`` at all), and
smooth over the whole mesh for PLY / glTF files without normals (no groups there), flat for
STL (facets). A computed normal of zero at a corner of a face of non-zero area (a bow-tie
polygon, faces of opposite winding on each other in one smoothing group) is refused
(``check_normals``); a zero normal the file gives is kept (the hard case
``hard_degenerate_mesh``).
"""

from __future__ import annotations

import codecs
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MAX_COORDINATE = 1e6  # |v| and |vt| in a mesh file (as scene lengths: validate.scene.model)
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf")


class MeshError(Exception):
    """A mesh file cannot be used; the scene loader adds the scene file and key."""


@dataclass(frozen=True)
class MeshInfo:
    """Provenance of a loaded mesh (results.json ``meshes``, the raster's meta).

    normals: "file", "computed" or "file+computed" (some faces had none); how they were
    computed in ``normals_computed`` ("smooth in smoothing groups", "flat per face", ...).
    ignored: statement or element -> count (OBJ ``l``, ``p``, ``usemtl``, unknown tags ...).
    """

    format: str
    encoding: str
    faces: int
    triangles: int
    normals: str
    normals_computed: str
    uvs: str  # "file", "none" or "partial" (some corners without uvs: those get (0, 0))
    ignored: dict[str, int] = field(default_factory=dict)

    @property
    def has_uvs(self) -> bool:
        return self.uvs == "file"

    def to_dict(self) -> dict[str, object]:
        return {"format": self.format, "encoding": self.encoding, "faces": self.faces,
                "triangles": self.triangles, "normals": self.normals,
                "normals_computed": self.normals_computed, "uvs": self.uvs,
                "ignored": dict(self.ignored)}


@dataclass(frozen=True)
class MeshData:
    """positions : (n, 3) float64 object space; normals : (n, 3) float64 unit (zero where a
    face is degenerate or the file's normal is zero); uvs : (n, 2) float64, (0, 0) = top-left
    of a texture; indices : (m, 3) int64 counter-clockwise seen from the side the computed
    normals face."""

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    indices: np.ndarray
    info: MeshInfo


# -- text decoding ----------------------------------------------------------------------------
def decode_text(data: bytes, name: str) -> tuple[str, str]:
    """(text, encoding): UTF-8 (with or without a BOM), UTF-16 with a BOM, else Latin-1. OBJ's
    syntax is ASCII; only comments and names may hold other bytes, and those are never used,
    so any 8-bit encoding reads correctly as Latin-1 (every byte is a character)."""
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8):]
    elif data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return data.decode("utf-16"), "utf-16"
        except UnicodeDecodeError as err:
            raise MeshError(f"{name}: starts with a UTF-16 byte-order mark but is not valid "
                            f"UTF-16 (byte {err.start}): save it as UTF-8 or ASCII") from None
    if b"\x00" in data[:4096]:
        raise MeshError(f"{name}: contains NUL bytes: a binary file or UTF-16 without a "
                        "byte-order mark; save it as UTF-8 or ASCII")
    try:
        return data.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "8-bit (read as latin-1)"


def _logical_lines(text: str) -> list[tuple[int, str]]:
    """(first line number, text) with backslash continuations joined; CR, LF and CRLF end a
    line, the last one needs no newline. Only those: str.splitlines would also break at form
    feeds, NEL (byte 0x85, the cp1252 ellipsis read as Latin-1), U+2028 ..., which can stand in
    a comment and would turn the comment's rest into a statement and shift the line numbers."""
    out: list[tuple[int, str]] = []
    pending: list[str] = []
    start = 0
    lines = re.split(r"\r\n|\r|\n", text)
    if lines and lines[-1] == "":
        lines.pop()  # the final newline ends the last line; it does not start another
    for number, line in enumerate(lines, 1):
        if not pending:
            start = number
        stripped = line.rstrip()
        if stripped.endswith("\\"):
            pending.append(stripped[:-1])
            continue
        pending.append(line)
        out.append((start, " ".join(pending)))
        pending = []
    if pending:
        out.append((start, " ".join(pending)))
    return out


# -- triangulation ----------------------------------------------------------------------------
def newell_normal(p: np.ndarray) -> np.ndarray:
    """(3,) float64 area vector of a polygon p (k, 3): twice its area along its normal,
    pointing where the corners turn counter-clockwise."""
    q = np.roll(p, -1, axis=0)
    return np.array([np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
                     np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
                     np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1]))])


def triangulate(p: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles (corner indices, counter-clockwise as the polygon) of a simple polygon p
    (k, 3) float64 by ear clipping in its Newell plane. Triangles and convex polygons give the
    fan from corner 0; a polygon with no ear (degenerate, self-intersecting) falls back to the
    fan too."""
    k = len(p)
    fan = [(0, i, i + 1) for i in range(1, k - 1)]
    if k == 3:
        return fan
    n = newell_normal(p)
    length = np.linalg.norm(n)
    if not length > 0:
        return fan
    n = n / length
    # 2D coordinates in the polygon's plane, counter-clockwise around n
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    xy = np.stack([p @ u, p @ w], axis=1)

    def cross(i: int, j: int, m: int) -> float:
        (x0, y0), (x1, y1), (x2, y2) = xy[i], xy[j], xy[m]
        return float((x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0))

    if all(cross(0, i, i + 1) >= 0 for i in range(1, k - 1)) and all(
            cross(i - 1, i, (i + 1) % k) >= 0 for i in range(k)):
        return fan  # convex: the fan is a correct triangulation
    ring = list(range(k))
    out: list[tuple[int, int, int]] = []
    guard = 0
    while len(ring) > 3 and guard < k * k:
        guard += 1
        for r in range(len(ring)):
            i, j, m = ring[r - 1], ring[r], ring[(r + 1) % len(ring)]
            if cross(i, j, m) <= 0:
                continue  # reflex or degenerate corner: not an ear
            inside = False
            for o in ring:
                if o in (i, j, m):
                    continue
                if (cross(i, j, o) >= 0 and cross(j, m, o) >= 0 and cross(m, i, o) >= 0):
                    inside = True
                    break
            if not inside:
                out.append((i, j, m))
                del ring[r]
                break
        else:
            return fan  # no ear: not a simple polygon
    out.append((ring[0], ring[1], ring[2]))
    return out


# -- OBJ --------------------------------------------------------------------------------------
_IGNORED_OBJ = {"mtllib", "usemtl", "o", "g", "mg", "maplib", "usemap", "lod", "bevel",
                "c_interp", "d_interp", "shadow_obj", "trace_obj"}


# What C's strtod reads as a whole token (as OBJ writers and readers do): ASCII digits, a sign,
# a point, an exponent; nan / inf are read and refused as non-finite. Python's float() would
# also take '1_0' (as 10) and non-ASCII digits ('\u0661' as 1), which no OBJ tool writes or reads.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|"
                     r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_INTEGER = re.compile(r"[+-]?[0-9]+")


def _numbers(args: list[str], lo: int, hi: int, tag: str, where: str) -> list[float]:
    if not lo <= len(args) <= hi:
        need = str(lo) if lo == hi else f"{lo} to {hi}"
        raise MeshError(f"{where}: {tag} needs {need} numbers, got {len(args)}")
    if not all(_NUMBER.fullmatch(a) for a in args):
        raise MeshError(f"{where}: cannot parse {' '.join([tag, *args])!r}")
    return [float(a) for a in args]


def _index(token: str, count: int, where: str, what: str) -> int:
    if not _INTEGER.fullmatch(token):
        raise MeshError(f"{where}: bad {what} index {token!r}")
    i = int(token)
    if i == 0:
        raise MeshError(f"{where}: {what} index 0 (OBJ indices start at 1, or count back from -1)")
    j = i - 1 if i > 0 else count + i
    if not 0 <= j < count:
        raise MeshError(f"{where}: {what} index {token} out of range (the file has {count} "
                        f"{what}s so far)")
    return j


def load_obj(path: Path) -> MeshData:
    """Parse an OBJ file (module docstring: what is read, computed and ignored)."""
    name = path.name
    try:
        data = path.read_bytes()
    except OSError as err:
        raise MeshError(f"cannot read OBJ file {name}: {err.strerror or err}") from None
    text, encoding = decode_text(data, name)
    v: list[list[float]] = []
    vt: list[list[float]] = []
    vn: list[list[float]] = []
    ignored: Counter[str] = Counter()
    # each face: corners as (position, uv or -1, normal or -1), its smoothing group (0 = none)
    faces: list[tuple[list[tuple[int, int, int]], int]] = []
    face_lines: list[int] = []
    group = 0
    last_line = 0
    for line_no, line in _logical_lines(text):
        last_line = line_no
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        tag, args = parts[0], parts[1:]
        where = f"{name}:{line_no}"
        if tag == "v":
            v.append(_numbers(args, 3, 7, "v", where)[:3])  # x y z [w] or x y z r g b
        elif tag == "vt":
            uv = _numbers(args, 1, 3, "vt", where)
            vt.append([uv[0], uv[1] if len(uv) > 1 else 0.0])
        elif tag == "vn":
            vn.append(_numbers(args, 3, 3, "vn", where))
        elif tag == "f":
            corners = []
            for corner in args:
                fields = corner.split("/")
                if len(fields) > 3 or not fields[0]:
                    raise MeshError(f"{where}: bad face corner {corner!r} (v, v/vt, v//vn or "
                                    "v/vt/vn)")
                p = _index(fields[0], len(v), where, "position")
                t = (_index(fields[1], len(vt), where, "uv")
                     if len(fields) > 1 and fields[1] else -1)
                nrm = (_index(fields[2], len(vn), where, "normal")
                       if len(fields) > 2 and fields[2] else -1)
                corners.append((p, t, nrm))
            if len(corners) < 3:
                raise MeshError(f"{where}: a face needs at least 3 corners, got {len(corners)}")
            faces.append((corners, group))
            face_lines.append(line_no)
        elif tag == "s":
            word = args[0].lower() if args else "off"
            if word in ("off", "0"):
                group = 0
            else:
                try:
                    group = int(word)
                except ValueError:
                    raise MeshError(f"{where}: smoothing group {args[0]!r} is not a number or "
                                    "'off'") from None
        elif tag in ("l", "p"):
            ignored["lines" if tag == "l" else "points"] += 1
        elif tag in _IGNORED_OBJ:
            ignored[tag] += 1
        else:
            ignored[f"unknown statement {tag[:20]!r}"] += 1
    if not faces:
        what = ", ".join(f"{n} {k}" for k, n in sorted(ignored.items()) if k in ("lines",
                                                                               "points"))
        raise MeshError(f"{name}:{last_line}: no faces" + (f" (only {what}: lines and points "
                                                           "are not rendered)" if what else ""))
    return _build_obj(name, encoding, np.array(v, np.float64).reshape(-1, 3),
                      np.array(vt, np.float64).reshape(-1, 2),
                      np.array(vn, np.float64).reshape(-1, 3), faces, dict(ignored),
                      face_lines)


def check_coordinates(name: str, what: str, data: np.ndarray) -> None:
    if not np.isfinite(data).all():
        raise MeshError(f"{name}: non-finite {what} coordinates (NaN or Inf)")
    big = float(np.abs(data).max(initial=0.0))
    if big > MAX_COORDINATE:
        raise MeshError(f"{name}: a {what} coordinate is {big:g}, beyond the documented "
                        f"float32-safe limit of {MAX_COORDINATE:g}")


def unit_rows(n: np.ndarray) -> np.ndarray:
    """Rows normalized in float64 (scaled first, so no length overflows); zero rows stay 0."""
    scaled = n / np.maximum(np.abs(n).max(axis=1, keepdims=True), 1e-300)
    length = np.linalg.norm(scaled, axis=1, keepdims=True)
    return np.divide(scaled, length, out=np.zeros_like(n), where=length > 0)


def _build_obj(name: str, encoding: str, v: np.ndarray, vt: np.ndarray, vn: np.ndarray,
               faces: list[tuple[list[tuple[int, int, int]], int]],
               ignored: dict[str, int], face_lines: list[int]) -> MeshData:
    check_coordinates(name, "position", v)
    check_coordinates(name, "uv", vt)
    if not np.isfinite(vn).all():
        raise MeshError(f"{name}: non-finite normal coordinates (NaN or Inf)")
    # Triangulate every face (ear clipping in its plane) and sum the smooth groups' face area
    # vectors per position: the computed normal of a corner in group g at position p.
    tris: list[tuple[int, int, int]] = []  # corner keys
    tri_faces: list[int] = []  # the face of each triangle
    keys: dict[tuple[int, int, int, int], int] = {}  # (position, uv, normal, source) -> vertex
    area_sums: dict[tuple[int, int], np.ndarray] = {}
    face_vectors: list[np.ndarray] = []
    for corners, group in faces:
        p = v[[c[0] for c in corners]]
        vec = newell_normal(p) * 0.5  # area vector
        face_vectors.append(vec)
        if group and any(c[2] < 0 for c in corners):
            for c in corners:
                at = (c[0], group)
                area_sums[at] = area_sums.get(at, 0.0) + vec
    counts = {"file": 0, "smooth": 0, "flat": 0}
    face_source: list[str] = []
    normals: list[np.ndarray] = []
    missing_uv = 0
    for f, (corners, group) in enumerate(faces):
        own = all(c[2] >= 0 for c in corners)
        face_source.append("file" if own else ("smooth" if group else "flat"))
        counts[face_source[-1]] += 1
        ids = []
        for c in corners:
            if own:
                key = (c[0], c[1], c[2], 0)  # the file's normal
            elif group:
                key = (c[0], c[1], group, 1)  # smooth within group
            else:
                key = (c[0], c[1], f, 2)  # flat: this face's normal
            missing_uv += c[1] < 0
            if key not in keys:
                keys[key] = len(keys)
                if own:
                    normals.append(vn[c[2]])
                elif group:
                    normals.append(area_sums[(c[0], group)])
                else:
                    normals.append(face_vectors[f])
            ids.append(keys[key])
        for a, b, c_ in triangulate(v[[c[0] for c in corners]]):
            tris.append((ids[a], ids[b], ids[c_]))
            tri_faces.append(f)
    k = np.array(list(keys.keys()), dtype=np.int64)
    positions = v[k[:, 0]]
    uvs = np.zeros((len(k), 2), np.float64)
    has_uv = k[:, 1] >= 0
    uvs[has_uv] = vt[k[has_uv, 1]]
    uvs[has_uv, 1] = 1.0 - uvs[has_uv, 1]  # OBJ v = 0 is the bottom of the image
    n = unit_rows(np.array(normals, np.float64).reshape(-1, 3))
    indices = np.array(tris, np.int64).reshape(-1, 3)
    check_normals(positions, n, indices, lambda t: f"{name}:{face_lines[tri_faces[t]]}",
                  lambda t: face_source[tri_faces[t]])
    total = len(faces)
    source = ("file" if counts["file"] == total else
              "computed" if counts["file"] == 0 else "file+computed")
    how = []
    if counts["smooth"]:
        how.append(f"smooth in smoothing groups (area-weighted) on {counts['smooth']} faces")
    if counts["flat"]:
        how.append(f"flat per face on {counts['flat']} faces (no smoothing group)")
    corners_total = sum(len(c) for c, _ in faces)
    uv_source = "file" if missing_uv == 0 else ("none" if missing_uv == corners_total
                                                else "partial")
    info = MeshInfo("obj", encoding, total, len(tris), source, "; ".join(how) or "none",
                    uv_source, ignored)
    return MeshData(positions, n, uvs, indices, info)


def check_normals(positions: np.ndarray, normals: np.ndarray, indices: np.ndarray,
                  where: Callable[[int], str], source: Callable[[int], str]) -> None:
    """Refuse a COMPUTED zero normal at a corner of a triangle of non-zero area: the file gave
    no normal there and none can be computed, so the face would be drawn with no normal to
    shade by (black, every sample flagged, a scene of "no interior pixels"). A zero normal the
    file itself gives is the file's data and is kept (black in both renderers and flagged as
    grazing: the hard case ``hard_degenerate_mesh``). Degenerate triangles (zero area) cover no
    pixel, so their zero normals are harmless. ``where(t)`` names triangle t's face in the
    file, ``source(t)`` how its normals came: "file", "smooth" (computed over the faces around
    each vertex) or "flat" (the face's own)."""
    if not len(indices):
        return
    p = positions[indices]
    area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    zero = np.linalg.norm(normals, axis=1)[indices] == 0
    bad = [t for t in map(int, np.flatnonzero((area > 0) & zero.any(axis=1)))
           if source(t) != "file"]
    if not len(bad):
        return
    t = bad[0]
    why = {"smooth": ("the area-weighted normals of the faces around it cancel (faces of "
                      "opposite winding on each other, e.g. a double-sided copy of a surface): "
                      "give normals in the file, or separate the copies (OBJ: different "
                      "smoothing groups)"),
           "flat": ("the polygon's corners enclose no net area (a self-intersecting polygon, "
                    "e.g. a bow-tie quad), so it has no normal: split it into simple polygons "
                    "or give normals in the file")}[source(t)]
    more = f"; {len(bad)} such triangles in the file" if len(bad) > 1 else ""
    raise MeshError(f"{where(t)}: a face of non-zero area gets a zero computed normal at a "
                    "corner: "
                    f"{why}{more}")


def smooth_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(n, 3) float64 unit normals: the area-weighted mean of the face normals around each
    vertex (zero where every face around it is degenerate)."""
    p = positions[indices]
    area = 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    sums = np.zeros_like(positions)
    for corner in range(3):
        np.add.at(sums, indices[:, corner], area)
    return unit_rows(sums)


def describe(info: MeshInfo) -> str:
    """One line for notes: the mesh's provenance."""
    ignored = ", ".join(f"{n} {k}" for k, n in sorted(info.ignored.items()))
    return (f"{info.format}, {info.triangles} triangles from {info.faces} faces, normals "
            f"{info.normals}" + (f" ({info.normals_computed})" if info.normals != "file" else "")
            + f", uvs {info.uvs}" + (f"; ignored: {ignored}" if ignored else ""))

