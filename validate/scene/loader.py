"""Scene format v1: TOML file -> validated, frozen ``validate.scene.Scene``.

Every problem is a ``SceneError`` naming the file and the key (``lights[1].cutoff_angle``); TOML
syntax errors name the line and column. A scene is returned only when every value is valid and
every asset exists inside the scene's folder and decodes, so nothing is rendered from a
half-valid scene. The key table is docs/scene-format.md.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, get_args

from validate.scene import assets, environments
from validate.scene.errors import AssetError, SceneError
from validate.scene.model import (
    MAX_COLOR,
    MAX_LENGTH,
    MAX_RESOLUTION,
    MAX_SAMPLES,
    MAX_SHININESS,
    MAX_SSAA,
    MAX_UV_SCALE,
    MIN_FOV,
    MIN_NEAR,
    AmbientLight,
    BumpDerivative,
    Camera,
    DeviationExpectation,
    DirectionalLight,
    Environment,
    Expectation,
    Framebuffer,
    Light,
    Material,
    PointLight,
    ReferenceGeometry,
    ReferenceOptions,
    ReflectionModel,
    RenderSettings,
    Scene,
    SceneObject,
    ShadingMode,
    ShapeType,
    SpotLight,
    TangentFrame,
    TextureFilter,
    TextureMode,
    TextureWrap,
    Vec3,
)

_MISSING: Any = object()
MAX_CUBE_SIZE = 4096
MAX_SEGMENTS = 4096
MAX_RINGS = 2048
MAX_REFERENCE_SPP = 1 << 16
MAX_SUPERSAMPLE = 64
MAX_REFERENCE_SAMPLES = 1 << 28  # width * height * (ssaa * supersample)^2

# Keys each object shape accepts beyond the common ones.
_SHAPE_KEYS: dict[str, set[str]] = {
    "plane": set(),
    "cube": set(),
    "sphere": {"radius", "segments", "rings", "reference_geometry"},
    "mesh": {"path"},
}
_OBJECT_COMMON_KEYS = {"shape", "material", "position", "rotation", "scale", "shading", "uv_scale"}


def _fmt(value: Any) -> str:
    if isinstance(value, float) and value.is_integer() and math.isfinite(value):
        return str(int(value))
    if isinstance(value, str):
        return repr(value)
    return str(value)


class _Context:
    """Where we are: the file's display name and its folder (assets must stay inside it)."""

    def __init__(self, file: str, folder: Path | None) -> None:
        self.file = file
        self.folder = folder

    def error(self, key: str, message: str) -> SceneError:
        return SceneError(self.file, key, message)


class _Table:
    """One TOML table being read: typed getters that record which keys were consumed."""

    def __init__(self, ctx: _Context, data: Any, key: str) -> None:
        if not isinstance(data, dict):
            raise ctx.error(key, f"must be a table, got {_type_name(data)}")
        self.ctx = ctx
        self.data: dict[str, Any] = data
        self.key = key
        self.used: set[str] = set()

    def sub(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is _MISSING:
                raise self.ctx.error(self.sub(name), "is required")
            return default
        return self.data[name]

    def error(self, name: str, message: str) -> SceneError:
        return self.ctx.error(self.sub(name), message)

    # -- typed getters ---------------------------------------------------------------------
    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        check: Callable[[float], bool] | None = None,
        rule: str = "",
        limit: float = MAX_LENGTH,
    ) -> float:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return float(value)
        value = _as_number(value)
        if value is None:
            raise self.error(name, f"must be a number, got {_type_name(self.data[name])}")
        if not math.isfinite(value):
            raise self.error(name, f"must be finite, got {_fmt(value)}")
        if abs(value) > limit:
            raise self.error(name, _beyond(value, limit))
        if check is not None and not check(value):
            raise self.error(name, f"must be {rule}, got {_fmt(value)}")
        return value

    def integer(self, name: str, default: Any = _MISSING, *, lo: int, hi: int) -> int:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be an integer, got {_type_name(value)}")
        if not lo <= value <= hi:
            raise self.error(name, f"must be in [{lo}, {hi}], got {value}")
        return value

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {_type_name(value)}")
        return value

    def string(self, name: str, default: Any = _MISSING) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, got {_type_name(value)}")
        return value

    def choice(self, name: str, options: Iterable[str], default: Any = _MISSING) -> Any:
        options = tuple(options)
        value = self.raw(name, default)
        if not isinstance(value, str) or value not in options:
            allowed = ", ".join(repr(o) for o in options)
            raise self.error(name, f"must be one of {allowed}, got {_fmt(value)}")
        return value

    def strings(self, name: str, default: Any = _MISSING) -> tuple[str, ...]:
        value = self.raw(name, default)
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise self.error(name, f"must be a list of strings, got {_type_name(value)}")
        return tuple(value)

    def vector(self, name: str, default: Any = _MISSING, *, n: int = 3,
               limit: float = MAX_LENGTH) -> tuple[float, ...]:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return tuple(float(v) for v in value)
        numbers = [_as_number(v) for v in value] if isinstance(value, list) else None
        if numbers is None or len(numbers) != n or any(v is None for v in numbers):
            raise self.error(name, f"must be a list of {n} numbers, got {_fmt_value(value)}")
        floats = [float(v) for v in numbers if v is not None]
        if not all(math.isfinite(v) for v in floats):
            raise self.error(name, f"must be finite, got {_fmt_value(value)}")
        if any(abs(v) > limit for v in floats):
            raise self.error(name, _beyond(max(floats, key=abs), limit))
        return tuple(floats)

    def vec3(self, name: str, default: Any = _MISSING) -> Vec3:
        x, y, z = self.vector(name, default, n=3)
        return (x, y, z)

    def direction(self, name: str, default: Any = _MISSING) -> Vec3:
        v = self.vec3(name, default)
        if math.sqrt(sum(c * c for c in v)) < 1e-12:
            raise self.error(name, f"must be a non-zero vector, got {_fmt_value(list(v))}")
        return v

    def color(self, name: str, default: Any = _MISSING) -> tuple[float, float, float]:
        value = self.raw(name, default)
        if value is default and default is not _MISSING:
            return default
        number = _as_number(value)
        if number is not None:
            rgb = (number, number, number)
        else:
            numbers = [_as_number(v) for v in value] if isinstance(value, list) else None
            if numbers is None or len(numbers) != 3 or any(v is None for v in numbers):
                raise self.error(
                    name, f"must be a number or a list [r, g, b], got {_fmt_value(value)}"
                )
            rgb = tuple(float(v) for v in numbers if v is not None)  # type: ignore[assignment]
        if not all(math.isfinite(c) for c in rgb):
            raise self.error(name, f"must be finite, got {_fmt_value(value)}")
        if any(c < 0.0 for c in rgb):
            raise self.error(name, f"must be >= 0, got {_fmt_value(value)}")
        if any(c > MAX_COLOR for c in rgb):
            raise self.error(name, _beyond(max(rgb), MAX_COLOR))
        return (float(rgb[0]), float(rgb[1]), float(rgb[2]))

    def asset(self, name: str, check: Callable[[Path], object]) -> Path | None:
        if name not in self.data:
            self.used.add(name)
            return None
        value = self.string(name)
        return _resolve_asset(self.ctx, self.sub(name), value, check)

    def finish(self, allowed: set[str] | None = None) -> None:
        """Reject keys nobody read (or, with ``allowed``, keys outside that set)."""
        known = self.used if allowed is None else allowed
        for name in self.data:
            if name not in known:
                raise self.error(name, "unknown key")


def _beyond(value: float, limit: float) -> str:
    return (f"must be within +-{limit:g} (the documented float32-safe limit), "
            f"got {_fmt(value)}")


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int | float):
        return f"number {_fmt(value)}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _fmt_value(value: Any) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return _fmt(value) if not isinstance(value, dict) else "a table"


def _as_number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def _resolve_asset(ctx: _Context, key: str, value: str, check: Callable[[Path], object]) -> Path:
    """An asset path relative to the scene file that must stay inside the scene's folder."""
    if ctx.folder is None:
        raise ctx.error(key, "assets need a scene file on disk to be relative to")
    if value == "":
        raise ctx.error(key, "must not be empty")
    if os.path.isabs(value) or re.match(r"^[A-Za-z]:[\\/]", value):
        raise ctx.error(key, f"must be relative to the scene file, got absolute path {value!r}")
    folder = ctx.folder.resolve()
    candidate = folder / value
    resolved = candidate.resolve()
    if not resolved.is_relative_to(folder):
        how = "through a symlink" if ".." not in Path(value).parts else "with '..'"
        raise ctx.error(key, f"{value!r} leaves the scene's folder {how}")
    if not resolved.exists():
        raise AssetError(ctx.file, key, f"file not found: {value!r} (looked for {candidate})")
    if not resolved.is_file():
        raise AssetError(ctx.file, key, f"not a file: {value!r}")
    try:
        check(resolved)
    except assets.AssetDecodeError as err:
        raise AssetError(ctx.file, key, f"{value!r}: {err}") from None
    return resolved


# -- sections ------------------------------------------------------------------------------
def _render(table: _Table) -> RenderSettings:
    width = table.integer("width", 256, lo=1, hi=MAX_RESOLUTION)
    height = table.integer("height", 256, lo=1, hi=MAX_RESOLUTION)
    ssaa = table.integer("ssaa", 1, lo=1, hi=MAX_SSAA)
    framebuffer: Framebuffer = table.choice("framebuffer", get_args(Framebuffer), "f32")
    table.finish()
    samples = width * height * ssaa * ssaa
    if samples > MAX_SAMPLES:
        raise table.error(
            "ssaa",
            f"width * height * ssaa^2 = {samples} samples exceeds the limit of {MAX_SAMPLES}",
        )
    return RenderSettings(table.key, width, height, ssaa, framebuffer)


def _camera(table: _Table) -> Camera:
    position = table.vec3("position")
    target = table.vec3("target")
    up = table.direction("up", (0.0, 1.0, 0.0))
    fov = table.number("fov", 45.0, check=lambda v: 0.0 < v < 180.0, rule="in (0, 180)")
    if fov < MIN_FOV:
        raise table.error("fov", f"must be >= {MIN_FOV:g} (the documented limit), got {_fmt(fov)}")
    near = table.number("near", 0.01, check=lambda v: v > 0.0, rule="> 0")
    if near < MIN_NEAR:
        raise table.error("near", f"must be >= {MIN_NEAR:g} (the documented limit), "
                                  f"got {_fmt(near)}")
    far = table.number("far", 100.0, check=lambda v: v > near, rule=f"> near ({_fmt(near)})")
    table.finish()
    view = [t - p for t, p in zip(target, position, strict=True)]
    length = math.sqrt(sum(c * c for c in view))
    if length < 1e-9:
        raise table.error("target", "must differ from camera.position")
    up_len = math.sqrt(sum(c * c for c in up))
    cos = abs(sum(v * u for v, u in zip(view, up, strict=True))) / (length * up_len)
    if cos > 1.0 - 1e-9:
        raise table.error("up", f"must not be parallel to the view direction, got {list(up)}")
    return Camera(table.key, position, target, up, fov, near, far)


def _light(table: _Table) -> Light:
    kind = table.choice("type", ("point", "spot", "directional", "ambient"))
    light: Light
    if kind == "point":
        light = PointLight(table.key, table.vec3("position"), table.color("intensity"))
    elif kind == "spot":
        position = table.vec3("position")
        target = table.vec3("target")
        if max(abs(t - p) for t, p in zip(target, position, strict=True)) < 1e-12:
            raise table.error("target", "must differ from the light's position")
        intensity = table.color("intensity")
        cutoff = table.number(
            "cutoff_angle", 20.0, check=lambda v: 0.0 < v <= 90.0, rule="in (0, 90]"
        )
        beam = table.number(
            "beam_width",
            0.75 * cutoff,
            check=lambda v: 0.0 < v <= cutoff,
            rule=f"in (0, cutoff_angle = {_fmt(cutoff)}]",
        )
        light = SpotLight(table.key, position, target, intensity, cutoff, beam)
    elif kind == "directional":
        d = table.direction("direction")
        n = math.sqrt(sum(c * c for c in d))
        light = DirectionalLight(
            table.key, (d[0] / n, d[1] / n, d[2] / n), table.color("irradiance")
        )
    else:
        light = AmbientLight(table.key, table.color("radiance"))
    table.finish()
    return light


def _material(table: _Table, name: str) -> Material:
    model: ReflectionModel = table.choice("model", ("phong", "blinn-phong"), "phong")
    ka = table.color("ka", (0.0, 0.0, 0.0))
    kd = table.color("kd", (0.5, 0.5, 0.5))
    ks = table.color("ks", (0.0, 0.0, 0.0))
    shininess = table.number("shininess", 1.0, check=lambda v: v >= 0.0, rule=">= 0",
                             limit=MAX_SHININESS)
    normalized = table.boolean("normalized", False)
    kr = table.color("kr", (0.0, 0.0, 0.0))
    diffuse_map = table.asset("diffuse_map", assets.check_color_texture)
    if table.has("normal_map") and table.has("bump_map"):
        raise table.error("bump_map", "normal_map and bump_map are exclusive; give one")
    normal_map = table.asset("normal_map", assets.check_normal_map)
    bump_map = table.asset("bump_map", assets.check_height_map)
    bump_scale = table.number("bump_scale", 1.0)
    texture_filter: TextureFilter = table.choice(
        "texture_filter", get_args(TextureFilter), "bilinear"
    )
    texture_wrap: TextureWrap = table.choice("texture_wrap", get_args(TextureWrap), "repeat")
    texture_mode: TextureMode = table.choice("texture_mode", get_args(TextureMode), "exact")
    tangent_frame: TangentFrame = table.choice(
        "tangent_frame", get_args(TangentFrame), "mitsuba"
    )
    bump_derivative: BumpDerivative = table.choice(
        "bump_derivative", get_args(BumpDerivative), "exact"
    )
    two_sided = table.boolean("two_sided", False)
    table.finish()
    return Material(
        key=table.key,
        name=name,
        model=model,
        ka=ka,
        kd=kd,
        ks=ks,
        shininess=shininess,
        normalized=normalized,
        kr=kr,
        diffuse_map=diffuse_map,
        normal_map=normal_map,
        bump_map=bump_map,
        bump_scale=bump_scale,
        texture_filter=texture_filter,
        texture_wrap=texture_wrap,
        texture_mode=texture_mode,
        tangent_frame=tangent_frame,
        bump_derivative=bump_derivative,
        two_sided=two_sided,
    )


def _object(table: _Table, index: int, materials: dict[str, Material]) -> SceneObject:
    shape: ShapeType = table.choice("shape", ("plane", "sphere", "cube", "mesh"))
    _reject_other_shape_keys(table, shape)
    table.finish(_OBJECT_COMMON_KEYS | _SHAPE_KEYS[shape])
    material = table.string("material")
    if material not in materials:
        known = ", ".join(sorted(materials)) or "none defined"
        raise table.error("material", f"no material named {material!r} (materials: {known})")
    position = table.vec3("position", (0.0, 0.0, 0.0))
    rotation = table.vec3("rotation", (0.0, 0.0, 0.0))
    if table.has("scale") and _as_number(table.data["scale"]) is not None:
        s = table.number("scale")
        scale: Vec3 = (s, s, s)
    else:
        scale = table.vec3("scale", (1.0, 1.0, 1.0))
    if any(abs(c) < 1e-12 for c in scale):
        raise table.error("scale", f"must be non-zero in every axis, got {_fmt_value(list(scale))}")
    shading: ShadingMode = table.choice("shading", get_args(ShadingMode), "phong")
    if shading != "phong":
        # vertex-lit modes evaluate the model per vertex: no per-pixel normal or reflection
        mat = materials[material]
        needs = [name for name, used in (("normal_map", mat.normal_map is not None),
                                         ("bump_map", mat.bump_map is not None),
                                         ("kr (cube-map reflection)", mat.has_reflection))
                 if used]
        if needs:
            raise table.error("shading", f"{shading!r} shading evaluates the model per vertex "
                                         f"and cannot use {mat.key}'s {', '.join(needs)}; use "
                                         "shading = \"phong\"")
    u, v = table.vector("uv_scale", (1.0, 1.0), n=2, limit=MAX_UV_SCALE)
    if u == 0.0 or v == 0.0:
        raise table.error("uv_scale", f"must be non-zero, got {_fmt_value([u, v])}")
    radius = table.number("radius", 1.0, check=lambda r: r > 0.0, rule="> 0")
    segments = table.integer("segments", 64, lo=3, hi=MAX_SEGMENTS)
    rings = table.integer("rings", 32, lo=2, hi=MAX_RINGS)
    reference_geometry: ReferenceGeometry = table.choice(
        "reference_geometry", get_args(ReferenceGeometry), "mesh"
    )
    if reference_geometry == "analytic" and not (
        math.isclose(abs(scale[0]), abs(scale[1]), rel_tol=1e-9)
        and math.isclose(abs(scale[0]), abs(scale[2]), rel_tol=1e-9)
    ):
        raise table.error(
            "reference_geometry",
            f"'analytic' needs a uniform scale, got scale = {_fmt_value(list(scale))}",
        )
    path = table.asset("path", assets.check_obj) if shape == "mesh" else None
    if shape == "mesh" and path is None:
        raise table.error("path", "is required for shape 'mesh'")
    return SceneObject(
        key=table.key,
        index=index,
        shape=shape,
        material=material,
        position=position,
        rotation=rotation,
        scale=scale,
        shading=shading,
        uv_scale=(u, v),
        radius=radius,
        segments=segments,
        rings=rings,
        reference_geometry=reference_geometry,
        path=path,
    )


def _reject_other_shape_keys(table: _Table, shape: str) -> None:
    """Name keys that belong to another shape with a clearer message than 'unknown key'."""
    for name in table.data:
        for other, keys in _SHAPE_KEYS.items():
            if other != shape and name in keys and name not in _SHAPE_KEYS[shape]:
                raise table.error(name, f"is a {other} key; shape {shape!r} does not take it")


def _environment(table: _Table) -> Environment:
    env_map = table.asset("map", assets.check_environment)
    faces: tuple[Path, ...] | None = None
    if table.has("faces"):
        names = table.strings("faces")
        if len(names) != 6:
            raise table.error("faces", f"must list 6 images [px, nx, py, ny, pz, nz], got {len(names)}")
        faces = tuple(
            _resolve_asset(table.ctx, f"{table.sub('faces')}[{i}]", n, assets.check_environment)
            for i, n in enumerate(names)
        )
    else:
        table.used.add("faces")
    if env_map is not None and faces is not None:
        raise table.error("faces", "map and faces are exclusive; give one")
    if env_map is None and faces is None:
        raise table.error("map", "is required (or faces)")
    default_size = 256
    if faces is not None:
        # six faces: square and of one size; they are the cube map unless cube_size resamples
        try:
            default_size = environments.load_faces(faces).shape[1]
        except assets.AssetDecodeError as err:
            raise AssetError(table.ctx.file, table.sub("faces"), str(err)) from None
    cube_size = table.integer("cube_size", default_size, lo=1, hi=MAX_CUBE_SIZE)
    scale = table.number("scale", 1.0, check=lambda v: v >= 0.0, rule=">= 0", limit=MAX_COLOR)
    mipmaps = table.boolean("mipmaps", False)
    table.finish()
    return Environment(table.key, env_map, faces, cube_size, scale, mipmaps)


def _expect(table: _Table) -> Expectation:
    def bound(name: str) -> float | None:
        """An optional error bound: any finite positive number (no float32-safe limit)."""
        if not table.has(name):
            table.used.add(name)
            return None
        return table.number(name, None, check=lambda v: v > 0.0, rule="> 0", limit=math.inf)

    rel_mae = bound("rel_mae")
    max_rel = bound("max_rel")
    table.used.update({"rel_mae", "max_rel"})
    options = get_args(DeviationExpectation)
    shadow: DeviationExpectation = table.choice("shadow", options, "absent")
    occlusion: DeviationExpectation = table.choice("ambient_occlusion", options, "absent")
    parallax: DeviationExpectation = table.choice("parallax", options, "absent")
    bg_rel_mae = bound("background_rel_mae")
    bg_max_rel = bound("background_max_rel")
    table.used.update({"background_rel_mae", "background_max_rel"})
    note = table.string("note", "")
    detect_bias = table.number("detect_bias", 0.01, check=lambda v: 0.0 < v < 1.0,
                               rule="in (0, 1)")
    table.finish()
    return Expectation(table.key, rel_mae, max_rel, shadow, occlusion, note,
                       detect_bias=detect_bias, parallax=parallax,
                       background_rel_mae=bg_rel_mae, background_max_rel=bg_max_rel)


def _reference(table: _Table, render: RenderSettings) -> ReferenceOptions:
    spp = table.integer("spp", 256, lo=1, hi=MAX_REFERENCE_SPP)
    seed = table.integer("seed", 0, lo=0, hi=2**31 - 1)
    supersample = table.integer("supersample", 1, lo=1, hi=MAX_SUPERSAMPLE)
    table.finish()
    samples = render.width * render.height * (render.ssaa * supersample) ** 2
    if samples > MAX_REFERENCE_SAMPLES:
        raise table.error(
            "supersample",
            f"width * height * (ssaa * supersample)^2 = {samples} reference samples exceeds the "
            f"limit of {MAX_REFERENCE_SAMPLES}",
        )
    return ReferenceOptions(table.key, spp, seed, supersample)


def _array_of_tables(root: _Table, name: str, *, required: bool) -> list[Any]:
    value = root.raw(name, _MISSING if required else [])
    if not isinstance(value, list):
        raise root.error(name, f"must be an array of tables ([[{name}]]), got {_type_name(value)}")
    return value


# -- entry points --------------------------------------------------------------------------
def parse_scene(data: dict[str, Any], file: str, folder: Path | None, source_text: str = "") -> Scene:
    """Validate an already-parsed TOML document (``file`` names it in errors)."""
    ctx = _Context(file, folder)
    root = _Table(ctx, data, "")
    stem = Path(file).stem
    name = root.string("name", stem)
    if not name.strip():
        raise root.error("name", "must not be empty")
    description = root.string("description", "")
    tags = root.strings("tags", ())
    render = _render(_Table(ctx, root.raw("render", {}), "render"))
    camera = _camera(_Table(ctx, root.raw("camera"), "camera"))

    lights = tuple(
        _light(_Table(ctx, item, f"lights[{i}]"))
        for i, item in enumerate(_array_of_tables(root, "lights", required=False))
    )
    material_tables = _Table(ctx, root.raw("materials"), "materials")
    materials: dict[str, Material] = {}
    for mat_name in material_tables.data:
        material_tables.used.add(mat_name)
        materials[mat_name] = _material(
            _Table(ctx, material_tables.data[mat_name], f"materials.{mat_name}"), mat_name
        )
    object_items = _array_of_tables(root, "objects", required=True)
    if not object_items:
        raise root.error("objects", "needs at least one object")
    objects = tuple(
        _object(_Table(ctx, item, f"objects[{i}]"), i, materials)
        for i, item in enumerate(object_items)
    )
    environment = (
        _environment(_Table(ctx, root.raw("environment"), "environment"))
        if root.has("environment")
        else None
    )
    root.used.add("environment")
    expect = _expect(_Table(ctx, root.raw("expect", {}), "expect"))
    reference = _reference(_Table(ctx, root.raw("reference", {}), "reference"), render)
    root.finish()
    return Scene(
        file=file,
        path=(folder / Path(file).name).resolve() if folder is not None else None,
        name=name,
        description=description,
        tags=tags,
        render=render,
        camera=camera,
        lights=lights,
        materials=materials,
        objects=objects,
        environment=environment,
        expect=expect,
        reference=reference,
        source_text=source_text,
    )


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read and validate one scene file. Raises ``SceneError`` naming the file and the key."""
    path = Path(path)
    file = str(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SceneError(file, "", "scene file not found") from None
    except OSError as err:
        raise SceneError(file, "", f"cannot read scene file: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(file, "", f"not UTF-8 text (byte {err.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        message = str(err)
        if message.endswith("(at end of document)"):
            # name the line and column of the end too
            line = text.count("\n") + 1
            column = len(text) - (text.rfind("\n") + 1) + 1
            message = message.replace("(at end of document)",
                                      f"(at line {line}, column {column}: the end of the file)")
        raise SceneError(file, "", f"TOML syntax error: {message}") from None
    return parse_scene(data, file, path.parent, text)


def scene_files(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Expand files and folders (``*.toml`` inside, sorted) into a list of scene files."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in p.glob("*.toml") if q.is_file()))
        else:
            out.append(p)
    return out
