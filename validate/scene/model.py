"""The scene model: frozen, validated records that both renderers consume.

A ``Scene`` is built only by ``validate.scene.loader.load_scene`` (scene format v1, TOML), which
checks every value; nothing downstream re-validates. Every record carries ``key``, its dotted path
in the scene file (``lights[1]``, ``materials.gold``), so later errors can still name
``file: key``. Colours are linear RGB triples, positions and directions world-space metres,
angles degrees. See docs/scene-format.md for the normative key table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from validate.scene.lights import (  # noqa: F401  (the model's light records)
    EPS32,
    LIGHT_TYPES,
    AmbientLight,
    Color,
    DeltaLight,
    DirectionalLight,
    Light,
    PointLight,
    SpotLight,
    Vec3,
)

ReflectionModel = Literal["phong", "blinn-phong"]
TextureFilter = Literal["nearest", "bilinear", "trilinear", "anisotropic"]
TextureWrap = Literal["repeat", "mirror", "clamp"]
TextureMode = Literal["exact", "native"]
TangentFrame = Literal["mitsuba", "vertex"]
BumpDerivative = Literal["exact", "finite_difference"]
ShapeType = Literal["plane", "sphere", "cube", "mesh"]
ShadingMode = Literal["flat", "gouraud", "phong"]
ReferenceGeometry = Literal["mesh", "analytic"]
Framebuffer = Literal["f32", "f16"]
# "report": measured, shown and kept in results.json, not judged ("ignore" is its older name)
DeviationExpectation = Literal["absent", "present", "report", "ignore"]
UNJUDGED: frozenset[str] = frozenset({"report", "ignore"})

# Documented limits (docs/scene-format.md); checked before anything is allocated.
MAX_RESOLUTION = 8192
MAX_SSAA = 16
MAX_SAMPLES = 1 << 26  # width * height * ssaa^2
# Magnitudes both renderers can compute with in float32 (docs/scene-format.md, "Limits";
# docs/numerical-notes.md): squared distances of lengths up to MAX_LENGTH stay far below
# float32's 3.4e38, and a product of a colour and an irradiance overflows only next to a light.
MAX_LENGTH = 1e6  # |coordinate|, length, scale component, in metres
MIN_NEAR = 1e-6  # camera.near, metres
MIN_FOV = 1e-3  # camera.fov, degrees
MAX_COLOR = 1e15  # any colour: reflectances, intensities, irradiances, radiances
MAX_SHININESS = 1e6  # beyond, x^n is 0 for every float32 x < 1: narrower than float32 resolves
MAX_UV_SCALE = 1e3  # keeps texel indices of large textures exact in float32 (< 2^24)


@dataclass(frozen=True)
class RenderSettings:
    key: str
    width: int = 256
    height: int = 256
    ssaa: int = 1
    framebuffer: Framebuffer = "f32"


@dataclass(frozen=True)
class Camera:
    key: str
    position: Vec3
    target: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float = 45.0  # horizontal, degrees
    near: float = 0.01
    far: float = 100.0


@dataclass(frozen=True)
class Material:
    key: str
    name: str
    model: ReflectionModel = "phong"
    ka: Color = (0.0, 0.0, 0.0)
    kd: Color = (0.5, 0.5, 0.5)
    ks: Color = (0.0, 0.0, 0.0)
    shininess: float = 1.0
    normalized: bool = False
    kr: Color = (0.0, 0.0, 0.0)
    diffuse_map: Path | None = None
    normal_map: Path | None = None
    bump_map: Path | None = None
    bump_scale: float = 1.0
    texture_filter: TextureFilter = "bilinear"
    texture_wrap: TextureWrap = "repeat"
    texture_mode: TextureMode = "exact"
    tangent_frame: TangentFrame = "mitsuba"
    bump_derivative: BumpDerivative = "exact"
    two_sided: bool = False

    @property
    def has_specular(self) -> bool:
        return any(c > 0.0 for c in self.ks)

    @property
    def has_reflection(self) -> bool:
        return any(c > 0.0 for c in self.kr)

    @property
    def has_ambient(self) -> bool:
        return any(c > 0.0 for c in self.ka)

    @property
    def has_maps(self) -> bool:
        """A diffuse, normal or bump map is read (the shading then depends on the uv)."""
        return any(m is not None for m in (self.diffuse_map, self.normal_map, self.bump_map))

    @property
    def specular_norm(self) -> float:
        """S of DESIGN.md: 1/pi, or (n+2)/(2 pi) for Phong and (n+8)/(8 pi) for Blinn-Phong
        when ``normalized``."""
        n = self.shininess
        if not self.normalized:
            return 1.0 / math.pi
        if self.model == "blinn-phong":
            return (n + 8.0) / (8.0 * math.pi)
        return (n + 2.0) / (2.0 * math.pi)


@dataclass(frozen=True)
class SceneObject:
    key: str
    index: int
    shape: ShapeType
    material: str
    position: Vec3 = (0.0, 0.0, 0.0)
    rotation: Vec3 = (0.0, 0.0, 0.0)  # degrees about world X, then Y, then Z
    scale: Vec3 = (1.0, 1.0, 1.0)
    shading: ShadingMode = "phong"
    uv_scale: tuple[float, float] = (1.0, 1.0)
    radius: float = 1.0
    segments: int = 64
    rings: int = 32
    reference_geometry: ReferenceGeometry = "mesh"
    path: Path | None = None  # mesh: OBJ file

    @property
    def analytic_reference(self) -> bool:
        """Mitsuba renders this object as its analytic sphere (the raster's tessellation is
        then not the reference's geometry)."""
        return self.shape == "sphere" and self.reference_geometry == "analytic"


@dataclass(frozen=True)
class Environment:
    key: str
    map: Path | None = None  # lat-long HDR EXR
    faces: tuple[Path, ...] | None = None  # +X, -X, +Y, -Y, +Z, -Z
    cube_size: int = 256
    scale: float = 1.0
    mipmaps: bool = False


@dataclass(frozen=True)
class Measurement:
    """A bound's measured basis (``[expect.measured]``): the error it was set from, when and
    where (provenance: device, command, commit). Bounds with no model of their error carry one;
    the report shows it beside the current error."""

    key: str
    rel_mae: float | None
    max_rel: float | None
    date: str  # ISO date, YYYY-MM-DD
    provenance: str


@dataclass(frozen=True)
class Expectation:
    """Per-scene acceptance: bounds on the interior error and the expected deviations.

    ``rel_mae`` / ``max_rel`` of None mean the suite's default for the scene's kind
    (``validate.judge.tolerances.default_tolerance``). ``shadow`` and ``ambient_occlusion`` state whether
    Mitsuba's shadowed / occluded passes are expected to differ from the unshadowed model;
    ``parallax`` whether Mitsuba's path-traced reflection (nearby geometry occluding or reflected)
    is expected to differ from the environment-at-infinity reflection.
    ``detect_bias``: a stochastic pass's reference must be converged enough that its noise-aware
    test detects a global relative bias this large (``validate.judge.noise``), else "too noisy".
    """

    key: str
    rel_mae: float | None = None
    max_rel: float | None = None
    # "report" by default: the raster model has no shadows, no ambient occlusion and no
    # parallax (DESIGN.md), so a scene's own concave model, or a lone tessellated sphere under
    # an ambient light (its facets occlude their neighbours' shading hemispheres), must not fail
    # over a term the raster is documented not to have (docs/scene-format.md)
    shadow: DeviationExpectation = "report"
    ambient_occlusion: DeviationExpectation = "report"
    note: str = ""
    detect_bias: float = 0.01  # stochastic passes: relative global bias the test must detect
    parallax: DeviationExpectation = "report"
    background_rel_mae: float | None = None  # None: rel_mae applies to the background too
    background_max_rel: float | None = None
    # the stated bounds' basis: ``derivation`` (a model of the error, required where an exact
    # scene raises its bounds), ``measured`` (the measurement they were set from)
    derivation: str = ""
    measured: Measurement | None = None
    judged_fraction: float | None = None  # the judged-pixel floor (None: the class default)
    judged_fraction_why: str = ""  # required with judged_fraction


@dataclass(frozen=True)
class ReferenceOptions:
    """How the Mitsuba side renders the scene's stochastic passes."""

    key: str
    spp: int = 256  # samples per pixel of stochastic passes (ambient occlusion)
    seed: int = 0
    # N: the light and ambient passes take (ssaa * N)^2 jittered stratified samples per pixel
    # (a box-filtered pixel integral) instead of the raster's k x k grid; 1 = the exact grid.
    # The ground truth of filters Mitsuba lacks (trilinear, anisotropic, native 8-bit).
    supersample: int = 1


@dataclass(frozen=True)
class Scene:
    file: str  # display name of the scene file, used in messages
    path: Path | None  # absolute path of the scene file, None for in-memory scenes
    name: str
    render: RenderSettings
    camera: Camera
    lights: tuple[Light, ...]
    materials: dict[str, Material]
    objects: tuple[SceneObject, ...]
    description: str = ""
    tags: tuple[str, ...] = ()
    environment: Environment | None = None
    expect: Expectation = field(default_factory=lambda: Expectation(key="expect"))
    reference: ReferenceOptions = field(default_factory=lambda: ReferenceOptions(key="reference"))
    source_text: str = ""

    def where(self, key: str) -> str:
        """``file: key`` for messages about a value of this scene."""
        return f"{self.file}: {key}"

    def material_of(self, obj: SceneObject) -> Material:
        return self.materials[obj.material]

    @property
    def delta_lights(self) -> tuple[DeltaLight, ...]:
        return tuple(light for light in self.lights  # type: ignore[misc]
                     if LIGHT_TYPES[light.type].delta)

    @property
    def ambient_radiance(self) -> Color:
        """Sum of all ambient lights' radiance (several ambient lights add up)."""
        total = [0.0, 0.0, 0.0]
        for light in self.lights:
            if not LIGHT_TYPES[light.type].delta:
                assert isinstance(light, AmbientLight)
                for c in range(3):
                    total[c] += light.radiance[c]
        return (total[0], total[1], total[2])

    @property
    def has_ambient(self) -> bool:
        return any(not LIGHT_TYPES[light.type].delta for light in self.lights)

    @property
    def max_shininess(self) -> float:
        """Largest shininess of a material with a specular term (0 when none has one)."""
        values = [
            self.material_of(o).shininess for o in self.objects if self.material_of(o).has_specular
        ]
        return max(values, default=0.0)
