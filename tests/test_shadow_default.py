"""`[expect] shadow` defaults to "report": measured, shown, kept in results.json, not judged.
"absent" and "present" stay assertions a scene makes."""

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
    # the other deviations keep their default
    assert make_scene(SCENE.format(expect="")).expect.ambient_occlusion == "absent"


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
