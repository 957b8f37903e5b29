"""The machine-facing parts: variant probing that never aborts the main process, a clear error
when there is no GL, and Mitsuba conventions the adapter relies on."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from validate.errors import MitsubaError
from validate.reference.mitsuba import variants


def test_probe_detects_a_process_abort(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # An LLVM abort kills the probe subprocess, never us: simulate it
    monkeypatch.setattr(variants, "_PROBE", "import os; os.abort()")
    ok, llvm, detail = variants.probe_variant("llvm_ad_rgb")
    assert not ok and llvm == ""
    assert "exited with status" in detail


def test_probe_of_the_default_variant_succeeds_here() -> None:
    ok, llvm, detail = variants.probe_variant("llvm_ad_rgb")
    assert ok, detail
    assert int(llvm.split(".")[0]) >= 16, "drjit should use a new enough libLLVM"


def test_fallback_to_scalar_with_a_warning(monkeypatch, tmp_path) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(variants, "_chosen", None)
    monkeypatch.setenv("VALIDATE_CACHE_DIR", str(tmp_path))  # no cached verdict
    monkeypatch.setattr(variants, "_record_folder", [])  # nor one an earlier --cache-dir set
    monkeypatch.setattr(variants, "probe_variant", lambda v, timeout=0: (False, "", "aborted"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        choice = variants.choose_variant()
    assert choice.variant == "scalar_rgb"
    assert "falling back" in choice.fallback_reason.lower()
    assert any("scalar_rgb" in str(w.message) for w in caught)
    # an explicitly requested variant that fails is an error, not a silent fallback
    monkeypatch.setattr(variants, "_chosen", None)
    with pytest.raises(MitsubaError, match="not usable"):
        variants.choose_variant("llvm_ad_rgb")
    monkeypatch.setattr(variants, "_chosen", None)


def test_unknown_variant_is_a_clear_error(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(variants, "_chosen", None)
    with pytest.raises(MitsubaError, match="not available"):
        variants.choose_variant("vulkan_rgb")
    monkeypatch.setattr(variants, "_chosen", None)


def test_libllvm_is_found() -> None:
    found = variants.find_libllvm()
    assert found is not None and "LLVM" in found


def test_no_gl_is_a_clear_error_not_a_crash() -> None:
    code = ("from rt_shading.context import get_context\n"
            "from rt_shading.errors import GLUnavailableError\n"
            "try:\n    get_context()\nexcept GLUnavailableError as e:\n    print('CLEAR', e)\n")
    env = dict(os.environ, RT_SHADING_GL_BACKEND="no-such-backend")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env=env, check=False, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "CLEAR" in result.stdout and "libegl1" in result.stdout


def test_spot_pointing_along_the_up_vector_renders(make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # look_at with an up vector parallel to the axis gives NaN in Mitsuba: the adapter must
    # pick another up vector. A spot straight down the world Y axis:
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.passes import model_passes

    scene = make_scene("""
[render]
width = 16
height = 16
[camera]
position = [0.0, 3.0, 0.5]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "spot"
position = [0.0, 2.0, 0.0]
target = [0.0, 0.0, 0.0]
intensity = 5.0
[materials.m]
[[objects]]
shape = "plane"
material = "m"
scale = 4.0
""")
    image = render_pass(scene, model_passes(scene)[0]).rgb
    assert np.all(np.isfinite(image)) and image.max() > 0.1


def test_analytic_sphere_has_the_mesh_uv_layout(make_scene, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    # The analytic reference sphere is Mitsuba's sphere rotated -90 deg about X: its uvs must
    # follow DESIGN.md's layout (u = atan2(-z, x) / 2pi, v = acos(y / r) / pi).
    import mitsuba as mi

    from validate.reference.mitsuba import adapter

    text = """
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
[materials.m]
[[objects]]
shape = "sphere"
material = "m"
radius = 0.8
rotation = [0.0, 30.0, 0.0]
reference_geometry = "analytic"
"""
    scene = make_scene(text)
    shape = mi.load_dict(adapter.object_shape(scene.objects[0], {"type": "diffuse"}))
    theta = np.linspace(0.3, 2.8, 7)
    phi = np.linspace(0.1, 6.1, 7)
    # points on the rotated sphere and their expected uv in object space
    local = np.stack([np.sin(theta) * np.cos(phi), np.cos(theta), -np.sin(theta) * np.sin(phi)],
                     axis=1)
    from validate.scene import shapes

    m = shapes.world_from_object(scene.objects[0])
    world = (m[:3, :3] @ (0.8 * local).T).T + m[:3, 3]
    ray_o = world + 2.0 * (world - m[:3, 3])
    ray_d = -(world - m[:3, 3]) / 0.8
    scene_mi = mi.load_dict({"type": "scene", "s": shape})
    si = scene_mi.ray_intersect(mi.Ray3f(mi.Point3f(ray_o.T.astype(np.float32)),
                                         mi.Vector3f(ray_d.T.astype(np.float32))))
    uv = np.array(si.uv).T
    np.testing.assert_allclose(uv[:, 0], phi / (2 * np.pi), atol=1e-5)
    np.testing.assert_allclose(uv[:, 1], theta / np.pi, atol=1e-5)


SCALAR_SCENE = """
name = "scalar_fallback"
[render]
width = 24
height = 16
ssaa = 2
[camera]
position = [0.0, 1.0, 3.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "spot"
position = [1.0, 2.0, 1.0]
target = [0.0, 0.0, 0.0]
intensity = 6.0
[[lights]]
type = "ambient"
radiance = 0.2
[materials.m]
ka = 0.5
kd = [0.6, 0.5, 0.4]
ks = 0.3
shininess = 20.0
[[objects]]
shape = "sphere"
material = "m"
radius = 0.7
segments = 24
rings = 12
[[objects]]
shape = "plane"
material = "m"
position = [0.0, -0.7, 0.0]
scale = 4.0
[expect]
shadow = "ignore"
ambient_occlusion = "ignore"
"""


def test_scalar_fallback_variant_renders_and_passes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # The fallback must work when llvm_ad_rgb cannot: run a whole scene on scalar_rgb (in a
    # subprocess: the variant is process-global) and judge it like any other.
    (tmp_path / "s.toml").write_text(SCALAR_SCENE)
    out = tmp_path / "out"
    env = dict(os.environ, VALIDATE_CACHE_DIR=str(tmp_path / "cache"))
    result = subprocess.run(
        [sys.executable, "-m", "validate.cli", "run", str(tmp_path / "s.toml"), "--out", str(out),
         "--variant", "scalar_rgb", "--frames", "0", "-q", "--no-baseline"],
        capture_output=True, text=True, env=env, check=False, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    import json

    data = json.loads((out / "results.json").read_text())
    assert data["provenance"]["mitsuba"]["variant"] == "scalar_rgb"
    assert data["scenes"][0]["passed"]
