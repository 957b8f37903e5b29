"""The scene's environment in one raster frame: its GPU texture, uniforms and the background.

``prepare(scene, lookup)`` returns a ``GpuEnvironment`` (None when the scene has none): the
texture the surface programs sample for reflection mapping and the background draw (camera rays
that miss everything see the environment). ``lookup`` is "cube" (the cube map: what the raster
validates) or "latlong" (the diagnostic baseline that samples the lat-long map exactly as
Mitsuba does). Conversion and texture caches live in ``rt_shading.cubemaps``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import moderngl
import numpy as np

from rt_shading import cubemaps
from rt_shading.cubemaps import EnvironmentLookup
from rt_shading.programs import ProgramKey, programs
from validate.scene.model import Scene


@dataclass
class GpuEnvironment:
    """What a frame needs to sample the environment (see module doc)."""

    lookup: EnvironmentLookup
    texture: moderngl.Texture | moderngl.TextureCube
    scale: float
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def lookup_code(self) -> int:
        return cubemaps.LOOKUP_CODES[self.lookup]

    @property
    def sampler_name(self) -> str:
        return "environment_cube" if self.lookup == "cube" else "environment_latlong"

    @property
    def uniforms(self) -> dict[str, object]:
        return {"environment_scale": self.scale}


def prepare(scene: Scene, lookup: EnvironmentLookup = "cube") -> GpuEnvironment | None:
    """The scene's environment on the GPU (cached across frames), or None without one."""
    env = scene.environment
    if env is None:
        return None
    tex: moderngl.Texture | moderngl.TextureCube
    if lookup == "direction":
        tex = cubemaps.environment_latlong_texture(env)  # bound but unused by that program
        return GpuEnvironment(lookup, tex, 1.0, {"environment_lookup": "direction"})
    if lookup == "latlong":
        tex = latlong = cubemaps.environment_latlong_texture(env)
        h, w = latlong.height, latlong.width
        meta: dict[str, object] = {"environment_lookup": "latlong", "latlong_size": [w, h],
                                   "environment_texture_bytes": w * h * 3 * 4}
    else:
        tex, cube = cubemaps.environment_cube_texture(env)
        meta = {
            "environment_lookup": "cube",
            "cube_size": env.cube_size,
            "cube_source": cube.source,
            "cube_build_ms": cube.build_ms,
            "cube_from_disk": cube.from_disk,
            "mipmaps": env.mipmaps,
            "environment_texture_bytes": cubemaps.texture_bytes(env.cube_size,
                                                                mipmaps=env.mipmaps),
        }
    return GpuEnvironment(lookup, tex, float(env.scale), meta)


def background_directions(world_from_clip: np.ndarray, camera_position: np.ndarray,
                          ndc: np.ndarray) -> np.ndarray:
    """(n, 3) float64 world-space ray directions through NDC points (n, 2) (unnormalized).

    A point on the far plane (NDC z = 1) unprojected minus the camera position: its direction
    is affine in NDC x, y because the clip w of a perspective projection depends on z only.
    """
    p = np.hstack([ndc, np.ones((len(ndc), 2))]) @ world_from_clip.T
    return p[:, :3] / p[:, 3:4] - camera_position


class BackgroundDraw:
    """One triangle covering the viewport that shows the environment where nothing is drawn."""

    _NDC = np.array([[-1.0, -1.0], [3.0, -1.0], [-1.0, 3.0]])

    def __init__(self, ctx: moderngl.Context, env: GpuEnvironment, clip_from_world: np.ndarray,
                 camera_position: tuple[float, float, float] | np.ndarray,
                 framebuffer_f16: bool = False) -> None:
        self.env = env
        self.key = ProgramKey(vertex="background.vert", fragment="background.frag",
                              environment_lookup=env.lookup_code,
                              framebuffer_f16=framebuffer_f16)
        self.program = programs.get(self.key)
        directions = background_directions(np.linalg.inv(clip_from_world),
                                           np.asarray(camera_position, np.float64), self._NDC)
        data = np.hstack([self._NDC, directions]).astype(np.float32)
        self.vbo = ctx.buffer(data.tobytes())
        self.vao = ctx.vertex_array(self.program,
                                    [(self.vbo, "2f 3f", "in_ndc", "in_direction_world")])
        self.ctx = ctx

    def __call__(self) -> None:
        # Drawn first, without depth test (so without depth writes): objects overwrite it
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.env.texture.use(location=0)
        for name, value in ((self.env.sampler_name, 0), ("environment_scale", self.env.scale)):
            if name in self.program:  # the compiler drops uniforms a lookup does not use
                self.program[name] = value
        self.vao.render(moderngl.TRIANGLES)
        self.ctx.enable(moderngl.DEPTH_TEST)

    def release(self) -> None:
        self.vao.release()
        self.vbo.release()


def enable_seamless(ctx: moderngl.Context) -> None:
    """GL_TEXTURE_CUBE_MAP_SEAMLESS: bilinear lookups filter across cube faces (set per frame)."""
    ctx.enable_direct(cubemaps.GL_TEXTURE_CUBE_MAP_SEAMLESS)
