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
