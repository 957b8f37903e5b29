"""``render(scene, options) -> RasterImage``: the real-time renderer's frame.

One frame = clear + one draw per object into a float framebuffer at k times the resolution
(k = render.ssaa, an ordered k x k grid of samples per pixel) with two colour targets: the
radiance and, per sample, the object id and flags (near a discontinuity, back side). After ``ctx.finish()`` the frame is read back (the single vertical flip of GL
read-back happens in ``_read_back``) and box-averaged to the output resolution.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import moderngl
import numpy as np

from rt_shading import cameras, cubemaps, environments, gpu_cache, normalmaps, shading_modes
from rt_shading.context import get_context, gl_info
from rt_shading.gpu_cache import ResourceCache, release_object
from rt_shading.lights import LightUniforms, pack_lights
from rt_shading.materials import material_maps, material_uniforms
from rt_shading.programs import ProgramKey, programs
from rt_shading.user_shaders import UserShader, check_uniforms, draw_parts
from validate.scene import shapes
from validate.scene.model import Scene, SceneObject


@dataclass(frozen=True)
class RenderOptions:
    """What one raster render includes and how it is timed.

    lights:  indices into ``scene.lights`` of the delta lights to include (None: all of them)
    ambient: include the ambient term ka * La
    timing_frames: timed frames after ``warmup_frames`` untimed ones (0: render once, untimed)
    shader:  "model" (DESIGN.md's model), "constant" (a trivial fill shader, for benchmarks) or
             "uv" (the interpolated mesh uv in rg, for measuring interpolation precision)
    surface_layers: render the first two surfaces per sample (untimed) and flag the pixels
             where they lie within the depth budget of each other (``RasterImage.intersection``)
    shader:  "model" (DESIGN.md's model), "constant" (a trivial fill shader, for benchmarks),
             "uv" (the interpolated mesh uv in rg, for measuring interpolation precision),
             "position" / "normal" / "normal_raw" (each sample's world-space position in
             metres / unit interpolated normal / interpolated normal before renormalising, in
             rgb: the geometry validate.judge.diagnosis fits against)
    user_shader: a user's shader (``rt_shading.user_shaders``, docs/own-shaders.md) in place of
             the per-pixel model; coverage (ids, flags, interior) is the model program's
    subpixel_offset: shifts the sample grid by (dx, dy) output pixels (+x right, +y down),
             e.g. for temporal jitter; (0, 0) puts samples where Mitsuba's stratified grid is
    reflection: include the reflection-mapping term kr * env(reflect(-v, n)) (needs an environment)
    background: show the environment where camera rays hit nothing (else black)
    environment_lookup: "cube" (the cube map) or "latlong" (the diagnostic baseline: the lat-long
             map sampled exactly as Mitsuba's envmap does, isolating the cube map's resampling);
             "direction" renders each sample's unit lookup direction instead (diagnostics)
    """

    lights: tuple[int, ...] | None = None
    ambient: bool = True
    timing_frames: int = 0
    warmup_frames: int = 2
    shader: Literal["model", "constant", "uv", "position", "normal", "normal_raw"] = "model"
    subpixel_offset: tuple[float, float] = (0.0, 0.0)
    reflection: bool = True
    background: bool = True
    environment_lookup: Literal["cube", "latlong", "direction"] = "cube"
    surface_layers: bool = False  # also find where two surfaces cross (rt_shading.layers)
    primitive_ids: bool = False  # also record each sample's triangle (RasterImage.primitive_ids)
    user_shader: UserShader | None = None
    flip_normal_map_green: bool = False  # diagnostics: the other normal-map green convention
    # diagnostics (validate.judge.findings_geometry's convention findings): the normal map's rgb
    # used without the * 2 - 1 decode, the maps looked up at v' = 1 - v (the other uv
    # convention), the diffuse map's linear texel decoded again as if sRGB, pow(texel, 2.2), an
    # sRGB-encoded (PNG) diffuse map's file values used as linear albedo without the decode, the
    # vertex normals left at their transformed length (normalised only after interpolation)
    normal_map_undecoded: bool = False
    flip_texture_v: bool = False
    diffuse_map_decoded_twice: bool = False
    diffuse_map_undecoded: bool = False
    vertex_normals_unnormalised: bool = False
    # the maps' lookups moved by (du, dv) times the reach within which the other renderer's uv
    # lies (surface.frag's uv_reach; validate.judge.texture_budget): (0, 0) leaves them
    uv_shift: tuple[float, float] = (0.0, 0.0)


@dataclass
class RasterTiming:
    """Times in milliseconds. ``frame_ms`` are wall-clock draw + finish of each timed frame."""

    frame_ms: list[float] = field(default_factory=list)
    gpu_ms: list[float] = field(default_factory=list)  # GL_TIME_ELAPSED where available
    first_frame_ms: float = 0.0  # includes compiling and uploading
    compile_ms: float = 0.0  # programs compiled for this render
    readback_ms: float = 0.0

    @property
    def median_ms(self) -> float:
        return statistics.median(self.frame_ms) if self.frame_ms else self.first_frame_ms


@dataclass
class RasterImage:
    """A rendered frame.

    rgb        : (H, W, 3) float32 linear radiance, row 0 = top
    object_ids : (kH, kW) int32 per sample, 0 = background, i + 1 = scene.objects[i]
    back_side  : (kH, kW) bool per sample, the sample sees its triangle's back side
    interior   : (H, W) bool, all k x k samples hit the same object and none lies within
                 float32 reach of a discontinuity of the shading model, or was clamped
    discontinuity : (H, W) bool, all samples hit one object but some sample is near a
                 discontinuity (specular cut at n.l = 0, n.v = 0, a hard spot edge)
    background : (H, W) bool, no sample hit anything
    silhouette : (H, W) bool, neither interior nor background (object edges, discontinuities)
    intersection : (H, W) bool or None, some sample's first two surfaces lie within the depth
                 budget of each other (rt_shading.layers; only with options.surface_layers)
    saturated  : (H, W) bool, some sample's radiance exceeded the framebuffer's largest finite
                 value (65504 for f16, float32 max) and was clamped to it (flag 4), or had a
                 NaN replaced by 0 (flag 8, counted in meta["nan_replaced_samples"]: a bug)
    flagged    : (H, W) bool, some sample is near a discontinuity of the model (flag 1), whatever
                 the pixel's coverage (silhouette pixels included)
    primitive_ids : (kH, kW) int32 per sample, the index of the triangle in its object's mesh
                 that the model's frame shows there, -1 where no object (only with
                 options.primitive_ids; else shape (0, 0))
    """

    rgb: np.ndarray
    object_ids: np.ndarray
    back_side: np.ndarray
    interior: np.ndarray
    discontinuity: np.ndarray
    background: np.ndarray
    silhouette: np.ndarray
    timing: RasterTiming
    meta: dict[str, object]
    saturated: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    intersection: np.ndarray | None = None  # (H, W) bool, with options.surface_layers
    flagged: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    primitive_ids: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int32))


# -- GPU resources -----------------------------------------------------------------------
class _GpuMesh:
    def __init__(self, ctx: moderngl.Context, mesh: shapes.TriangleMesh) -> None:
        interleaved = np.hstack([mesh.positions, mesh.normals, mesh.uvs]).astype(np.float32)
        self.mesh = mesh  # keeps the cache key (id) alive
        self.vbo = ctx.buffer(interleaved.tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(mesh.indices, np.uint32).tobytes())
        self.vaos: dict[int, moderngl.VertexArray] = {}

    def vao(self, ctx: moderngl.Context, program: moderngl.Program) -> moderngl.VertexArray:
        vao = self.vaos.get(id(program))
        if vao is None:
            vao = ctx.vertex_array(
                program,
                [(self.vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")],
                index_buffer=self.ibo,
                index_element_size=4,
                skip_errors=True,
            )
            self.vaos[id(program)] = vao
        return vao

    def release(self) -> None:
        for vao in self.vaos.values():
            vao.release()
        self.vbo.release()
        self.ibo.release()


MAX_CACHED_MESHES = 64
_meshes: ResourceCache[_GpuMesh] = ResourceCache("meshes", MAX_CACHED_MESHES, release_object)
_framebuffers: dict[tuple[int, int, str], moderngl.Framebuffer] = {}


def _gpu_mesh(ctx: moderngl.Context, mesh: shapes.TriangleMesh) -> _GpuMesh:
    return _meshes.get(id(mesh), lambda: _GpuMesh(ctx, mesh), owner=mesh)


def _framebuffer(ctx: moderngl.Context, width: int, height: int, dtype: str
                 ) -> moderngl.Framebuffer:
    """Radiance (RGBA, ``dtype``) + per-sample info (RG32F: object id, flags) + depth."""
    key = (width, height, dtype)
    fb = _framebuffers.get(key)
    if fb is None:
        if len(_framebuffers) > 4:
            for old in _framebuffers.values():
                for attachment in (*old.color_attachments, old.depth_attachment):
                    attachment.release()
                old.release()
            _framebuffers.clear()
        radiance = ctx.texture((width, height), 4, dtype=dtype)
        sample_info = ctx.texture((width, height), 2, dtype="f4")
        depth = ctx.depth_renderbuffer((width, height))
        fb = ctx.framebuffer(color_attachments=[radiance, sample_info], depth_attachment=depth)
        _framebuffers[key] = fb
    return fb


def coordinate_scale(mesh: shapes.TriangleMesh, world_from_object: np.ndarray) -> float:
    """Largest |world coordinate| of the mesh's vertices (from its object-space bounding box):
    the shading point interpolated from them is known to about this many float32 ulps."""
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])], np.float64)
    world = corners @ world_from_object[:3, :3].T + world_from_object[:3, 3]
    return float(np.abs(world).max())


def _set(program: moderngl.Program, name: str, value: object) -> None:
    """Set a uniform if the compiler kept it (unused uniforms are optimized out)."""
    if name in program:
        member = program[name]
        if isinstance(value, np.ndarray | list | tuple):
            data = np.ascontiguousarray(value, np.float32).tobytes()
            if isinstance(value, list):  # an array the compiler trimmed to the elements read
                data = data[:member.array_length * member.element_size]  # type: ignore[union-attr]
            member.write(data)  # type: ignore[union-attr]
        else:
            member.value = value  # type: ignore[union-attr]


def _mat_bytes(m: np.ndarray) -> np.ndarray:
    """numpy row-major matrix -> GL column-major float32 data."""
    return np.ascontiguousarray(m.T, np.float32)


# -- the frame ---------------------------------------------------------------------------
@dataclass
class _Draw:
    program: moderngl.Program
    vao: moderngl.VertexArray
    uniforms: dict[str, object]
    textures: list[tuple[str, moderngl.Texture]]
    key: ProgramKey
    buffer_bytes: int = 0  # vertex + index data this draw reads

    def __call__(self) -> None:
        for name, value in self.uniforms.items():
            _set(self.program, name, value)
        for unit, (name, tex) in enumerate(self.textures):
            tex.use(location=unit)
            _set(self.program, name, unit)
        self.vao.render(moderngl.TRIANGLES)


def _object_draw(
    ctx: moderngl.Context,
    scene: Scene,
    obj: SceneObject,
    options: RenderOptions,
    lights: LightUniforms,
    frame_uniforms: dict[str, object],
    env: environments.GpuEnvironment | None = None,
) -> _Draw:
    material = scene.material_of(obj)
    mesh = shapes.object_mesh(obj)
    world_from_object = shapes.world_from_object(obj)
    uniforms: dict[str, object] = dict(frame_uniforms)
    uniforms["world_from_object"] = _mat_bytes(world_from_object)
    uniforms["world_normal_from_object"] = _mat_bytes(shapes.normal_matrix(world_from_object))
    uniforms["object_id"] = float(obj.index + 1)
    uniforms["coordinate_scale_world"] = coordinate_scale(mesh, world_from_object)
    uniforms["mirrored"] = bool(np.linalg.det(world_from_object[:3, :3]) < 0)
    bound: list[tuple[str, moderngl.Texture]] = []
    if options.user_shader is not None and options.shader == "model":
        program, vao, nbytes, extra, bound = draw_parts(
            ctx, scene, obj, options.user_shader, lights, options.reflection, env)
        uniforms.update(extra)
        check_uniforms(options.user_shader, program, uniforms)
        return _Draw(program, vao, uniforms, bound, ProgramKey(fragment="user"), nbytes)
    if options.shader in ("constant", "uv", "position", "normal", "normal_raw"):
        key = ProgramKey(fragment=f"{options.shader}.frag")
    else:
        shading_modes.check_supported(obj, material, scene.where(f"{obj.key}.shading"))
        reflects = env is not None and options.reflection and material.has_reflection
        if not (any(lights.counts.values()) or lights.has_ambient or reflects):
            # No term lights this draw: black whatever the normal, so no normal or bump map
            # (a cheaper program; it also kept clear of an llvmpipe crash before the context's
            # workaround: docs/numerical-notes.md)
            material = dataclasses.replace(material, normal_map=None, bump_map=None)
        maps = material_maps(material, options.diffuse_map_undecoded)
        key = ProgramKey(
            **shading_modes.program_files(obj.shading),
            light_counts=lights.defines(),
            has_ambient=lights.has_ambient,
            has_specular=material.has_specular,
            model_blinn=material.model == "blinn-phong",
            two_sided=material.two_sided,
            **maps.program_features(),  # type: ignore[arg-type]
            framebuffer_f16=scene.render.framebuffer == "f16",
            has_reflection=reflects,
            environment_lookup=env.lookup_code if reflects and env is not None else 0,
            flip_normal_map_green=options.flip_normal_map_green and maps.material.normal_map
            is not None,
            normal_map_undecoded=options.normal_map_undecoded and maps.material.normal_map
            is not None,
            flip_texture_v=options.flip_texture_v and maps.material.has_maps,
            diffuse_map_decoded_twice=options.diffuse_map_decoded_twice
            and maps.material.diffuse_map is not None,
            vertex_normals_unnormalised=options.vertex_normals_unnormalised,
            uv_shift=options.uv_shift != (0.0, 0.0) and maps.material.has_maps,
        )
        uniforms.update(material_uniforms(material))
        uniforms.update(lights.values)
        uniforms.update(maps.uniforms(obj))
        if key.uv_shift:
            uniforms["uv_shift"] = tuple(float(x) for x in options.uv_shift)
        bound.extend(maps.textures())
        if reflects and env is not None:
            uniforms.update(env.uniforms)
            uniforms["kr"] = material.kr
            bound.append((env.sampler_name, env.texture))  # type: ignore[arg-type]
    if not lights.has_ambient:
        uniforms.pop("ambient_radiance", None)
    program = programs.get(key)
    vao, nbytes = _vertex_array(ctx, key, obj, options, program)
    return _Draw(program, vao, uniforms, bound, key, nbytes)


def _vertex_array(ctx: moderngl.Context, key: ProgramKey, obj: SceneObject,
                  options: RenderOptions, program: moderngl.Program
                  ) -> tuple[moderngl.VertexArray, int]:
    """(the vertex stream ``program`` draws ``obj`` from, its size in bytes)."""
    mesh = shapes.object_mesh(obj)
    if options.shader == "model" and obj.shading == "flat":
        return shading_modes.flat_vertex_array(ctx, mesh, program)
    if key.normal_map or key.bump_map:
        tangent = normalmaps.gpu_tangent_mesh(ctx, mesh)
        return tangent.vao(ctx, program), tangent.vbo.size
    gpu = _gpu_mesh(ctx, mesh)
    return gpu.vao(ctx, program), gpu.vbo.size + gpu.ibo.size


def _begin_frame(ctx: moderngl.Context, fbo: moderngl.Framebuffer) -> None:
    """Bind ``fbo``, set the frame's fixed state (depth test "<", no blending, no culling) and
    clear it: every frame starts so (the model's, and its primitive twin)."""
    fbo.use()
    ctx.enable(moderngl.DEPTH_TEST)
    ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
    ctx.depth_func = "<"
    fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)


def _primitive_ids(ctx: moderngl.Context, scene: Scene, options: RenderOptions,
                   draws: Sequence[_Draw], fbo: moderngl.Framebuffer) -> np.ndarray:
    """(kH, kW) int32: the triangle each sample of the model's frame shows (-1: no object).
    Each draw again with its fragment stage replaced by primitive.frag: the same vertex stage
    (the key's defines are unchanged) and vertex stream, the same order and depth test, so the
    same fragment wins every sample."""
    _begin_frame(ctx, fbo)
    for obj, draw in zip(scene.objects, draws, strict=True):
        key = dataclasses.replace(draw.key, fragment="primitive.frag")
        program = programs.get(key)
        vao, _ = _vertex_array(ctx, key, obj, options, program)
        _Draw(program, vao, draw.uniforms, [], key)()
    info = _read_sample_info(fbo, *fbo.size)
    return np.where(info[..., 0] > 0.5, np.rint(info[..., 1]), -1).astype(np.int32)


def _texture_bytes(tex: moderngl.Texture | moderngl.TextureCube) -> int:
    bytes_per = 2 if tex.dtype == "f2" else 1 if tex.dtype == "f1" else 4
    if isinstance(tex, moderngl.TextureCube):  # six faces, and the mip chain if it has one
        mipmapped = tex.filter[0] not in (moderngl.LINEAR, moderngl.NEAREST)
        return cubemaps.texture_bytes(tex.size[0], mipmaps=mipmapped,
                                      components=tex.components, bytes_per=bytes_per)
    return tex.width * tex.height * tex.components * bytes_per


def _gpu_bytes(draws: Sequence[_Draw], width: int, height: int, dtype: str,
               extra_textures: Sequence[moderngl.Texture | moderngl.TextureCube] = ()
               ) -> dict[str, int]:
    """Bytes of the GPU resources a frame uses (accounted, not queried: GL has no portable
    memory query): the RGBA radiance and RG32F sample-info targets and a 32-bit depth buffer
    at the supersampled size, the vertex and index buffers and the textures of the draws (and
    ``extra_textures``, the background's environment)."""
    textures_seen: dict[int, int] = {}
    for draw in draws:
        for _, tex in draw.textures:
            textures_seen[id(tex)] = _texture_bytes(tex)
    for tex in extra_textures:
        textures_seen[id(tex)] = _texture_bytes(tex)
    return {
        "framebuffer": width * height * (4 * (2 if dtype == "f2" else 4) + 8 + 4),
        "geometry": sum(d.buffer_bytes for d in draws),
        "textures": sum(textures_seen.values()),
    }


def _read_back(fbo: moderngl.Framebuffer, width: int, height: int, dtype: str
               ) -> tuple[np.ndarray, np.ndarray]:
    """(radiance (kH, kW, 3), sample info (kH, kW, 2)) float32, row 0 = top: with
    ``_read_sample_info``, the one place where GL's bottom-up rows are flipped."""
    data = fbo.read(components=4, dtype=dtype, attachment=0)
    rgba = np.frombuffer(data, dtype=np.float16 if dtype == "f2" else np.float32)
    rgba = np.flipud(rgba.reshape(height, width, 4)).astype(np.float32)
    return rgba[..., :3], _read_sample_info(fbo, width, height)


def _read_sample_info(fbo: moderngl.Framebuffer, width: int, height: int) -> np.ndarray:
    """The sample-info target (kH, kW, 2) float32, row 0 = top."""
    info = np.frombuffer(fbo.read(components=2, dtype="f4", attachment=1), dtype=np.float32)
    return np.flipud(info.reshape(height, width, 2))


@dataclass
class _Coverage:
    ids: np.ndarray  # (kH, kW) int32
    back_side: np.ndarray  # (kH, kW) bool
    same_object: np.ndarray  # (H, W) bool: all k x k samples hit the same object
    near_discontinuity: np.ndarray  # (H, W) bool: some sample near a model discontinuity
    background: np.ndarray  # (H, W) bool: no sample hit anything
    saturated: np.ndarray  # (H, W) bool: some sample clamped (flag 4) or NaN-guarded (flag 8)
    nan_replaced: int  # samples whose NaN the shader replaced by 0 (flag 8)
    clamped: int  # samples clamped to the framebuffer's largest finite value (flag 4)


def _downsample(radiance: np.ndarray, info: np.ndarray, k: int) -> tuple[np.ndarray, _Coverage]:
    kh, kw = radiance.shape[:2]
    h, w = kh // k, kw // k
    rgb = radiance.astype(np.float64).reshape(h, k, w, k, 3).mean(axis=(1, 3))
    ids = np.rint(info[..., 0]).astype(np.int32)
    flags = np.rint(info[..., 1]).astype(np.int32)
    blocks = ids.reshape(h, k, w, k)
    lo, hi = blocks.min(axis=(1, 3)), blocks.max(axis=(1, 3))
    near = ((flags & 1) > 0).reshape(h, k, w, k).any(axis=(1, 3))
    bad = (flags & 12) > 0
    saturated = bad.reshape(h, k, w, k).any(axis=(1, 3))
    coverage = _Coverage(ids, (flags & 2) > 0, (lo == hi) & (lo > 0), near, hi == 0, saturated,
                         int(np.count_nonzero(flags & 8)), int(np.count_nonzero(flags & 4)))
    return rgb.astype(np.float32), coverage


def render(scene: Scene, options: RenderOptions | None = None) -> RasterImage:
    """Render ``scene`` (or the subset of its terms that ``options`` selects)."""
    options = options or RenderOptions()
    # camera-relative: the scene moved so that the camera is near the origin
    # (validate.scene.shapes.camera_relative), so that float32 resolves what the camera sees
    # however far from the origin it is; world_origin is where that frame's origin lies
    origin = tuple(shapes.rebase_offset(scene))
    scene = shapes.camera_relative(scene)
    ctx = get_context()
    width, height, k = scene.render.width, scene.render.height, scene.render.ssaa
    dtype = "f2" if scene.render.framebuffer == "f16" else "f4"
    compiled_before = dict(programs.compile_ms)
    fbo = _framebuffer(ctx, width * k, height * k, dtype)

    lights = pack_lights(scene.lights, options.lights, options.ambient)
    clip_from_world = cameras.clip_from_world(scene.camera, width, height)
    if options.subpixel_offset != (0.0, 0.0):
        # Moving the image content by (-dx, -dy) pixels moves the samples by (+dx, +dy)
        dx, dy = options.subpixel_offset
        shift = np.eye(4)
        shift[0, 3], shift[1, 3] = -2.0 * dx / width, 2.0 * dy / height
        clip_from_world = shift @ clip_from_world
    frame_uniforms: dict[str, object] = {
        "clip_from_world": _mat_bytes(clip_from_world),
        "camera_position_world": scene.camera.position,
        "world_origin": origin,  # (position.frag)
    }
    start = time.perf_counter()
    gpu_cache.trim_all()  # between frames: never while this frame's draws hold resources
    env = None
    if options.shader == "model" and (options.reflection or options.background):
        env = environments.prepare(scene, options.environment_lookup)
    draws = [
        _object_draw(ctx, scene, obj, options, lights, frame_uniforms, env)
        for obj in scene.objects
    ]
    background = (environments.BackgroundDraw(ctx, env, clip_from_world, scene.camera.position,
                                              scene.render.framebuffer == "f16")
                  if env is not None and options.background else None)

    def frame() -> None:
        _begin_frame(ctx, fbo)
        if env is not None:
            environments.enable_seamless(ctx)
        if background is not None:
            background()
        for draw in draws:
            draw()

    timing = RasterTiming()
    frame()
    ctx.finish()
    timing.first_frame_ms = (time.perf_counter() - start) * 1e3
    if options.timing_frames > 0:
        query = ctx.query(time=True)
        for i in range(options.warmup_frames + options.timing_frames):
            t0 = time.perf_counter()
            with query:
                frame()
            ctx.finish()
            t1 = time.perf_counter()
            if i >= options.warmup_frames:
                timing.frame_ms.append((t1 - t0) * 1e3)
                if query.elapsed:
                    timing.gpu_ms.append(query.elapsed / 1e6)
    timing.compile_ms = sum(v for key, v in programs.compile_ms.items()
                            if key not in compiled_before)
    if background is not None:
        background.release()
    t0 = time.perf_counter()
    radiance, info = _read_back(fbo, width * k, height * k, dtype)
    if options.user_shader is not None and options.shader == "model":
        info = np.zeros_like(info)  # a user program writes radiance only: its coverage follows
    timing.readback_ms = (time.perf_counter() - t0) * 1e3
    rgb, cov = _downsample(radiance, info, k)
    user_frame = options.user_shader is not None and options.shader == "model"
    primitive_ids = (_primitive_ids(ctx, scene, options, draws, fbo)
                     if options.primitive_ids and options.shader == "model" and not user_frame
                     else np.zeros((0, 0), np.int32))
    interior = cov.same_object & ~cov.near_discontinuity & ~cov.saturated
    meta: dict[str, object] = dict(gl_info())
    meta.update({
        "renderer": "rt_shading",
        "width": width,
        "height": height,
        "ssaa": k,
        "framebuffer": scene.render.framebuffer,
        "triangles": sum(shapes.object_mesh(o).triangle_count for o in scene.objects),
        "shading": [o.shading for o in scene.objects],
        "gpu_bytes": _gpu_bytes(draws, width * k, height * k, dtype,
                                [env.texture] if background is not None and env else []),
        "programs": sorted({str(d.key.defines()) for d in draws}),
        "lights": list(options.lights) if options.lights is not None else "all",
        "ambient": options.ambient,
        "clamped_samples": cov.clamped,
        "nan_replaced_samples": cov.nan_replaced,
        "reflection": options.reflection and env is not None,
        "background": background is not None,
    })
    if env is not None:
        meta.update(env.meta)
    intersection = None
    if options.surface_layers and not user_frame:  # (a user frame takes the model's)
        from rt_shading.layers import surface_layers

        found = surface_layers(scene)
        intersection = found.pixels(k)
        meta["intersection_samples"] = int(found.crossing.sum())
    meshes_info = [{"object": o.key, "file": o.path.name, **shapes.mesh_info(o.path).to_dict()}
                   for o in scene.objects if o.shape == "mesh" and o.path is not None]
    if meshes_info:
        meta["meshes"] = meshes_info
    if user_frame:
        return _with_model_coverage(scene, options, rgb, timing, meta)
    return RasterImage(
        rgb=rgb,
        object_ids=cov.ids,
        back_side=cov.back_side,
        interior=interior,
        discontinuity=cov.same_object & (cov.near_discontinuity | cov.saturated),
        background=cov.background,
        silhouette=~(interior | cov.background),
        timing=timing,
        meta=meta,
        saturated=cov.saturated,
        intersection=intersection,
        flagged=cov.near_discontinuity,
        primitive_ids=primitive_ids,
    )


def _with_model_coverage(scene: Scene, options: RenderOptions, rgb: np.ndarray,
                         timing: RasterTiming, meta: dict[str, object]) -> RasterImage:
    """A user shader's frame with the coverage of the model program over the same geometry:
    object ids, back sides and the flags of the model's discontinuities (a user program writes
    radiance only). Non-finite radiance of the user's is kept as it is (the comparison counts
    it and fails the scene)."""
    model = render(scene, replace(options, user_shader=None, timing_frames=0))
    meta = {**meta, **{k: model.meta[k] for k in ("intersection_samples",) if k in model.meta},
            "user_shader": options.user_shader.fragment_path if options.user_shader
            else None, "coverage": "rt_shading model program"}
    return replace(model, rgb=rgb, timing=timing, meta=meta)
