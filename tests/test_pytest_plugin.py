"""The rt_validate pytest plugin (validate.pytest_plugin), run inside pytest with ``pytester``:
a passing and a failing scene, the update and variant options, and pytest-xdist workers sharing
one cache. (The scalar_rgb fallback cannot be used here: the foundation's Python integrator
crashes in scalar variants.)"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

from tests.conftest import REFERENCE_SCENES
from validate.reference import cache as c

pytestmark = pytest.mark.usefixtures("gl_context", "mitsuba_variant")


def small_copy(src: Path, folder: Path, size: int = 32) -> Path:
    """A reference scene at a small resolution (same content otherwise)."""
    text = src.read_text()
    text = re.sub(r"(?m)^width = \d+", f"width = {size}", text)
    text = re.sub(r"(?m)^height = \d+", f"height = {size}", text)
    out = folder / src.name
    out.write_text(text)
    return out


BAD = """
name = "wrong_expectation"
description = "one plane under one light cannot shadow itself, yet the scene expects a shadow"
[render]
width = 32
height = 32
[camera]
position = [0, 2, 2]
target = [0, 0, 0]
[[lights]]
type = "point"
position = [0, 1, 0]
intensity = 1.0
[materials.m]
kd = 0.7
[[objects]]
shape = "plane"
material = "m"
[expect]
shadow = "present"
"""


@pytest.fixture
def scene_files(pytester: pytest.Pytester) -> dict[str, Path]:
    folder = pytester.path / "scenes"
    folder.mkdir()
    (folder / "bad.toml").write_text(BAD)
    return {"good": small_copy(REFERENCE_SCENES / "point_plane_red.toml", folder),
            "spot": small_copy(REFERENCE_SCENES / "spot_plane_cone.toml", folder),
            "bad": folder / "bad.toml"}


def test_fixture_passes_good_scene_and_fails_bad_one_with_metrics_and_images(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    pytester.makepyfile(test_scenes=textwrap.dedent(f"""
        def test_good(rt_validate):
            result = rt_validate(r"{scene_files['good']}")
            assert result.passed and result.metrics.rel_mae < 1e-5

        def test_bad(rt_validate):
            rt_validate(r"{scene_files['bad']}")
        """))
    cache, out = tmp_path / "cache", tmp_path / "images"
    res = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-out", str(out))
    res.assert_outcomes(passed=1, failed=1)
    text = res.stdout.str()
    assert "rt_validate: " in text and "wrong_expectation) FAILED" in text
    assert re.search(r"interior: rel_mae [0-9.e-]+, max_rel [0-9.e-]+ at pixel", text)
    assert "tolerance rel_mae <= 2e-05" in text
    assert "shadow[0] was expected present" in text
    paths = re.findall(r"(?:raster|reference|error)_(?:png|exr): (\S+)", text)
    assert len(paths) >= 4 and all(Path(p).is_file() for p in paths)
    assert all(str(out) in p for p in paths)
    # two scenes, each a coverage pass (the interior mask), a light pass and a shadow pass
    assert "6 rendered, 0 cached" in text

    again = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-out", str(out))
    again.assert_outcomes(passed=1, failed=1)
    assert "0 rendered, 6 cached" in again.stdout.str()
    entries = {p: p.stat().st_mtime_ns for p in c.ReferenceCache(root=cache).entries()}

    updated = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-update-refs",
                                           "test_scenes.py::test_good")
    updated.assert_outcomes(passed=1)
    assert "3 rendered, 0 cached" in updated.stdout.str()
    changed = [p for p, t in entries.items() if p.stat().st_mtime_ns != t]
    assert len(changed) == 3  # only the good scene's three entries were replaced

    bad_variant = pytester.runpytest_inprocess("--rt-cache-dir", str(cache), "--rt-variant",
                                               "no_such_variant", "test_scenes.py::test_good")
    bad_variant.assert_outcomes(failed=1)
    assert "'no_such_variant' is not available" in bad_variant.stdout.str()


def test_xdist_workers_share_the_cache_and_the_variant_option(
        pytester: pytest.Pytester, scene_files, tmp_path) -> None:  # type: ignore[no-untyped-def]
    pytester.makepyfile(test_parallel=textwrap.dedent(f"""
        import pytest

        @pytest.mark.parametrize("copy", [1, 2])
        @pytest.mark.parametrize("scene", [r"{scene_files['good']}", r"{scene_files['spot']}"])
        def test_scene(rt_validate, scene, copy):
            result = rt_validate(scene)
            assert result.reference_meta["variant"] == "llvm_ad_rgb"
        """))
    cache = tmp_path / "cache"
    res = pytester.runpytest_subprocess("-n", "2", "--rt-cache-dir", str(cache),
                                        "--rt-variant", "llvm_ad_rgb", "-p", "no:cacheprovider")
    res.assert_outcomes(passed=4)
    store = c.ReferenceCache(root=cache)
    assert len(store.entries()) == 6  # 2 scenes x (coverage, light, shadow), each stored once
    assert store.verify() == []
