"""The spot ramps' float32 budget for rel_mae (validate.judge.spot_ramps): a narrow soft spot
passes as an exact scene, and a ramp that is wrong by a few times that budget still fails."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rt_shading.lights
from validate.judge import spot_ramps
from validate.runner import RunSettings, run_scene
from validate.scene.lights import EPS32, SpotLight

EXACT = RunSettings(timing_frames=0, deviations=False)

NARROW = """
    name = "narrow_soft_spot"
    [render]
    width = 96
    height = 96
    [camera]
    position = [0.0, 3.0, 0.001]
    target = [0.0, 0.0, 0.0]
    fov = 2.0
    [[lights]]
    type = "spot"
    position = [0.0, 2.0, 0.0]
    target = [0.0, 0.0, 0.0]
    intensity = 50.0
    cutoff_angle = 0.5
    beam_width = 0.3
    [materials.m]
    kd = [0.8, 0.7, 0.6]
    [[objects]]
    shape = "plane"
    material = "m"
    scale = 3.0
    """


def test_angle_error_follows_the_derivation() -> None:
    light = SpotLight("s", (0, 1, 0), (0, 0, 0), (1, 1, 1), 30.0, 20.0)
    assert spot_ramps.angle_error(light) == pytest.approx(8 * EPS32 / math.sin(math.radians(20)))
    # near theta = 0 acos's own conditioning bounds it: sqrt(2 * 8 eps)
    tiny = SpotLight("s", (0, 1, 0), (0, 0, 0), (1, 1, 1), 1e-3, 1e-4)
    assert spot_ramps.angle_error(tiny) == pytest.approx(math.sqrt(16 * EPS32))


def test_no_budget_without_a_soft_spot(make_scene) -> None:  # type: ignore[no-untyped-def]
    hard = make_scene(NARROW.replace("beam_width = 0.3", "beam_width = 0.5"))
    assert spot_ramps.soft_spots(hard) == [] and spot_ramps.ramp_budget(hard) is None


def test_budget_is_zero_off_the_ramp(make_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(NARROW)
    budget = spot_ramps.ramp_budget(scene)
    assert budget is not None and budget.shape == (96, 96, 3)
    # the image's corners lie outside the cone and its centre inside the beam: no ramp there
    assert budget[0, 0].max() == 0.0 and budget[48, 48].max() == 0.0
    assert budget.max() > 0.0


def test_a_narrow_soft_spot_passes_and_a_ramp_bug_fails(make_scene, gl_context, mitsuba_variant,
                                                        monkeypatch) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(NARROW)
    honest = run_scene(scene, EXACT)
    assert honest.passed, honest.verdict.reasons
    # the raster's ramp moved by 4 x the budget's angle: beyond what float32 explains
    delta = 4.0 * spot_ramps.angle_error(scene.lights[0])
    constants = rt_shading.lights.spot_constants

    def shifted(light):  # type: ignore[no-untyped-def]
        c = constants(light)
        return {**c, "cutoff_rad": c["cutoff_rad"] + delta}

    monkeypatch.setattr(rt_shading.lights, "spot_constants", shifted)
    buggy = run_scene(scene, EXACT)
    assert not buggy.passed
    reason = " ".join(buggy.verdict.reasons)
    assert "rel_mae" in reason and "beyond the float32 budget of its spot ramps" in reason, reason
    assert "map lookups" not in reason, reason  # no map: only what the budget drew
    assert buggy.rel_mae_excess is not None and np.isfinite(buggy.rel_mae_excess)


# -- mutation-tested (round 2) ------------------------------------------------------------------
TWO = """
    name = "two_soft_spots"
    [render]
    width = 64
    height = 64
    [camera]
    position = [0.0, 3.0, 0.001]
    target = [0.0, 0.0, 0.0]
    fov = 2.0
    SPOTS
    [materials.m]
    kd = [0.8, 0.7, 0.6]
    [[objects]]
    shape = "plane"
    material = "m"
    scale = 3.0
    """
SPOT = """
    [[lights]]
    type = "spot"
    position = [{x}, 2.0, 0.0]
    target = [{x}, 0.0, 0.0]
    intensity = 50.0
    cutoff_angle = 0.5
    beam_width = {beam}
    """


def test_the_ramp_budget_is_the_sum_over_every_soft_spot(make_scene, gl_context) -> None:  # type: ignore[no-untyped-def]
    """ramp_budget sums each soft spot's own budget: with two soft spots side by side it is
    the budget of the first alone plus that of the second alone (each drawn by its own pass),
    pixel by pixel; a hard spot adds nothing."""
    a = SPOT.format(x=-0.022, beam=0.3)
    b = SPOT.format(x=0.022, beam=0.35)
    hard = SPOT.format(x=0.0, beam=0.5)
    both = spot_ramps.ramp_budget(make_scene(TWO.replace("SPOTS", a + b + hard)))
    alone_a = spot_ramps.ramp_budget(make_scene(TWO.replace("SPOTS", a)))
    alone_b = spot_ramps.ramp_budget(make_scene(TWO.replace("SPOTS", b)))
    assert both is not None and alone_a is not None and alone_b is not None
    # each ramp lies in its own half of the view (the spots are 0.044 apart, 0.035 wide)
    assert alone_a[:, :32].max() > 0.0 and alone_a[:, 33:].max() == 0.0
    assert alone_b[:, 32:].max() > 0.0 and alone_b[:, :31].max() == 0.0
    np.testing.assert_allclose(both, alone_a + alone_b, rtol=1e-12, atol=0.0)


# A narrow soft spot whose ramp only grazes a corner of the view, under a directional light as
# bright as the spot: the ramp's float32 error (up to 8 eps / (sin(beam) (cutoff - beam)), a few
# 1e-3 of the spot's radiance) sets max_rel far above 1e-4 in a handful of pixels, while rel_mae,
# the mean over the whole view, stays within 2e-5.
CORNER = """
    name = "ramp_in_a_corner"
    [render]
    width = 64
    height = 64
    [camera]
    position = [0.0, 3.0, 0.001]
    target = [0.0, 0.0, 0.0]
    fov = 2.0
    [[lights]]
    type = "spot"
    position = [0.06, 2.0, 0.06]
    target = [0.06, 0.0, 0.06]
    intensity = 50.0
    cutoff_angle = 0.5
    beam_width = 0.3
    [[lights]]
    type = "directional"
    direction = [0.0, -1.0, 0.0]
    irradiance = 12.0
    [materials.m]
    kd = [0.8, 0.7, 0.6]
    [[objects]]
    shape = "plane"
    material = "m"
    scale = 3.0
    """


def test_max_rel_alone_over_its_bound_is_judged_beyond_the_ramp_budget(  # type: ignore[no-untyped-def]
        make_scene, gl_context, mitsuba_variant) -> None:
    """The amplifiers' budgets are drawn where either metric breaks its bound: here only
    max_rel does (the ramp's pixels), and beyond the ramp's budget it is within 1e-4."""
    result = run_scene(make_scene(CORNER), EXACT)
    assert result.metrics is not None and result.tolerance is not None
    assert result.metrics.rel_mae <= result.tolerance.rel_mae == 2e-5
    assert result.metrics.max_rel > 10 * result.tolerance.max_rel
    assert result.amplifiers == ("spot ramps",)
    assert result.max_rel_excess is not None and result.max_rel_excess <= 1e-4
    assert result.passed, result.verdict.reasons
