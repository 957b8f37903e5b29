"""The raster's cube faces on disk (rt_shading.cubecache): read-back faces equal the computed
ones bit for bit, the key follows the file's bytes and the face size (not its name or time), a
damaged entry is rebuilt, and the disk cache can be turned off."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rt_shading import cubecache, cubemaps
from validate.scene import imageio
from validate.scene.model import Environment

SIZE = 8


@pytest.fixture
def folder(tmp_path: Path):  # type: ignore[no-untyped-def]
    cubecache.configure(tmp_path / "cache")
    cubemaps._cube_faces_cached.cache_clear()
    yield tmp_path
    cubecache._configured.clear()
    cubemaps._cube_faces_cached.cache_clear()


def _latlong(path: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    imageio.write_exr(path, rng.uniform(0.0, 4.0, (16, 32, 3)).astype(np.float32))
    return path


def _faces(path: Path, size: int = SIZE) -> cubemaps.CubeFaces:
    cubemaps._cube_faces_cached.cache_clear()  # as a new process would
    return cubemaps.environment_cube_faces(Environment(key="environment", map=path,
                                                       cube_size=size))


def test_cached_faces_equal_the_computed_ones(folder: Path) -> None:
    path = _latlong(folder / "sky.exr")
    computed = cubemaps.cube_faces_from_latlong(imageio.read_exr_rgb(path), SIZE)
    first = _faces(path)
    assert not first.from_disk and first.source == "latlong"
    second = _faces(path)
    assert second.from_disk
    np.testing.assert_array_equal(first.faces, computed)
    np.testing.assert_array_equal(second.faces, computed)
    assert second.faces.dtype == np.float32 and second.faces.shape == (6, SIZE, SIZE, 3)
    assert len(list((folder / "cache" / "cubemaps").glob("*/*.npz"))) == 1


def test_the_key_is_the_content_and_the_size(folder: Path) -> None:
    a = _latlong(folder / "a.exr", seed=1)
    copy = folder / "copy.exr"
    copy.write_bytes(a.read_bytes())
    _faces(a)
    assert _faces(copy).from_disk  # same bytes under another name: the same entry
    assert not _faces(a, size=4).from_disk  # another face size: another entry
    _latlong(a, seed=2)  # new bytes under the old name
    rebuilt = _faces(a)
    assert not rebuilt.from_disk
    np.testing.assert_array_equal(rebuilt.faces,
                                  cubemaps.cube_faces_from_latlong(imageio.read_exr_rgb(a), SIZE))


def test_a_damaged_entry_is_rebuilt(folder: Path) -> None:
    path = _latlong(folder / "sky.exr")
    good = _faces(path).faces
    (entry,) = (folder / "cache" / "cubemaps").glob("*/*.npz")
    entry.write_bytes(entry.read_bytes()[:-100])
    again = _faces(path)
    assert not again.from_disk
    np.testing.assert_array_equal(again.faces, good)
    assert _faces(path).from_disk  # rewritten whole


def test_the_disk_cache_can_be_off(folder: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    path = _latlong(folder / "sky.exr")
    cubecache.configure(None)
    assert cubecache.root() is None
    assert not _faces(path).from_disk and not _faces(path).from_disk
    assert not (folder / "cache").exists()
    cubecache.configure(folder / "cache")
    monkeypatch.setenv(cubecache.OFF_VAR, "1")
    assert cubecache.root() is None
