"""Environment maps on the CPU: the lat-long and cube-map conventions both renderers share.

Everything here works on WORLD-space unit directions (the environment is at infinity: only the
direction matters) and is float64 internally. Both renderers use it: ``rt_shading`` converts a
lat-long map into cube faces with it, and the Mitsuba adapter turns six face images into the
lat-long map its ``envmap`` needs. It imports neither renderer.

Lat-long (Mitsuba's ``envmap``, MITSUBA_NOTES.md "envmap", DESIGN.md conventions):
  u = atan2(d.x, -d.z) / 2pi wrapped to [0, 1), v = acos(d.y) / pi; u = 0 is -Z, u = 0.25 is +X,
  v = 0 is +Y. Columns are texel-centred and periodic (texel x = u W - 0.5), rows are
  "align-corners" and clamped (texel y = v (H - 1): row 0 is exactly +Y, row H-1 exactly -Y).
  A lat-long image is ``(H, W, 3)`` float32 linear radiance, row 0 = the top row of the file.

Cube maps (OpenGL's layout, GL 4.6 spec table 8.19 - the RenderMan convention, which is
LEFT-handed: seen from the cube's centre in our right-handed world, each face appears mirrored):
  faces are ordered +X, -X, +Y, -Y, +Z, -Z; for a direction r the face is that of the major axis
  ma, and with (sc, tc) from the table below, s = (sc / |ma| + 1) / 2, t = (tc / |ma| + 1) / 2.

      face   sc    tc          face   sc    tc
      +X     -rz   -ry         +Y     +rx   +rz
      -X     +rz   -ry         -Y     +rx   -rz
      +Z     +rx   -ry         -Z     -rx   -ry

  A face image is ``(N, N, 3)``: column i, row j hold the texel at s = (i + .5)/N, t = (j + .5)/N;
  row 0 (the top row of a face file) is t = 0, as glTexImage2D receives it.
  Bilinear lookups are seamless (ARB_seamless_cube_map): a texel that falls off a face is taken
  from the adjacent face, and at a corner, where only three texels exist, the missing fourth is
  the mean of the other three (what Mesa does; verified against llvmpipe in the tests).
"""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import numpy as np

from validate.scene import assets
from validate.scene.model import Environment

FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

# Per face: (major axis, direction of increasing s, direction of increasing t), unit vectors in
# world space, so that direction(face, s, t) = major + (2s - 1) s_axis + (2t - 1) t_axis.
FACE_FRAMES = np.array([
    [[1, 0, 0], [0, 0, -1], [0, -1, 0]],   # +X: sc = -rz, tc = -ry
    [[-1, 0, 0], [0, 0, 1], [0, -1, 0]],   # -X: sc = +rz, tc = -ry
    [[0, 1, 0], [1, 0, 0], [0, 0, 1]],     # +Y: sc = +rx, tc = +rz
    [[0, -1, 0], [1, 0, 0], [0, 0, -1]],   # -Y: sc = +rx, tc = -rz
    [[0, 0, 1], [1, 0, 0], [0, -1, 0]],    # +Z: sc = +rx, tc = -ry
    [[0, 0, -1], [-1, 0, 0], [0, -1, 0]],  # -Z: sc = -rx, tc = -ry
], dtype=np.float64)

# How many lat-long columns the faces -> lat-long conversion uses per cube texel along a face
# (the reference then interpolates a function sampled 16/(pi/2) ~ 10 times per cube texel).
LATLONG_COLUMNS_PER_FACE_TEXEL = 16
MAX_LATLONG_WIDTH = 8192


# -- cube-map geometry ---------------------------------------------------------------------
def face_st_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face (n,) int64, s (n,) float64, t (n,) float64) of directions ``d`` (n, 3).

    Ties between axes of equal magnitude go to X, then Y (GL leaves ties to the implementation;
    seamless filtering makes the looked-up value continuous across them).
    """
    d = np.asarray(d, np.float64).reshape(-1, 3)
    a = np.abs(d)
    axis = np.where((a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2]), 0,
                    np.where(a[:, 1] >= a[:, 2], 1, 2))
    major = d[np.arange(len(d)), axis]
    face = 2 * axis + (major < 0)
    frames = FACE_FRAMES[face]
    ma = np.abs(major)
    with np.errstate(invalid="ignore", divide="ignore"):
        sc = np.einsum("ij,ij->i", d, frames[:, 1]) / ma
        tc = np.einsum("ij,ij->i", d, frames[:, 2]) / ma
    return face, 0.5 * (sc + 1.0), 0.5 * (tc + 1.0)


def direction_from_face_st(face: np.ndarray, s: np.ndarray, t: np.ndarray,
                           *, normalize: bool = True) -> np.ndarray:
    """(n, 3) float64 world directions of face coordinates (s, t) (s, t may leave [0, 1])."""
    face = np.asarray(face, np.int64).reshape(-1)
    s = np.asarray(s, np.float64).reshape(-1)
    t = np.asarray(t, np.float64).reshape(-1)
    a = (2.0 * s - 1.0)[:, None]
    b = (2.0 * t - 1.0)[:, None]
    if face.size and np.all(face == face[0]):  # one face: its frame once, not per direction
        major, s_axis, t_axis = FACE_FRAMES[face[0]]
        d = major + a * s_axis + b * t_axis
    else:
        frames = FACE_FRAMES[face]
        d = frames[:, 0] + a * frames[:, 1] + b * frames[:, 2]
    if normalize:
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d


def face_texel_directions(size: int) -> np.ndarray:
    """(6, N, N, 3) float64 unit directions of every texel centre (face, row j, column i)."""
    c = (np.arange(size) + 0.5) / size
    t, s = np.meshgrid(c, c, indexing="ij")
    out = np.empty((6, size, size, 3))
    for f in range(6):
        out[f] = direction_from_face_st(np.full(s.size, f), s.ravel(), t.ravel()).reshape(size, size, 3)
    return out


def texel_solid_angle_weight(s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """d(solid angle) / d(s, t) up to a constant: (1 + a^2 + b^2)^-3/2 with a = 2s-1, b = 2t-1."""
    a = 2.0 * np.asarray(s, np.float64) - 1.0
    b = 2.0 * np.asarray(t, np.float64) - 1.0
    return (1.0 + a * a + b * b) ** -1.5


def validate_faces(faces: np.ndarray) -> np.ndarray:
    """(6, N, N, 3) float32 view of ``faces`` or ValueError naming what is wrong."""
    faces = np.asarray(faces)
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] \
            or faces.shape[3] != 3:
        raise ValueError(f"cube faces must have shape (6, N, N, 3), got {faces.shape}")
    return np.ascontiguousarray(faces, np.float32)


def sample_cube(faces: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Seamless bilinear cube-map lookup (GL_LINEAR, GL_TEXTURE_CUBE_MAP_SEAMLESS) of ``d``.

    faces: (6, N, N, 3) linear radiance; d: (n, 3) world directions (any length > 0).
    Returns (n, 3) float64. Matches llvmpipe's ``texture(samplerCube, d)`` to float32 round-off.
    """
    faces = validate_faces(faces)
    n_texels = faces.shape[1]
    face, s, t = face_st_from_direction(d)
    x = s * n_texels - 0.5
    y = t * n_texels - 0.5
    i0 = np.floor(x).astype(np.int64)
    j0 = np.floor(y).astype(np.int64)
    fx, fy = x - i0, y - j0
    values = []
    missing = []
    for di, dj in ((0, 0), (1, 0), (0, 1), (1, 1)):
        v, miss = _texel_seamless(faces, face, i0 + di, j0 + dj)
        values.append(v)
        missing.append(miss)
    # A corner: the texel diagonally off the face does not exist; use the mean of the other three
    for k in range(4):
        if missing[k].any():
            others = sum(values[m] for m in range(4) if m != k) / 3.0
            values[k] = np.where(missing[k][:, None], others, values[k])
    w00 = ((1 - fx) * (1 - fy))[:, None]
    w10 = (fx * (1 - fy))[:, None]
    w01 = ((1 - fx) * fy)[:, None]
    w11 = (fx * fy)[:, None]
    return values[0] * w00 + values[1] * w10 + values[2] * w01 + values[3] * w11


def _texel_seamless(faces: np.ndarray, face: np.ndarray, i: np.ndarray, j: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Texel (i, j) of ``face`` (indices may be one off the face): (values (n, 3), missing (n,)).

    A texel off one edge is the adjacent face's edge texel: the texel centre extended onto the
    face's plane, projected back onto the cube, lands on it (with a margin of about 1/(N+1)
    texel, safe in float64). Off two edges (a corner) it does not exist: ``missing``.
    """
    n_texels = faces.shape[1]
    out_i = (i < 0) | (i >= n_texels)
    out_j = (j < 0) | (j >= n_texels)
    missing = out_i & out_j
    s = (i + 0.5) / n_texels
    t = (j + 0.5) / n_texels
    off = (out_i ^ out_j)
    f2, i2, j2 = face.copy(), i.copy(), j.copy()
    if off.any():
        d = direction_from_face_st(face[off], s[off], t[off], normalize=False)
        fo, so, to = face_st_from_direction(d)
        f2[off] = fo
        i2[off] = np.floor(so * n_texels).astype(np.int64)
        j2[off] = np.floor(to * n_texels).astype(np.int64)
    i2 = np.clip(i2, 0, n_texels - 1)
    j2 = np.clip(j2, 0, n_texels - 1)
    return faces[f2, j2, i2].astype(np.float64), missing


# -- lat-long (Mitsuba's envmap) -----------------------------------------------------------
def latlong_uv_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u in [0, 1), v in [0, 1]) of UNIT directions (n, 3), Mitsuba's envmap orientation.

    d is used as given, as Mitsuba's envmap does (v = acos(d.y) / pi): a vector that is unit
    only to float32 round-off is looked up exactly where Mitsuba would look it up."""
    d = np.asarray(d, np.float64).reshape(-1, 3)
    u = np.arctan2(d[:, 0], -d[:, 2]) / (2.0 * math.pi)
    u -= np.floor(u)
    v = np.arccos(np.clip(d[:, 1], -1.0, 1.0)) / math.pi
    return u, v


def direction_from_latlong_uv(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n, 3) unit directions: (sin 2pi u sin pi v, cos pi v, -cos 2pi u sin pi v)."""
    u = np.asarray(u, np.float64).reshape(-1)
    v = np.asarray(v, np.float64).reshape(-1)
    phi, theta = 2.0 * math.pi * u, math.pi * v
    st = np.sin(theta)
    return np.stack([np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st], axis=1)


def latlong_texel_directions(height: int, width: int) -> np.ndarray:
    """(H, W, 3) unit directions of the lat-long texels: u = (x + .5)/W, v = y/(H - 1)."""
    u = (np.arange(width) + 0.5) / width
    v = np.arange(height) / (height - 1)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    return direction_from_latlong_uv(uu.ravel(), vv.ravel()).reshape(height, width, 3)


def sample_latlong(latlong: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Bilinear lat-long lookup of UNIT directions d (n, 3) with Mitsuba's envmap texel
    convention, in float64: (n, 3).

    Columns: x = u W - 0.5, periodic. Rows: y = v (H - 1), clamped. (Mitsuba also wraps v = 1,
    i.e. exactly -Y, to the top row - a quirk of ``uv -= floor(uv)``; here v = 1 is the bottom
    row, the continuous function the map describes.)
    """
    latlong = np.asarray(latlong)
    height, width = latlong.shape[:2]
    u, v = latlong_uv_from_direction(d)
    x = u * width - 0.5
    y = v * (height - 1)
    x0 = np.floor(x)
    y0 = np.minimum(np.floor(y), height - 2)
    wx, wy = x - x0, y - y0
    c0 = np.mod(x0.astype(np.int64), width)
    c1 = np.where(c0 + 1 == width, 0, c0 + 1)
    i00 = y0.astype(np.int64) * width + c0
    i01 = i00 - c0 + c1
    flat = latlong.reshape(-1, latlong.shape[2])
    wx, wy = wx[:, None], wy[:, None]
    top = flat[i00] * (1 - wx) + flat[i01] * wx
    bottom = flat[i00 + width] * (1 - wx) + flat[i01 + width] * wx
    return top * (1 - wy) + bottom * wy


def latlong_from_faces(faces: np.ndarray, width: int | None = None) -> np.ndarray:
    """The lat-long map Mitsuba needs for a cube given as six faces: (H, W, 3) float32.

    Each lat-long texel is the seamless bilinear cube lookup at its direction (point samples of
    the function the raster's cube map describes, LATLONG_COLUMNS_PER_FACE_TEXEL columns per
    face texel, H = W/2 + 1 so rows and columns have the same angular spacing). Mitsuba's
    bilinear interpolation of these samples differs from the cube's own bilinear function by the
    re-interpolation error, which is the whole error of a faces scene's reference.
    """
    faces = validate_faces(faces)
    if width is None:
        width = min(MAX_LATLONG_WIDTH, LATLONG_COLUMNS_PER_FACE_TEXEL * faces.shape[1])
    height = width // 2 + 1
    dirs = latlong_texel_directions(height, width)
    out = np.empty((height, width, 3), np.float32)
    rows = max(1, (1 << 20) // width)
    for r in range(0, height, rows):
        chunk = dirs[r:r + rows].reshape(-1, 3)
        out[r:r + rows] = sample_cube(faces, chunk).reshape(-1, width, 3)
    return out


# -- what a scene's environment is ---------------------------------------------------------
def load_faces(paths: tuple[Path, ...]) -> np.ndarray:
    """(6, N, N, 3) float32 faces from six image files (checked square and of one size)."""
    images = [assets.load_environment(p) for p in paths]
    size = images[0].shape[0]
    for name, p, img in zip(FACE_NAMES, paths, images, strict=True):
        if img.shape[0] != img.shape[1]:
            raise assets.AssetDecodeError(f"face {name} ({p.name}) is not square: "
                                          f"{img.shape[1]}x{img.shape[0]}")
        if img.shape[0] != size:
            raise assets.AssetDecodeError(f"face {name} ({p.name}) is {img.shape[0]} pixels, "
                                          f"face +X is {size}")
    faces = np.stack(images)
    faces.flags.writeable = False
    return faces


def _file_keys(paths: tuple[Path, ...]) -> tuple[tuple[str, int, int], ...]:
    out = []
    for p in paths:
        st = os.stat(p)
        out.append((str(p), st.st_size, st.st_mtime_ns))
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _latlong_from_face_files(keys: tuple[tuple[str, int, int], ...]) -> np.ndarray:
    out = latlong_from_faces(load_faces(tuple(Path(k[0]) for k in keys)))
    out.flags.writeable = False
    return out


def environment_latlong(env: Environment) -> np.ndarray:
    """The lat-long map (H, W, 3) float32 of ``env`` WITHOUT its scale (the renderers apply it):
    the file itself for ``map``, the faces resampled by ``latlong_from_faces`` for ``faces``."""
    if env.map is not None:
        return assets.load_environment(env.map)
    assert env.faces is not None
    return _latlong_from_face_files(_file_keys(env.faces))


def environment_faces(env: Environment) -> np.ndarray | None:
    """(6, N, N, 3) float32 faces of a ``faces`` environment, None for a lat-long ``map``."""
    if env.faces is None:
        return None
    return load_faces(env.faces)
