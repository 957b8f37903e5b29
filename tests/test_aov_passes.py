"""Shared launches: a scene's deterministic reference passes rendered in one Mitsuba launch,
each pass in its own AOV (validate.reference.mitsuba.aov_passes), cached pass by pass
(validate.reference.shared_launch)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from tests.conftest import REFERENCE_SCENES
from validate.reference.cache import ReferenceCache
from validate.reference.mitsuba import adapter
from validate.reference.sources import DirectReferences
from validate.scene.passes import COVERAGE, PASS_KINDS

ENVMAP = REFERENCE_SCENES / "envmaps" / "sky_markers.exr"

# Every batchable kind: two delta lights (delta + shadow each), ambient, a mirror and a diffuse
# ball under an environment (reflection, background, parallax): 8 passes, two launches.
SCENE = """
name = "shared_launch"
[render]
width = 24
height = 20
ssaa = 2
[camera]
position = [0.0, 0.6, 3.4]
target = [0.0, 0.0, 0.0]
fov = 50.0
[[lights]]
type = "point"
position = [2.0, 3.0, 3.0]
intensity = 25.0
[[lights]]
type = "directional"
direction = [-0.3, -1.0, -0.2]
irradiance = 1.5
[[lights]]
type = "ambient"
radiance = 0.2
[environment]
map = "sky.exr"
cube_size = 16
[materials.mirror]
kd = 0.2
ks = 0.3
shininess = 20.0
ka = 0.5
kr = 0.7
[materials.red]
kd = [0.8, 0.05, 0.05]
ka = 0.3
[[objects]]
shape = "sphere"
material = "mirror"
radius = 0.75
[[objects]]
shape = "sphere"
material = "red"
radius = 0.3
position = [0.9, 0.0, 0.4]
"""


@pytest.fixture
def scene(make_scene, mitsuba_variant, tmp_path):  # type: ignore[no-untyped-def]
    if not adapter.shares_launches():
        pytest.skip(f"{mitsuba_variant}: no shared launches in a scalar variant")
    shutil.copy(ENVMAP, tmp_path / "sky.exr")
    return make_scene(SCENE)


def test_every_batchable_kind_is_deterministic_and_not_coverage() -> None:
    for kind in adapter.BATCHABLE_KINDS:
        assert not PASS_KINDS[kind].stochastic and PASS_KINDS[kind].role != "auxiliary"


def test_padding_makes_the_film_a_power_of_two_of_at_most_16_channels(mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba import aov_passes

    for passes in range(1, aov_passes.MAX_PASSES_PER_LAUNCH + 1):
        aovs = 3 * (passes - 1)
        channels = aov_passes.FILM_BASE_CHANNELS + aovs + aov_passes.padding(aovs)
        assert channels & (channels - 1) == 0 and channels <= 16
    assert aov_passes.padding(0) == 0  # one pass: the film of its own launch


def test_shared_launch_matches_each_pass_s_own_launch(scene) -> None:  # type: ignore[no-untyped-def]
    specs = adapter.batch_specs(scene)
    assert {s.kind for s in specs} == set(adapter.BATCHABLE_KINDS)
    shared = adapter.render_passes(scene, specs)
    for spec in specs:
        own = adapter.render_pass(scene, spec).rgb.astype(np.float64)
        got = shared[spec.name].rgb.astype(np.float64)
        assert got.shape == own.shape
        assert np.isfinite(got).all() and np.abs(own).max() > 0, spec.name
        # the same operations on the same rays: equal up to float32 round-off of the values
        # (measured bit-identical: benchmarks/reference_launches.py)
        assert np.abs(got - own).max() <= 1e-6 * np.abs(own).max(), spec.name


def test_time_is_apportioned_and_the_launch_recorded(scene) -> None:  # type: ignore[no-untyped-def]
    specs = adapter.batch_specs(scene)
    shared = adapter.render_passes(scene, specs)
    launches: dict[tuple[str, ...], list[float]] = {}
    for ref in shared.values():
        launch = ref.meta["launch"]
        launches.setdefault(tuple(launch["passes"]), []).append(ref.time_s)
        assert ref.time_s == pytest.approx(launch["seconds"] / len(launch["passes"]))
        assert ref.meta["integrator"] == "rt_passes" and not ref.stochastic
    assert sorted(n for names in launches for n in names) == sorted(s.name for s in specs)
    assert len(launches) == 2  # 8 passes, at most 5 a launch


def test_cache_renders_only_the_missing_passes_in_one_launch(scene, tmp_path) -> None:  # type: ignore[no-untyped-def]
    specs = adapter.batch_specs(scene)
    first = ReferenceCache.open(tmp_path / "cache")
    images = {s.name: first.get(scene, s) for s in specs}
    assert all(not cached for _, cached in images.values())  # all rendered in this run
    assert first.stats.rendered == len(specs) and first.stats.launches == 2
    assert first.stats.hits == 0 and len(first.entries()) == len(specs)  # one entry per pass
    # drop two entries: a new process renders those two only, in one launch
    for spec in specs[1:3]:
        first.path(first.key(scene, spec).digest).unlink()
    second = ReferenceCache.open(tmp_path / "cache")
    again = {s.name: second.get(scene, s) for s in specs}
    assert second.stats.rendered == 2 and second.stats.launches == 1
    assert [again[s.name][1] for s in specs] == [True, False, False] + [True] * (len(specs) - 3)
    for spec in specs:
        np.testing.assert_array_equal(again[spec.name][0].rgb, images[spec.name][0].rgb)


def test_coverage_and_stochastic_passes_keep_their_own_launch(scene, tmp_path) -> None:  # type: ignore[no-untyped-def]
    cache = ReferenceCache.open(tmp_path / "cache")
    cache.get(scene, COVERAGE)
    assert cache.stats.rendered == 1 and cache.stats.launches == 1
    assert not adapter.batchable(scene, COVERAGE)
    ao = next(s for s in adapter.deviation_passes(scene) if s.kind == "ambient_occlusion")
    assert not adapter.batchable(scene, ao) and ao not in adapter.batch_specs(scene)


def test_direct_references_hand_each_pass_out_once(scene) -> None:  # type: ignore[no-untyped-def]
    source = DirectReferences()
    specs = adapter.batch_specs(scene)
    first = source.get(scene, specs[0])[0]
    assert set(source._pending) == {s.name for s in specs[1:]}
    for spec in specs[1:]:
        source.get(scene, spec)
    assert not source._pending
    again = source.get(scene, specs[0])[0]  # rendered again
    np.testing.assert_array_equal(again.rgb, first.rgb)


def test_a_launch_whose_shortcut_does_not_hold_falls_back_to_one_launch_a_pass(  # type: ignore[no-untyped-def]
        scene, monkeypatch) -> None:
    from validate.reference.mitsuba import aov_passes

    def refuse(mi_scene, specs):  # type: ignore[no-untyped-def]
        raise aov_passes.NotShareable("test")

    monkeypatch.setattr(aov_passes, "_check_flags", refuse)
    specs = adapter.batch_specs(scene)[:2]
    out = adapter.render_passes(scene, specs)
    assert sorted(out) == sorted(s.name for s in specs)
    assert all("launch" not in ref.meta for ref in out.values())  # each its own launch


def test_other_renders_work_while_a_shared_launch_s_scene_is_alive(scene) -> None:  # type: ignore[no-untyped-def]
    """Dr.Jit traces a virtual call for every live BSDF of the variant: a plain render must not
    trip over a live ``rt_select`` (it is traced with the default context there)."""
    import mitsuba as mi

    from validate.reference.mitsuba import aov_passes

    aov_passes.register()
    specs = adapter.batch_specs(scene)[:3]
    alive = mi.load_dict(aov_passes.build(scene, specs)[0])  # noqa: F841 (kept alive)
    for spec in (specs[0], COVERAGE):
        assert np.isfinite(adapter.render_pass(scene, spec).rgb).all()
