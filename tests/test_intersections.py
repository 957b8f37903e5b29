"""Interpenetrating surfaces (rt_shading.layers): two boxes in ONE mesh whose front and top
faces cross at a shallow angle. Where the first two surfaces along a sample lie within the
depth budget, the sample is an edge sample; everything else must be judged exact.

The oracle is float64 ray casting against the two analytic boxes (slab test), independent of
both renderers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rt_shading import cameras
from rt_shading.layers import depth_budget, surface_layers
from validate.runner import RunSettings, run_scene
from validate.scene import shapes

TILT_DEG = 4.0  # box B is box A scaled (0.6, 1, 1) and rotated about X by this much
SCALE_B = np.array([0.6, 1.0, 1.0])

SCENE = """\
name = "interpenetrating_boxes"
[render]
width = 96
height = 96
ssaa = 2
[camera]
position = [1.2, 1.4, 2.6]
target = [0.0, 0.0, 0.0]
fov = 40.0
[[lights]]
type = "point"
position = [2.0, 3.0, 3.0]
intensity = 8.0
[materials.grey]
kd = 0.7
[[objects]]
shape = "mesh"
material = "grey"
path = "boxes.obj"
"""


def _box_faces() -> list[list[int]]:
    # corner i at ((i >> 2) & 1, (i >> 1) & 1, i & 1) - 0.5; faces counter-clockwise seen from
    # outside (the computed normals follow the winding)
    return [[1, 3, 2, 0], [6, 7, 5, 4], [4, 5, 1, 0], [3, 7, 6, 2], [2, 6, 4, 0], [5, 7, 3, 1]]


def _rotation_b() -> np.ndarray:
    return shapes.rotation_x(TILT_DEG)


def write_boxes(path: Path) -> None:
    corners = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], float) - 0.5
    b = (corners * SCALE_B) @ _rotation_b().T
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.vstack([corners, b])]
    for base in (0, 8):
        lines += ["f " + " ".join(str(base + c + 1) for c in face) for face in _box_faces()]
    path.write_text("\n".join(lines) + "\n")


def _slab(origin: np.ndarray, direction: np.ndarray, half: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit t (float64, inf where missed) of rays (n, 3) against the box |x| <= half."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (-half - origin) / direction
        t1 = (half - origin) / direction
    near = np.nanmax(np.minimum(t0, t1), axis=1)
    far = np.nanmin(np.maximum(t0, t1), axis=1)
    miss = (near > far) | (far < 0)
    return np.where(miss, np.inf, near), np.where(miss, np.inf, far)


def oracle_gap(scene) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """(view-axis depth of the first surface, gap to the second), (kH, kW) float64."""
    k = scene.render.ssaa
    w, h = scene.render.width * k, scene.render.height * k
    f, right, up = cameras.camera_basis(scene.camera)
    ys, xs = np.mgrid[0:h, 0:w]
    # DESIGN.md's film point -> direction (cameras.film_ray_direction, for all samples at once)
    t = math.tan(math.radians(scene.camera.fov) / 2.0)
    x = ((xs.ravel() + 0.5) / w)[:, None]
    y = ((ys.ravel() + 0.5) / h)[:, None]
    dirs = f + (2 * x - 1) * t * right + (1 - 2 * y) * t * (h / w) * up
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    probe = cameras.film_ray_direction(scene.camera, w, h, 0.5 / w, 0.5 / h)
    np.testing.assert_allclose(dirs[0], probe, atol=1e-15)
    o = np.tile(np.asarray(scene.camera.position, float), (len(dirs), 1))
    a_in, a_out = _slab(o, dirs, np.full(3, 0.5))
    r = _rotation_b()  # world = R (S local): rays into B's rotated frame, t unchanged
    b_in, b_out = _slab(o @ r, dirs @ r, 0.5 * SCALE_B)
    hits = np.sort(np.stack([a_in, a_out, b_in, b_out], axis=1), axis=1)
    cos = dirs @ f
    first, second = hits[:, 0] * cos, hits[:, 1] * cos
    with np.errstate(invalid="ignore"):
        gap = second - first
    return first.reshape(h, w), gap.reshape(h, w)


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    from validate.scene.loader import load_scene

    folder = tmp_path_factory.mktemp("boxes")
    write_boxes(folder / "boxes.obj")
    (folder / "boxes.toml").write_text(SCENE)
    return load_scene(folder / "boxes.toml")


def test_crossing_samples_match_the_float64_oracle(boxes) -> None:  # type: ignore[no-untyped-def]
    layers = surface_layers(boxes)
    first, gap = oracle_gap(boxes)
    with np.errstate(invalid="ignore"):
        budget = depth_budget(boxes, first)
    found = layers.crossing
    assert found.sum() > 0
    # The oracle's crossing band (half the budget, so that the raster's own round-off cannot
    # move a sample out of it) is found; every found sample is within twice the budget.
    both = np.isfinite(gap)  # two surfaces along the sample
    sure = both & (gap <= 0.5 * budget)
    assert sure.sum() > 0
    assert found[sure].all(), f"{int((sure & ~found).sum())} oracle crossings missed"
    loose = both & (gap <= 2.0 * budget)
    # (a sample the oracle misses but the raster hits lies on a silhouette to within
    # round-off: an edge sample either way, not a crossing to check)
    stray = found & ~loose & np.isfinite(first)
    assert not stray.any(), f"{int(stray.sum())} samples flagged away from any crossing"
    # the raster's first depth is the oracle's (float32 interpolation of clip w)
    hit = np.isfinite(first)
    np.testing.assert_allclose(layers.depth[..., 0][hit], first[hit], rtol=1e-5)


def test_interpenetration_masked_and_the_rest_exact(boxes) -> None:  # type: ignore[no-untyped-def]
    result = run_scene(boxes, RunSettings(timing_frames=0))
    counts = result.mask_counts
    samples = result.raster.meta["intersection_samples"]
    m = result.metrics
    assert m is not None
    print(f"masked: {samples} samples, {counts['intersection']} pixels; interior "
          f"{counts['interior']} pixels: rel_mae {m.rel_mae:.3g}, max_rel {m.max_rel:.3g}; "
          f"shadow[0] (reported) max {result.deviations['shadow[0]'].metrics.max_rel:.3g}")
    assert counts["intersection"] > 0 and samples > 0
    assert result.passed, result.verdict.reasons  # the exact default tolerance, the rest
    # the masked pixels are excluded from the interior and counted with the edges
    assert not (result.interior & result.raster.intersection).any()
    assert result.deviations["shadow[0]"].expectation == "report"



def test_the_same_concave_mesh_fails_only_when_it_asserts_no_shadow(boxes) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    absent = dataclasses.replace(boxes, expect=dataclasses.replace(boxes.expect, shadow="absent"))
    result = run_scene(absent, RunSettings(timing_frames=0))
    assert not result.passed
    assert any("shadow[0] was expected absent" in r for r in result.verdict.reasons)
