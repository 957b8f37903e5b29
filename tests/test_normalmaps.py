"""Tangent-space normal mapping and bump mapping: the tangent frames, closed-form renders on both
renderers (Mitsuba's frame: red along +u, green toward decreasing v; flip_invalid_normals; the
double cutoff; two-sided; the ambient term), and injected mistakes that must be detected.

Tolerances are named after their cause: FLOAT32 for single-precision rendering round-off;
DETECTION is the factor by which an injected mistake must raise the error.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rt_shading import normalmaps
from validate.judge import metrics
from validate.scene import imageio, shapes
from validate.scene.loader import load_scene
from validate.scene.model import Scene

ROOT = Path(__file__).resolve().parent.parent
# relative: the shading frame (dp_du's projection and normalisation, n x s: ~10 roundings),
# the decoded texel (2c - 1: 2), the perturbed normal's normalisation (2) and the model's ~20
# operations (tests/oracle.FLOAT32), each frame vector's error reaching the result through a
# cosine: 34 + 3 * 14 < 168 eps = 1e-5
FLOAT32 = 1e-5
DETECTION = 10.0


def _encode(m: np.ndarray) -> np.ndarray:
    """A unit tangent-space normal -> its RGB8 texel, round(255 (m + 1) / 2)."""
    return np.clip(np.rint(255.0 * (np.asarray(m) + 1.0) / 2.0), 0, 255).astype(np.uint8)


def _constant_map(tmp_path: Path, texel: np.ndarray, name: str = "n.png") -> str:
    imageio.write_png(tmp_path / name, np.tile(np.asarray(texel, np.uint8), (2, 2, 1)))
    return name


SCENE = """
[render]
width = 24
height = 24
[camera]
position = {camera}
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov = 30.0
[[lights]]
type = "directional"
direction = {direction}
irradiance = 3.14159265
[materials.m]
kd = 1.0
two_sided = {two_sided}
{maps}
[[objects]]
shape = "plane"
material = "m"
scale = 4.0
"""


def _scene(tmp_path: Path, maps: str, direction: tuple[float, float, float],
           camera: tuple[float, float, float] = (0.0, 2.0, 0.0), two_sided: bool = False,
           extra: str = "", name: str = "scene.toml") -> Scene:
    text = SCENE.format(camera=[float(c) for c in camera],
                        direction=[float(c) for c in direction], maps=maps,
                        two_sided=str(two_sided).lower())
    path = tmp_path / name
    path.write_text(textwrap.dedent(text) + extra)
    return load_scene(path)


def _render_both(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    image = rt_shading.render(scene)
    mitsuba = sum(render_pass(scene, p).rgb.astype(np.float64) for p in model_passes(scene))
    return image.rgb.astype(np.float64), np.asarray(mitsuba), image.interior


def _lambert(n: np.ndarray, direction: tuple[float, float, float], base=(0.0, 1.0, 0.0)
             ) -> float:
    """kd / pi * E * max(n.l, 0) with kd = 1, E = pi, and the double cutoff n_base.l > 0."""
    to_light = -np.asarray(direction, np.float64)
    to_light /= np.linalg.norm(to_light)
    if np.dot(base, to_light) <= 0.0:
        return 0.0
    return max(float(np.dot(n / np.linalg.norm(n), to_light)), 0.0)


def _decoded(texel: np.ndarray) -> np.ndarray:
    return 2.0 * np.asarray(texel, np.float64) / 255.0 - 1.0


# On the plane (normal +Y, u = x + 0.5, v = z + 0.5): s = dp_du = +X, t = n x s = -Z.
S, T, N = np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])


# -- tangent frames on the CPU ---------------------------------------------------------------
@pytest.mark.parametrize("mesh", [shapes.plane(), shapes.sphere(1.0, 24, 12), shapes.cube()],
                         ids=["plane", "sphere", "cube"])
def test_tangents_are_unit_orthogonal_to_normals_and_along_plus_u(mesh) -> None:  # type: ignore[no-untyped-def]
    frames = normalmaps.triangle_frames(mesh)
    tangents = normalmaps.vertex_tangents(mesh, frames)
    n = mesh.normals.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), 1.0, atol=1e-12)
    # float32 vertex normals are unit length only to ~1e-7, which Gram-Schmidt inherits
    assert np.abs(np.einsum("ij,ij->i", tangents, n)).max() < 1e-6
    # along +u: positive against the dp_du of every triangle using the vertex
    for corner in range(3):
        dots = np.einsum("ij,ij->i", tangents[mesh.indices[:, corner]], frames.dp_du)
        assert dots.min() > 0.0
    # the triangle frames reproduce each triangle's affine uv map
    p = mesh.positions.astype(np.float64)[mesh.indices]
    uv = mesh.uvs.astype(np.float64)[mesh.indices]
    for a, b in ((0, 1), (0, 2)):
        duv = uv[:, b] - uv[:, a]
        predicted = frames.dp_du * duv[:, :1] + frames.dp_dv * duv[:, 1:]
        np.testing.assert_allclose(predicted, p[:, b] - p[:, a], atol=1e-6)


def test_plane_and_sphere_tangents_in_closed_form() -> None:
    plane = normalmaps.vertex_tangents(shapes.plane())
    np.testing.assert_allclose(plane, np.tile(S, (4, 1)), atol=1e-12)
    sphere = shapes.sphere(1.0, 32, 16)
    tangents = normalmaps.vertex_tangents(sphere)
    # u = atan2(-z, x) / 2 pi grows from +X toward -Z: the tangent at (1, 0, 0) is -Z
    at = np.nonzero(np.all(np.abs(sphere.positions - [1.0, 0.0, 0.0]) < 1e-6, axis=1))[0]
    assert len(at) == 2  # the seam's two copies
    for i in at:
        np.testing.assert_allclose(tangents[i], [0.0, 0.0, -1.0], atol=1e-12)


def test_flat_texel_decodes_within_half_a_degree_of_the_normal() -> None:
    m = normalmaps.decode_normal(np.array([128, 128, 255]))
    angle = math.degrees(math.acos(m[2]))
    assert angle < 0.5, f"(128, 128, 255) decodes {angle:.3f} degrees from +N"


# -- closed-form renders on both renderers ---------------------------------------------------
@pytest.mark.parametrize(("tilt", "axis"), [((0.5, 0.0), S), ((0.0, 0.5), T)],
                         ids=["red-along-plus-u", "green-toward-decreasing-v"])
@pytest.mark.parametrize("light_side", [1.0, -1.0], ids=["lit-side", "far-side"])
def test_tilted_normal_map_in_closed_form(tmp_path: Path, gl_context, mitsuba_variant,
                                          tilt, axis, light_side) -> None:  # type: ignore[no-untyped-def]
    """A constant normal tilted 30 degrees toward +s (red) or +t (green) shades the plane as
    a Lambertian of normal m.x s + m.y t + m.z n, on both renderers."""
    m = np.array([tilt[0], tilt[1], math.sqrt(1.0 - tilt[0] ** 2 - tilt[1] ** 2)])
    texel = _encode(m)
    direction = tuple(-(light_side * axis * 0.8 + N))
    scene = _scene(tmp_path, f"normal_map = '{_constant_map(tmp_path, texel)}'", direction)
    raster, mitsuba, interior = _render_both(scene)
    c = _decoded(texel)
    expected = _lambert(c[0] * S + c[1] * T + c[2] * N, direction)
    assert expected > 0.05
    for name, image in (("raster", raster), ("mitsuba", mitsuba)):
        got = image[interior]
        np.testing.assert_allclose(got, expected, rtol=FLOAT32,
                                   err_msg=f"{name}: expected {expected:.6f}")


def test_flat_texel_renders_as_its_decoded_normal(tmp_path: Path, gl_context,
                                                 mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    texel = np.array([128, 128, 255])
    direction = (0.6, -1.0, 0.3)
    scene = _scene(tmp_path, f"normal_map = '{_constant_map(tmp_path, texel)}'", direction)
    raster, mitsuba, interior = _render_both(scene)
    c = _decoded(texel)
    expected = _lambert(c[0] * S + c[1] * T + c[2] * N, direction)
    np.testing.assert_allclose(raster[interior], expected, rtol=FLOAT32)
    np.testing.assert_allclose(mitsuba[interior], expected, rtol=FLOAT32)
    # and within the half degree of the unperturbed plane: cos changes by < tan(theta) 0.5 deg
    flat = _lambert(N, direction)
    assert abs(expected - flat) / flat < math.tan(math.acos(flat)) * math.radians(0.5)


def test_invalid_normals_are_flipped_as_mitsuba_does(tmp_path: Path, gl_context,
                                                     mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """Seen from the -X side at a low angle, a normal tilted 75 degrees toward +X faces away
    from the viewer although the plane does not: Mitsuba mirrors it about n ((x, y) -> -(x, y))."""
    m = np.array([math.sin(math.radians(75)), 0.0, math.cos(math.radians(75))])
    texel = _encode(m)
    camera = (-3.0, 1.0, 0.0)
    direction = (0.2, -1.0, 0.1)
    scene = _scene(tmp_path, f"normal_map = '{_constant_map(tmp_path, texel)}'", direction,
                   camera=camera)
    raster, mitsuba, interior = _render_both(scene)
    c = _decoded(texel)
    unflipped = c[0] * S + c[1] * T + c[2] * N
    flipped = -c[0] * S - c[1] * T + c[2] * N
    v = np.asarray(camera) / np.linalg.norm(camera)
    assert np.dot(v, unflipped) < 0 < np.dot(v, flipped)
    expected = _lambert(flipped, direction)
    assert abs(expected - _lambert(unflipped, direction)) > 0.1
    # every pixel sees the flip (v changes little over the small field of view)
    np.testing.assert_allclose(raster[interior], expected, rtol=2e-3)
    np.testing.assert_allclose(raster[interior], mitsuba[interior], rtol=FLOAT32)


@pytest.mark.parametrize(("below", "expected_zero"), [(0.1, True), (-0.1, False)])
def test_double_cutoff(tmp_path: Path, gl_context, mitsuba_variant, below: float,
                       expected_zero: bool) -> None:  # type: ignore[no-untyped-def]
    """A light just below the plane but above the tilted normal contributes nothing
    (cos(wo) * cos(perturbed wo) > 0 fails); just above the plane it does."""
    m = np.array([math.sin(math.radians(40)), 0.0, math.cos(math.radians(40))])
    texel = _encode(m)
    direction = (-1.0, below, 0.0)  # travelling toward -X: the light sits on the +X side
    scene = _scene(tmp_path, f"normal_map = '{_constant_map(tmp_path, texel)}'", direction)
    raster, mitsuba, interior = _render_both(scene)
    c = _decoded(texel)
    perturbed = c[0] * S + c[1] * T + c[2] * N
    assert np.dot(perturbed, -np.asarray(direction)) > 0  # the tilted normal sees the light
    expected = _lambert(perturbed, direction)
    assert (expected == 0.0) == expected_zero
    np.testing.assert_allclose(raster[interior], expected, rtol=FLOAT32, atol=1e-7)
    np.testing.assert_allclose(mitsuba[interior], expected, rtol=FLOAT32, atol=1e-7)


def test_two_sided_back_mirrors_the_perturbation(tmp_path: Path, gl_context,
                                                mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """Seen from below, a two-sided normal-mapped plane uses the frame (s, t, -n)."""
    m = np.array([0.4, 0.3, math.sqrt(1 - 0.25)])
    texel = _encode(m)
    direction = (0.3, 1.0, -0.2)  # travelling up: lights the underside
    scene = _scene(tmp_path, f"normal_map = '{_constant_map(tmp_path, texel)}'", direction,
                   camera=(0.0, -2.0, 0.0), two_sided=True)
    raster, mitsuba, interior = _render_both(scene)
    c = _decoded(texel)
    expected = _lambert(c[0] * S + c[1] * T - c[2] * N, direction, base=-N)
    assert expected > 0.05
    np.testing.assert_allclose(raster[interior], expected, rtol=FLOAT32)
    np.testing.assert_allclose(mitsuba[interior], expected, rtol=FLOAT32)


def test_ambient_term_under_a_normal_map(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """ka * La wherever the viewer is above the perturbed normal, on both renderers (Mitsuba's
    ambient pass samples the perturbed normal itself: rt_ambient)."""
    texel = _encode(np.array([0.5, 0.2, math.sqrt(1 - 0.29)]))
    maps = f"normal_map = '{_constant_map(tmp_path, texel)}'\nka = 0.7"
    scene = _scene(tmp_path, maps, (0.0, -1.0, 0.0),
                   extra="[[lights]]\ntype = \"ambient\"\nradiance = 0.25\n")
    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    ambient = next(p for p in model_passes(scene) if p.kind == "ambient")
    reference = render_pass(scene, ambient).rgb
    raster = rt_shading.render(scene, rt_shading.RenderOptions(lights=(), ambient=True))
    np.testing.assert_allclose(raster.rgb[raster.interior], 0.7 * 0.25, rtol=FLOAT32)
    np.testing.assert_allclose(reference[raster.interior], 0.7 * 0.25, rtol=FLOAT32)


# -- bump mapping ------------------------------------------------------------------------------
def test_bump_ramp_in_closed_form(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A height ramp rising 0.1 per texel along +u (8 texels, clamped): the exact bilinear
    gradient is 8 * 0.1 per unit u, times bump_scale, and tilts the plane's normal toward -u:
    dp_du' = dp_du + n grad_u, n' = normalize(dp_du' x dp_dv) on the +Y side."""
    import OpenEXR

    heights = np.tile(np.arange(8, dtype=np.float32) * 0.1, (8, 1))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Y": heights}) as f:
        f.write(str(tmp_path / "ramp.exr"))
    bump_scale = 1.5
    direction = (0.7, -1.0, 0.2)
    maps = f"bump_map = 'ramp.exr'\nbump_scale = {bump_scale}\ntexture_wrap = 'clamp'"
    scene = _scene(tmp_path, maps, direction)
    raster, mitsuba, interior = _render_both(scene)
    scale = 4.0  # plane scale: dp_du = (4, 0, 0), dp_dv = (0, 0, 4)
    grad_u = bump_scale * 8 * 0.1
    normal = np.cross([scale, grad_u, 0.0], [0.0, 0.0, scale])
    normal = -normal if normal[1] < 0 else normal
    expected = _lambert(normal, direction)
    # the ramp's interior (texel centres 0.5 .. 7.5): u in (1/16, 15/16), here the central part
    import rt_shading

    uv = rt_shading.render(scene, rt_shading.RenderOptions(shader="uv")).rgb[..., 0]
    inside = interior & (uv > 0.1) & (uv < 0.9)
    assert inside.sum() > 50
    np.testing.assert_allclose(raster[inside], expected, rtol=FLOAT32)
    np.testing.assert_allclose(mitsuba[inside], expected, rtol=FLOAT32)


# -- injected mistakes are detected --------------------------------------------------------
SPHERE = ROOT / "reference_scenes" / "normalmap_brick_sphere.toml"


def _small(scene: Scene) -> Scene:
    render = dataclasses.replace(scene.render, width=96, height=96)
    return dataclasses.replace(scene, render=render)


def _error(test_scene: Scene, reference_scene: Scene) -> float:
    """rel_mae of the raster rendering ``test_scene`` against Mitsuba's ``reference_scene``."""
    import rt_shading
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    reference = sum(render_pass(reference_scene, p).rgb.astype(np.float64)
                    for p in model_passes(reference_scene))
    interior = rt_shading.render(reference_scene).interior
    return metrics.compute(rt_shading.render(test_scene).rgb, reference, interior).rel_mae


def _with_material(scene: Scene, **changes: object) -> Scene:
    materials = {k: dataclasses.replace(m, **changes) for k, m in scene.materials.items()}  # type: ignore[arg-type]
    return dataclasses.replace(scene, materials=materials)


@pytest.fixture(scope="module")
def sphere_errors(tmp_path_factory, gl_context, mitsuba_variant) -> dict[str, float]:  # type: ignore[no-untyped-def]
    scene = _small(load_scene(SPHERE))
    material = next(iter(scene.materials.values()))
    assert material.normal_map is not None
    flipped = imageio.read_png(material.normal_map).copy()
    flipped[..., 1] = 255 - flipped[..., 1]
    folder = tmp_path_factory.mktemp("maps")
    imageio.write_png(folder / "green_flipped.png", flipped)
    obj = scene.objects[0]
    mirrored = dataclasses.replace(obj, uv_scale=(-obj.uv_scale[0], obj.uv_scale[1]))
    errors = {
        "matched": _error(scene, scene),
        "green flipped": _error(_with_material(scene, normal_map=folder / "green_flipped.png"),
                                scene),
        "u mirrored": _error(dataclasses.replace(scene, objects=(mirrored,)), scene),
        "per-vertex tangents": _error(_with_material(scene, tangent_frame="vertex"), scene),
    }
    print({k: f"{v:.3g}" for k, v in errors.items()})
    return errors


def test_matched_frame_agrees(sphere_errors: dict[str, float]) -> None:
    assert sphere_errors["matched"] <= 1e-4


@pytest.mark.parametrize("mistake", ["green flipped", "u mirrored", "per-vertex tangents"])
def test_mistake_is_detected(sphere_errors: dict[str, float], mistake: str) -> None:
    ratio = sphere_errors[mistake] / sphere_errors["matched"]
    assert ratio >= DETECTION, (f"{mistake}: rel_mae {sphere_errors[mistake]:.3g} is only "
                                f"{ratio:.1f} x the matched frame's {sphere_errors['matched']:.3g}")


def test_finite_difference_bump_is_measurably_not_the_exact_one(gl_context,
                                                               mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    scene = _small(load_scene(ROOT / "reference_scenes" / "bumpmap_brick_sphere.toml"))
    exact = _error(scene, scene)
    finite = _error(_with_material(scene, bump_derivative="finite_difference"), scene)
    print(f"bump: exact derivative rel_mae {exact:.3g}, finite differences {finite:.3g}")
    assert exact <= 1e-4
    assert finite >= DETECTION * exact


def test_flat_bump_keeps_the_specular_where_dp_du_is_along_world_z(tmp_path: Path, gl_context,
                                                                    mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """Mitsuba 3.9's bumpmap orthogonalizes the WORLD dp_du against the LOCAL perturbed normal:
    on the cube's +x face (dp_du along world -z) a flat height map gives n' = +Z exactly and a
    NaN tangent, and a Phong highlight there came out 0 (the reference's rt_bumpmap fixes
    the frame). Camera and light inside a two-sided cube, specular only."""
    imageio.write_png(tmp_path / "flat.png", np.full((2, 2), 128, np.uint8))
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent("""
        name = "flat_bump_inside_cube"
        [render]
        width = 64
        height = 48
        [camera]
        position = [0.0, 0.5, 0.0]
        target = [1.0, 0.0, -1.0]
        fov = 70.0
        [[lights]]
        type = "point"
        position = [0.5, 1.0, -0.5]
        intensity = 2.0
        [materials.m]
        kd = 0.0
        ks = 0.2
        shininess = 10.0
        two_sided = true
        bump_map = "flat.png"
        bump_scale = 0.01
        [[objects]]
        shape = "cube"
        material = "m"
        position = [0.0, 0.5, 0.0]
        scale = 4.0
        """))
    raster, mitsuba, interior = _render_both(load_scene(path))
    lit = interior & (raster.max(-1) > 1e-3 * raster.max())
    assert lit.sum() > 100
    np.testing.assert_allclose(mitsuba[lit], raster[lit], rtol=FLOAT32, atol=1e-7)
