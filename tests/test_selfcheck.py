"""``validate selfcheck``: the ground truth itself against float64 closed forms (issue 13).

The scenes compare the raster with Mitsuba; a mistake both share (the specular normalisation
S, a reflect convention) passes there. These tests show that the selfcheck passes as it stands
and fails when Mitsuba's ``rt_phong`` evaluates a wrong S while the raster keeps the right one.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from validate import selfcheck
from validate.cli.main import main


def test_selfcheck_passes_with_every_case_and_both_renderers(gl_context, mitsuba_variant,
                                                             capsys) -> None:  # type: ignore[no-untyped-def]
    code = main(["selfcheck", "--json"])
    out = capsys.readouterr().out
    cases = json.loads(out[out.index("["):])
    assert code == 0, [c for c in cases if not c["ok"]]
    names = " ".join(c["case"] for c in cases)
    for expected in ("point light", "spot ramp", "directional light", "phong lobe energy",
                     "blinn-phong lobe energy", "uniform environment on a mirror",
                     "nearest texture", "bilinear texture"):
        assert expected in names, names
    for c in cases:
        assert c["mitsuba"] <= c["bound"], c
        assert c["raster"] is None or c["raster"] <= c["bound"], c
    # the image cases judge both renderers; only the lobe integrals are Mitsuba's alone
    assert sum(c["raster"] is None for c in cases) == 8


def test_the_lobe_closed_forms() -> None:
    # n = 0: Phong's constant lobe S = 1/pi integrates to 2; Blinn-Phong's (8/(8 pi)) too
    # times (1 - 1/2) * 4: both from the integrals written out by hand
    assert selfcheck.lobe_energy(0.0, "phong") == pytest.approx(2.0)
    assert selfcheck.lobe_energy(0.0, "blinn-phong") == pytest.approx(4.0 * (1 - 0.5))
    # large n: the lobe is inside the hemisphere and the normalised energy tends to 1
    assert selfcheck.lobe_energy(1e6, "phong") == pytest.approx(1.0, abs=1e-5)
    assert selfcheck.lobe_energy(1e6, "blinn-phong") == pytest.approx(1.0, abs=1e-5)


def test_a_wrong_specular_normalisation_in_rt_phong_fails_it(gl_context, mitsuba_variant,
                                                             monkeypatch, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from validate.reference.mitsuba import plugins

    class WrongS(plugins.RtPhong):
        """(n+1)/(2 pi), the normalisation of a lobe without the cosine, instead of (n+2)/(2 pi)
        (and 1/pi * (n+1)/(n+2) in place of 1/pi): a mistake the raster does not share."""

        def __init__(self, props):  # type: ignore[no-untyped-def]
            super().__init__(props)
            n = self.shininess
            self.specular_norm *= (n + 1) / (n + 2)

    monkeypatch.setattr(plugins, "RtPhong", WrongS)
    lobes = selfcheck._lobe_cases(tmp_path, None)
    highlights = selfcheck._highlight_cases(tmp_path, None)
    assert all(not r.ok for r in lobes if not r.case.endswith("n=1000")), lobes
    assert all(not r.ok for r in highlights), [r.to_dict() for r in highlights]
    for r in highlights:  # Mitsuba is off, the raster is not: the selfcheck says which
        assert r.raster is not None and r.raster <= r.bound, r
        assert r.mitsuba > r.bound, r
    worst = max(r.mitsuba for r in lobes)
    assert worst == pytest.approx(1 / 3, rel=1e-3), worst  # n = 1: (n+1)/(n+2) = 2/3, off 1/3


def test_selfcheck_runs_on_the_scalar_fallback_variant(tmp_path: Path) -> None:
    # scalar_rgb is what Mitsuba falls back to where LLVM is unusable: the lobe integrals
    # evaluated the BSDF on numpy arrays, which a scalar variant's Vector3f cannot hold
    # (TypeError traceback). In a subprocess: the variant is process-global.
    import os
    import subprocess
    import sys

    env = dict(os.environ, VALIDATE_CACHE_DIR=str(tmp_path / "cache"))
    result = subprocess.run([sys.executable, "-m", "validate.cli", "selfcheck", "--json",
                             "--variant", "scalar_rgb"], capture_output=True, text=True,
                            env=env, check=False, timeout=600)
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    assert result.returncode == 0, result.stderr[-2000:]
    cases = json.loads(result.stdout)
    lobes = [c for c in cases if "lobe energy" in c["case"]]
    assert len(lobes) == 8 and all(c["ok"] for c in lobes), lobes
