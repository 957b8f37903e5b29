"""The GPU side of cube maps: GL's face orientation (RenderMan's left-handed layout) tested
directly, seamless filtering across edges and corners, mipmaps, and the GLSL lat-long lookup of
the diagnostic baseline against Mitsuba's envmap for the same directions."""

from __future__ import annotations

import numpy as np
import pytest

from rt_shading import cubemaps
from validate.judge.lookups import EPS32, LOOKUP_COORD_ULPS, lookup_bound
from validate.scene import environments as env

FLOAT32_FILTER = 2e-6  # llvmpipe's bilinear weights vs the float64 CPU lookup (values ~1)


def unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def linear_rgb(d: np.ndarray) -> np.ndarray:
    """Radiance linear in the direction: different on every face and every face rotation."""
    return np.stack([1.0 + 0.5 * d[:, 0], 1.0 + 0.5 * d[:, 1], 1.0 + 0.5 * d[:, 2]], axis=1)


def texel_id_faces(n: int) -> np.ndarray:
    """(6, n, n, 3): texel (face, row j, column i) holds (face, i, j) as floats."""
    f, j, i = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
    return np.stack([f, i, j], axis=-1).astype(np.float32)


def nearest_cube(faces: np.ndarray):  # type: ignore[no-untyped-def]
    import moderngl

    tex = cubemaps.cube_texture(faces)
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex


# -- face orientation ----------------------------------------------------------------------
def test_gl_face_orientation_is_the_specifications(gl_context) -> None:  # type: ignore[no-untyped-def]
    """Every texel centre's direction (from the CPU table) reads back that texel from GL."""
    n = 8
    tex = nearest_cube(texel_id_faces(n))
    d = env.face_texel_directions(n).reshape(-1, 3)
    got = cubemaps.sample_cube_gl(tex, d)
    np.testing.assert_array_equal(got, texel_id_faces(n).reshape(-1, 3))
    tex.release()


@pytest.mark.parametrize(("direction", "texel"), [
    # (face, column i, row j) by hand from the spec's table, 4 x 4 faces
    ((1.0, 0.6, 0.2), (0, 1, 0)),      # +X: s = (1 - rz) / 2 = 0.4, t = (1 - ry) / 2 = 0.2
    ((-1.0, -0.6, 0.7), (1, 3, 3)),    # -X: s = (1 + rz) / 2 = 0.85, t = (1 - ry) / 2 = 0.8
    ((0.3, 1.0, -0.9), (2, 2, 0)),     # +Y: s = (1 + rx) / 2 = 0.65, t = (1 + rz) / 2 = 0.05
    ((0.3, -1.0, -0.9), (3, 2, 3)),    # -Y: s = 0.65, t = (1 - rz) / 2 = 0.95
    ((-0.9, 0.1, 1.0), (4, 0, 1)),     # +Z: s = (1 + rx) / 2 = 0.05, t = (1 - ry) / 2 = 0.45
    ((-0.9, 0.1, -1.0), (5, 3, 1)),    # -Z: s = (1 - rx) / 2 = 0.95, t = 0.45
])
def test_gl_face_orientation_by_hand(gl_context, direction, texel) -> None:  # type: ignore[no-untyped-def]
    """Closed-form spot checks, and the handedness: on +Z, looking along +Z from the centre of
    our right-handed world (+Y up), +X is on the LEFT - yet s grows toward +X."""
    tex = nearest_cube(texel_id_faces(4))
    got = cubemaps.sample_cube_gl(tex, np.array([direction]))[0]
    np.testing.assert_array_equal(got, np.array(texel, np.float32))
    tex.release()


# -- seamless filtering, edges and corners -------------------------------------------------
def test_gl_cube_lookup_equals_the_cpu_seamless_lookup(gl_context) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(11)
    faces = rng.random((6, 6, 6, 3)).astype(np.float32) + 0.5
    tex = cubemaps.cube_texture(faces)
    d = unit(rng.normal(size=(5000, 3)))
    edges = unit(np.array([[1, 1, t] for t in np.linspace(-1, 1, 9)]
                          + [[t, -1, 1] for t in np.linspace(-1, 1, 9)]))
    corners = unit(np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float))
    for name, dirs in (("random", d), ("edges", edges), ("corners", corners)):
        got = cubemaps.sample_cube_gl(tex, dirs)
        want = env.sample_cube(faces, dirs.astype(np.float32).astype(np.float64))
        np.testing.assert_allclose(got, want, rtol=FLOAT32_FILTER, err_msg=name)
    tex.release()


def _seam_check(seamless: bool) -> dict[str, float]:
    """Errors of a cube map of linear_rgb (16 x 16 faces) against linear_rgb itself: lookups
    exactly on edges and corners, lookups in the band within one texel of an edge (where
    seamless filtering already reaches across), and the largest change of the looked-up value
    for a 1e-4 step off an edge or corner toward any axis (a seam is a jump there)."""
    n = 16
    faces = linear_rgb(env.face_texel_directions(n).reshape(-1, 3)).reshape(6, n, n, 3)
    tex = cubemaps.cube_texture(faces)
    ts = np.linspace(-0.95, 0.95, 17)
    on_edges = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            for t in ts:
                on_edges += [[sx, sy, t], [sx, t, sy], [t, sx, sy]]
    edges = unit(np.array(on_edges, float))
    corners = unit(np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float))
    d = unit(np.random.default_rng(2).normal(size=(40000, 3)))
    _, s, t = env.face_st_from_direction(d)
    texels_from_edge = np.minimum(np.minimum(s, 1 - s), np.minimum(t, 1 - t)) * n
    band = d[(texels_from_edge > 0.05) & (texels_from_edge < 1.0)]

    def error(dirs: np.ndarray) -> float:
        return float(np.abs(cubemaps.sample_cube_gl(tex, dirs, seamless=seamless)
                            - linear_rgb(dirs)).max())

    steps = np.vstack([np.eye(3), -np.eye(3)]) * 1e-4
    jump = 0.0
    for base in np.vstack([edges, corners]):
        probes = unit(np.vstack([base, base + steps]))
        values = cubemaps.sample_cube_gl(tex, probes, seamless=seamless)
        jump = max(jump, float(np.abs(values - values[0]).max()))
    out = {"edges": error(edges), "corners": error(corners), "band": error(band), "jump": jump}
    tex.release()
    return out


# The value of linear_rgb changes by at most 0.5 * |step| = 5e-5 per 1e-4 step; the bilinear
# interpolant's slope can reach about twice that inside a texel.
CONTINUOUS_JUMP = 2e-4


def test_no_seam_outliers_on_edges_and_corners(gl_context) -> None:  # type: ignore[no-untyped-def]
    """Lookups exactly on cube edges and corners are no worse than lookups beside the edges
    (both interpolate across the seam), and the value is continuous across edges and corners."""
    e = _seam_check(seamless=True)
    assert e["edges"] <= 1.25 * e["band"] and e["corners"] <= 1.25 * e["band"], e
    assert e["jump"] <= CONTINUOUS_JUMP, e


def test_the_seam_test_detects_seams(gl_context) -> None:  # type: ignore[no-untyped-def]
    """Test the tester: without GL_TEXTURE_CUBE_MAP_SEAMLESS each face clamps to its own edge
    texels, and the value jumps across every edge by ~half a texel's worth of change."""
    e = _seam_check(seamless=False)
    assert e["jump"] > 50 * CONTINUOUS_JUMP, e


# -- mipmaps -------------------------------------------------------------------------------
def test_mipmap_level_one_is_the_2x2_box(gl_context) -> None:  # type: ignore[no-untyped-def]
    """glGenerateMipmap's level 1 is the 2x2 box of level 0 (per face). Read through the
    sampler: a grid of directions two level-0 texels apart on +Z makes GL pick LOD 1 (nearest
    mip level), and each lands on a level-1 texel centre."""
    import moderngl

    n = 16
    rng = np.random.default_rng(4)
    faces = rng.random((6, n, n, 3)).astype(np.float32)
    tex = cubemaps.cube_texture(faces, mipmaps=True)
    tex.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
    half = n // 2
    centres = (np.arange(half) + 0.5) / half  # level-1 texel centres, s and t
    t, s = np.meshgrid(centres, centres, indexing="ij")
    d = env.direction_from_face_st(np.full(s.size, 4), s.ravel(), t.ravel())
    got = cubemaps.sample_cube_gl(tex, d, width=half).reshape(half, half, 3)
    box = faces[4].reshape(half, 2, half, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(got, box, rtol=1e-6)
    tex.release()
    assert cubemaps.texture_bytes(8, mipmaps=True) == 6 * 12 * (64 + 16 + 4 + 1)
    assert cubemaps.texture_bytes(8, mipmaps=False) == 6 * 12 * 64


# -- the baseline's GLSL lat-long lookup ---------------------------------------------------
@pytest.mark.parametrize("name", ["sky_markers.exr", "sunset.exr", "gradient.exr"])
def test_glsl_latlong_lookup_is_mitsubas(gl_context, mitsuba_variant, name) -> None:  # type: ignore[no-untyped-def]
    """Same float32 directions into the shader's lat-long lookup and Mitsuba's envmap eval: they
    agree within the float32 bound of the lookup arithmetic (texel coordinates of each side
    within 4 ulp of max(W, H), validate.judge.lookups), i.e. the conventions are identical."""
    import drjit as dr
    import mitsuba as mi

    from tests.conftest import REFERENCE_SCENES
    from validate.scene import assets

    ll = np.array(assets.load_environment(REFERENCE_SCENES / "envmaps" / name))
    rng = np.random.default_rng(6)
    d = unit(rng.normal(size=(20000, 3))).astype(np.float32)
    h, w = ll.shape[:2]
    texel_dirs = env.latlong_texel_directions(h, w)[1:-1:7, ::5].reshape(-1, 3)
    d = np.vstack([d, texel_dirs.astype(np.float32)])
    ours = cubemaps.sample_latlong_gl(cubemaps.latlong_texture(ll), d).astype(np.float64)
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(ll)})
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(-d[:, 0], -d[:, 1], -d[:, 2])
    theirs = np.array(emitter.eval(si), np.float64).T
    exact = env.sample_latlong(ll, d.astype(np.float64))
    shift = np.full(len(d), LOOKUP_COORD_ULPS * EPS32 * max(w, h))
    bound = lookup_bound(ll, d.astype(np.float64), shift) + 4 * EPS32 * np.abs(exact)
    for who, value in (("GLSL", ours), ("Mitsuba", theirs)):
        excess = np.abs(value - exact) - bound
        worst = int(np.argmax(excess.max(axis=1)))
        assert excess.max() <= 0, (f"{who} lookup differs from the float64 convention by "
                                   f"{np.abs(value - exact)[worst]} at {d[worst]} (bound "
                                   f"{bound[worst]})")
    if name == "gradient.exr":  # smooth: the lookups agree to float32 round-off
        np.testing.assert_allclose(ours, theirs, rtol=1e-5)


def test_the_latlong_check_detects_a_half_texel_offset(gl_context) -> None:  # type: ignore[no-untyped-def]
    """Test the tester: the (u + 0.5) / H row convention instead of align-corners, or a
    missing half-texel column shift, breaks the bound above by orders of magnitude."""
    from tests.conftest import REFERENCE_SCENES
    from validate.scene import assets

    ll = np.array(assets.load_environment(REFERENCE_SCENES / "envmaps" / "gradient.exr"))
    h, w = ll.shape[:2]
    rng = np.random.default_rng(9)
    d = unit(rng.normal(size=(2000, 3)))
    exact = env.sample_latlong(ll, d)
    u, v = env.latlong_uv_from_direction(d)
    shifted_rows = env.sample_latlong(ll, env.direction_from_latlong_uv(u, (v * h - 0.5) / (h - 1)))
    shifted_cols = env.sample_latlong(ll, env.direction_from_latlong_uv(u + 0.5 / w, v))
    bound = lookup_bound(ll, d, np.full(len(d), LOOKUP_COORD_ULPS * EPS32 * max(w, h)))
    for wrong in (shifted_rows, shifted_cols):
        assert (np.abs(wrong - exact) - bound).max() > 100 * bound.max()
