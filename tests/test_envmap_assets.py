"""The environment assets: tools/make_envmaps.py makes exactly the committed procedural maps,
and they show what they promise (sun, sharp horizon, axis labels where their axes are)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REFERENCE_SCENES, ROOT
from validate.scene import environments as env
from validate.scene import imageio

ENVMAPS = REFERENCE_SCENES / "envmaps"
SCRIPT = ROOT / "tools" / "make_envmaps.py"


def _script_module():  # type: ignore[no-untyped-def]
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_envmaps", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("envmaps")
    subprocess.run([sys.executable, str(SCRIPT), "--out", str(out)], check=True,
                   capture_output=True)
    return out


@pytest.mark.parametrize("name", ["sky_markers.exr", "gradient.exr", *(
    f"gradient_faces/{f}.exr" for f in ("px", "nx", "py", "ny", "pz", "nz"))])
def test_committed_maps_are_what_the_script_makes(regenerated: Path, name: str) -> None:
    """(The labels are drawn with Pillow's built-in font: a Pillow release that draws glyphs
    differently changes the sky, and the committed file must then be regenerated.)"""
    np.testing.assert_array_equal(imageio.read_exr_rgb(regenerated / name),
                                  imageio.read_exr_rgb(ENVMAPS / name))


def test_sky_has_its_sun_horizon_and_constant_poles() -> None:
    mod = _script_module()
    sky = imageio.read_exr_rgb(ENVMAPS / "sky_markers.exr")
    h, w = sky.shape[:2]
    assert (h, w) == (513, 1024)
    sun = env.sample_latlong(sky, env.direction_from_latlong_uv(
        *env.latlong_uv_from_direction(mod.SUN_DIRECTION[None] / np.linalg.norm(mod.SUN_DIRECTION))))
    np.testing.assert_allclose(sun[0], mod.SUN_RADIANCE, rtol=1e-6)
    # the horizon is a one-texel step: row (H-1)/2 is y = 0 (sky), the next row is ground
    column = 3 * w // 8  # away from labels and the sun
    assert sky[(h - 1) // 2, column].min() > 0.5 and sky[(h - 1) // 2 + 1, column].max() < 0.2
    for row in (0, h - 1):  # the poles are single directions
        np.testing.assert_array_equal(sky[row], np.broadcast_to(sky[row, :1], sky[row].shape))


@pytest.mark.parametrize("axis", range(6))
def test_each_axis_label_sits_on_its_axis(axis: int) -> None:
    """The pixels of each label's colour cluster around that axis's direction, and the label is
    not mirrored: the letter, which has more ink than the sign before it, lies right of the
    label's centre for a viewer at the centre looking along the axis."""
    mod = _script_module()
    sky = imageio.read_exr_rgb(ENVMAPS / "sky_markers.exr")
    name, forward, right, _ = mod._label_frames()[axis]
    color = np.array(mod.LABEL_COLORS[name[1]], np.float32)
    d = env.latlong_texel_directions(*sky.shape[:2])
    hit = np.all(sky == color, axis=-1) & ((d @ forward) > 0.5)
    assert hit.sum() > 20
    mean = d[hit].mean(axis=0)
    assert np.dot(mean / np.linalg.norm(mean), forward) > 0.99
    # ink centroid on the tangent plane, texels weighted by their solid angle (sin theta)
    sin_theta = np.sqrt(np.maximum(0.0, 1.0 - d[..., 1] ** 2))[hit]
    lateral = (d[hit] @ right) / (d[hit] @ forward)
    assert float((lateral * sin_theta).sum() / sin_theta.sum()) > 0.01


def test_gradient_assets_are_the_function() -> None:
    mod = _script_module()
    grad = imageio.read_exr_rgb(ENVMAPS / "gradient.exr")
    d = env.latlong_texel_directions(*grad.shape[:2]).reshape(-1, 3)
    np.testing.assert_allclose(grad.reshape(-1, 3), mod.gradient_rgb(d), rtol=1e-6)
    faces = np.stack([imageio.read_exr_rgb(ENVMAPS / "gradient_faces" / f"{f}.exr")
                      for f in mod.FACE_FILES])
    n = faces.shape[1]
    want = mod.gradient_rgb(env.face_texel_directions(n).reshape(-1, 3)).reshape(faces.shape)
    np.testing.assert_allclose(faces, want, rtol=1e-6)


def test_cc0_copies_have_no_negative_radiance() -> None:
    from validate.scene import assets

    for name in ("courtyard.exr", "sunset.exr"):
        data = assets.load_environment(ENVMAPS / name)  # the loader rejects negative values
        assert data.shape == (512, 1024, 3) and data.min() >= 0.0
    assert assets.load_environment(ENVMAPS / "sunset.exr").max() == 6520.0


def test_grey_alpha_png_environment_is_grey(tmp_path: Path) -> None:
    # A grey + alpha PNG decodes to (H, W, 2); the environment must be its grey broadcast to
    # RGB (alpha dropped), not a 2-channel array that fails later inside the cube conversion.
    from PIL import Image

    from validate.scene import assets

    grey = np.arange(5 * 8, dtype=np.uint8).reshape(5, 8) * 6
    Image.fromarray(np.dstack([grey, np.full_like(grey, 77)]), "LA").save(tmp_path / "la.png")
    Image.fromarray(grey, "L").save(tmp_path / "l.png")
    la = assets.load_environment(tmp_path / "la.png")
    assert la.shape == (5, 8, 3)
    np.testing.assert_array_equal(la, assets.load_environment(tmp_path / "l.png"))
