"""Dotted and bare keys into a scene document, command-line values, and the pure speed/error
analysis (Pareto front, log-log fits, cost of an error target)."""

from __future__ import annotations

import math

import pytest

from validate.errors import SceneError
from validate.scene import keys
from validate.sweeps import tradeoffs

DOC = {
    "render": {"width": 64},
    "lights": [{"type": "point", "position": [0, 1, 2]}],
    "materials": {"gold": {"ks": 0.3}, "red": {"kd": [1, 0, 0]}},
    "objects": [{"shape": "sphere", "segments": 16}, {"shape": "plane"},
                {"shape": "sphere", "segments": 32, "position": [1, 0, 0]}],
}


def test_parse_and_format_keys() -> None:
    assert keys.parse_key("objects[0].segments") == ("objects", 0, "segments")
    assert keys.parse_key("materials.gold.texture_filter") == ("materials", "gold",
                                                              "texture_filter")
    assert keys.format_key(("objects", 2, "position")) == "objects[2].position"
    for bad in ("", "objects[x].a", "a..b", ".a", " a", "a[0"):
        with pytest.raises(ValueError):
            keys.parse_key(bad)


def test_set_key_copies_and_creates_tables() -> None:
    out = keys.with_values(DOC, {"objects[2].segments": 8, "reference.spp": 4,
                                 "render.ssaa": 2})
    assert out["objects"][2]["segments"] == 8 and DOC["objects"][2]["segments"] == 32
    assert out["reference"] == {"spp": 4} and "reference" not in DOC
    assert out["render"] == {"width": 64, "ssaa": 2}


def test_set_key_errors_name_the_key() -> None:
    with pytest.raises(SceneError, match=r"s.toml: objects\[5\]: no such element"):
        keys.with_values(DOC, {"objects[5].segments": 8}, "s.toml")
    with pytest.raises(SceneError, match=r"s.toml: cameras: no such array of tables"):
        keys.with_values(DOC, {"cameras[0].fov": 8}, "s.toml")
    with pytest.raises(SceneError, match=r"render.width: is not a table"):
        keys.with_values(DOC, {"render.width.x": 1})


def test_bare_key_names_every_table_that_sets_it() -> None:
    assert keys.find_bare(DOC, "segments") == ["objects[0].segments", "objects[2].segments"]
    assert keys.find_bare(DOC, "position") == ["lights[0].position", "objects[2].position"]
    assert keys.find_bare(DOC, "kd") == ["materials.red.kd"]
    assert keys.find_bare(DOC, "objects") == []  # an array of tables is not a value
    assert keys.find_bare(DOC, "rings") == []


def test_command_line_values() -> None:
    assert keys.parse_assignment("segments=8,16,32") == ("segments", [8, 16, 32])
    assert keys.parse_assignment("objects[0].shading=flat,gouraud") == (
        "objects[0].shading", ["flat", "gouraud"])
    assert keys.parse_assignment("camera.position=[0, 1, 4],[0,2,4]") == (
        "camera.position", [[0, 1, 4], [0, 2, 4]])
    assert keys.parse_assignment('name="a,b",c') == ("name", ["a,b", "c"])
    assert keys.parse_assignment("x=0.5,1e-3,true") == ("x", [0.5, 1e-3, True])
    for bad in ("segments", "=1,2", "segments=1,,2", "segments=1 2"):
        with pytest.raises(ValueError):
            keys.parse_assignment(bad)


def test_pareto_front() -> None:
    costs = [1.0, 2.0, 2.0, 3.0, 0.5, 4.0, math.nan]
    errors = [0.5, 0.4, 0.3, 0.35, 0.9, 0.1, 0.0]
    # 0.5 ms / 0.9 (cheapest), 1 / 0.5, 2 / 0.3 (beats 2 / 0.4), 4 / 0.1; 3 / 0.35 is dominated
    assert tradeoffs.pareto_front(costs, errors) == [4, 0, 2, 5]
    assert tradeoffs.pareto_front([1.0, 1.0], [0.2, 0.2]) == [0]


def test_loglog_fit_recovers_a_power_law() -> None:
    x = [8, 16, 32, 64, 128]
    y = [3.0 * v**-1.5 for v in x]
    fit = tradeoffs.loglog_fit(x, y)
    assert fit is not None
    assert fit.slope == pytest.approx(-1.5, abs=1e-12)
    assert 10**fit.intercept == pytest.approx(3.0, rel=1e-12)
    assert fit.r2 == pytest.approx(1.0) and fit.n == 5
    tail = tradeoffs.loglog_fit(x, [*y[:2], *(v * 2 for v in y[2:])], x_min=32)
    assert tail is not None and tail.n == 3 and tail.slope == pytest.approx(-1.5)
    assert tradeoffs.loglog_fit([1, 2], [0.0, 0.0]) is None  # no positive error
    assert tradeoffs.loglog_fit([4, 4], [1.0, 2.0]) is None  # one distinct x


def test_cost_at_target_interpolates_on_the_log_log_line() -> None:
    x = [8.0, 16.0, 32.0, 64.0]
    err = [10.0 * v**-2 for v in x]  # 1e-2 is reached at x = sqrt(1000)
    ms = [0.1 * v for v in x]
    out = tradeoffs.cost_at_target(err, {"x": x, "ms": ms}, 1e-2)
    assert out["reached"] and out["index"] == 2
    assert out["first"] == {"x": 32.0, "ms": pytest.approx(3.2)}
    assert out["interpolated"]["x"] == pytest.approx(math.sqrt(1000.0))
    assert out["interpolated"]["ms"] == pytest.approx(0.1 * math.sqrt(1000.0))
    missed = tradeoffs.cost_at_target(err, {"x": x}, 1e-4)
    assert not missed["reached"] and missed["best_index"] == 3
