"""Error models on disk (validate.judge.modelcache): the cube-map resampling model's
oscillation read back equals the computed one bit for bit and is not recomputed; the key follows
the inputs' content (the lat-long map, the cube size, the directions) and the source of the code
that computes it; a damaged entry is rebuilt; the disk cache follows the cube faces' (off
with it)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from rt_shading import cubecache
from validate.judge import modelcache, models

SIZE = 8


@pytest.fixture
def folder(tmp_path: Path):  # type: ignore[no-untyped-def]
    cubecache.configure(tmp_path / "cache")
    yield tmp_path
    cubecache._configured.clear()


def _inputs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    latlong = rng.uniform(0.0, 4.0, (16, 32, 3)).astype(np.float32)
    d = rng.normal(size=(200, 3))
    return latlong, d / np.linalg.norm(d, axis=1, keepdims=True)


def _entries(folder: Path) -> list[Path]:
    return sorted((folder / "cache" / "models").glob("*/*.npz"))


def _no_recompute(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    def fail(*args: object) -> np.ndarray:
        raise AssertionError("recomputed although an entry holds it")

    monkeypatch.setattr(models, "cube_oscillation", fail)


def test_the_read_back_oscillation_equals_the_computed_one(folder: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    latlong, d = _inputs()
    computed = models.cube_oscillation(latlong, SIZE, d)
    first = models.cached_cube_oscillation(latlong, SIZE, d)
    assert len(_entries(folder)) == 1
    _no_recompute(monkeypatch)
    second = models.cached_cube_oscillation(latlong, SIZE, d)
    np.testing.assert_array_equal(first, computed)
    np.testing.assert_array_equal(second, computed)
    assert second.dtype == computed.dtype and second.shape == (len(d), 3)


def test_the_key_is_the_content_of_every_input(folder: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    latlong, d = _inputs()
    models.cached_cube_oscillation(latlong, SIZE, d)
    models.cached_cube_oscillation(latlong.copy(), SIZE, d.copy())  # same content: same entry
    assert len(_entries(folder)) == 1
    changed = latlong.copy()
    changed[3, 5, 1] += 1.0  # one texel
    moved = d.copy()
    moved[7] = -moved[7]  # one direction
    for args in ((changed, SIZE, d), (latlong, SIZE * 2, d), (latlong, SIZE, moved),
                 (latlong.astype(np.float64), SIZE, d)):  # the same values in another dtype
        np.testing.assert_array_equal(models.cached_cube_oscillation(*args),
                                      models.cube_oscillation(*args))
    assert len(_entries(folder)) == 5
    _no_recompute(monkeypatch)
    models.cached_cube_oscillation(changed, SIZE, d)  # each of them is read back now


def test_the_key_follows_the_source_of_the_code(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    module = tmp_path / "pkg_model_code.py"
    module.write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "pkg_model_code", raising=False)
    latlong, d = _inputs()
    inputs = {"latlong": latlong, "d": d, "size": SIZE}
    key = modelcache.model_key("m", inputs, ("pkg_model_code",))
    assert modelcache.model_key("m", dict(inputs), ("pkg_model_code",)) == key
    assert modelcache.model_key("other", inputs, ("pkg_model_code",)) != key
    module.write_text("X = 2\n")  # an edit of the code that computes the model
    assert modelcache.model_key("m", inputs, ("pkg_model_code",)) != key
    # the oscillation's own key names the modules it is computed by
    assert {"validate.judge.models", "validate.judge.lookups",
            "validate.scene.environments"} <= set(models.OSCILLATION_CODE)


def test_a_damaged_entry_is_rebuilt(folder: Path) -> None:
    latlong, d = _inputs()
    good = models.cached_cube_oscillation(latlong, SIZE, d)
    (entry,) = _entries(folder)
    for damage in (entry.read_bytes()[:-50], b"not a zip"):
        entry.write_bytes(damage)
        value, from_disk = modelcache.load_or_build(
            "cube_oscillation", {"latlong": latlong, "size": SIZE, "d": d, "grid": models.GRID},
            models.OSCILLATION_CODE, lambda: models.cube_oscillation(latlong, SIZE, d))
        assert not from_disk
        np.testing.assert_array_equal(value, good)
    value, from_disk = modelcache.load_or_build(
        "cube_oscillation", {"latlong": latlong, "size": SIZE, "d": d, "grid": models.GRID},
        models.OSCILLATION_CODE, lambda: models.cube_oscillation(latlong, SIZE, d))
    assert from_disk  # rewritten whole
    np.testing.assert_array_equal(value, good)


def test_the_disk_cache_is_off_with_the_cube_faces(folder: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    latlong, d = _inputs()
    cubecache.configure(None)
    assert modelcache.root() is None
    np.testing.assert_array_equal(models.cached_cube_oscillation(latlong, SIZE, d),
                                  models.cube_oscillation(latlong, SIZE, d))
    assert not (folder / "cache").exists()
    cubecache.configure(folder / "cache")
    assert modelcache.root() == folder / "cache" / "models"
    monkeypatch.setenv(cubecache.OFF_VAR, "1")
    assert modelcache.root() is None


def test_an_unwritable_folder_warns_and_still_answers(folder: Path) -> None:
    (folder / "cache").write_text("a file where the folder should be")
    latlong, d = _inputs()
    with pytest.warns(RuntimeWarning, match="error-model cache .* cannot write"):
        value = models.cached_cube_oscillation(latlong, SIZE, d)
    np.testing.assert_array_equal(value, models.cube_oscillation(latlong, SIZE, d))


def test_inputs_of_another_type_are_refused() -> None:
    with pytest.raises(TypeError, match="model cache input of type list"):
        modelcache.model_key("m", {"x": [1, 2]}, ())  # type: ignore[dict-item]
