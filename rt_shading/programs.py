"""GLSL programs specialized to what a draw needs, compiled once and cached.

A ``ProgramKey`` lists the compile-time features (light counts, reflection model, textures,
two-sidedness, ...). Only those features are compiled in: a scene with one point light gets a
shader with one point-light loop iteration and nothing else. Sources live in
``rt_shading/shaders`` (package data) and may ``#include "file.glsl"`` each other.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, fields
from importlib import resources

import moderngl

from rt_shading.context import get_context
from rt_shading.errors import ShaderError
from validate.scene.lights import LIGHT_TYPES

_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.MULTILINE)


@dataclass(frozen=True)
class ProgramKey:
    """Compile-time features of one surface program (each becomes a #define)."""

    # (NUM_<TYPE>, count) per delta light type (rt_shading.lights.LightUniforms.defines)
    light_counts: tuple[tuple[str, int], ...] = ()
    has_ambient: bool = False
    has_specular: bool = False
    model_blinn: bool = False
    two_sided: bool = False
    has_diffuse_map: bool = False
    filter_nearest: bool = False
    wrap_mode: int = 0  # 0 repeat, 1 mirror, 2 clamp
    has_reflection: bool = False  # kr * environment(reflect(-v, n))
    environment_lookup: int = 0  # 0 cube map, 1 lat-long (diagnostic baseline); cubemaps.py
    texture_gpu_filter: bool = False  # maps filtered by the GPU sampler (rt_shading/textures.py)
    normal_map: int = 0  # 0 none, 1 Mitsuba's per-triangle frame, 2 per-vertex tangents
    bump_map: int = 0  # 0 none, 1 exact bilinear gradient, 2 finite differences
    framebuffer_f16: bool = False  # half-float colour target: clamp to its largest value
    flip_normal_map_green: bool = False  # diagnostics: the map's green negated (normalmaps.glsl)
    normal_map_undecoded: bool = False  # diagnostics: the map's rgb used without * 2 - 1
    flip_texture_v: bool = False  # diagnostics: the maps looked up at v' = 1 - v (surface.frag)
    diffuse_map_decoded_twice: bool = False  # diagnostics: pow(texel, 2.2) (surface.frag)
    vertex_normals_unnormalised: bool = False  # diagnostics: no per-vertex normalize (surface.vert)
    uv_shift: bool = False  # the lookups' uv moved by uv_shift times the agreement reach
    fragment: str = "surface.frag"
    vertex: str = "surface.vert"

    def defines(self) -> dict[str, int]:
        out = {f"NUM_{name.upper()}": 0 for name, t in LIGHT_TYPES.items() if t.delta}
        out.update(self.light_counts)
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool | int):
                out[f.name.upper()] = int(value)
        return out


def shader_source(name: str) -> str:
    """A shader file from the package, with its #includes expanded (once each)."""
    return shader_source_text(f'#include "{name}"')


def shader_source_text(text: str) -> str:
    """GLSL text with its #includes of package shader files expanded (once each)."""
    seen: set[str] = set()

    def expand(file: str) -> str:
        if file in seen:
            return ""
        seen.add(file)
        try:
            text = resources.files("rt_shading.shaders").joinpath(file).read_text("utf-8")
        except FileNotFoundError:
            raise ShaderError(f"shader file not found: {file}") from None
        return _INCLUDE.sub(lambda m: expand(m.group(1)), text)

    return _INCLUDE.sub(lambda m: expand(m.group(1)), text)


def with_defines(source: str, defines: dict[str, int]) -> str:
    """The program text GL compiles: version line, one #define per feature, then ``source``."""
    header = "#version 330 core\n" + "".join(f"#define {k} {v}\n" for k, v in sorted(defines.items()))
    return header + "#line 1\n" + source


class ProgramCache:
    """Compiled programs per key, on the process's context, with compile times recorded."""

    def __init__(self) -> None:
        self._programs: dict[ProgramKey, moderngl.Program] = {}
        self.compile_ms: dict[ProgramKey, float] = {}

    def get(self, key: ProgramKey) -> moderngl.Program:
        program = self._programs.get(key)
        if program is None:
            ctx = get_context()
            defines = key.defines()
            start = time.perf_counter()
            try:
                program = ctx.program(
                    vertex_shader=with_defines(shader_source(key.vertex), defines),
                    fragment_shader=with_defines(shader_source(key.fragment), defines),
                )
            except moderngl.Error as err:
                raise ShaderError(f"GLSL program {key} failed to build: {err}") from None
            self.compile_ms[key] = (time.perf_counter() - start) * 1e3
            self._programs[key] = program
        return program

    def __len__(self) -> int:
        return len(self._programs)


programs = ProgramCache()
