"""The first two surfaces along every sample (depth peeling), and where they cross.

Where two surfaces lie within the depth budget of each other along a sample (interpenetrating
parts, coplanar faces, the rim just inside a silhouette), the raster's depth test and Mitsuba's
first ray hit may pick different surfaces: the shading there is not decided by the model, and
the sample is an edge sample (reason "intersection" in the runner's mask counts), as
silhouettes are.

Two draws at the frame's k x k resolution: the first keeps the nearest fragment per sample
(its view-axis depth, object and primitive); the second discards that primitive of that object
and keeps the nearest of the rest. Rasterization is watertight (each sample of a shared edge
belongs to exactly one triangle), so the second layer of one smooth surface is never its own
neighbouring triangle.

The depth budget of a sample at view-axis depth d (metres), derived in docs/meshes.md:
    budget(d) = (2^-24 + 4 eps32) d^2 (f - n) / (f n) + 2 C_HIT eps32 d
the first term the raster's 24-bit window depth (one step of the fixed-point buffer plus
float32 rounding of the projected z, which is below 1), mapped back to distance through
dz_w/dd = f n / ((f - n) d^2); the second both renderers' float32 hit points (as
``validate.judge.tolerances.C_HIT``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import moderngl
import numpy as np

from rt_shading import cameras
from rt_shading.context import get_context
from validate.scene import shapes
from validate.scene.lights import EPS32
from validate.scene.model import Scene

DEPTH_STEP = 2.0**-24  # moderngl's depth renderbuffer is GL_DEPTH_COMPONENT24
C_PROJECT = 4.0  # float32 round-offs of the projected window depth (multiply-add, divide)
C_HIT = 8.0  # hit-point round-off of each renderer, in eps32 relative to distance

_VERTEX = """
#version 330
uniform mat4 clip_from_world;
in vec3 in_position;  // world space (metres)
out float depth_view;  // view-axis depth (metres): clip w of a perspective projection
void main() {
    gl_Position = clip_from_world * vec4(in_position, 1.0);
    depth_view = gl_Position.w;
}
"""
_FRAGMENT = """
#version 330
uniform sampler2D first_layer;  // (depth, object id, primitive id, 1) of the nearest fragment
uniform int peel;  // 0: nearest fragment; 1: nearest fragment of another primitive
uniform float object_id;  // scene.objects[i] -> i + 1
in float depth_view;
out vec4 out_layer;
void main() {
    if (peel == 1) {
        vec4 first = texelFetch(first_layer, ivec2(gl_FragCoord.xy), 0);
        if (first.y == object_id && first.z == float(gl_PrimitiveID)) discard;
    }
    out_layer = vec4(depth_view, object_id, float(gl_PrimitiveID), 1.0);
}
"""


@dataclass(frozen=True)
class SurfaceLayers:
    """depth : (kH, kW, 2) float32 view-axis depth (metres) of the first and second surface per
    sample, row 0 = top; inf where there is none.
    crossing : (kH, kW) bool, both exist and lie within ``depth_budget`` of each other."""

    depth: np.ndarray
    crossing: np.ndarray

    def pixels(self, k: int) -> np.ndarray:
        """(H, W) bool: pixels with a crossing sample."""
        kh, kw = self.crossing.shape
        return np.asarray(self.crossing.reshape(kh // k, k, kw // k, k).any(axis=(1, 3)), bool)


def depth_budget(scene: Scene, depth: np.ndarray) -> np.ndarray:
    """Float64 metres, same shape as ``depth`` (view-axis depths): how close two surfaces may
    lie along a sample before the renderers' choice between them is round-off (module
    docstring)."""
    n, f = scene.camera.near, scene.camera.far
    d = np.asarray(depth, np.float64)
    return ((DEPTH_STEP + C_PROJECT * EPS32) * d * d * (f - n) / (f * n)
            + 2.0 * C_HIT * EPS32 * d)


def surface_layers(scene: Scene) -> SurfaceLayers:
    """Render the first two surface layers of ``scene`` at k x its resolution."""
    ctx = get_context()
    k = scene.render.ssaa
    width, height = scene.render.width * k, scene.render.height * k
    program = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
    clip = cameras.clip_from_world(scene.camera, scene.render.width, scene.render.height)
    program["clip_from_world"].write(np.ascontiguousarray(clip.T, np.float32).tobytes())  # type: ignore[union-attr]
    resources: list[Any] = []
    try:
        vaos = []
        for obj in scene.objects:
            mesh = shapes.to_world(shapes.object_mesh(obj), shapes.world_from_object(obj))
            vbo = ctx.buffer(np.ascontiguousarray(mesh.positions, np.float32).tobytes())
            ibo = ctx.buffer(np.ascontiguousarray(mesh.indices, np.uint32).tobytes())
            vao = ctx.vertex_array(program, [(vbo, "3f", "in_position")], index_buffer=ibo,
                                   index_element_size=4)
            resources += [vbo, ibo, vao]
            vaos.append((obj.index + 1, vao))
        layers = []
        first = None
        for peel in (0, 1):
            target = ctx.texture((width, height), 4, dtype="f4")
            target.filter = (moderngl.NEAREST, moderngl.NEAREST)
            depth = ctx.depth_renderbuffer((width, height))
            fbo = ctx.framebuffer(color_attachments=[target], depth_attachment=depth)
            resources += [target, depth, fbo]
            fbo.use()
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
            ctx.depth_func = "<"
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            program["peel"].value = peel  # type: ignore[union-attr]
            if peel == 1 and "first_layer" in program:
                assert first is not None
                first.use(location=0)
                program["first_layer"].value = 0  # type: ignore[union-attr]
            for object_id, vao in vaos:
                program["object_id"].value = float(object_id)  # type: ignore[union-attr]
                vao.render(moderngl.TRIANGLES)
            data = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)
            layers.append(np.flipud(data.reshape(height, width, 4)))
            first = target
        ctx.finish()
    finally:
        for r in reversed(resources):
            r.release()
        program.release()
    hit = np.stack([layer[..., 3] > 0.5 for layer in layers], axis=-1)
    depth_view = np.where(hit, np.stack([layer[..., 0] for layer in layers], axis=-1), np.inf)
    with np.errstate(invalid="ignore"):  # inf - inf where no surface: not a crossing
        gap = depth_view[..., 1].astype(np.float64) - depth_view[..., 0]
        crossing = hit.all(axis=-1) & (gap <= depth_budget(scene, depth_view[..., 0]))
    return SurfaceLayers(depth_view.astype(np.float32), crossing)
