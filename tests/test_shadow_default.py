"""`[expect] shadow`, `ambient_occlusion` and `parallax` default to "report": measured, shown,
kept in results.json, not judged (the raster models none of them). "absent" and "present" stay
assertions a scene makes."""

from __future__ import annotations

import numpy as np
import pytest

from validate.judge import tolerances as compare
from validate.scene.model import Expectation

SCENE = """\
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "point"
position = [0.0, 0.0, 3.0]
intensity = 1.0
[materials.m]
kd = 0.5
[[objects]]
shape = "plane"
material = "m"
{expect}
"""


def test_loader_default_is_report(make_scene) -> None:  # type: ignore[no-untyped-def]
    assert Expectation(key="expect").shadow == "report"
    assert make_scene(SCENE.format(expect="")).expect.shadow == "report"
    for value in ("absent", "present", "report", "ignore"):
        scene = make_scene(SCENE.format(expect=f'[expect]\nshadow = "{value}"'))
        assert scene.expect.shadow == value
    # the other deviations the raster does not model default to "report" as well
    default = make_scene(SCENE.format(expect="")).expect
    assert default.ambient_occlusion == "report" and default.parallax == "report"
    assert Expectation(key="expect").ambient_occlusion == "report"
    assert Expectation(key="expect").parallax == "report"


LONE_SPHERE = """\
[render]
width = 48
height = 48
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
[[lights]]
type = "ambient"
radiance = [0.3, 0.3, 0.3]
[materials.m]
kd = [0.6, 0.5, 0.4]
ka = [0.6, 0.5, 0.4]
[[objects]]
shape = "sphere"
material = "m"
{expect}
"""


def test_a_lone_sphere_under_an_ambient_light_passes_by_default(  # type: ignore[no-untyped-def]
        make_scene, gl_context, mitsuba_variant) -> None:
    # A tessellated sphere occludes itself a little: the shading normal is interpolated, so a
    # share of its hemisphere lies below the facet and hits the neighbouring facets (a bias of
    # about -4e-4, far beyond the AO pass's noise). The raster has no occlusion, so by default
    # the deviation is reported; a scene that asserts "absent" fails on it.
    from validate.runner import RunSettings, run_scene

    settings = RunSettings(timing_frames=0)
    by_default = run_scene(make_scene(LONE_SPHERE.format(expect="")), settings)
    assert by_default.verdict.passed, by_default.verdict.reasons
    reported = by_default.deviations["ambient_occlusion"]
    assert reported.expectation == "report" and reported.to_dict()["expectation"] == "report"
    asserted = run_scene(make_scene(LONE_SPHERE.format(
        expect='[expect]\nambient_occlusion = "absent"')), settings)
    assert not asserted.verdict.passed
    assert any("ambient_occlusion" in r for r in asserted.verdict.reasons)


@pytest.mark.parametrize("expectation, ok", [("report", True), ("ignore", True),
                                              ("absent", False), ("present", True)])
def test_reported_deviation_is_measured_not_judged(expectation: str, ok: bool) -> None:
    model = np.full((8, 8, 3), 0.5, np.float32)
    real = model.copy()
    real[:4] = 0.0  # half the image in shadow
    mask = np.ones((8, 8), bool)
    dev = compare.deviation("shadow[0]", "light[0]", model, real, mask, expectation,
                            compare.Tolerance(2e-5, 1e-4, "exact", "default"))
    assert dev.ok is ok and dev.status == ("pass" if ok else "fail")
    assert dev.fraction == pytest.approx(0.5)  # measured whatever the expectation
    assert dev.metrics.max_rel == pytest.approx(1.0)
    assert dev.to_dict()["expectation"] == expectation
    if not ok:
        assert "shadow[0] was expected absent but deviates by up to 1" in dev.reason


def test_a_deviation_of_two_percent_in_one_channel_is_present() -> None:
    """A pixel deviates when SOME channel is more than 1 % off (PRESENT_THRESHOLD); an absent
    deviation is judged against the scene's max_rel."""
    model = np.full((4, 4, 3), 0.5, np.float32)
    real = model.copy()
    real[0, 0, 0] = 0.5 * 0.98  # 2 % darker, red only
    mask = np.ones((4, 4), bool)
    exact = compare.Tolerance(2e-5, 1e-4, "exact", "default")
    dev = compare.deviation("shadow[0]", "light[0]", model, real, mask, "present", exact)
    assert dev.ok and dev.fraction == pytest.approx(1 / 16)
    # 0.5 % off is no deviation: expected present, it fails
    real[0, 0, 0] = 0.5 * 0.995
    dev = compare.deviation("shadow[0]", "light[0]", model, real, mask, "present", exact)
    assert not dev.ok and dev.fraction == 0.0
    # expected absent: 5e-4 relative is beyond max_rel 1e-4, 5e-5 within it
    for off, ok in ((5e-4, False), (5e-5, True)):
        real = model.astype(np.float64)
        real[2, 1, 1] *= 1.0 + off
        dev = compare.deviation("shadow[0]", "light[0]", model, real, mask, "absent", exact)
        assert dev.ok is ok, (off, dev.reason)
