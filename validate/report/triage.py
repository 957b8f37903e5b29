"""The report at a glance: the run's verdict, the order of the overview (failures and
regressions first), each scene's class (exact or approximation) and the command that accepts a
failing or regressed scene into the baseline.

Everything here reads a results.json document (``validate.report.results``) alone.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

# The run's verdicts, worst first (results.json ``summary.verdict`` when the run states it).
VERDICTS = ("error", "fail", "regressed", "too_noisy", "pass")
VERDICT_TEXT = {"error": "ERROR", "fail": "FAIL", "regressed": "REGRESSED",
                "too_noisy": "TOO NOISY", "pass": "PASS"}
# Overview order: failed, then regressed (but passing), then too noisy, then passed scenes,
# then those not applicable to the renderer under test (never judged: neither pass nor fail).
_RANK = {"fail": 0, "regressed": 1, "too_noisy": 2, "pass": 3, "not_applicable": 4}


def regressed_names(data: dict[str, Any]) -> set[str]:
    """Names of the scenes ``regression`` (validate.judge.baselines.compare) calls regressed."""
    reg = data.get("regression")
    if not isinstance(reg, dict):
        return set()
    return {str(s.get("name")) for s in reg.get("scenes") or []
            if isinstance(s, dict) and s.get("status") == "regressed"}


def scene_state(scene: dict[str, Any], regressed: set[str]) -> str:
    """``fail``, ``regressed``, ``too_noisy``, ``pass`` or ``not_applicable`` (a failure
    outranks a regression; a scene the renderer under test cannot render is not a failure)."""
    status = scene.get("status") or ("pass" if scene.get("passed") else "fail")
    if status == "not_applicable":
        return "not_applicable"
    if status == "fail" or (status != "too_noisy" and not scene.get("passed")):
        return "fail"
    if scene.get("name") in regressed:
        return "regressed"
    return "too_noisy" if status == "too_noisy" else "pass"


def overview_order(scenes: list[dict[str, Any]], regressed: set[str]) -> list[int]:
    """Indices of ``scenes``: failures first, then regressions, too noisy, passes, not
    applicable; by name."""
    return sorted(range(len(scenes)),
                  key=lambda i: (_RANK[scene_state(scenes[i], regressed)],
                                 str(scenes[i].get("name", ""))))


def run_verdict(data: dict[str, Any]) -> str:
    """``summary.verdict`` when results.json has it (one of ``VERDICTS``), else derived the
    same way: error (a scene file did not load, or a sweep failed), fail, regressed, too
    noisy, pass."""
    found = data.get("summary")
    summary: dict[str, Any] = found if isinstance(found, dict) else {}
    stated = summary.get("verdict")
    if stated in VERDICTS:
        return str(stated)
    if data.get("scene_errors") or summary.get("sweeps_failed"):
        return "error"
    scenes = [s for s in data.get("scenes") or [] if isinstance(s, dict)]
    regressed = regressed_names(data)
    states = {scene_state(s, regressed) for s in scenes}
    for verdict in ("fail", "regressed", "too_noisy"):
        if verdict in states:
            return verdict
    return "pass"


def scene_class(scene: dict[str, Any]) -> str:
    """``exact`` (every term has an exact Mitsuba counterpart: judged by the float32 bound)
    or ``approximation`` (validate.judge.tolerances.approximations: the scene states its
    bounds): results.json's ``class`` where it has one, else its baseline record's ``exact``;
    ``-`` when results.json does not say."""
    stated = scene.get("class")
    if stated in ("exact", "approximation"):
        return str(stated)
    record = scene.get("baseline_record")
    if isinstance(record, dict) and isinstance(record.get("exact"), bool):
        return "exact" if record["exact"] else "approximation"
    return "-"


def baseline_files(data: dict[str, Any]) -> dict[str, str]:
    """Scene name -> the baseline file its ``regression`` entry names (the pytest plugin's
    entries do: each scene has its own nearest baseline; ``validate run``'s do not)."""
    reg = data.get("regression")
    if not isinstance(reg, dict):
        return {}
    return {str(s.get("name")): str(s["baseline"]) for s in reg.get("scenes") or []
            if isinstance(s, dict) and isinstance(s.get("baseline"), str)}


def accept_command(results_path: Path, name: str, baseline: str | None = None) -> str:
    """The shell command that accepts scene ``name``'s reviewed metrics into the baseline
    (``baseline``: the file, where the scene's entry names one)."""
    into = f" --baseline {shlex.quote(baseline)}" if baseline else ""
    return (f"validate baseline --update --from {shlex.quote(str(results_path))}{into} "
            f"{shlex.quote(name)}")
