"""Flat, Gouraud and per-pixel shading against closed forms computed here with numpy from
DESIGN.md's model (independently of the shaders):

- flat: every pixel of a triangle shows the model at the triangle's centroid, geometric normal;
- gouraud: the model at the three vertices (vertex normals), interpolated with the world-space
  (perspective-correct) barycentrics of the pixel's hit point;
- phong: the model at the hit point;
and the n.v <= 0 / two_sided rules applied at the vertex for the vertex-lit modes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from tests.oracle import camera_rays as pixel_rays
from tests.oracle import model
from validate.errors import SceneError
from validate.scene import shapes
from validate.scene.model import Scene

# float32 round-off of positions, directions and the interpolation (a few ulp of each, amplified
# by the Phong lobe's shininess 20 to ~1e-6), plus the GL rasterizer's fixed-point pixel
# positions; an error in a convention shows as 1e-2 or more.
RTOL = 2e-5

SCENE = """
[render]
width = 64
height = 64

[camera]
position = {camera}
target = [0.0, 0.0, 0.0]
fov = 60.0

[[lights]]
type = "point"
position = {light}
intensity = 2.0

[[lights]]
type = "ambient"
radiance = 0.25

[materials.m]
ka = 0.2
kd = [0.6, 0.5, 0.4]
ks = 0.4
shininess = 20.0
two_sided = {two_sided}

[[objects]]
shape = "{shape}"
material = "m"
shading = "{shading}"
{extra}
"""


def _scene(make_scene: Callable[..., Scene], shading: str, *, shape: str = "plane",
           camera: str = "[0.0, 2.5, 1.5]", light: str = "[0.3, 1.0, -0.2]",
           two_sided: bool = False, extra: str = 'scale = 2.0') -> Scene:
    return make_scene(SCENE.format(shading=shading, shape=shape, camera=camera, light=light,
                                   two_sided=str(two_sided).lower(), extra=extra))


def plane_hits(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(world hit points (H, W, 3), object-space hit points (H, W, 3)) of the pixel-centre rays
    with the plane of objects[0] (NaN where a ray misses the plane's infinite extension)."""
    obj = scene.objects[0]
    world_from_object = shapes.world_from_object(obj)
    normal = shapes.normal_matrix(world_from_object) @ np.array([0.0, 1.0, 0.0])
    origin = np.asarray(scene.camera.position, np.float64)
    d = pixel_rays(scene)
    t = ((world_from_object[:3, 3] - origin) @ normal) / (d @ normal)
    t = np.where(t > 0, t, np.nan)
    p = origin + t[..., None] * d
    p_obj = (p - world_from_object[:3, 3]) @ np.linalg.inv(world_from_object[:3, :3]).T
    return p, p_obj


def _triangles_world(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(world corner positions (m, 3, 3), world vertex normals (m, 3, 3)) of objects[0]."""
    obj = scene.objects[0]
    mesh = shapes.to_world(shapes.object_mesh(obj), shapes.world_from_object(obj))
    return (mesh.positions.astype(np.float64)[mesh.indices],
            mesh.normals.astype(np.float64)[mesh.indices])


def _barycentrics(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(..., 3) barycentric coordinates of points p (..., 3) in the world triangle tri (3, 3)."""
    e1, e2, q = tri[1] - tri[0], tri[2] - tri[0], p - tri[0]
    d11, d12, d22 = e1 @ e1, e1 @ e2, e2 @ e2
    q1, q2 = q @ e1, q @ e2
    det = d11 * d22 - d12 * d12
    b1 = (d22 * q1 - d12 * q2) / det
    b2 = (d11 * q2 - d12 * q1) / det
    return np.stack([1.0 - b1 - b2, b1, b2], axis=-1)


def _plane_triangle(p_obj: np.ndarray, margin: float) -> np.ndarray:
    """Triangle index of the plane mesh under each object-space hit (-1 near an edge). The
    plane's triangles are (0, 2, 1) where x > z and (0, 3, 2) where x < z (validate.scene.shapes)."""
    x, z = p_obj[..., 0], p_obj[..., 2]
    inside = (np.abs(x) < 0.5 - margin) & (np.abs(z) < 0.5 - margin) & (np.abs(x - z) > margin)
    return np.where(inside, np.where(x > z, 0, 1), -1)


def expected_plane(scene: Scene, mode: str, margin: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """(expected (H, W, 3), mask (H, W)) for objects[0], a plane, in shading ``mode``."""
    p, p_obj = plane_hits(scene)
    tri_of = _plane_triangle(np.nan_to_num(p_obj, nan=9.0), margin)
    corners, normals = _triangles_world(scene)
    out = np.zeros(p.shape)
    for t in (0, 1):
        sel = tri_of == t
        if mode == "flat":
            geometric = np.cross(corners[t, 1] - corners[t, 0], corners[t, 2] - corners[t, 0])
            geometric *= np.sign(geometric @ normals[t].sum(axis=0))
            out[sel] = model(scene, corners[t].mean(axis=0), geometric)
        elif mode == "gouraud":
            at_vertices = model(scene, corners[t], normals[t])  # (3, 3): vertex x channel
            out[sel] = _barycentrics(p[sel], corners[t]) @ at_vertices
        else:
            out[sel] = model(scene, p[sel], np.broadcast_to(normals[t, 0], p[sel].shape))
    return out, tri_of >= 0


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_plane_matches_closed_form(mode: str, make_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    import rt_shading

    scene = _scene(make_scene, mode)
    image = rt_shading.render(scene)
    expected, mask = expected_plane(scene, mode)
    mask &= image.interior
    assert mask.sum() > 1000
    np.testing.assert_allclose(image.rgb[mask], expected[mask], rtol=RTOL, atol=0)


def test_flat_is_one_value_per_triangle_under_rotation_and_nonuniform_scale(
        make_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    import rt_shading

    scene = _scene(make_scene, "flat", camera="[0.3, 2.0, 2.2]",
                   extra="scale = [2.0, 1.0, 1.5]\nrotation = [25.0, 30.0, 0.0]")
    image = rt_shading.render(scene)
    expected, mask = expected_plane(scene, "flat")
    mask &= image.interior
    assert mask.sum() > 500
    np.testing.assert_allclose(image.rgb[mask], expected[mask], rtol=RTOL, atol=0)
    values = {tuple(v) for v in image.rgb[image.interior].round(6)}
    assert len(values) == 2  # two triangles, two colours


def test_gouraud_misses_a_highlight_between_vertices(make_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    """The classic failure: a sharp highlight inside a big triangle is lost by Gouraud (its
    vertices see almost none of it) and kept by per-pixel shading."""
    import rt_shading

    phong = rt_shading.render(_scene(make_scene, "phong", light="[0.0, 1.5, 0.3]"))
    gouraud = rt_shading.render(_scene(make_scene, "gouraud", light="[0.0, 1.5, 0.3]"))
    mask = phong.interior & gouraud.interior
    assert phong.rgb[mask].max() > 1.5 * gouraud.rgb[mask].max()


@pytest.mark.parametrize("mode", ["flat", "gouraud"])
def test_back_face_is_black_unless_two_sided(mode: str, make_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    """Seen from below, the plane's normal faces away from the viewer: black (and still drawn,
    object id set) when one-sided; with two_sided the normal flips toward the viewer."""
    import rt_shading

    below = {"camera": "[0.2, -2.5, 1.5]", "light": "[0.3, -1.0, -0.2]"}
    one_sided = rt_shading.render(_scene(make_scene, mode, **below))
    assert one_sided.interior.sum() > 1000
    assert np.all(one_sided.rgb[one_sided.interior] == 0.0)
    scene = _scene(make_scene, mode, two_sided=True, **below)
    two_sided = rt_shading.render(scene)
    expected, mask = expected_plane(scene, mode)
    mask &= two_sided.interior
    assert expected[mask].min() > 0.0
    np.testing.assert_allclose(two_sided.rgb[mask], expected[mask], rtol=RTOL, atol=0)


QUAD_OBJ = """\
v -1 0 -1
v 1 0 -1
v 1 0 1
v -1 0 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 1 0
vn {n1}
vn 0 1 0
vn 0 1 0
f 1/1/1 3/3/3 2/2/2
f 1/1/1 4/4/4 3/3/3
"""


@pytest.mark.parametrize("two_sided", [False, True])
def test_gouraud_applies_the_view_rule_at_each_vertex(two_sided: bool, tmp_path, make_scene,
                                                      gl_context) -> None:  # type: ignore[no-untyped-def]
    """A vertex whose normal faces away from the viewer (n.v < 0) contributes black when one-sided
    and its flipped normal's value when two_sided; the rest of the triangle interpolates."""
    import rt_shading

    # vertex 2 (x = 1, z = -1): normal tilted far from the camera at (0, 2.5, 1.5)
    (tmp_path / "quad.obj").write_text(QUAD_OBJ.format(n1="0.0 -0.3 -1.0"))
    scene = _scene(make_scene, "gouraud", shape="mesh", two_sided=two_sided,
                   extra='path = "quad.obj"')
    corners, normals = _triangles_world(scene)
    v = np.asarray(scene.camera.position) - corners
    n_dot_v = np.sum(normals * v, axis=-1)
    assert (n_dot_v < 0).sum() == 1  # the tilted vertex, used by one triangle
    image = rt_shading.render(scene)
    p, _ = plane_hits(scene)
    p_obj = p  # identity transform: object space = world space, the quad spans [-1, 1]^2
    tri_of = _plane_triangle(np.nan_to_num(p_obj, nan=9.0) / 2.0, 0.03)
    expected = np.zeros(p.shape)
    for t in (0, 1):
        sel = tri_of == t
        expected[sel] = _barycentrics(p[sel], corners[t]) @ model(scene, corners[t], normals[t])
    mask = (tri_of >= 0) & image.interior
    np.testing.assert_allclose(image.rgb[mask], expected[mask], rtol=RTOL, atol=1e-7)
    tilted = model(scene, corners[n_dot_v < 0], normals[n_dot_v < 0])
    assert (tilted.max() > 0.0) == two_sided


def test_vertex_lit_modes_with_a_diffuse_map(make_scene, gl_context, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """kd * map multiplies the interpolated diffuse term per fragment: with a constant map of
    value c the image equals the untextured one with kd * c."""
    import rt_shading
    from validate.scene import imageio

    imageio.write_exr(tmp_path / "grey.exr", np.full((4, 4, 3), 0.5, np.float32))
    base = SCENE.format(shading="gouraud", shape="plane", camera="[0.0, 2.5, 1.5]",
                        light="[0.3, 1.0, -0.2]", two_sided="false", extra="scale = 2.0")
    mapped = make_scene(base.replace("two_sided = false",
                                     'two_sided = false\ndiffuse_map = "grey.exr"'))
    halved = make_scene(base.replace("kd = [0.6, 0.5, 0.4]", "kd = [0.3, 0.25, 0.2]"))
    native = make_scene(base.replace("two_sided = false", 'two_sided = false\ndiffuse_map = '
                                     '"grey.exr"\ntexture_mode = "native"\n'
                                     'texture_filter = "trilinear"'))
    for mode in ("gouraud", "flat"):
        a = rt_shading.render(_with_shading(mapped, mode))
        b = rt_shading.render(_with_shading(halved, mode))
        mask = a.interior
        # the map path evaluates the model twice (kd = 1 and kd = 0) and subtracts: float32
        # cancellation against the specular and ambient terms
        np.testing.assert_allclose(a.rgb[mask], b.rgb[mask], rtol=1e-5, atol=1e-7)
        # the GPU-filtered path (mipmaps) through the same lookup as per-pixel shading; a
        # constant map filters to itself up to the storage format's rounding of 0.5
        c = rt_shading.render(_with_shading(native, mode))
        np.testing.assert_allclose(c.rgb[mask], b.rgb[mask], rtol=1e-3, atol=1e-7)


def _with_shading(scene: Scene, mode: str) -> Scene:
    import tomllib

    from validate.scene.loader import parse_scene

    data = tomllib.loads(scene.source_text)
    data["objects"][0]["shading"] = mode
    assert scene.path is not None
    return parse_scene(data, scene.file, scene.path.parent, scene.source_text)


def test_vertex_lit_mode_rejects_per_pixel_features(make_scene, gl_context, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    import rt_shading
    from rt_shading.shading_modes import UnsupportedShadingError

    text = SCENE.format(shading="flat", shape="plane", camera="[0.0, 2.5, 1.5]",
                        light="[0.3, 1.0, -0.2]", two_sided="false", extra="scale = 2.0")
    # The loader refuses the scene (bad input is a SceneError before anything renders) ...
    with pytest.raises(SceneError, match=r"objects\[0\]\.shading: 'flat' shading .*kr"):
        make_scene(text.replace("ks = 0.4", "ks = 0.4\nkr = 0.5"))
    # ... and the renderer still refuses such a scene built in code
    s = make_scene(text)
    material = next(iter(s.materials.values()))
    s = dataclasses.replace(s, materials={material.name: dataclasses.replace(
        material, kr=(0.5, 0.5, 0.5))})
    with pytest.raises(UnsupportedShadingError, match=r"objects\[0\]\.shading: 'flat' shading .*kr"):
        rt_shading.render(s)


def test_unknown_shading_mode_names_the_key(make_scene) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SceneError, match=r"objects\[0\]\.shading: must be one of"):
        _scene(make_scene, "toon")
