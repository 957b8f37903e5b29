"""Cube maps: lat-long -> cube conversion, GPU cube / lat-long textures and lookup probes.

Conversion (``cube_faces_from_latlong``): each cube texel is the SOLID-ANGLE-WEIGHTED MEAN of the
lat-long map over the texel's footprint (an S x S grid of sub-samples inside the texel, each a
bilinear lookup with Mitsuba's envmap convention, weighted by d(omega)/d(s, t)). S is chosen so
that sub-samples are at most half a lat-long texel apart at the face centre, where a cube texel
is largest, so small cube maps are box-prefiltered instead of aliased (a sun disc smaller than a
texel still contributes its energy). ``method="point"`` takes one lookup at the texel centre
instead (the naive conversion, kept to measure what prefiltering buys).

Face layout and seamless filtering: ``validate.scene.environments`` (OpenGL's table, RenderMan's
left-handed orientation). Faces are uploaded as RGB32F with row 0 at t = 0, filtered GL_LINEAR
(GL_LINEAR_MIPMAP_LINEAR with mipmaps: levels from glGenerateMipmap, a per-face 2x2 box), and
sampled with GL_TEXTURE_CUBE_MAP_SEAMLESS enabled by the renderer for every frame.

Probes (``sample_cube_gl``, ``sample_environment_gl``) run the renderer's GLSL lookup for a list
of directions - the tests compare them against the CPU conventions and against Mitsuba.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import moderngl
import numpy as np

from rt_shading.context import get_context
from rt_shading.errors import RtShadingError
from rt_shading.gpu_cache import ResourceCache, release_object
from validate.scene import environments
from validate.scene.model import Environment

GL_TEXTURE_CUBE_MAP_SEAMLESS = 0x884F
CubeFilter = Literal["box", "point"]
EnvironmentLookup = Literal["cube", "latlong", "direction"]
LOOKUP_CODES: dict[str, int] = {"cube": 0, "latlong": 1, "direction": 2}
_CHUNK = 1 << 20  # directions per conversion batch (bounds the float64 temporaries)


# -- conversion ----------------------------------------------------------------------------
def supersampling(latlong_width: int, size: int) -> int:
    """Sub-samples per texel axis: a cube texel spans 2/N radians at the face centre and a
    lat-long column 2 pi / W; keep sub-samples at most half a lat-long texel apart there."""
    return max(1, math.ceil(2.0 * (2.0 / size) / (2.0 * math.pi / latlong_width)))


def _faces_from_function(fn: Callable[[np.ndarray], np.ndarray], size: int, sub: int
                         ) -> np.ndarray:
    """(6, N, N, 3) float32: the solid-angle-weighted mean of fn over each texel (sub x sub)."""
    out = np.empty((6, size, size, 3), np.float32)
    offsets = (np.arange(sub) + 0.5) / sub
    rows_per_chunk = max(1, _CHUNK // (size * sub * sub))
    for face in range(6):
        for j0 in range(0, size, rows_per_chunk):
            j1 = min(size, j0 + rows_per_chunk)
            # Sub-sample coordinates of rows j0..j1, shape (rows, sub, N, sub)
            t = (np.arange(j0, j1)[:, None, None, None] + offsets[None, :, None, None]) / size
            s = (np.arange(size)[None, None, :, None] + offsets[None, None, None, :]) / size
            t, s = np.broadcast_arrays(t, s)
            d = environments.direction_from_face_st(np.full(s.size, face), s.ravel(), t.ravel())
            values = fn(d).reshape(j1 - j0, sub, size, sub, 3)
            if sub == 1:
                out[face, j0:j1] = values[:, 0, :, 0]
                continue
            w = environments.texel_solid_angle_weight(s, t)[..., None]
            total = (values * w).sum(axis=(1, 3))
            out[face, j0:j1] = total / w.sum(axis=(1, 3))
    return out


def cube_faces_from_latlong(latlong: np.ndarray, size: int,
                            method: CubeFilter = "box") -> np.ndarray:
    """(6, N, N, 3) float32 cube faces of an (H, W, 3) lat-long map (module doc: filtering)."""
    latlong = np.asarray(latlong)
    sub = 1 if method == "point" else supersampling(latlong.shape[1], size)
    return _faces_from_function(lambda d: environments.sample_latlong(latlong, d), size, sub)


def cube_faces_resampled(faces: np.ndarray, size: int, method: CubeFilter = "box") -> np.ndarray:
    """Six faces resampled to another face size through the seamless bilinear cube function."""
    faces = environments.validate_faces(faces)
    sub = 1 if method == "point" else max(1, math.ceil(2.0 * faces.shape[1] / size))
    return _faces_from_function(lambda d: environments.sample_cube(faces, d), size, sub)


@dataclass(frozen=True)
class CubeFaces:
    """The raster's cube map of one environment: faces (6, N, N, 3) float32, how it was made."""

    faces: np.ndarray
    source: str  # "latlong" (converted from the map) or "faces" (as given / resampled)
    build_ms: float  # converting, or reading the converted faces back from disk
    from_disk: bool = False  # read from the cube-face cache (rt_shading.cubecache)


@functools.lru_cache(maxsize=4)
def _cube_faces_cached(key: tuple[object, ...], env: Environment) -> CubeFaces:
    from rt_shading import cubecache

    start = time.perf_counter()
    given = environments.environment_faces(env)
    files = (env.map,) if env.map is not None else tuple(env.faces or ())
    if given is None:
        faces, from_disk = cubecache.load_or_build(
            files, env.cube_size, "latlong",  # type: ignore[arg-type]
            lambda: cube_faces_from_latlong(environments.environment_latlong(env),
                                            env.cube_size))
        source = "latlong"
    elif given.shape[1] == env.cube_size:
        faces, source, from_disk = given, "faces", False
    else:
        faces, from_disk = cubecache.load_or_build(files, env.cube_size, "faces",  # type: ignore[arg-type]
                                           lambda: cube_faces_resampled(given, env.cube_size))
        source = "faces"
    faces = np.ascontiguousarray(faces, np.float32)
    faces.flags.writeable = False
    return CubeFaces(faces, source, (time.perf_counter() - start) * 1e3, from_disk)


def _env_files_key(env: Environment) -> tuple[object, ...]:
    paths = (env.map,) if env.map is not None else tuple(env.faces or ())
    key: list[object] = [env.cube_size]
    for p in paths:
        assert p is not None
        st = os.stat(p)
        key.append((str(p), st.st_size, st.st_mtime_ns))
    return tuple(key)


def environment_cube_faces(env: Environment) -> CubeFaces:
    """The cube faces the raster uses for ``env`` (cached per files and cube_size)."""
    return _cube_faces_cached(_env_files_key(env), env)


# -- GPU textures --------------------------------------------------------------------------
_gpu_cache: ResourceCache[Any] = ResourceCache("environment textures", 6, release_object)


def cube_texture(faces: np.ndarray, *, mipmaps: bool = False) -> moderngl.TextureCube:
    """A new RGB32F cube texture of ``faces`` (6, N, N, 3), face order +X -X +Y -Y +Z -Z."""
    faces = environments.validate_faces(faces)
    size = faces.shape[1]
    ctx = get_context()
    limit = int(ctx.info["GL_MAX_CUBE_MAP_TEXTURE_SIZE"])
    if size > limit:
        raise RtShadingError(f"cube faces of {size} pixels are larger than this driver's "
                             f"GL_MAX_CUBE_MAP_TEXTURE_SIZE {limit}")
    tex = ctx.texture_cube((size, size), 3, dtype="f4")
    for face in range(6):
        tex.write(face, np.ascontiguousarray(faces[face]).tobytes())
    if mipmaps:
        tex.build_mipmaps()  # glGenerateMipmap: a 2x2 box per face, levels down to 1x1
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    else:
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    return tex


def latlong_texture(latlong: np.ndarray) -> moderngl.Texture:
    """A new RGB32F 2D texture of an (H, W, 3) lat-long map, texel row 0 = file row 0 (+Y).
    Fetched with texelFetch only (environment.glsl filters it as Mitsuba does)."""
    latlong = np.ascontiguousarray(latlong, np.float32)
    h, w = latlong.shape[:2]
    ctx = get_context()
    limit = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
    if max(w, h) > limit:
        # GL would leave the texture invalid and every texelFetch 0: a black baseline
        raise RtShadingError(f"a {w}x{h} lat-long map is larger than this driver's "
                             f"GL_MAX_TEXTURE_SIZE {limit}")
    tex = ctx.texture((w, h), 3, latlong.tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex


def texture_bytes(size: int, *, mipmaps: bool, components: int = 3, bytes_per: int = 4) -> int:
    """GPU memory of a cube map's texels (6 faces, every mip level when ``mipmaps``)."""
    total, n = 0, size
    while True:
        total += 6 * n * n * components * bytes_per
        if not mipmaps or n == 1:
            return total
        n = max(1, n // 2)


def _cached_texture(key: tuple[object, ...], make: Callable[[], Any]) -> Any:
    return _gpu_cache.get(key, make)


def environment_cube_texture(env: Environment) -> tuple[moderngl.TextureCube, CubeFaces]:
    """The (cached) GPU cube map of ``env`` and the faces it holds."""
    cube = environment_cube_faces(env)
    key = ("cube", *_env_files_key(env), env.mipmaps)
    tex = _cached_texture(key, lambda: cube_texture(cube.faces, mipmaps=env.mipmaps))
    return tex, cube


def environment_latlong_texture(env: Environment) -> moderngl.Texture:
    """The (cached) GPU lat-long map of ``env`` for the diagnostic baseline."""
    key = ("latlong", *_env_files_key(env))
    return _cached_texture(key, lambda: latlong_texture(environments.environment_latlong(env)))


# -- probes: the renderer's GLSL lookups for given directions ------------------------------
_PROBE_VS = """
in vec2 in_ndc;
void main() { gl_Position = vec4(in_ndc, 0.0, 1.0); }
"""
_PROBE_FS = """
#include "environment.glsl"
uniform sampler2D directions;   // RGB32F, one world-space direction per texel
out vec4 out_radiance;
void main() {
    vec3 d_world = texelFetch(directions, ivec2(gl_FragCoord.xy), 0).xyz;
    out_radiance = vec4(environment_radiance(d_world), 1.0);
}
"""


@functools.lru_cache(maxsize=4)
def _probe_program(lookup: int) -> moderngl.Program:
    from rt_shading.programs import shader_source_text, with_defines

    defines = {"ENVIRONMENT_LOOKUP": lookup}
    ctx = get_context()
    return ctx.program(vertex_shader=with_defines(_PROBE_VS, defines),
                       fragment_shader=with_defines(shader_source_text(_PROBE_FS), defines))


def _run_probe(lookup: str, texture: moderngl.Texture | moderngl.TextureCube,
               directions: np.ndarray, scale: float, seamless: bool,
               width: int | None = None) -> np.ndarray:
    ctx = get_context()
    d = np.asarray(directions, np.float32).reshape(-1, 3)
    n = len(d)
    width = min(n, 4096) if width is None else width
    height = -(-n // width)
    padded = np.zeros((width * height, 3), np.float32)
    padded[:n] = d
    padded[n:] = (0.0, 0.0, 1.0)
    dir_tex = ctx.texture((width, height), 3, padded.tobytes(), dtype="f4")
    dir_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    target = ctx.texture((width, height), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    program = _probe_program(LOOKUP_CODES[lookup])
    vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
    vao = ctx.vertex_array(program, [(vbo, "2f", "in_ndc")])
    try:
        fbo.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        if seamless:
            ctx.enable_direct(GL_TEXTURE_CUBE_MAP_SEAMLESS)
        else:
            ctx.disable_direct(GL_TEXTURE_CUBE_MAP_SEAMLESS)
        texture.use(location=0)
        dir_tex.use(location=1)
        name = "environment_cube" if lookup == "cube" else "environment_latlong"
        if name in program:
            program[name] = 0
        program["directions"] = 1
        if "environment_scale" in program:
            program["environment_scale"] = float(scale)
        vao.render(moderngl.TRIANGLES)
        ctx.finish()
        out = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)
    finally:
        ctx.enable_direct(GL_TEXTURE_CUBE_MAP_SEAMLESS)
        for obj in (vao, vbo, fbo, target, dir_tex):
            obj.release()
    return out.reshape(width * height, 4)[:n, :3].copy()


def sample_cube_gl(texture: moderngl.TextureCube, directions: np.ndarray, *,
                   seamless: bool = True, width: int | None = None) -> np.ndarray:
    """(n, 3) float32: the renderer's cube lookup ``texture(samplerCube, d)`` of (n, 3) world
    directions (``seamless=False`` turns GL_TEXTURE_CUBE_MAP_SEAMLESS off, for tests).

    Direction i is looked up by pixel (i mod width, i // width) of the probe's framebuffer
    (width: up to 4096 by default); with mipmaps the level follows from how the directions of
    neighbouring pixels differ, as GL's derivatives see them."""
    return _run_probe("cube", texture, directions, 1.0, seamless, width)


def sample_latlong_gl(texture: moderngl.Texture, directions: np.ndarray) -> np.ndarray:
    """(n, 3) float32: the diagnostic baseline's lat-long lookup (Mitsuba's envmap convention,
    evaluated in GLSL) of (n, 3) world directions."""
    return _run_probe("latlong", texture, directions, 1.0, True)
