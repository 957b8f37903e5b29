"""The portability check: the verdict is a property of the code and the scene, not the machine.

A handful of exact and approximate scenes run twice in subprocesses, once for the portable
reference target (what every machine renders by default) and once for this CPU at the other
vector width (``--reference-target other-width``: another machine's float32 round-off, as an
AVX-512 host's 16 lanes differ from an AVX2 host's 8). Both runs must reach the same verdict on
every scene, and neither may regress against the repository's baseline, judged with
``--strict`` so that the other target's entries are compared, not set aside as "not comparable":
the baseline's margins, measured as the spread between targets, must hold.

Marked ``portability`` (about a minute on 2 cores); ``.ci/run`` runs it after the default tests.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REFERENCE_SCENES

pytestmark = pytest.mark.portability

SCENES = (
    "point_sphere_falloff",  # exact: a lit sphere, the case whose round-off moved with the width
    "spot_plane_cone",  # exact, with the spot ramp's precision floor
    "hard_degenerate_mesh",  # exact, the entry that regressed at both widths before pinning
    "env_normalmap_mirror",  # approximate: cube-map resampling through a normal map
    "texture_plane_spot_native",  # approximate: the native 8-bit texture path
)


def _run(target: str, out: Path, cache: Path) -> tuple[int, dict]:  # type: ignore[type-arg]
    cmd = [sys.executable, "-m", "validate.cli", "run",
           *(str(REFERENCE_SCENES / f"{s}.toml") for s in SCENES),
           "--out", str(out), "--cache-dir", str(cache), "--reference-target", target,
           "--no-sweeps", "--frames", "1", "--strict", "-q"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
    results = out / "results.json"
    assert results.is_file(), f"{target}: no results (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return proc.returncode, json.loads(results.read_text())


def test_verdicts_do_not_depend_on_the_numeric_target(tmp_path: Path) -> None:
    runs = {target: _run(target, tmp_path / target, tmp_path / "cache")
            for target in ("portable", "other-width")}
    verdicts = {t: {s["name"]: s["status"] for s in data["scenes"]} for t, (_, data) in runs.items()}
    assert verdicts["portable"] == verdicts["other-width"]
    for target, (code, data) in runs.items():
        summary = data["summary"]
        assert summary["exit_code"] == code, target
        regression = data["regression"]["summary"]
        changed = [(s["name"], s["status"], s.get("metrics")) for s in data["regression"]["scenes"]
                   if s["status"] not in ("unchanged", "improved")]
        assert regression["regressed"] == 0, f"{target}: {changed}"
        # the other target really is another one: its fingerprint names it
        label = data["provenance"]["mitsuba"].get("reference_target", "")
        assert label.startswith("native:") == (target == "other-width"), label
