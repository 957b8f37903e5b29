"""A user's own GLSL 3.30 shader, run by the raster in place of its per-pixel program.

The interface is docs/own-shaders.md: the suite's vertex stage (``shaders/user.vert``, or the
user's own) hands the fragment stage world-space inputs (``v_position_world``,
``v_normal_world``, ``v_uv``, ``v_tangent_world``, the per-triangle ``v_dp_du_world`` /
``v_dp_dv_world``); the uniforms are the ones the built-in per-pixel shader reads
(``shaders/lighting.glsl``: lights per type, the material, ``camera_position_world``, the
samplers); ``#define``s say which terms the current pass includes (``DEFINE_NAMES``). The
fragment stage writes linear radiance to location 0. Coverage (object ids, the flags of the
model's discontinuities) is the built-in program's, drawn over the same geometry.

``load_user_shader`` reads the files and the declared features (``#pragma rt_features ...``);
``program`` compiles one pass's specialization, turning the driver's log into ``file:line``.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import moderngl
import numpy as np

from rt_shading import environments, normalmaps, textures
from rt_shading.errors import RtShadingError
from rt_shading.lights import LightUniforms
from rt_shading.materials import material_uniforms
from rt_shading.programs import shader_source
from validate.scene import features as scene_features
from validate.scene import shapes
from validate.scene.errors import ValidateError
from validate.scene.model import Material, Scene, SceneObject

_VERSION = re.compile(r"^\s*#\s*version\s+(\d+)(\s+core)?\s*$")
_COMMENT = re.compile(r"//[^\n]*|/\*.*?(?:\*/|\Z)", re.DOTALL)
_PRAGMA = re.compile(r"^[ \t]*#[ \t]*pragma[ \t]+rt_features\b(.*)$", re.MULTILINE)
# Mesa / most drivers: "0:12(5): error: ..."; NVIDIA: "0(12) : error ..."
_LOG_LOCATION = re.compile(r"\b0:(\d+)\((\d+)\)|\b0\((\d+)\)")

# The #defines a user program is compiled with (docs/own-shaders.md)
DEFINE_NAMES = ("NUM_POINT", "NUM_SPOT", "NUM_DIRECTIONAL", "HAS_AMBIENT", "HAS_SPECULAR",
                "MODEL_BLINN", "TWO_SIDED", "HAS_DIFFUSE_MAP", "HAS_NORMAL_MAP",
                "HAS_BUMP_MAP", "TANGENT_VERTEX", "WRAP_MODE", "FILTER_NEAREST",
                "HAS_REFLECTION")


class UserShaderError(RtShadingError, ValidateError):
    """A user's shader cannot be read, declares an unknown feature, or does not compile; the
    message names the file and line (the driver's log rewritten to ``file:line:column``)."""


@dataclass(frozen=True)
class UserShader:
    """A user's fragment shader (and optional vertex shader), read once."""

    fragment_path: str
    fragment_source: str
    vertex_path: str | None = None
    vertex_source: str | None = None
    features: frozenset[str] = scene_features.DEFAULT_FEATURES

    @property
    def name(self) -> str:
        return Path(self.fragment_path).name


def _read(path: str | Path, what: str) -> str:
    try:
        # utf-8-sig: a byte-order mark (some editors write one) is not GLSL; left in, it hides
        # the #version line ("#version must appear on the first line") or is an invalid token
        return Path(path).read_text("utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise UserShaderError(f"{path}: cannot read the {what} shader: {err}") from None


def load_user_shader(fragment: str | Path, vertex: str | Path | None = None) -> UserShader:
    """Read a user's shader files and the features its ``#pragma rt_features`` lines declare
    (without one: ``validate.scene.features.DEFAULT_FEATURES``)."""
    frag = _read(fragment, "fragment")
    vert = _read(vertex, "vertex") if vertex is not None else None
    declared: set[str] = set()
    found = False
    for text, path in ((frag, fragment), (vert or "", vertex)):
        # comments blanked (offsets kept): a comment on the pragma's line is not a feature,
        # and a pragma inside a comment declares nothing
        for match in _PRAGMA.finditer(_without_comments(text)):
            found = True
            declared.update(w for w in re.split(r"[\s,()]+", match.group(1)) if w)
            try:
                scene_features.check_features(declared)
            except scene_features.UnknownFeatureError as err:
                line = text[:match.start()].count("\n") + 1
                raise UserShaderError(f"{path}:{line}: #pragma rt_features: {err}") from None
    return UserShader(str(fragment), frag, str(vertex) if vertex is not None else None, vert,
                      frozenset(declared) if found else scene_features.DEFAULT_FEATURES)


def _without_comments(source: str) -> str:
    """``source`` with every comment's characters blanked (newlines kept): the same length and
    the same offsets, so a position in it is the position in ``source``."""
    return _COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), source)


def _prepare(source: str, path: str, defines: dict[str, int]) -> str:
    """The text GL compiles: our #version and #defines, the interface's helper functions, then
    the user's source with a #line so that the driver's line numbers are the file's. The
    user's own ``#version`` (GLSL allows comments, ``//`` or ``/* */``, before it) is
    commented out in place."""
    bare = _without_comments(source)
    start = len(bare) - len(bare.lstrip())
    end = bare.find("\n", start)
    directive = bare[start:end if end >= 0 else len(bare)]
    if re.match(r"#\s*version\b", directive):
        line = source.count("\n", 0, start) + 1
        match = _VERSION.match(directive)
        if match is None or match.group(1) != "330":
            raise UserShaderError(f"{path}:{line}: the interface is GLSL 3.30: write "
                                  f"'#version 330 core' (or no #version line), got "
                                  f"{directive.strip()!r}")
        stop = start + len(directive)  # blank the directive, not a comment after it
        source = source[:start] + "".join(" " if b == c else c for b, c in zip(
            bare[start:stop], source[start:stop], strict=True)) + source[stop:]
    source, extensions = _hoist_extensions(source)
    header = "#version 330 core\n" + extensions + "".join(f"#define {k} {v}\n"
                                                         for k, v in sorted(defines.items()))
    return header + shader_source("user_interface.glsl") + "\n#line 1 0\n" + source


_EXTENSION = re.compile(r"[ \t]*#[ \t]*extension\b")


def _hoist_extensions(source: str) -> tuple[str, str]:
    """(``source`` with its leading ``#extension`` directives blanked in place, those
    directives). GLSL wants an ``#extension`` before any non-preprocessor token, and the
    interface's helpers (``user_interface.glsl``) come before the user's text: left there, a
    valid ``#version 330 core`` + ``#extension ...`` prelude fails to compile ("#extension
    directive is not allowed in the middle of a shader"). Only the directives before the
    user's first non-preprocessor line and outside any ``#if`` move; line numbers are kept
    (each moved directive's own too, by a ``#line``)."""
    bare = _without_comments(source)
    lines = source.split("\n")
    hoisted: list[str] = []
    depth = 0
    for i, line in enumerate(bare.split("\n")):
        d = _DIRECTIVE.match(line)
        if d is None:
            if line.strip():
                break  # the first non-preprocessor token
            continue
        word = d.group(1)
        depth += word in ("if", "ifdef", "ifndef")
        depth -= word == "endif"
        if word == "extension" and depth == 0 and _EXTENSION.match(line):
            hoisted.append(f"#line {i + 1} 0\n{line.strip()}\n")  # its errors name its line
            lines[i] = ""
    return "\n".join(lines), "".join(hoisted)


def _log_with_files(log: str, vertex_path: str, fragment_path: str) -> str:
    """The driver's log with ``0:LINE(COL)`` rewritten to ``FILE:LINE:COL`` of the stage's file."""
    out = []
    path = fragment_path
    for line in log.splitlines():
        if line.strip().startswith("vertex_shader"):
            path = vertex_path
        elif line.strip().startswith("fragment_shader"):
            path = fragment_path

        def repl(m: re.Match[str], path: str = path) -> str:
            return f"{path}:{m.group(1)}:{m.group(2)}" if m.group(1) else f"{path}:{m.group(3)}"

        out.append(_LOG_LOCATION.sub(repl, line))
    return "\n".join(line for line in out if line.strip() and not set(line.strip()) <= {"="})


def _link_declarations(log: str, shader: UserShader, vertex_path: str) -> str:
    """For a link error (whose log names variables, not lines: Mesa's "vertex shader output
    `x' declared as type ..."), the file:line where each varying it names is declared in either
    stage."""
    vertex = (shader.vertex_source if shader.vertex_source is not None
              else shader_source("user.vert"))
    vertex, fragment = _without_comments(vertex), _without_comments(shader.fragment_source)
    outs = _global_variables(vertex, "out") or {}
    ins = _global_variables(fragment, "in") or {}
    # Mesa names a block, not a line: "definitions of interface block `VS_OUT' do not match"
    outs.update({k: b.line for k, b in (_global_blocks(vertex, "out") or {}).items()})
    ins.update({k: b.line for k, b in (_global_blocks(fragment, "in") or {}).items()})
    lines = []
    for name in dict.fromkeys(re.findall(r"[`'\"](\w+)['\"]", log)):
        if name in outs:
            lines.append(f"{vertex_path}:{outs[name]}: '{name}' is declared here (output)")
        if name in ins:
            lines.append(f"{shader.fragment_path}:{ins[name]}: '{name}' is declared here (input)")
    return "".join("\n" + line for line in lines)


class UserPrograms:
    """Compiled specializations of user shaders, per (shader, defines)."""

    def __init__(self) -> None:
        self._programs: dict[tuple[UserShader, tuple[tuple[str, int], ...]], moderngl.Program] = {}

    def get(self, shader: UserShader, defines: dict[str, int]) -> moderngl.Program:
        key = (shader, tuple(sorted(defines.items())))
        program = self._programs.get(key)
        if program is None:
            from rt_shading.context import get_context

            vertex_path = shader.vertex_path or "rt_shading/shaders/user.vert"
            vertex = (_prepare(shader.vertex_source, vertex_path, defines)
                      if shader.vertex_source is not None else
                      "#version 330 core\n" + shader_source("user.vert"))
            fragment = _prepare(shader.fragment_source, shader.fragment_path, defines)
            try:
                program = get_context().program(vertex_shader=vertex, fragment_shader=fragment)
            except moderngl.Error as err:
                active = ", ".join(f"{k}={v}" for k, v in sorted(defines.items()) if v)
                files = shader.fragment_path + (f" with {shader.vertex_path}"
                                                if shader.vertex_path else "")
                raise UserShaderError(
                    f"{files}: the shader does not compile (defines: {active or 'none'}):\n"
                    + _log_with_files(str(err), vertex_path, shader.fragment_path)
                    + _link_declarations(str(err), shader, vertex_path)) from None
            check_interface(shader, defines)
            check_known_uniforms(shader, program)
            self._programs[key] = program
        return program


user_programs = UserPrograms()


def _global_qualifiers(bare: str, qualifier: str) -> Iterator[re.Match[str]]:
    """Each ``qualifier`` keyword (``in``, ``out``) of comment-blanked GLSL ``bare`` at global
    scope: outside any parentheses or braces, so a function's ``out`` parameter is not one."""
    for match in re.finditer(rf"\b{qualifier}\b", bare):
        before = bare[:match.start()]
        if before.count("(") == before.count(")") and before.count("{") == before.count("}"):
            yield match


def _output_locations(source: str) -> list[int | None]:
    """The location of each ``out`` the fragment source declares at global scope (None: no
    ``layout(location = N)``)."""
    bare = _without_comments(source)
    found: list[int | None] = []
    for match in _global_qualifiers(bare, "out"):
        statement = re.split(r"[;}]", bare[:match.start()])[-1]
        layout = re.search(r"\blayout\s*\(([^)]*)\)\s*$", statement)
        location = re.search(r"\blocation\s*=\s*(\d+)", layout.group(1)) if layout else None
        found.append(int(location.group(1)) if location else None)
    return found


def _global_variables(bare: str, qualifier: str) -> dict[str, int] | None:
    """name -> line of each global ``in`` / ``out`` (``qualifier``) variable the comment-blanked
    source ``bare`` declares, interface blocks (``out Name { ... } inst;``, ``_global_blocks``)
    left out; None where a block's declaration is beyond the small parser there."""
    found: dict[str, int] = {}
    for match in _global_qualifiers(bare, qualifier):
        end = bare.find(";", match.end())
        declaration = bare[match.end():end if end >= 0 else len(bare)]
        if "{" in declaration:
            if _BLOCK.match(bare, match.end()) is None:
                return None
            continue
        for part in re.sub(r"\[[^\]]*\]", "", declaration).split(","):
            names = re.findall(r"[A-Za-z_]\w*", part)
            if names:
                found.setdefault(names[-1], bare.count("\n", 0, match.start()) + 1)
    return found


# an interface block after its ``in`` / ``out``: name, members, instance name (optional, not an
# array: the vertex -> fragment interface has none)
_BLOCK = re.compile(r"\s*([A-Za-z_]\w*)\s*\{([^{}]*)\}\s*([A-Za-z_]\w*)?\s*;")


@dataclass(frozen=True)
class _Block:
    """An interface block one stage declares: where, its members (name -> line) and instance."""

    line: int
    members: dict[str, int]
    instance: str | None

    def uses(self, bare: str, member: str) -> int:
        """How often ``bare`` names ``member`` of this block (through its instance name; a
        block without one puts its members in the global scope, the declaration included)."""
        if self.instance is None:
            return _mentions(bare, member) - 1
        return len(re.findall(rf"\b{re.escape(self.instance)}\s*\.\s*{re.escape(member)}\b",
                              bare))


def _global_blocks(bare: str, qualifier: str) -> dict[str, _Block] | None:
    """block name -> ``_Block`` of each global ``in`` / ``out`` (``qualifier``) interface block
    of comment-blanked ``bare``; None where one is beyond this small parser."""
    found: dict[str, _Block] = {}
    for match in _global_qualifiers(bare, qualifier):
        end = bare.find(";", match.end())
        if "{" not in bare[match.end():end if end >= 0 else len(bare)]:
            continue
        block = _BLOCK.match(bare, match.end())
        if block is None:
            return None
        members: dict[str, int] = {}
        offset = block.start(2)
        for statement in block.group(2).split(";"):
            # the statement's first character: after the previous ';' and its newline
            line = bare.count("\n", 0, offset + len(statement) - len(statement.lstrip())) + 1
            offset += len(statement) + 1
            for part in re.sub(r"\[[^\]]*\]", "", statement).split(","):
                names = re.findall(r"[A-Za-z_]\w*", part)
                if names:
                    members.setdefault(names[-1], line)
        found[block.group(1)] = _Block(bare.count("\n", 0, match.start()) + 1, members,
                                       block.group(3))
    return found


def _mentions(bare: str, name: str) -> int:
    """How often comment-blanked ``bare`` names ``name``."""
    return len(re.findall(rf"\b{re.escape(name)}\b", bare))


_DIRECTIVE = re.compile(r"^[ \t]*#[ \t]*(\w+)(.*)$")


def _active_text(source: str, defines: dict[str, int]) -> str | None:
    """``source`` (comments blanked) with the lines that ``#if`` / ``#ifdef`` / ``#elif`` /
    ``#else`` leave out under ``defines`` (and the source's own object-like ``#define``s, expanded) blanked,
    line numbers kept; None where a condition is beyond this small evaluator (then the caller
    checks nothing rather than guess)."""
    # macro name -> its body (None: a function-like macro, beyond this evaluator in an #if)
    known: dict[str, str | None] = {k: str(v) for k, v in defines.items()}
    known.update(__VERSION__="330", GL_core_profile="1")

    def expand(expr: str, depth: int = 0) -> str:
        """``expr`` with every identifier replaced by its macro body, expanded in turn (an
        undefined one is 0, as the C preprocessor has it)."""
        if depth > 32:
            raise ValueError(expr)  # a self-referential macro

        def one(m: re.Match[str]) -> str:
            if m.group(0) not in known:
                return "0"
            body = known[m.group(0)]
            if body is None:
                raise ValueError(m.group(0))
            return "(" + expand(body, depth + 1) + ")"

        return re.sub(r"\b[A-Za-z_]\w*", one, expr)

    stack: list[tuple[bool, bool]] = []   # (this branch active, some branch of it taken)
    out = []

    def value(expr: str) -> bool:
        expr = re.sub(r"\bdefined\s*\(?\s*(\w+)\s*\)?",
                      lambda m: str(int(m.group(1) in known)), expr)
        expr = expand(expr)
        expr = expr.replace("&&", " and ").replace("||", " or ")
        expr = re.sub(r"!(?!=)", " not ", expr)
        if not re.fullmatch(r"[\d\s()<>=!+\-*/%]*", re.sub(r"\b(and|or|not)\b", "", expr)):
            raise ValueError(expr)
        return bool(eval(expr, {"__builtins__": {}}, {}))  # digits, operators, and/or/not only

    try:
        for line in _without_comments(source).split("\n"):
            active = all(a for a, _ in stack)
            d = _DIRECTIVE.match(line)
            word, rest = (d.group(1), d.group(2).strip()) if d else ("", "")
            if word in ("if", "ifdef", "ifndef"):
                cond = (value(rest) if word == "if" else (rest.split()[0] in known) ^
                        (word == "ifndef")) if active else False
                stack.append((cond, cond))
            elif word == "elif":
                _, taken = stack[-1]
                outer = all(a for a, _ in stack[:-1])
                cond = outer and not taken and value(rest)
                stack[-1] = (cond, taken or cond)
            elif word == "else":
                _, taken = stack[-1]
                stack[-1] = (not taken, True)
            elif word == "endif":
                stack.pop()
            elif word == "define" and active:
                head = re.match(r"([A-Za-z_]\w*)(\()?\s*(.*)$", rest)
                if head is None:
                    raise ValueError(rest)
                known[head.group(1)] = (None if head.group(2) else
                                        head.group(3).strip() or "1")
            elif word == "undef" and active:
                known.pop(rest.split()[0], None)
            out.append(line if active and not d else "")
    except (ValueError, IndexError, SyntaxError, TypeError, ZeroDivisionError):
        return None
    return "\n".join(out) if not stack else None


def check_interface(shader: UserShader, defines: dict[str, int]) -> None:
    """Every input the fragment stage reads must be an output the vertex stage (the user's, or
    ``shaders/user.vert``) declares and writes. GLSL 3.30 leaves such an input undefined and
    drivers differ (Mesa links it and reads zero, others refuse to link): without this check a
    misspelt or forgotten varying is a driver-dependent wrong image with a diagnosis of an
    unrelated bug (a zero normal shades black: "light reversed")."""
    vertex_path = shader.vertex_path or "rt_shading/shaders/user.vert"
    fragment = _active_text(shader.fragment_source, defines)
    vertex = _active_text(shader.vertex_source if shader.vertex_source is not None
                          else shader_source("user.vert"), defines)
    if fragment is None or vertex is None:
        return
    _check_blocks(shader, fragment, vertex, vertex_path)
    inputs = _global_variables(fragment, "in")
    outputs = _global_variables(vertex, "out")
    if inputs is None or outputs is None:
        return
    for name, line in inputs.items():
        if _mentions(fragment, name) < 2:
            continue  # declared, never read: GLSL allows it unwritten
        where = f"{shader.fragment_path}:{line}: the fragment shader reads input '{name}'"
        if name not in outputs:
            raise UserShaderError(
                f"{where}, which {vertex_path} does not declare as an output (it declares: "
                f"{', '.join(outputs) or 'none'}): what it would read is undefined "
                "(docs/own-shaders.md)")
        if _mentions(vertex, name) < 2:
            raise UserShaderError(
                f"{where}, which {vertex_path}:{outputs[name]} declares but never writes: "
                "what it would read is undefined (docs/own-shaders.md)")


def _check_blocks(shader: UserShader, fragment: str, vertex: str, vertex_path: str) -> None:
    """``check_interface`` for interface blocks (``in VS_OUT { vec3 normal; } fs_in;``): every
    member the fragment stage reads must be written by the vertex stage's block of that name
    (the linker has matched the blocks' names and members)."""
    inputs = _global_blocks(fragment, "in")
    outputs = _global_blocks(vertex, "out")
    if not inputs or outputs is None:
        return
    for name, block in inputs.items():
        written = outputs.get(name)
        if written is None:
            continue  # the linker refuses an input block the vertex stage does not declare
        for member, line in block.members.items():
            if block.uses(fragment, member) < 1 or member not in written.members:
                continue
            if written.uses(vertex, member) < 1:
                raise UserShaderError(
                    f"{shader.fragment_path}:{line}: the fragment shader reads '{member}' of "
                    f"interface block '{name}', which {vertex_path}:{written.members[member]} "
                    "declares but never writes: what it would read is undefined "
                    "(docs/own-shaders.md)")


# Every uniform the suite sets in some pass (docs/own-shaders.md, "Uniforms", and the vertex
# stage's): tests/test_own_shaders.py holds this to what the renderer sets over every shipped
# scene. A shader may declare any of these whether or not this pass sets it.
INTERFACE_UNIFORMS = frozenset({
    "camera_position_world", "clip_from_world", "world_from_object", "world_normal_from_object",
    "world_origin", "coordinate_scale_world", "object_id", "mirrored",
    "ka", "kd", "ks", "kr", "shininess", "specular_norm", "ambient_radiance",
    "point_position_world", "point_intensity",
    "spot_position_world", "spot_axis_world", "spot_intensity", "spot_cutoff_rad",
    "spot_inv_transition_rad", "spot_cos_cutoff", "spot_cos_beam",
    "directional_to_light_world", "directional_irradiance",
    "diffuse_map", "normal_map", "bump_map", "uv_scale", "bump_scale",
    "environment_cube", "environment_scale",
})


@functools.lru_cache(maxsize=16)
def _stage_sources(shader: UserShader) -> tuple[tuple[str, str], ...]:
    """(path, comment-blanked source) of the shader's own stages, fragment first (memoised:
    the uniform checks read them for every draw)."""
    sources = [(shader.fragment_path, _without_comments(shader.fragment_source))]
    if shader.vertex_source is not None:
        sources.append((shader.vertex_path or "", _without_comments(shader.vertex_source)))
    return tuple(sources)


def _declared_at(shader: UserShader, pattern: str) -> tuple[str, re.Match[str]] | None:
    """("file:line", match) of the first match of ``pattern`` in the shader's stages (fragment
    first), or None."""
    for path, bare in _stage_sources(shader):
        match = re.search(pattern, bare)
        if match is not None:
            return f"{path}:{bare.count(chr(10), 0, match.start()) + 1}", match
    return None


def check_known_uniforms(shader: UserShader, program: moderngl.Program) -> None:
    """Every uniform ``program`` keeps must be one the suite sets (``INTERFACE_UNIFORMS``) or
    have an initializer: any other reads 0 (an unbound sampler, texture unit 0) in every pass,
    which is a misspelt name or an engine's own uniform (``exposure``) far more often than a
    constant meant, and the scene then fails with no word of why. Run once per compiled
    program (``UserPrograms.get``)."""
    for name in program:
        member = program[name]
        base = name.split("[", 1)[0]
        if isinstance(member, moderngl.UniformBlock):
            # the suite binds no buffer to a uniform block: its members read whatever binding
            # point 0 holds (nothing: zeros on Mesa), the interface's names inside one included
            found = _declared_at(shader, rf"\buniform\s+{re.escape(base)}\s*{{")
            raise UserShaderError(
                f"{found[0] if found else shader.fragment_path}: uniform block '{base}': the "
                "suite sets no uniform block, so its members would read 0 in every pass "
                "(docs/own-shaders.md, 'Uniforms'). Declare the interface's uniforms one by "
                "one, and a constant of your own as 'uniform ... NAME = ...;' or 'const'")
        if not isinstance(member, moderngl.Uniform) or base in INTERFACE_UNIFORMS:
            continue
        found = _declared_at(shader, rf"\buniform\b[^;]*\b{re.escape(base)}\b[^;]*;")
        if found is None or "=" in found[1].group(0):  # an initializer: the linker sets it
            continue
        raise UserShaderError(
            f"{found[0]}: uniform '{base}' is not one the suite sets (docs/own-shaders.md, "
            "'Uniforms'): it would read 0 in every pass. Use the interface's name, or give "
            f"it an initializer ('uniform ... {base} = ...;') if a constant is meant")


def check_compiles(shader: UserShader) -> None:
    """Compile ``shader`` once with every term off (raises ``UserShaderError`` with the log),
    check that every input its fragment stage reads is written by its vertex stage
    (``check_interface``, under every pass's defines as each is compiled), and that its
    fragment stage writes location 0: without an output there, what the suite reads is
    undefined (garbage that differs between drivers), not a wrong shading."""
    user_programs.get(shader, {name: 0 for name in DEFINE_NAMES})
    locations = _output_locations(shader.fragment_source)
    if not locations or all(loc is not None and loc != 0 for loc in locations):
        at = sorted({loc for loc in locations if loc is not None})
        got = (f"its outputs are at location(s) {', '.join(map(str, at))}" if locations
               else "it declares no output")
        raise UserShaderError(f"{shader.fragment_path}: {got}: write the linear radiance to "
                              "'layout(location = 0) out vec4 NAME;' (docs/own-shaders.md)")
    if len(locations) > 1 and None in locations:
        raise UserShaderError(f"{shader.fragment_path}: it declares {len(locations)} outputs, "
                              "not all with a layout location: which one the linker puts at "
                              "location 0 is up to the driver. Write the linear radiance to "
                              "'layout(location = 0) out vec4 NAME;' (docs/own-shaders.md)")


_GL_TYPES = {0x1406: "float", 0x8B50: "vec2", 0x8B51: "vec3", 0x8B52: "vec4", 0x1404: "int",
             0x8B53: "ivec2", 0x8B54: "ivec3", 0x8B55: "ivec4", 0x1405: "uint", 0x8B56: "bool",
             0x8B5A: "mat2", 0x8B5B: "mat3", 0x8B5C: "mat4", 0x8B5E: "sampler2D",
             0x8B60: "samplerCube"}


def _suite_type(value: object) -> tuple[str, int | None]:
    """(GLSL type, array length or None) of a value the suite sets (rt_shading.renderer._set:
    a list is an array of lights' values, a tuple a vector, a 3x3 / 4x4 array a matrix)."""
    if isinstance(value, list):
        element, _ = _suite_type(value[0]) if value else ("float", None)
        return element, len(value)
    if isinstance(value, bool):
        return "bool", None
    if isinstance(value, int | float):
        return "float", None
    shape = np.shape(value)
    if len(shape) == 2 and shape[0] == shape[1]:
        return f"mat{shape[0]}", None
    n = int(np.prod(shape))
    return ("float" if n == 1 else f"vec{n}"), None


def check_uniforms(shader: UserShader, program: moderngl.Program,
                   uniforms: dict[str, object]) -> None:
    """Every uniform of the interface that ``program`` keeps must have the type the suite sets
    (docs/own-shaders.md): a ``vec4 kd`` or an ``int shininess`` would otherwise stop the draw
    with the GL binding's bare "invalid uniform size" / "not an integer", naming no file. An
    array may be shorter than the pass's lights (the compiler trims what is never read), not
    longer (``[8]`` for a pass with one light: size it NUM_POINT etc.)."""
    for name, value in uniforms.items():
        member = program.get(name, None)
        if not isinstance(member, moderngl.Uniform):
            continue
        want, count = _suite_type(value)
        got = _GL_TYPES.get(member.gl_type, f"GL type 0x{member.gl_type:x}")
        length = member.array_length
        if got == want and (length == 1 if count is None else length <= count):
            continue
        found = _declared_at(shader, rf"\buniform\b[^;]*\b{re.escape(name)}\b")
        where = found[0] if found else shader.vertex_path or shader.fragment_path
        declared = got + (f"[{length}]" if length > 1 or count is not None else "")
        expected = want + (f"[{count}]" if count is not None else "")
        raise UserShaderError(f"{where}: uniform '{name}' is declared {declared}; the suite "
                              f"sets {expected} in this pass (docs/own-shaders.md)")


def defines(scene: Scene, material: Material, lights: LightUniforms, reflects: bool
            ) -> dict[str, int]:
    """The #defines of one draw (DEFINE_NAMES): what this pass includes for this material."""
    out = {name: count for name, count in lights.defines()}
    out.update({
        "HAS_AMBIENT": int(lights.has_ambient),
        "HAS_SPECULAR": int(material.has_specular),
        "MODEL_BLINN": int(material.model == "blinn-phong"),
        "TWO_SIDED": int(material.two_sided),
        "HAS_DIFFUSE_MAP": int(material.diffuse_map is not None),
        "HAS_NORMAL_MAP": int(material.normal_map is not None),
        "HAS_BUMP_MAP": int(material.bump_map is not None),
        "TANGENT_VERTEX": int(material.tangent_frame == "vertex"),
        "WRAP_MODE": {"repeat": 0, "mirror": 1, "clamp": 2}[material.texture_wrap],
        "FILTER_NEAREST": int(material.texture_filter == "nearest"),
        "HAS_REFLECTION": int(reflects),
    })
    return out


def draw_parts(ctx: moderngl.Context, scene: Scene, obj: SceneObject, shader: UserShader,
               lights: LightUniforms, reflection: bool,
               env: environments.GpuEnvironment | None
               ) -> tuple[moderngl.Program, moderngl.VertexArray, int, dict[str, object],
                          list[tuple[str, moderngl.Texture]]]:
    """(program, vertex array, its bytes, uniforms, samplers) of one object's user draw. The
    mesh is the unindexed tangent mesh (every corner carries its triangle's dp_du, dp_dv)."""
    material = scene.material_of(obj)
    reflects = env is not None and reflection and material.has_reflection
    program = user_programs.get(shader, defines(scene, material, lights, reflects))
    uniforms: dict[str, object] = dict(material_uniforms(material))
    uniforms.update(lights.values)
    uniforms["uv_scale"] = obj.uv_scale
    uniforms["bump_scale"] = float(material.bump_scale)
    bound: list[tuple[str, moderngl.Texture]] = []
    sampling = textures.Sampling.of(material)
    for name, path, kind in (("diffuse_map", material.diffuse_map, "color"),
                             ("normal_map", material.normal_map, "data"),
                             ("bump_map", material.bump_map, "data")):
        if path is not None:  # the GPU's sampler filters, with the material's filter and wrap
            bound.append((name, textures.gpu_texture(path, kind, sampling)))  # type: ignore[arg-type]
    if reflects and env is not None:
        uniforms.update(env.uniforms)
        uniforms["kr"] = material.kr
        bound.append((env.sampler_name, env.texture))  # type: ignore[arg-type]
    mesh = normalmaps.gpu_tangent_mesh(ctx, shapes.object_mesh(obj))
    return program, mesh.vao(ctx, program), mesh.vbo.size, uniforms, bound
