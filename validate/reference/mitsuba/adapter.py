"""The Mitsuba adapter: one scene pass -> a Mitsuba scene dict -> a reference image.

This module holds the only table translating the scene model's names into Mitsuba's. It
never imports rt_shading. Geometry is the same triangle mesh as the raster's (world-space
positions, normals and uvs computed by ``validate.scene.shapes``) unless an object asks for
``reference_geometry = "analytic"``.

Pixel sampling matches the raster exactly: ``stratified`` with ``jitter = false`` and
``sample_count = k*k`` puts every sample at ((a + .5)/k, (b + .5)/k) in its pixel, and the
``box`` filter makes each pixel the plain mean of its samples. Stochastic passes (ambient
occlusion) use the ``independent`` sampler with ``scene.reference.spp`` samples, rendered through
``validate.reference.mitsuba.moments`` so that they carry a per-pixel RGB variance.

Environment passes use an ``envmap`` of the scene's lat-long map (for six faces, the faces
resampled to lat-long by ``validate.scene.environments``), ``scale`` as the environment's:
- ``reflection``: ``rt_unshadowed`` with every object a ``conductor`` (material none,
  specular_reflectance = kr): one deterministic mirror sample looked up in the envmap without
  visibility, i.e. exactly kr * env(R), the environment at infinity;
- ``background``: ``path`` with max_depth 1 (only directly visible emitters): camera rays that
  miss see the envmap, rays that hit an object get 0;
- ``parallax`` (deviation of ``reflection``): ``path`` with PARALLAX_MAX_DEPTH, no Russian
  roulette and hidden emitters at depth 0, the same conductors: mirrors now see nearby geometry
  (black where a non-reflective object occludes the environment, its mirror image where it is a
  mirror). All BSDFs are delta, so the pass is deterministic.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from validate.errors import MitsubaError
from validate.reference.mitsuba import moments, textures, variants
from validate.scene import environments, shapes
from validate.scene.model import (
    AmbientLight,
    DirectionalLight,
    Environment,
    Light,
    Material,
    PointLight,
    Scene,
    SceneObject,
    SpotLight,
)
from validate.scene.passes import PassSpec, deviation_passes, model_passes


@dataclass
class ReferenceImage:
    """One reference pass.

    rgb          : (H, W, 3) float32 linear radiance, row 0 = top
    variance     : (H, W, 3) float32 variance of each pixel's mean (linear RGB, per channel),
                   None for deterministic passes (``validate.reference.mitsuba.moments``)
    noise_sample : (H, W, 3) float32, an independent draw of the reference's own error
                   (distributed like rgb - truth, uncorrelated with rgb), None when deterministic
    """

    rgb: np.ndarray
    variance: np.ndarray | None
    time_s: float
    spp: int
    seed: int
    stochastic: bool
    meta: dict[str, Any] = field(default_factory=dict)
    noise_sample: np.ndarray | None = None


COVERAGE_ID_SCALE = 4096.0  # object ids up to 4095 in the coverage pass


def _mi() -> Any:
    import mitsuba as mi

    return mi


# -- sensor ------------------------------------------------------------------------------
def camera_to_world(scene: Scene) -> np.ndarray:
    """Mitsuba's ``look_at(position, target, up)`` computed in float64 (4x4, columns left,
    up', forward, position). Mitsuba's own look_at runs in the variant's float32: with an up
    vector close to the view direction (legal down to an angle of about 4.5e-5 rad, the
    loader's limit) cross(up, dir) loses most of its digits and the camera rolls (7e-4 rad at
    5e-5 rad, a fifth of a pixel at the edge of a 256 pixel image), where the raster's float64
    basis (rt_shading.cameras.camera_basis) is right. Rounding this matrix to float32 moves no
    entry by more than an ulp."""
    cam = scene.camera
    origin = np.asarray(cam.position, np.float64)
    forward = np.asarray(cam.target, np.float64) - origin
    forward /= np.linalg.norm(forward)
    left = np.cross(np.asarray(cam.up, np.float64), forward)
    left /= np.linalg.norm(left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, np.cross(forward, left), forward, origin
    return m


def sensor_dict(scene: Scene, sampler: dict[str, Any]) -> dict[str, Any]:
    mi = _mi()
    cam = scene.camera
    return {
        "type": "perspective",
        "fov": cam.fov,
        "fov_axis": "x",
        "near_clip": cam.near,
        "far_clip": cam.far,
        "to_world": mi.ScalarTransform4f(camera_to_world(scene).tolist()),
        "film": {
            "type": "hdrfilm",
            "width": scene.render.width,
            "height": scene.render.height,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
            "component_format": "float32",
        },
        "sampler": sampler,
    }


def stratified_sampler(scene: Scene) -> dict[str, Any]:
    """The raster's k x k ordered grid per pixel; with ``[reference] supersample = N`` instead
    (k N)^2 JITTERED strata: an unbiased estimate of each pixel's box integral, where an ordered
    grid would alias on the texture frequencies a supersampled reference exists to resolve."""
    n = scene.render.ssaa * scene.reference.supersample
    return {"type": "stratified", "sample_count": n * n,
            "jitter": scene.reference.supersample > 1, "seed": scene.reference.seed}


def independent_sampler(spp: int, seed: int) -> dict[str, Any]:
    return {"type": "independent", "sample_count": spp, "seed": seed}


# -- emitters ----------------------------------------------------------------------------
def _rgb(c: tuple[float, float, float]) -> dict[str, Any]:
    return {"type": "rgb", "value": [float(v) for v in c]}


def _up_not_parallel(axis: np.ndarray) -> list[float]:
    """A world axis far from ``axis`` (look_at with a parallel up gives NaN and a black pass)."""
    candidates = np.eye(3)
    return candidates[int(np.argmin(np.abs(candidates @ axis)))].tolist()


def _point(light: PointLight) -> dict[str, Any]:
    return {"type": "point", "position": list(light.position),
            "intensity": _rgb(light.intensity)}


def _spot(light: SpotLight) -> dict[str, Any]:
    axis = np.subtract(light.target, light.position).astype(np.float64)
    axis /= np.linalg.norm(axis)
    return {
        "type": "spot",
        "to_world": _mi().ScalarTransform4f().look_at(
            origin=list(light.position), target=list(light.target), up=_up_not_parallel(axis)
        ),
        "intensity": _rgb(light.intensity),
        "cutoff_angle": light.cutoff_angle,
        "beam_width": light.beam_width,
    }


def _directional(light: DirectionalLight) -> dict[str, Any]:
    return {"type": "directional", "direction": list(light.direction),
            "irradiance": _rgb(light.irradiance)}


def _ambient(light: AmbientLight) -> dict[str, Any]:
    return {"type": "constant", "radiance": _rgb(light.radiance)}


# The Mitsuba emitter of each light type of ``validate.scene.lights.LIGHT_TYPES``
EMITTERS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "point": _point,
    "spot": _spot,
    "directional": _directional,
    "ambient": _ambient,
}


def emitter_dict(light: Light) -> dict[str, Any]:
    make = EMITTERS.get(light.type)
    if make is None:
        raise MitsubaError(f"no Mitsuba emitter for {light!r}")
    return make(light)


# -- materials ---------------------------------------------------------------------------
def _wrap_two_sided(bsdf: dict[str, Any], material: Material) -> dict[str, Any]:
    return {"type": "twosided", "bsdf": bsdf} if material.two_sided else bsdf


def model_bsdf(material: Material, obj: SceneObject) -> dict[str, Any]:
    """The BSDF of the light passes: built-in ``diffuse`` for pure Lambert, else ``rt_phong``;
    inside the material's normal or bump map (``validate.reference.mitsuba.textures``)."""
    kd, kd_mean = textures.diffuse_reflectance(material, obj)
    if not material.has_specular:
        bsdf: dict[str, Any] = {"type": "diffuse", "reflectance": kd}
    else:
        bsdf = {
            "type": "rt_phong",
            "kd": kd,
            "kd_mean": kd_mean,
            "ks": _mi().ScalarColor3f(*material.ks),
            "shininess": float(material.shininess),
            "specular_norm": float(material.specular_norm),
            "model": material.model,
        }
    return _wrap_two_sided(textures.perturbed(bsdf, material, obj), material)


def ambient_bsdf(material: Material, obj: SceneObject, *, occlusion: bool = False
                 ) -> dict[str, Any]:
    """ka * La is a Lambertian of reflectance ka under a constant emitter of radiance La.

    Under a normal or bump map the model pass uses ``rt_ambient`` instead of ``diffuse``: its
    one BSDF sample is the perturbed normal itself with weight ka, so ``rt_unshadowed`` gets
    exactly ka * La where the viewer is above the perturbed normal (a cosine-sampled direction
    could fall below the unperturbed surface, which the wrappers reject). The occlusion pass
    (``occlusion = True``) needs the real cosine lobe and keeps ``diffuse``.
    """
    reflectance = textures.constant_reflectance(material.ka)
    if textures.is_perturbed(material) and not occlusion:
        bsdf: dict[str, Any] = {"type": "rt_ambient", "reflectance": reflectance}
    else:
        bsdf = {"type": "diffuse", "reflectance": reflectance}
    return _wrap_two_sided(textures.perturbed(bsdf, material, obj), material)


def reflection_bsdf(material: Material, obj: SceneObject) -> dict[str, Any]:
    """kr * env(R) is a perfect mirror (Fresnel 1) of reflectance kr (kr = 0 is black), inside
    the material's normal or bump map: R about the perturbed normal, kept only above the
    unperturbed one too (the wrappers' double cutoff; the raster does the same)."""
    bsdf = {"type": "conductor", "material": "none", "specular_reflectance":
            textures.constant_reflectance(material.kr)}
    return _wrap_two_sided(textures.perturbed(bsdf, material, obj), material)


# -- environments ------------------------------------------------------------------------
PARALLAX_MAX_DEPTH = 8  # camera ray + up to 6 mirror-to-mirror bounces + the escaping ray


def envmap_dict(env: Environment) -> dict[str, Any]:
    """The scene's environment as Mitsuba's ``envmap`` (identity to_world: DESIGN.md's
    orientation is Mitsuba's)."""
    mi = _mi()
    # a writable copy: nanobind refuses read-only arrays (the asset cache freezes its arrays)
    data = np.array(environments.environment_latlong(env), dtype=np.float32, order="C")
    return {"type": "envmap", "bitmap": mi.Bitmap(data), "scale": float(env.scale)}


# -- shapes ------------------------------------------------------------------------------
def mesh_shape(mesh: shapes.TriangleMesh, bsdf: Any, name: str) -> Any:
    """A Mitsuba mesh with exactly these world-space positions, normals and uvs."""
    mi = _mi()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf) if isinstance(bsdf, dict) else bsdf
    m = mi.Mesh(name, mesh.positions.shape[0], mesh.indices.shape[0], props=props,
                has_vertex_normals=True, has_vertex_texcoords=True)
    params = mi.traverse(m)
    # Each buffer's own type: a JIT array in llvm/cuda variants, a dynamic CPU array in scalar
    for name, data, dtype in (("vertex_positions", mesh.positions, np.float32),
                              ("vertex_normals", mesh.normals, np.float32),
                              ("vertex_texcoords", mesh.uvs, np.float32),
                              ("faces", mesh.indices, np.uint32)):
        params[name] = type(params[name])(np.ravel(data).astype(dtype))
    params.update()
    return m


# Mitsuba's hit point on a triangle much larger than its distance from the camera errs by
# up to ~1e3 eps32 times the triangle's size (its float32 solve for the hit; a probe measured
# 2.7 cm at 2 m from the camera on a plane 1000 m long, the raster's own point within 2e-5 of
# the analytic one), where the raster's interpolation errs by a few eps32 times the coordinates.
# The reference's mesh is therefore subdivided, every triangle into 4 at its edges' midpoints,
# level after level, until no edge is longer than REFINE_EDGE times the camera's distance to
# its target: the same surface, normals and uvs interpolated linearly as before (a midpoint's
# values are its edge's mean, so a child interpolates exactly what its parent did), positions
# rounded once to float32. Measured (tests/test_reference_refinement.py): a cube stretched
# 100 x along z 2.5 m from the camera, rel_mae 2.6e-5 and max_rel 2.9e-4 (an exact scene's
# fail) as 12 triangles, 2.4e-6 refined; of the shipped scenes, hard_point_light_close (a light
# 0.1 mm above a 1 m plane seen from 7 mm) went from rel_mae 7.5e-5 to 8.5e-6, the two others
# refined (checker_horizon_minification, env_grazing_mirror) did not move.
REFINE_EDGE = 4.0
MAX_REFINED_TRIANGLES = 2**22  # a level that would pass this is not taken


def refine_length(scene: Scene) -> float:
    """The longest edge the reference's meshes keep (``REFINE_EDGE`` x the camera's distance
    to what it looks at, ``shapes.view_point``: its target, or a nearer object's position; inf
    when that is not a positive finite length)."""
    d = float(np.linalg.norm(shapes.view_point(scene) - np.asarray(scene.camera.position)))
    return REFINE_EDGE * d if d > 0.0 and np.isfinite(d) else float("inf")


def refinement_level(mesh: shapes.TriangleMesh, max_edge: float) -> int:
    """How many times ``subdivide`` halves the edges so that none is longer than ``max_edge``
    (fewer where the triangle count would pass MAX_REFINED_TRIANGLES)."""
    if mesh.indices.shape[0] == 0 or not np.isfinite(max_edge):
        return 0
    p = mesh.positions.astype(np.float64)[mesh.indices.astype(np.int64)]
    longest = float(np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=-1)))
    if not longest > max_edge:
        return 0
    level = int(np.ceil(np.log2(longest / max_edge)))
    while level > 0 and mesh.indices.shape[0] * 4**level > MAX_REFINED_TRIANGLES:
        level -= 1
    return level


def subdivide(mesh: shapes.TriangleMesh, levels: int) -> shapes.TriangleMesh:
    """``mesh`` with each triangle split into 4^levels, children in their parent's order
    (triangle i's children are i * 4^levels .. (i + 1) * 4^levels - 1), winding kept."""
    p = mesh.positions.astype(np.float64)
    n = mesh.normals.astype(np.float64)
    uv = mesh.uvs.astype(np.float64)
    t = mesh.indices.astype(np.int64)
    for _ in range(levels):
        edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        unique, inverse = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True)
        mid = len(p) + inverse.reshape(3, -1)  # the midpoint of edge ab, bc, ca per triangle
        a, b = unique[:, 0], unique[:, 1]
        p = np.concatenate([p, 0.5 * (p[a] + p[b])])  # in float64: the same from either side
        n = np.concatenate([n, 0.5 * (n[a] + n[b])])
        uv = np.concatenate([uv, 0.5 * (uv[a] + uv[b])])
        ab, bc, ca = mid
        v0, v1, v2 = t[:, 0], t[:, 1], t[:, 2]
        t = np.stack([np.stack([v0, ab, ca], 1), np.stack([ab, v1, bc], 1),
                      np.stack([ca, bc, v2], 1), np.stack([ab, bc, ca], 1)], axis=1).reshape(-1, 3)
    return shapes.TriangleMesh(p.astype(np.float32), n.astype(np.float32),
                               uv.astype(np.float32), t.astype(np.uint32))


def object_levels(scene: Scene) -> dict[int, int]:
    """Per object index, the ``refinement_level`` the reference's mesh of it takes (0 for an
    analytic sphere); ``scene`` camera-relative, as the passes draw it."""
    max_edge = refine_length(scene)
    return {obj.index: 0 if obj.analytic_reference else refinement_level(
        shapes.to_world(shapes.object_mesh(obj), shapes.world_from_object(obj)), max_edge)
        for obj in scene.objects}


def object_shape(obj: SceneObject, bsdf: dict[str, Any], max_edge: float = float("inf")) -> Any:
    """The Mitsuba shape of ``obj`` with ``bsdf``, its mesh subdivided until no edge is longer
    than ``max_edge`` (``refine_length`` of the scene; ``subdivide``)."""
    mi = _mi()
    world_from_object = shapes.world_from_object(obj)
    if obj.analytic_reference:
        # Mitsuba's sphere has its poles on local +-Z; rotating it -90 degrees about X puts them
        # on +-Y with the uv layout of DESIGN.md.
        m = world_from_object @ np.diag([obj.radius, obj.radius, obj.radius, 1.0])
        m = m @ np.block([[shapes.rotation_x(-90.0), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
        sphere = {"type": "sphere", "to_world": mi.ScalarTransform4f(m.tolist()), "bsdf": bsdf}
        if np.linalg.det(m[:3, :3]) < 0.0:
            # a mirroring scale (scale = [-1, 1, 1], uniform in magnitude): Mitsuba's sphere
            # turns its normals inward under a to_world of negative determinant, where the
            # raster's mirrored mesh keeps them outward (every pixel disagreed on the side)
            sphere["flip_normals"] = True
        return sphere
    mesh = shapes.to_world(shapes.object_mesh(obj), world_from_object)
    levels = refinement_level(mesh, max_edge)
    if levels:
        mesh = subdivide(mesh, levels)
    return mesh_shape(mesh, bsdf, f"object_{obj.index}")


# -- passes ------------------------------------------------------------------------------
def scene_dict(scene: Scene, spec: PassSpec, *, spp: int | None = None,
               seed: int | None = None) -> tuple[dict[str, Any], int, int, bool]:
    """(Mitsuba scene dict, spp, seed, stochastic) for one pass, camera-relative (the scene
    moved so that the camera is near the origin, as the raster draws it:
    ``validate.scene.shapes.camera_relative``)."""
    scene = shapes.camera_relative(scene)
    max_edge = refine_length(scene)
    k2 = scene.render.ssaa**2
    seed = scene.reference.seed if seed is None else seed
    stochastic = spec.info.stochastic
    if stochastic:
        spp = spp or scene.reference.spp
        sampler = independent_sampler(spp, seed)
    else:
        spp = k2 * scene.reference.supersample**2
        sampler = stratified_sampler(scene)
        stochastic = scene.reference.supersample > 1 and spec.kind != "coverage"
    d: dict[str, Any] = {"type": "scene", "sensor": sensor_dict(scene, sampler)}
    if spec.kind in ("delta", "shadow"):
        assert spec.light_index is not None
        d["light"] = emitter_dict(scene.lights[spec.light_index])
        d["integrator"] = (
            {"type": "rt_unshadowed"}
            if spec.kind == "delta"
            else {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}
        )
        for obj in scene.objects:
            d[f"object_{obj.index}"] = object_shape(
                obj, model_bsdf(scene.material_of(obj), obj), max_edge)
    elif spec.kind in ("ambient", "ambient_occlusion"):
        d["light"] = {"type": "constant", "radiance": _rgb(scene.ambient_radiance)}
        d["integrator"] = (
            {"type": "rt_unshadowed"}
            if spec.kind == "ambient"
            else {"type": "direct", "emitter_samples": 0, "bsdf_samples": 1, "hide_emitters": True}
        )
        for obj in scene.objects:
            d[f"object_{obj.index}"] = object_shape(obj, ambient_bsdf(
                scene.material_of(obj), obj, occlusion=spec.kind == "ambient_occlusion"), max_edge)
    elif spec.kind in ("reflection", "parallax", "background"):
        if scene.environment is None:
            raise MitsubaError(f"{scene.file}: pass {spec.name} needs an environment")
        d["environment"] = envmap_dict(scene.environment)
        if spec.kind == "background":
            d["integrator"] = {"type": "path", "max_depth": 1}
            black = {"type": "diffuse", "reflectance": _rgb((0.0, 0.0, 0.0))}
            for obj in scene.objects:
                d[f"object_{obj.index}"] = object_shape(obj, black, max_edge)
        else:
            d["integrator"] = (
                {"type": "rt_unshadowed"}
                if spec.kind == "reflection"
                else {"type": "path", "max_depth": PARALLAX_MAX_DEPTH,
                      "rr_depth": PARALLAX_MAX_DEPTH, "hide_emitters": True}
            )
            for obj in scene.objects:
                d[f"object_{obj.index}"] = object_shape(
                    obj, reflection_bsdf(scene.material_of(obj), obj), max_edge)
    elif spec.kind == "coverage":
        # One sample at the centre of each of the k x k sub-pixels: the stratified grid's points
        k = scene.render.ssaa
        spp = 1
        d["sensor"]["film"]["width"] = scene.render.width * k
        d["sensor"]["film"]["height"] = scene.render.height * k
        d["sensor"]["sampler"] = {"type": "stratified", "sample_count": 1, "jitter": False}
        # Each object's id (index + 1) / ID_SCALE is the "albedo" of its diffuse BSDF (exact in
        # float32, and a valid reflectance <= 1); depth > 0 marks hits.
        d["integrator"] = {"type": "aov",
                           "aovs": "id:albedo,t:depth,gn:geo_normal,p:position,pi:prim_index"}
        for obj in scene.objects:
            albedo = (obj.index + 1.0) / COVERAGE_ID_SCALE
            d[f"object_{obj.index}"] = object_shape(
                obj, {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}},
                max_edge)
    else:
        raise MitsubaError(f"unknown pass kind {spec.kind!r}")
    return d, spp, seed, stochastic


def _coverage(scene: Scene, aov: np.ndarray) -> np.ndarray:
    """(kH, kW, 3) float32 per sample: [object index + 1 (0: nothing), 1 if the hit triangle is
    seen from its back side (geometric normal away from the camera), the index of the hit
    triangle in the object's mesh (exact in float32 below 2^24 triangles; 0 for an analytic
    shape; -1: nothing)]."""
    hit = aov[..., 3] > 0.0
    ids = np.where(hit, np.rint(aov[..., 0] * COVERAGE_ID_SCALE), 0.0)
    # the positions are camera-relative (scene_dict)
    moved = shapes.camera_relative(scene)
    camera = moved.camera.position
    to_camera = np.asarray(camera, np.float64) - aov[..., 7:10]
    back = hit & (np.einsum("...i,...i->...", aov[..., 4:7].astype(np.float64), to_camera) < 0)
    primitive = np.where(hit, np.rint(aov[..., 10]), -1.0)
    # the triangle of the object's own mesh: a subdivided mesh's child i * 4^k + j is of i
    levels = object_levels(moved)
    divisor = np.ones_like(primitive)
    for index, level in levels.items():
        divisor[ids == index + 1] = 4.0**level
    primitive = np.where(hit, np.floor(primitive / divisor), -1.0)
    return np.stack([ids, back.astype(np.float64), primitive], axis=-1).astype(np.float32)


def render_pass(
    scene: Scene,
    spec: PassSpec,
    *,
    variant: str | None = None,
    spp: int | None = None,
    seed: int | None = None,
) -> ReferenceImage:
    """Render one pass of ``scene`` with Mitsuba (the variant is chosen and probed once)."""
    choice = variants.activate(variant)
    mi = _mi()
    start = time.perf_counter()
    d, spp_used, seed_used, stochastic = scene_dict(scene, spec, spp=spp, seed=seed)
    variance: np.ndarray | None = None
    noise_sample: np.ndarray | None = None
    try:
        if stochastic and spp_used >= 2:
            # per-pixel RGB variance from two independent halves (validate.reference.mitsuba.moments)
            estimate = moments.render_with_variance(d, spp_used, seed_used)
            rgb, variance, noise_sample = (estimate.rgb, estimate.variance,
                                           estimate.noise_sample)
            spp_used = estimate.spp  # the count the sampler took, not the one asked for
        else:
            mi_scene = mi.load_dict(d)
            image = np.array(mi.render(mi_scene, spp=spp_used, seed=seed_used),
                             dtype=np.float32)
            if spec.kind == "coverage":
                rgb = _coverage(scene, image)
            else:
                rgb = image[..., :3]
    except RuntimeError as err:
        raise MitsubaError(f"{scene.file}: pass {spec.name}: Mitsuba failed: {err}") from None
    elapsed = time.perf_counter() - start
    return ReferenceImage(
        rgb=np.ascontiguousarray(rgb),
        variance=variance,
        noise_sample=noise_sample,
        time_s=elapsed,
        spp=spp_used,
        seed=seed_used,
        stochastic=stochastic,
        meta={
            "variant": choice.variant,
            "llvm_version": choice.llvm_version,
            "reference_target": choice.target_label,
            "integrator": d["integrator"]["type"],
            "sampler": d["sensor"]["sampler"]["type"],
            "supersample": scene.reference.supersample,
            "pass": spec.name,
            "variance": "rgb moments, two independent halves" if variance is not None else None,
        },
    )


# -- several passes in one launch (validate.reference.mitsuba.aov_passes) ----------------
BATCHABLE_KINDS = ("delta", "shadow", "ambient", "reflection", "background", "parallax")


def batchable(scene: Scene, spec: PassSpec, spp: int | None = None) -> bool:
    """Whether ``spec`` can share a launch with the scene's other deterministic passes: a
    deterministic kind, no spp override, no supersampling (a supersampled pass is stochastic)."""
    return (spec.kind in BATCHABLE_KINDS and spp is None and not spec.info.stochastic
            and scene.reference.supersample == 1)


def batch_specs(scene: Scene) -> list[PassSpec]:
    """The passes of ``scene`` that a shared launch renders: its batchable model and deviation
    passes (what ``validate run`` asks for), in that order."""
    return [s for s in (*model_passes(scene), *deviation_passes(scene)) if batchable(scene, s)]


def shares_launches(variant: str | None = None) -> bool:
    """Shared launches need a JIT variant (a Python integrator in a scalar variant runs per
    sample; there each pass keeps its own launch)."""
    return variants.activate(variant).variant.startswith(("llvm_", "cuda_"))


def render_passes(scene: Scene, specs: list[PassSpec], *, variant: str | None = None
                  ) -> dict[str, ReferenceImage]:
    """Render ``specs`` (all ``batchable``): pass name -> image, in as few Mitsuba launches as
    the film allows (``aov_passes.MAX_PASSES_PER_LAUNCH`` passes each); one launch per pass
    where the variant cannot share them (``shares_launches``)."""
    bad = [s.name for s in specs if not batchable(scene, s)]
    if bad:
        raise MitsubaError(f"{scene.file}: passes {bad} cannot share a launch")
    if not shares_launches(variant):
        return {s.name: render_pass(scene, s, variant=variant) for s in specs}
    from validate.reference.mitsuba import aov_passes

    out: dict[str, ReferenceImage] = {}
    step = aov_passes.MAX_PASSES_PER_LAUNCH
    for i in range(0, len(specs), step):
        chunk = specs[i:i + step]
        try:
            out.update(aov_passes.render_launch(scene, chunk, variant=variant))
            continue
        except aov_passes.NotShareable:
            pass  # (rendering inside the handler, with the refused launch alive, fails)
        out.update({s.name: render_pass(scene, s, variant=variant) for s in chunk})
    return out
