"""The reference cache (validate.reference.cache): what its key depends on, hits and misses, corrupt and
truncated entries, explicit updates, and its location."""

from __future__ import annotations

import logging
import shutil
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from validate.reference import cache as c
from validate.reference.mitsuba.adapter import ReferenceImage
from validate.scene.loader import load_scene
from validate.scene.model import Scene
from validate.scene.passes import PassSpec, model_passes

ASSET = Path(__file__).resolve().parent / "conformance" / "assets" / "checker_marked.png"
LIGHT0 = PassSpec("light[0]", "delta", 0)

SCENE = """
    name = "cache_probe"
    description = "a plane under a point light"
    tags = ["cache"]
    [render]
    width = 16
    height = 16
    [camera]
    position = [0, 2, 2]
    target = [0, 0, 0]
    [[lights]]
    type = "point"
    position = [0, 1, 0]
    intensity = 1.0
    [materials.m]
    kd = {kd}
    diffuse_map = "checker.png"
    [[objects]]
    shape = "plane"
    material = "m"
    [reference]
    seed = {seed}
    [expect]
    note = "{note}"
    """


@pytest.fixture
def write_scene(tmp_path: Path) -> Callable[..., Scene]:
    shutil.copy(ASSET, tmp_path / "checker.png")

    def _write(kd: str = "0.5", seed: int = 0, note: str = "", name: str = "s.toml",
               **replace: str) -> Scene:
        text = textwrap.dedent(SCENE.format(kd=kd, seed=seed, note=note))
        for old, new in replace.items():
            text = text.replace(old, new)
        (tmp_path / name).write_text(text)
        return load_scene(tmp_path / name)

    return _write


class FakeRenderer:
    """Stands in for Mitsuba where only the cache's logic is under test: an image that depends
    on the call count, so a re-render is visible."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, scene: Scene, spec: PassSpec, *, variant: str | None = None,
                 spp: int | None = None) -> ReferenceImage:
        self.calls += 1
        h, w = scene.render.height, scene.render.width
        rgb = np.full((h, w, 3), float(self.calls), np.float32)
        return ReferenceImage(rgb=rgb, variance=None, time_s=0.5, spp=1, seed=0,
                              stochastic=False, meta={"pass": spec.name})


def key(scene: Scene, spec: PassSpec = LIGHT0, spp: int | None = None,
        variant: str = "llvm_ad_rgb", llvm: str = "19.1.7") -> str:
    return c.make_key(scene, spec, spp, variant, llvm).digest


# -- the key -------------------------------------------------------------------------------
def test_key_ignores_what_does_not_affect_the_pass(write_scene) -> None:  # type: ignore[no-untyped-def]
    base = key(write_scene())
    assert key(write_scene()) == base  # deterministic
    assert key(write_scene(note="accepted")) == base  # [expect] judges, it does not render
    renamed = write_scene(name="other.toml", **{'"cache_probe"': '"renamed"',
                                                "a plane under": "one plane under",
                                                '["cache"]': '["x", "y"]'})
    assert key(renamed) == base


def test_key_changes_with_everything_that_affects_the_pass(write_scene, tmp_path,
                                                          monkeypatch) -> None:  # type: ignore[no-untyped-def]
    scene = write_scene()
    base = key(scene)
    changed = {
        "material": key(write_scene(kd="0.6")),
        "seed": key(write_scene(seed=1)),
        "light": key(write_scene(**{"intensity = 1.0": "intensity = 1.5"})),
        "resolution": key(write_scene(**{"width = 16": "width = 17"})),
        "pass": key(scene, PassSpec("shadow[0]", "shadow", 0, "light[0]")),
        "spp": key(scene, spp=64),
        "variant": key(scene, variant="scalar_rgb", llvm=""),
        "llvm": key(scene, llvm="20.1.0"),
    }
    monkeypatch.setattr(c, "_package_versions", lambda: {"mitsuba": "3.9.2", "drjit": "1.5.0"})
    changed["mitsuba version"] = key(scene)
    monkeypatch.undo()
    monkeypatch.setattr(c, "reference_code_digest", lambda: "0" * 64)
    changed["adapter code"] = key(scene)
    monkeypatch.undo()
    # the asset's BYTES matter, not its name or time stamp
    png = tmp_path / "checker.png"
    data = bytearray(png.read_bytes())
    from validate.scene import imageio

    img = imageio.read_png(png).copy()
    img[0, 0, :3] = 255 - img[0, 0, :3]
    imageio.write_png(png, img[..., :3] if img.shape[2] > 3 else img)
    changed["asset bytes"] = key(write_scene())
    png.write_bytes(bytes(data))
    assert key(write_scene()) == base
    same = [name for name, k in changed.items() if k == base]
    assert not same, f"the key ignores: {same}"
    assert len(set(changed.values())) == len(changed)


def test_key_rejects_values_it_cannot_represent() -> None:
    with pytest.raises(TypeError, match="cannot key"):
        c.canonical(object())


# -- hits, misses, corruption ----------------------------------------------------------------
def test_miss_then_hit_returns_the_stored_image(write_scene, tmp_path) -> None:  # type: ignore[no-untyped-def]
    scene = write_scene()
    fake = FakeRenderer()
    cache = c.ReferenceCache.open(tmp_path / "cache", render=fake, variant="llvm_ad_rgb")
    ref, cached = cache.get(scene, LIGHT0)
    assert not cached and fake.calls == 1
    again, cached = cache.get(scene, LIGHT0)
    assert cached and fake.calls == 1
    assert np.array_equal(again.rgb, ref.rgb) and again.time_s == ref.time_s
    # a new process (a new cache object) reads it too
    other = c.ReferenceCache.open(tmp_path / "cache", render=fake, variant="llvm_ad_rgb")
    assert other.get(scene, LIGHT0)[1] and fake.calls == 1
    assert cache.stats.hits == 1 and cache.stats.rendered == 1
    assert len(cache.entries()) == 1 and cache.verify() == []


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty", "foreign"])
def test_corrupt_entry_is_detected_and_rerendered(write_scene, tmp_path, caplog,
                                                  damage: str) -> None:  # type: ignore[no-untyped-def]
    scene = write_scene()
    fake = FakeRenderer()
    cache = c.ReferenceCache.open(tmp_path / "cache", render=fake, variant="llvm_ad_rgb")
    cache.get(scene, LIGHT0)
    path = cache.entries()[0]
    data = bytearray(path.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0x40
    elif damage == "truncate":
        data = data[: len(data) - 100]
    elif damage == "empty":
        data = bytearray()
    else:  # another key's (valid) entry copied over this one
        cache.get(write_scene(kd="0.7"), LIGHT0)
        other = next(p for p in cache.entries() if p != path)
        data = bytearray(other.read_bytes())
    path.write_bytes(bytes(data))
    assert [p for p, _ in cache.verify()] == [path]
    fresh = c.ReferenceCache.open(tmp_path / "cache", render=fake, variant="llvm_ad_rgb")
    calls = fake.calls
    with caplog.at_level(logging.WARNING, logger="validate.reference.cache"):
        _ref, cached = fresh.get(scene, LIGHT0)
    assert not cached and fake.calls == calls + 1
    assert fresh.stats.corrupt == 1
    assert len(fresh.messages) == 1 and "corrupt" in fresh.messages[0]
    assert str(path) in fresh.messages[0] and "re-rendering" in fresh.messages[0]
    assert any("corrupt" in r.getMessage() for r in caplog.records)
    assert fresh.verify() == []
    assert fresh.get(scene, LIGHT0)[1]


def test_update_rerenders_once_per_process(write_scene, tmp_path) -> None:  # type: ignore[no-untyped-def]
    scene = write_scene()
    fake = FakeRenderer()
    c.ReferenceCache.open(tmp_path / "cache", render=fake, variant="llvm_ad_rgb").get(scene,
                                                                                     LIGHT0)
    updating = c.ReferenceCache.open(tmp_path / "cache", render=fake, update=True,
                                     variant="llvm_ad_rgb")
    ref, cached = updating.get(scene, LIGHT0)
    assert not cached and fake.calls == 2 and ref.rgb[0, 0, 0] == 2.0
    assert updating.get(scene, LIGHT0)[1] and fake.calls == 2
    reader = c.ReferenceCache.open(tmp_path / "cache", render=fake, variant="llvm_ad_rgb")
    assert reader.get(scene, LIGHT0)[0].rgb[0, 0, 0] == 2.0


def test_next_writer_removes_a_killed_writers_temporary_file(write_scene, tmp_path) -> None:  # type: ignore[no-untyped-def]
    scene = write_scene()
    cache = c.ReferenceCache.open(tmp_path / "cache", render=FakeRenderer(),
                                  variant="llvm_ad_rgb")
    path = cache.path(cache.key(scene, LIGHT0).digest)
    path.parent.mkdir(parents=True)
    stale = path.parent / f".{path.name}.abc123.tmp"
    stale.write_bytes(b"half an entry")
    cache.get(scene, LIGHT0)
    assert not stale.exists() and path.exists()


def test_cache_location(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("VALIDATE_CACHE_DIR", str(tmp_path / "env"))
    assert c.cache_root() == tmp_path / "env"
    assert c.cache_root(tmp_path / "cli") == tmp_path / "cli"  # --cache-dir wins
    monkeypatch.delenv("VALIDATE_CACHE_DIR")
    from platformdirs import user_cache_dir

    assert c.cache_root() == Path(user_cache_dir("rt-shading-validate"))


def test_unusable_cache_folder_is_a_clear_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(c.CacheError, match="cannot use as the reference cache"):
        c.ReferenceCache.open(blocker)


def test_real_reference_round_trips_bit_for_bit(make_scene, tmp_path, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba.adapter import render_pass

    scene = make_scene("""
        [render]
        width = 16
        height = 16
        [camera]
        position = [0, 2, 2]
        target = [0, 0, 0]
        [[lights]]
        type = "ambient"
        radiance = 1.0
        [[lights]]
        type = "point"
        position = [0, 1, 0]
        intensity = 1.0
        [materials.m]
        ka = 0.3
        [[objects]]
        shape = "plane"
        material = "m"
        [[objects]]
        shape = "cube"
        material = "m"
        position = [0, 0.6, 0]
        scale = 0.3
        [reference]
        spp = 32
        """)
    cache = c.ReferenceCache.open(tmp_path / "cache")
    ao = PassSpec("ambient_occlusion", "ambient_occlusion", None, "ambient")
    for spec in [*model_passes(scene), ao]:
        _ref, cached = cache.get(scene, spec)
        assert not cached
        hit, cached = c.ReferenceCache.open(tmp_path / "cache").get(scene, spec)
        assert cached
        direct = render_pass(scene, spec)
        for name in ("rgb", "variance", "noise_sample"):
            a, b = getattr(hit, name), getattr(direct, name)
            assert (a is None) == (b is None), name
            if a is not None:
                assert np.array_equal(a, b), f"{spec.name}.{name}"
        assert hit.stochastic == direct.stochastic and hit.spp == direct.spp
        assert hit.meta["variant"] == mitsuba_variant


# -- timed passes (a sweep's measured reference cost, kept with the reference) ---------------
class FakeMeasurement:
    """Stands in for a timed render: counts its calls, each giving another timing."""

    def __init__(self, renderer: FakeRenderer, scene: Scene) -> None:
        self.renderer, self.scene, self.calls = renderer, scene, 0

    def __call__(self) -> tuple[ReferenceImage, dict[str, object]]:
        self.calls += 1
        ref = self.renderer(self.scene, LIGHT0)
        return ref, {"median_s": 0.25 * self.calls, "times_s": [0.25 * self.calls]}


def test_a_timed_pass_is_measured_once_and_read_back_with_its_timing(tmp_path, write_scene) -> None:  # type: ignore[no-untyped-def]
    scene = write_scene()
    renderer = FakeRenderer()
    cache = c.ReferenceCache(root=tmp_path / "cache", render=renderer)
    measure = FakeMeasurement(renderer, scene)
    # an entry written by a plain get has no timing: the first timed request measures it
    cache.get(scene, LIGHT0)
    ref, timing, cached = cache.get_timed(scene, LIGHT0, measure)
    assert (measure.calls, cached, timing["median_s"]) == (1, False, 0.25)
    assert float(ref.rgb[0, 0, 0]) == 2.0
    # another process (a warm run) reads image and timing back and measures nothing
    warm = c.ReferenceCache(root=tmp_path / "cache", render=renderer)
    ref2, timing2, cached2 = warm.get_timed(scene, LIGHT0, measure)
    assert (measure.calls, cached2) == (1, True)
    assert timing2["median_s"] == 0.25 and timing2["times_s"] == [0.25]
    np.testing.assert_array_equal(ref2.rgb, ref.rgb)
    assert warm.stats.hits == 1 and warm.stats.rendered == 0
    # the plain get of the same pass still serves the (timed) entry
    assert warm.get(scene, LIGHT0)[1] is True
    # --retime measures again and replaces the timing
    _, timing3, cached3 = warm.get_timed(scene, LIGHT0, measure, retime=True)
    assert (measure.calls, cached3, timing3["median_s"]) == (2, False, 0.5)
    again = c.ReferenceCache(root=tmp_path / "cache", render=renderer)
    assert again.get_timed(scene, LIGHT0, measure)[1]["median_s"] == 0.5
    assert measure.calls == 2
    assert again.verify() == []


def test_a_source_without_timings_measures_every_time(write_scene) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.sources import DirectReferences, timed_reference

    scene = write_scene()
    measure = FakeMeasurement(FakeRenderer(), scene)
    for n in (1, 2):
        _, timing, cached = timed_reference(DirectReferences(), scene, LIGHT0, measure)
        assert (measure.calls, cached, timing["median_s"]) == (n, False, 0.25 * n)


def test_the_code_digest_is_memoised_by_the_files_stat_not_by_the_process(
        tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The adapter's source is hashed once per process while it is unchanged; an edit (another
    size or time stamp) changes the digest, and a file changed within RACY_S is never
    memoised, so a same-size edit within its time stamp's granularity counts too."""
    import hashlib
    import os
    import time

    source = tmp_path / "adapter.py"
    monkeypatch.setattr(c, "reference_code_files", lambda: [("adapter.py", source)])
    monkeypatch.setattr(c, "_code_digests", {})

    def expected(text: str) -> str:
        return hashlib.sha256(b"adapter.py\0" + text.encode()).hexdigest()

    source.write_text("X = 1\n")
    old = time.time() - 10 * c.RACY_S
    os.utime(source, (old, old))
    assert c.reference_code_digest() == expected("X = 1\n")
    assert len(c._code_digests) == 1  # memoised: old enough
    source.write_text("X = 2\n")  # same size, a new time stamp
    assert c.reference_code_digest() == expected("X = 2\n")
    stamp = source.stat().st_mtime_ns
    source.write_text("X = 3\n")  # same size, and the same time stamp forced back
    os.utime(source, ns=(stamp, stamp))
    assert c.reference_code_digest() == expected("X = 3\n")
    assert len(c._code_digests) == 1  # the recent versions were not memoised
