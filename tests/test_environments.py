"""The environment conventions on the CPU (validate.scene.environments): OpenGL's cube-face table,
Mitsuba's lat-long orientation and texel convention, seamless bilinear cube lookups, and the
lat-long <-> cube conversions, each against closed forms or Mitsuba itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_shading import cubemaps
from validate.judge.lookups import EPS32, LOOKUP_COORD_ULPS, lookup_bound
from validate.scene import environments as env

FLOAT32_VALUE = 2e-6  # relative: one float32 lookup (a few roundings of values near 1)


def unit(v: list[float] | np.ndarray) -> np.ndarray:
    a = np.asarray(v, np.float64)
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def smooth_rgb(d: np.ndarray) -> np.ndarray:
    """A smooth, positive, anisotropic radiance (every face differs from every rotation)."""
    return np.stack([0.6 + 0.3 * d[:, 0], 0.6 + 0.3 * d[:, 1] + 0.1 * d[:, 0] * d[:, 2],
                     0.6 + 0.3 * d[:, 2]], axis=1)


# -- OpenGL's face table (GL 4.6 table 8.19), written out literally -------------------------
@pytest.mark.parametrize(("direction", "face", "s", "t"), [
    ((1.0, 0.5, 0.25), 0, 0.375, 0.25),    # +X: sc = -rz, tc = -ry
    ((-1.0, 0.5, 0.25), 1, 0.625, 0.25),   # -X: sc = +rz, tc = -ry
    ((0.5, 1.0, 0.25), 2, 0.75, 0.625),    # +Y: sc = +rx, tc = +rz
    ((0.5, -1.0, 0.25), 3, 0.75, 0.375),   # -Y: sc = +rx, tc = -rz
    ((0.5, 0.25, 1.0), 4, 0.75, 0.375),    # +Z: sc = +rx, tc = -ry
    ((0.5, 0.25, -1.0), 5, 0.25, 0.375),   # -Z: sc = -rx, tc = -ry
])
def test_face_table_matches_the_gl_specification(direction, face, s, t) -> None:  # type: ignore[no-untyped-def]
    f, s_, t_ = env.face_st_from_direction(np.array([direction]))
    assert (int(f[0]), float(s_[0]), float(t_[0])) == (face, s, t)
    back = env.direction_from_face_st(f, s_, t_)
    np.testing.assert_allclose(back[0], unit(direction), atol=1e-15)


def test_face_frames_are_left_handed() -> None:
    """RenderMan's convention: for every face, s_axis x t_axis = -major (a mirror image seen
    from the centre of a right-handed world), the property that makes cube maps confusing."""
    for major, s_axis, t_axis in env.FACE_FRAMES:
        np.testing.assert_array_equal(np.cross(s_axis, t_axis), -major)


def test_face_texel_directions_round_trip() -> None:
    n = 8
    d = env.face_texel_directions(n).reshape(-1, 3)
    f, s, t = env.face_st_from_direction(d)
    np.testing.assert_array_equal(f, np.repeat(np.arange(6), n * n))
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    np.testing.assert_allclose(s, np.tile((i.ravel() + 0.5) / n, 6), atol=1e-14)
    np.testing.assert_allclose(t, np.tile((j.ravel() + 0.5) / n, 6), atol=1e-14)


# -- Mitsuba's lat-long orientation (MITSUBA_NOTES.md, envmap) ------------------------------
@pytest.mark.parametrize(("direction", "u", "v"), [
    ((0.0, 0.0, -1.0), 0.0, 0.5), ((1.0, 0.0, 0.0), 0.25, 0.5), ((0.0, 0.0, 1.0), 0.5, 0.5),
    ((-1.0, 0.0, 0.0), 0.75, 0.5), ((0.0, 1.0, 0.0), 0.0, 0.0), ((0.0, -1.0, 0.0), 0.0, 1.0),
])
def test_latlong_orientation(direction, u, v) -> None:  # type: ignore[no-untyped-def]
    u_, v_ = env.latlong_uv_from_direction(np.array([direction]))
    assert abs(float(v_[0]) - v) < 1e-15
    if 0.0 < v < 1.0:  # at the poles u is arbitrary (their rows hold one direction)
        assert abs(float(u_[0]) - u) < 1e-15
        np.testing.assert_allclose(env.direction_from_latlong_uv(u_, v_)[0], direction, atol=1e-15)


def test_latlong_texel_convention() -> None:
    """Columns texel-centred and periodic, rows align-corners: at its own direction each texel
    is returned exactly, and half-way between columns 0 and W-1 is their mean (the seam)."""
    rng = np.random.default_rng(3)
    ll = rng.random((5, 8, 3))
    d = env.latlong_texel_directions(5, 8)[1:-1].reshape(-1, 3)  # the pole rows are one point
    np.testing.assert_allclose(env.sample_latlong(ll, d), ll[1:-1].reshape(-1, 3), atol=1e-12)
    seam = env.direction_from_latlong_uv([0.0], [2 / 4])  # u = 0: between columns 7 and 0
    np.testing.assert_allclose(env.sample_latlong(ll, seam)[0], 0.5 * (ll[2, 7] + ll[2, 0]),
                               atol=1e-12)
    quarter_row = env.direction_from_latlong_uv([0.5 / 8], [0.25 / 4])  # y = 0.25 rows
    np.testing.assert_allclose(env.sample_latlong(ll, quarter_row)[0],
                               0.75 * ll[0, 0] + 0.25 * ll[1, 0], atol=1e-12)


def test_latlong_lookup_equals_mitsubas_envmap(mitsuba_variant: str) -> None:
    """The CPU lookup IS Mitsuba's envmap eval: random directions and exact texel centres."""
    import drjit as dr
    import mitsuba as mi

    rng = np.random.default_rng(5)
    ll = rng.random((9, 16, 3)).astype(np.float32) + 0.1
    d = unit(rng.normal(size=(4000, 3))).astype(np.float32)
    d = np.vstack([d, env.latlong_texel_directions(9, 16)[1:-1].reshape(-1, 3).astype(np.float32)])
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(ll)})
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(-d[:, 0], -d[:, 1], -d[:, 2])
    theirs = np.array(emitter.eval(si), np.float64).T  # drjit returns (3, n)
    ours = env.sample_latlong(ll, d.astype(np.float64))
    # float32 bound (validate.judge.lookups): Mitsuba computes texel coordinates in float32, which
    # shifts them by <= 4 ulp of max(W, H); the value moves by that times the texel difference
    shift = np.full(len(d), LOOKUP_COORD_ULPS * EPS32 * 16)
    bound = lookup_bound(ll, d.astype(np.float64), shift) + 4 * EPS32 * np.abs(ours)
    excess = np.abs(theirs - ours) - bound
    assert excess.max() <= 0, (f"Mitsuba's envmap and validate.scene.environments disagree beyond "
                               f"float32 by {excess.max():.3g} at {d[np.argmax(excess.max(1))]}")
    # and the bound is tight enough to matter: it is far below the texel differences
    assert bound.max() < 1e-4


# -- seamless bilinear cube lookups --------------------------------------------------------
def test_cube_lookup_reproduces_texels_and_constants() -> None:
    rng = np.random.default_rng(7)
    faces = rng.random((6, 4, 4, 3))
    d = env.face_texel_directions(4).reshape(-1, 3)
    np.testing.assert_allclose(env.sample_cube(faces, d), faces.reshape(-1, 3), atol=1e-12)
    const = np.full((6, 4, 4, 3), 0.7)
    anywhere = unit(rng.normal(size=(500, 3)))
    corners = unit(np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]))
    np.testing.assert_allclose(env.sample_cube(const, np.vstack([anywhere, corners])), 0.7,
                               atol=1e-12)


def test_cube_lookup_is_continuous_across_edges_and_corners() -> None:
    """Either side of an edge (a tie of two axes) and of a corner gives the same value."""
    rng = np.random.default_rng(8)
    faces = rng.random((6, 8, 8, 3))
    eps = 1e-9
    for d in ([1.0, 1.0, 0.3], [1.0, -1.0, -0.7], [0.2, 1.0, -1.0], [1.0, 1.0, 1.0],
              [-1.0, 1.0, -1.0]):
        base = np.array(d)
        probes = np.array([base + eps * np.array(o) for o in
                           ((1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, 0, 0), (0, -1, 0), (0, 0, -1))])
        values = env.sample_cube(faces, probes)
        np.testing.assert_allclose(values, values[:1].repeat(len(values), 0), atol=1e-7)


# -- conversions ---------------------------------------------------------------------------
def test_conversion_of_a_constant_map_is_exact() -> None:
    ll = np.full((33, 64, 3), 0.25, np.float32)
    for method in ("box", "point"):
        faces = cubemaps.cube_faces_from_latlong(ll, 8, method=method)  # type: ignore[arg-type]
        np.testing.assert_array_equal(faces, np.float32(0.25))


def test_conversion_converges_at_second_order_on_a_smooth_map() -> None:
    """Box-filtered conversion of a smooth map: texel error against the function at the texel
    centre shrinks ~4x per doubling of cube_size (the texel mean differs from the centre value
    by O(h^2)); the lat-long map is fine enough that its own interpolation is negligible."""
    ll = smooth_rgb(env.latlong_texel_directions(513, 1024).reshape(-1, 3)).reshape(513, 1024, 3)
    errors = []
    for n in (16, 32, 64):
        faces = cubemaps.cube_faces_from_latlong(ll, n)
        exact = smooth_rgb(env.face_texel_directions(n).reshape(-1, 3)).reshape(faces.shape)
        errors.append(float(np.abs(faces - exact).max()))
    ratios = [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]
    assert all(3.0 < r < 5.0 for r in ratios), f"errors {errors}, ratios {ratios}"


def test_box_filter_conserves_a_small_bright_disc() -> None:
    """A sun disc smaller than a cube texel: point sampling keeps all or nothing of it, the box
    filter keeps its energy (solid-angle-weighted mean over the texel)."""
    d = env.latlong_texel_directions(513, 1024)
    sun = unit([0.3, 0.4, -0.8])
    ll = np.repeat(np.where(d @ sun > math.cos(math.radians(1.5)), 1000.0, 0.0)[..., None], 3, -1)
    texel_area = 2.0 * math.pi / 1024 * math.pi / 512 * np.sin(math.pi * np.arange(513) / 512)
    energy_ll = float((ll[..., 0] * texel_area[:, None]).sum())
    n = 16
    faces = cubemaps.cube_faces_from_latlong(ll, n)
    c = (np.arange(n) + 0.5) / n
    t, s = np.meshgrid(c, c, indexing="ij")
    # exact solid angle of a texel (4/N^2 dA at distance (1 + a^2 + b^2)^1/2)
    omega = env.texel_solid_angle_weight(s, t) * 4.0 / n**2
    energy_cube = float((faces[..., 0] * omega[None]).sum())
    assert abs(energy_cube - energy_ll) / energy_ll < 0.02
    point = cubemaps.cube_faces_from_latlong(ll, n, method="point")
    assert abs(float((point[..., 0] * omega[None]).sum()) - energy_ll) / energy_ll > 0.5


def test_faces_to_latlong_resampling_converges() -> None:
    """faces -> lat-long -> faces: the error a ``faces`` scene's reference carries. The cube's
    bilinear function has slope kinks at its texel centres, so re-interpolating it from
    lat-long point samples errs by O(h_latlong): halving the lat-long spacing halves it."""
    n = 16
    faces = smooth_rgb(env.face_texel_directions(n).reshape(-1, 3)).reshape(6, n, n, 3)
    default = env.latlong_from_faces(faces)
    assert default.shape == (env.LATLONG_COLUMNS_PER_FACE_TEXEL * n // 2 + 1,
                             env.LATLONG_COLUMNS_PER_FACE_TEXEL * n, 3)
    errors = []
    for width in (128, 256, 512):
        back = cubemaps.cube_faces_from_latlong(env.latlong_from_faces(faces, width), n,
                                                method="point")
        errors.append(float(np.abs(back - faces).max()))
    assert errors[1] < 1e-3, errors  # the default resolution (256 columns for n = 16)
    assert errors[0] / errors[1] > 1.5 and errors[1] / errors[2] > 1.5, errors


def test_bad_faces_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"\(6, N, N, 3\)"):
        env.validate_faces(np.zeros((5, 4, 4, 3)))
    with pytest.raises(ValueError, match=r"\(6, N, N, 3\)"):
        env.validate_faces(np.zeros((6, 4, 5, 3)))


def test_supersampling_keeps_subsamples_within_half_a_latlong_texel() -> None:
    for width, n in ((1024, 32), (1024, 256), (1024, 1024), (256, 64)):
        sub = cubemaps.supersampling(width, n)
        spacing = (2.0 / n) / sub  # radians between sub-samples at the face centre
        assert spacing <= 0.5 * (2 * math.pi / width) + 1e-12
        assert sub == 1 or (2.0 / n) / (sub - 1) > 0.5 * (2 * math.pi / width)
