"""Scene format v1: TOML file -> validated, frozen ``validate.scene.Scene``.

Every problem is a ``SceneError`` naming the file and the key (``lights[1].cutoff_angle``); TOML
syntax errors name the line and column. A scene is returned only when every value is valid and
every asset exists inside the scene's folder and decodes, so nothing is rendered from a
half-valid scene. The key table is docs/scene-format.md.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any, get_args

from validate.scene import assets, environments
from validate.scene.errors import AssetError, SceneError
from validate.scene.expectations import check_exact_bounds, read_expect
from validate.scene.lights import LIGHT_TYPES
from validate.scene.model import (
    MAX_COLOR,
    MAX_RESOLUTION,
    MAX_SAMPLES,
    MAX_SHININESS,
    MAX_SSAA,
    MAX_UV_SCALE,
    MIN_FOV,
    MIN_NEAR,
    BumpDerivative,
    Camera,
    Environment,
    Framebuffer,
    Light,
    Material,
    ReferenceGeometry,
    ReferenceOptions,
    ReflectionModel,
    RenderSettings,
    Scene,
    SceneObject,
    ShadingMode,
    ShapeType,
    TangentFrame,
    TextureFilter,
    TextureMode,
    TextureWrap,
    Vec3,
)
from validate.scene.tables import (
    MISSING,
    Context,
    Table,
    as_number,
    fmt,
    fmt_value,
    resolve_asset,
    type_name,
)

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


# -- sections ------------------------------------------------------------------------------
def _render(table: Table) -> RenderSettings:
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


def _camera(table: Table) -> Camera:
    position = table.vec3("position")
    target = table.vec3("target")
    up = table.direction("up", (0.0, 1.0, 0.0))
    fov = table.number("fov", 45.0, check=lambda v: 0.0 < v < 180.0, rule="in (0, 180)")
    if fov < MIN_FOV:
        raise table.error("fov", f"must be >= {MIN_FOV:g} (the documented limit), got {fmt(fov)}")
    near = table.number("near", 0.01, check=lambda v: v > 0.0, rule="> 0")
    if near < MIN_NEAR:
        raise table.error("near", f"must be >= {MIN_NEAR:g} (the documented limit), "
                                  f"got {fmt(near)}")
    far = table.number("far", 100.0, check=lambda v: v > near, rule=f"> near ({fmt(near)})")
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


def _light(table: Table) -> Light:
    kind = table.choice("type", tuple(LIGHT_TYPES))
    light: Light = LIGHT_TYPES[kind].read(table)
    table.finish()
    return light


def _material(table: Table, name: str) -> Material:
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


def _object(table: Table, index: int, materials: dict[str, Material]) -> SceneObject:
    shape: ShapeType = table.choice("shape", ("plane", "sphere", "cube", "mesh"))
    _reject_other_shape_keys(table, shape)
    table.finish(_OBJECT_COMMON_KEYS | _SHAPE_KEYS[shape])
    material = table.string("material")
    if material not in materials:
        known = ", ".join(sorted(materials)) or "none defined"
        raise table.error("material", f"no material named {material!r} (materials: {known})")
    position = table.vec3("position", (0.0, 0.0, 0.0))
    rotation = table.vec3("rotation", (0.0, 0.0, 0.0))
    if table.has("scale") and as_number(table.data["scale"]) is not None:
        s = table.number("scale")
        scale: Vec3 = (s, s, s)
    else:
        scale = table.vec3("scale", (1.0, 1.0, 1.0))
    if any(abs(c) < 1e-12 for c in scale):
        raise table.error("scale", f"must be non-zero in every axis, got {fmt_value(list(scale))}")
    shading: ShadingMode = table.choice("shading", get_args(ShadingMode), "phong")
    if shading != "phong":
        # vertex-lit modes evaluate the model per vertex: no per-pixel normal or reflection
        mat = materials[material]
        needs = [name for name, used in (("normal_map", mat.normal_map is not None),
                                         ("bump_map", mat.bump_map is not None),
                                         ("kr (cube-map reflection)", mat.has_reflection))
                 if used]
        if needs:
            raise table.error("shading", f"{shading!r} shading evaluates the model per "
                                         f"{'triangle' if shading == 'flat' else 'vertex'} "
                                         f"and cannot use {mat.key}'s {', '.join(needs)}; use "
                                         "shading = \"phong\"")
    u, v = table.vector("uv_scale", (1.0, 1.0), n=2, limit=MAX_UV_SCALE)
    if u == 0.0 or v == 0.0:
        raise table.error("uv_scale", f"must be non-zero, got {fmt_value([u, v])}")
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
            f"'analytic' needs a uniform scale, got scale = {fmt_value(list(scale))}",
        )
    path = table.asset("path", assets.check_mesh) if shape == "mesh" else None
    if shape == "mesh" and path is None:
        raise table.error("path", "is required for shape 'mesh'")
    if path is not None:
        _check_mesh_uvs(table, path, materials[material])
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


def _check_mesh_uvs(table: Table, path: Path, material: Material) -> None:
    """A mesh without uvs is fine unless its material reads a map through them."""
    from validate.scene import shapes

    info = shapes.mesh_info(path)
    if info.has_uvs:
        return
    maps = [name for name in ("diffuse_map", "normal_map", "bump_map")
            if getattr(material, name) is not None]
    if maps:
        lack = "has no uvs" if info.uvs == "none" else "lacks uvs on some face corners"
        raise table.error("path", f"{path.name} {lack} (OBJ vt / PLY u,v / glTF TEXCOORD_0), "
                                  f"but {material.key}.{maps[0]} needs them: add uvs to the "
                                  "mesh or drop the map")


def _reject_other_shape_keys(table: Table, shape: str) -> None:
    """Name keys that belong to another shape with a clearer message than 'unknown key'."""
    for name in table.data:
        for other, keys in _SHAPE_KEYS.items():
            if other != shape and name in keys and name not in _SHAPE_KEYS[shape]:
                raise table.error(name, f"is a {other} key; shape {shape!r} does not take it")


def _environment(table: Table) -> Environment:
    env_map = table.asset("map", assets.check_latlong_environment)
    faces: tuple[Path, ...] | None = None
    if table.has("faces"):
        names = table.strings("faces")
        if len(names) != 6:
            raise table.error("faces", f"must list 6 images [px, nx, py, ny, pz, nz], got {len(names)}")
        faces = tuple(
            resolve_asset(table.ctx, f"{table.sub('faces')}[{i}]", n, assets.check_environment)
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
            face_data = environments.load_faces(faces)
        except assets.AssetDecodeError as err:
            raise AssetError(table.ctx.file, table.sub("faces"), str(err)) from None
        default_size = face_data.shape[1]
        peak = float(face_data.max())
        if default_size > MAX_CUBE_SIZE and not table.has("cube_size"):
            raise table.error("faces", f"faces of {default_size} pixels are above the cube "
                              f"map's limit {MAX_CUBE_SIZE}: give a cube_size to resample them")
    else:
        assert env_map is not None
        peak = float(assets.load_environment(env_map).max())
    cube_size = table.integer("cube_size", default_size, lo=1, hi=MAX_CUBE_SIZE)
    scale = table.number("scale", 1.0, check=lambda v: v >= 0.0, rule=">= 0", limit=MAX_COLOR)
    if peak * scale > MAX_COLOR:
        # texels are radiances: the float32-safe limit of every colour holds for them times
        # the scale (kr times a radiance then stays far below float32's largest value)
        key = "faces" if faces is not None else "map"
        named = "the faces'" if faces is not None else repr(table.raw("map"))
        raise table.error(key, f"{named}: radiance up to {peak:g}" + (
            f" times scale {scale:g} is {peak * scale:g}" if scale != 1.0 else "")
            + f", above the float32-safe limit {MAX_COLOR:g} of a radiance")
    mipmaps = table.boolean("mipmaps", False)
    table.finish()
    return Environment(table.key, env_map, faces, cube_size, scale, mipmaps)


def _reference(table: Table, render: RenderSettings) -> ReferenceOptions:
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


def _array_of_tables(root: Table, name: str, *, required: bool) -> list[Any]:
    value = root.raw(name, MISSING if required else [])
    if not isinstance(value, list):
        raise root.error(name, f"must be an array of tables ([[{name}]]), got {type_name(value)}")
    return value


# -- entry points --------------------------------------------------------------------------
def parse_scene(data: dict[str, Any], file: str, folder: Path | None, source_text: str = "") -> Scene:
    """Validate an already-parsed TOML document (``file`` names it in errors)."""
    ctx = Context(file, folder)
    root = Table(ctx, data, "")
    stem = Path(file).stem
    name = root.string("name", stem)
    if not name.strip():
        raise root.error("name", "must not be empty")
    description = root.string("description", "")
    tags = root.strings("tags", ())
    render = _render(Table(ctx, root.raw("render", {}), "render"))
    camera = _camera(Table(ctx, root.raw("camera"), "camera"))

    lights = tuple(
        _light(Table(ctx, item, f"lights[{i}]"))
        for i, item in enumerate(_array_of_tables(root, "lights", required=False))
    )
    material_tables = Table(ctx, root.raw("materials"), "materials")
    materials: dict[str, Material] = {}
    for mat_name in material_tables.data:
        material_tables.used.add(mat_name)
        materials[mat_name] = _material(
            Table(ctx, material_tables.data[mat_name], f"materials.{mat_name}"), mat_name
        )
    object_items = _array_of_tables(root, "objects", required=True)
    if not object_items:
        raise root.error("objects", "needs at least one object")
    objects = tuple(
        _object(Table(ctx, item, f"objects[{i}]"), i, materials)
        for i, item in enumerate(object_items)
    )
    environment = (
        _environment(Table(ctx, root.raw("environment"), "environment"))
        if root.has("environment")
        else None
    )
    root.used.add("environment")
    expect = read_expect(Table(ctx, root.raw("expect", {}), "expect"))
    reference = _reference(Table(ctx, root.raw("reference", {}), "reference"), render)
    root.finish()
    scene = Scene(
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
    check_exact_bounds(scene, root)
    return scene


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
    # a UTF-8 byte-order mark (Windows editors write one) is not part of the document; tomllib
    # refuses it as "Invalid statement (at line 1, column 1)", an invisible character
    text = text.removeprefix("\ufeff")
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
    """Expand files and folders (``*.toml`` inside, hidden files left out, sorted) into a list
    of scene files, each file once however often it is given (``scenes scenes/a.toml``: a.toml
    was an error of its own, "'a' is also the name of scenes/a.toml")."""
    out: list[Path] = []
    seen: set[Path] = set()
    for p in paths:
        p = Path(p)
        # hidden files are not scenes: macOS's AppleDouble "._a.toml" beside every a.toml on a
        # copied folder, editors' lock files; the shell's DIR/*.toml leaves them out too
        found = (sorted(q for q in p.glob("*.toml") if q.is_file() and not q.name.startswith("."))
                 if p.is_dir() else [p])
        for q in found:
            key = q.resolve()
            if key not in seen:
                seen.add(key)
                out.append(q)
    return out
