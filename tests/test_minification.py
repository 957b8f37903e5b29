"""Minification: the raster-only filters against the supersampled Mitsuba reference.

The checkerboard recedes to the horizon; the reference is the pixel's box integral of the
bilinear texture ([reference] supersample). Where texels are most minified (the far band of
rows), point-sampling filters alias and mipmapped ones must do much better, and the reference's
own noise (a second seed) must be well below the differences it is used to measure.
benchmarks/texture_filters.py prints the full table with raster times.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from validate.judge import metrics
from validate.scene.loader import load_scene
from validate.scene.model import Scene

SCENE = Path(__file__).resolve().parent.parent / "reference_scenes" / \
    "checker_horizon_minification.toml"
FILTERS = ("nearest", "bilinear", "trilinear", "anisotropic")


def with_filter(scene: Scene, texture_filter: str) -> Scene:
    materials = {k: dataclasses.replace(m, texture_filter=texture_filter)
                 for k, m in scene.materials.items()}
    return dataclasses.replace(scene, materials=materials)


def _reference(scene: Scene, seed: int) -> np.ndarray:
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    return sum(render_pass(scene, p, seed=seed).rgb.astype(np.float64)
               for p in model_passes(scene))  # type: ignore[return-value]


@pytest.fixture(scope="module")
def errors(gl_context, mitsuba_variant) -> dict[str, dict[str, float]]:  # type: ignore[no-untyped-def]
    import rt_shading

    scene = with_filter(load_scene(SCENE), "bilinear")
    assert scene.reference.supersample >= 16
    reference = _reference(scene, scene.reference.seed)
    second = _reference(scene, scene.reference.seed + 1)
    interior = rt_shading.render(scene).interior
    rows = np.nonzero(interior.any(axis=1))[0]
    third = (rows.max() + 1 - rows.min()) // 3
    far, near = interior.copy(), interior.copy()
    far[rows.min() + third:] = False
    near[:rows.max() + 1 - third] = False
    out = {"reference": {"far": metrics.compute(second, reference, far).rel_mae,
                         "near": metrics.compute(second, reference, near).rel_mae}}
    for f in FILTERS:
        image = rt_shading.render(with_filter(scene, f)).rgb
        out[f] = {"far": metrics.compute(image, reference, far).rel_mae,
                  "near": metrics.compute(image, reference, near).rel_mae}
    print({k: {b: f"{v:.3g}" for b, v in e.items()} for k, e in out.items()})
    return out


@pytest.mark.parametrize("mipmapped", ["trilinear", "anisotropic"])
def test_mipmaps_cut_the_far_aliasing(errors, mipmapped: str) -> None:  # type: ignore[no-untyped-def]
    for point in ("nearest", "bilinear"):
        assert errors[mipmapped]["far"] < errors[point]["far"], (mipmapped, point)


def test_anisotropic_beats_trilinear_where_the_plane_recedes(errors) -> None:  # type: ignore[no-untyped-def]
    """Trilinear picks the mip level of the footprint's long axis and blurs the short one;
    anisotropic filtering follows the long axis with several probes."""
    assert errors["anisotropic"]["far"] < errors["trilinear"]["far"]


def test_trilinear_overblurs_the_nearer_rows(errors) -> None:  # type: ignore[no-untyped-def]
    """Near the camera the checker squares cover many pixels: point sampling is right except
    at their edges, while trilinear already averages across the foreshortened footprint."""
    assert errors["trilinear"]["near"] > errors["bilinear"]["near"]


def test_reference_noise_is_below_what_it_measures(errors) -> None:  # type: ignore[no-untyped-def]
    best = min(e["far"] for k, e in errors.items() if k != "reference")
    assert errors["reference"]["far"] < 0.5 * best
    assert errors["reference"]["near"] < 0.1 * errors["bilinear"]["near"]
