"""The conformance fixtures (tests/conformance, copied from the spec's shared folder): each scene
must reproduce its independently computed expected image on BOTH renderers, within the fixture
README's tolerance: max relative error 1e-3 over the mask, relative to max(|expected|, 1e-3 * its
maximum)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from validate.scene import imageio
from validate.scene.loader import load_scene

CONFORMANCE = Path(__file__).resolve().parent / "conformance"
SCENES = sorted(p.stem for p in CONFORMANCE.glob("*.toml"))
TOLERANCE = 1e-3  # stated by tests/conformance/README.md


def _expected(name: str) -> tuple[np.ndarray, np.ndarray]:
    image = imageio.read_exr_rgb(CONFORMANCE / f"{name}.expected.exr")
    mask = imageio.read_png(CONFORMANCE / f"{name}.mask.png")[..., 0] > 127
    return image, mask


def _max_rel(test: np.ndarray, expected: np.ndarray, mask: np.ndarray) -> float:
    peak = float(expected[mask].max())
    rel = np.abs(test - expected) / np.maximum(np.abs(expected), 1e-3 * peak)
    return float(rel[mask].max())


def test_all_five_fixtures_present() -> None:
    assert len(SCENES) == 5


@pytest.mark.parametrize("name", SCENES)
def test_raster_matches_expected(name: str, gl_context) -> None:  # type: ignore[no-untyped-def]
    import rt_shading

    expected, mask = _expected(name)
    image = rt_shading.render(load_scene(CONFORMANCE / f"{name}.toml"))
    assert image.rgb.shape == expected.shape
    err = _max_rel(image.rgb, expected, mask)
    assert err <= TOLERANCE, f"{name}: raster max_rel {err:.3g} > {TOLERANCE}"
    # the raster's interior mask is the fixture's mask
    assert np.array_equal(image.interior, mask)


@pytest.mark.parametrize("name", SCENES)
def test_mitsuba_matches_expected(name: str, mitsuba_variant: str) -> None:
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    scene = load_scene(CONFORMANCE / f"{name}.toml")
    expected, mask = _expected(name)
    total = sum(render_pass(scene, spec).rgb for spec in model_passes(scene))
    err = _max_rel(np.asarray(total), expected, mask)
    assert err <= TOLERANCE, f"{name}: Mitsuba ({mitsuba_variant}) max_rel {err:.3g} > {TOLERANCE}"
