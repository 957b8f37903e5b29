"""Sweeps end to end on tiny scenes: the grid, which references are rendered (and that the
raster-only fields really do not change the reference), the measured behaviour (errors fall as
tessellation and samples grow), the outputs, and the ``validate sweep`` / ``validate run`` CLI."""

from __future__ import annotations

import csv
import json
import math
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REFERENCE_SCENES
from validate import sweeps
from validate.errors import SceneError, SweepError
from validate.scene.passes import model_passes

SPHERE = """
name = "tiny_sphere"
[render]
width = 32
height = 32

[camera]
position = [0.0, 0.0, 3.2]
target = [0.0, 0.0, 0.0]
fov = 45.0

[[lights]]
type = "point"
position = [2.0, 2.5, 3.5]
intensity = 25.0

[materials.gold]
kd = [0.8, 0.6, 0.2]
ks = 0.3
shininess = 100.0

[[objects]]
shape = "sphere"
material = "gold"
segments = 16
rings = 8
{extra}
"""

AO = """
name = "tiny_ao"
[render]
width = 24
height = 24

[camera]
position = [0.0, 1.6, 3.0]
target = [0.0, 0.3, 0.0]
fov = 45.0

[[lights]]
type = "ambient"
radiance = 1.0

[materials.clay]
ka = 0.8
kd = 0.0

[[objects]]
shape = "plane"
material = "clay"
scale = 4.0

[[objects]]
shape = "sphere"
material = "clay"
radius = 0.5
position = [0.0, 0.5, 0.0]
segments = 32
rings = 16
"""


PLANE = """
name = "tiny_plane"
[render]
width = 32
height = 32

[camera]
position = [0.0, 2.5, 3.0]
target = [0.0, 0.0, 0.0]

[[lights]]
type = "point"
position = [0.3, 1.2, 0.2]
intensity = 3.0

[materials.red]
kd = [1.0, 0.0, 0.0]

[[objects]]
shape = "plane"
material = "red"
scale = 4.0
"""


def _write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


class CountingReferences:
    """A ReferenceSource that renders directly and records what it was asked for."""

    def __init__(self) -> None:
        from validate.reference.sources import DirectReferences

        self.inner = DirectReferences()
        self.calls: list[tuple[str, int, int]] = []

    def get(self, scene, spec, *, spp=None):  # type: ignore[no-untyped-def]
        self.calls.append((spec.name, scene.render.ssaa, scene.objects[0].segments))
        return self.inner.get(scene, spec, spp=spp)


def _spec(path: Path, axes, **kw) -> sweeps.SweepSpec:  # type: ignore[no-untyped-def]
    return sweeps.make_spec(name=kw.pop("name", "t"), file="test", scene_path=path, axes=axes,
                            **kw)


# -- definitions ---------------------------------------------------------------------------
def test_bare_key_resolves_to_every_table_and_lockstep_keys(tmp_path: Path) -> None:
    extra = '[[objects]]\nshape = "sphere"\nmaterial = "gold"\nsegments = 24\nposition = [2, 0, 0]'
    path = _write(tmp_path, SPHERE.format(extra=extra))
    spec = _spec(path, [("segments", [8, 32], [("objects[0].rings", [4, 16])])])
    (axis,) = spec.axes
    assert axis.keys == ("objects[0].segments", "objects[1].segments", "objects[0].rings")
    grid = sweeps.points(spec)
    assert [(p.scene.objects[0].segments, p.scene.objects[1].segments, p.scene.objects[0].rings)
            for p in grid] == [(8, 8, 4), (32, 32, 16)]
    assert spec.analysis.x == "segments"


def test_definition_errors_name_the_key(tmp_path: Path) -> None:
    path = _write(tmp_path, SPHERE.format(extra=""))
    with pytest.raises(SweepError, match=r"test: vary\[0\]: no table of the scene sets 'shading'"):
        _spec(path, [("shading", ["flat"], [])])
    with pytest.raises(SweepError, match=r"vary\[0\].with: objects\[0\].rings has 1 values"):
        _spec(path, [("segments", [8, 16], [("objects[0].rings", [4])])])
    with pytest.raises(SweepError, match=r"vary\[1\]: objects\[0\].segments is already varied"):
        _spec(path, [("segments", [8], []), ("objects[0].segments", [16], [])])
    with pytest.raises(SweepError, match=r"regions: unknown region 'rim'"):
        _spec(path, [("segments", [8], [])], regions=("rim",))
    with pytest.raises(SweepError, match=r"target: must be 'raster' or a stochastic pass"):
        _spec(path, [("segments", [8], [])], target="light[0]")


def test_analysis_and_convergence_errors_are_found_before_anything_renders(
        tmp_path: Path) -> None:
    """Found by a probe: each of these rendered the whole sweep and then ended in a traceback
    (a fit of an unknown metric: AttributeError; an error target <= 0: a math domain error),
    or measured a stochastic pass against itself (no ``converged`` seed: every error 0, and the
    log-scaled plot raised)."""
    from validate.sweeps.spec import CommandLine, spec_from_command_line

    path = _write(tmp_path, SPHERE.format(extra=""))
    ao = _write(tmp_path, AO, "ao.toml")
    axes = [("segments", [8, 16], [])]
    for metric in ("bogus", "psnr"):
        with pytest.raises(SweepError, match=rf"test: analysis.fit_metrics: unknown metric "
                                             rf"'{metric}' \(fitted metrics: rel_mae, rmse, "
                                             r"max_rel\)"):
            _spec(path, axes, analysis=sweeps.Analysis(x="segments", fit_metrics=(metric,)))
    for target in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(SweepError, match=r"analysis.error_target: must be a finite number"):
            _spec(path, axes, analysis=sweeps.Analysis(x="segments", error_target=target))
        with pytest.raises(SweepError, match=r"command line: --error-target: must be a finite "
                                             r"number > 0"):
            spec_from_command_line(CommandLine(file=path, axes=(("vary", "segments=8,16"),),
                                               error_target=target))
    # the converged reference of a stochastic pass needs a seed no point uses
    spp = [("reference.spp", [1, 4], [])]
    for converged in ({}, {"reference.spp": 64}, {"reference.spp": 64, "reference.seed": 0}):
        with pytest.raises(SweepError, match=r"test: converged: reference.seed 0 is also a "
                                             r"point's seed"):
            _spec(ao, spp, target="ambient_occlusion", converged=converged)
    with pytest.raises(SweepError, match=r"converged: reference.seed 3 is also a point's seed"):
        _spec(ao, [("reference.seed", [2, 3], [])], target="ambient_occlusion",
              converged={"reference.seed": 3})
    ok = _spec(ao, spp, target="ambient_occlusion", converged={"reference.seed": 1})
    assert ok.converged == {"reference.seed": 1}
    # on the command line it defaults to the next seed
    cli = spec_from_command_line(CommandLine(file=ao, axes=(("vary", "reference.spp=1,4"),)))
    assert cli.target == "ambient_occlusion" and cli.converged["reference.seed"] == 1


def test_a_bad_point_is_an_error_naming_file_key_and_point(tmp_path: Path) -> None:
    path = _write(tmp_path, SPHERE.format(extra=""))
    spec = _spec(path, [("segments", [8, 2], [])])
    with pytest.raises(SceneError, match=r"scene.toml: objects\[0\].segments: must be in \[3, "
                                         r"4096\], got 2 \(sweep t, point objects\[0\].segments=2\)"):
        sweeps.points(spec)


def test_sweep_file_loads_and_its_errors_name_the_key(tmp_path: Path) -> None:
    _write(tmp_path, SPHERE.format(extra=""))
    good = _write(tmp_path, """
        scene = "scene.toml"
        [set]
        "objects[0].reference_geometry" = "analytic"
        [[vary]]
        key = "objects[0].segments"
        values = [8, 16]
        with = { "objects[0].rings" = [4, 8] }
        [analysis]
        error_target = 0.05
    """, "s.toml")
    spec = sweeps.load_sweep(good)
    assert spec.name == "s" and spec.analysis.error_target == 0.05
    assert spec.axes[0].keys == ("objects[0].segments", "objects[0].rings")
    assert spec.set_values == {"objects[0].reference_geometry": "analytic"}
    bad = _write(tmp_path, 'scene = "scene.toml"\nframes = 0\n[[vary]]\nkey = "segments"\n'
                           'values = [8]\n', "bad.toml")
    with pytest.raises(SweepError, match=r"bad.toml: frames: must be in \[1, 1000\], got 0"):
        sweeps.load_sweep(bad)
    bad.write_text('scene = "scene.toml"\ncolour = 1\n[[vary]]\nkey = "segments"\nvalues = [8]\n')
    with pytest.raises(SweepError, match=r"bad.toml: colour: unknown key"):
        sweeps.load_sweep(bad)
    bad.write_text('scene = "nope.toml"\n[[vary]]\nkey = "segments"\nvalues = [8]\n')
    with pytest.raises(SweepError, match=r"bad.toml: scene: scene file not found"):
        sweeps.load_sweep(bad)


def test_default_sweeps_load_and_every_point_validates() -> None:
    files = sweeps.discover([REFERENCE_SCENES])
    names = {f.stem for f in files}
    assert {"sphere_shading", "checker_ssaa", "ao_convergence"} <= names
    for f in files:
        spec = sweeps.load_sweep(f)
        assert len(sweeps.points(spec)) == math.prod(len(a.steps) for a in spec.axes)
    sphere = sweeps.load_sweep(REFERENCE_SCENES / "sweeps" / "sphere_shading.toml")
    shading = {p.scene.objects[0].shading for p in sweeps.points(sphere)}
    assert shading == {"flat", "gouraud", "phong"}
    assert {p.scene.objects[0].reference_geometry for p in sweeps.points(sphere)} == {"analytic"}


# -- references ----------------------------------------------------------------------------
@pytest.mark.parametrize("key, a, b", [
    ("objects[0].shading", "phong", "flat"),
    ("objects[0].segments", 8, 64),  # the sphere is analytic in Mitsuba
    ("render.framebuffer", "f32", "f16"),
])
def test_raster_only_fields_do_not_change_the_reference(key, a, b, tmp_path: Path,
                                                        mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """The fingerprint's claim, checked by rendering: same fingerprint, identical images."""
    from validate.reference.mitsuba.adapter import render_pass

    path = _write(tmp_path, SPHERE.format(extra='reference_geometry = "analytic"'))
    spec = _spec(path, [(key, [a, b], [])])
    p0, p1 = sweeps.points(spec)
    assert sweeps.reference_fingerprint(p0.reference_scene) == sweeps.reference_fingerprint(
        p1.reference_scene)
    for pass_spec in model_passes(p0.scene):
        img0 = render_pass(p0.reference_scene, pass_spec).rgb
        img1 = render_pass(p1.reference_scene, pass_spec).rgb
        assert np.array_equal(img0, img1)


def test_fingerprint_changes_with_what_the_reference_reads(tmp_path: Path) -> None:
    path = _write(tmp_path, SPHERE.format(extra=""))  # mesh reference: segments reach Mitsuba
    for key, values in (("objects[0].segments", [8, 16]), ("materials.gold.ks", [0.3, 0.4]),
                        ("render.ssaa", [1, 2])):
        p0, p1 = sweeps.points(_spec(path, [(key, values, [])]))
        assert (sweeps.reference_fingerprint(p0.reference_scene)
                != sweeps.reference_fingerprint(p1.reference_scene)), key


def test_downsample_to_is_the_finer_ordered_grid() -> None:
    fine = np.arange(4 * 6 * 3, dtype=np.float32).reshape(4, 6, 3)
    out = sweeps.downsample_to(fine, (2, 3, 3), "t")
    np.testing.assert_allclose(out[1, 2], fine[2:4, 4:6].mean(axis=(0, 1)))
    with pytest.raises(Exception, match="only by an integer factor"):
        sweeps.downsample_to(fine, (3, 3, 3), "t")


# -- running -------------------------------------------------------------------------------
def test_shading_sweep_against_the_analytic_sphere(tmp_path: Path, gl_context,
                                                   mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.sweeps import outputs as sweep_outputs

    path = _write(tmp_path, SPHERE.format(extra='reference_geometry = "analytic"'))
    spec = _spec(path, [("objects[0].shading", ["flat", "phong"], []),
                        ("segments", [8, 64], [("rings", [4, 32])])],
                 regions=("interior", "highlight", "elsewhere"), frames=2, warmup=1,
                 name="tiny shading")
    refs = CountingReferences()
    result = sweeps.run_sweep(spec, references=refs)
    # only raster-side keys vary: one converged reference, one specular-only reference, and
    # one coverage pass (Mitsuba's geometry is the analytic sphere at every tessellation)
    assert sorted(c[0] for c in refs.calls) == ["coverage", "light[0]", "light[0]"]
    assert sum(p.reference_reused for p in result.points) == 3
    err = {(p.point.values["objects[0].shading"], p.point.values["segments"]):
           p.metrics["interior"].rel_mae for p in result.points}
    assert err["phong", 64] < err["phong", 8] / 4  # tessellation error falls ~ segments^-2
    assert err["flat", 64] > 3 * err["phong", 64]
    for p in result.points:
        assert p.metrics["highlight"].pixels > 0
        assert (p.metrics["highlight"].pixels + p.metrics["elsewhere"].pixels
                == p.metrics["interior"].pixels)
        # region means are pixel-weighted parts of the interior mean (same tau * P floor)
        parts = (p.metrics["highlight"].rel_mae * p.metrics["highlight"].pixels
                 + p.metrics["elsewhere"].rel_mae * p.metrics["elsewhere"].pixels)
        assert parts == pytest.approx(p.metrics["interior"].rel_mae * p.metrics["interior"].pixels)
        assert p.raster_ms is not None and p.raster_ms > 0 and len(p.raster["frame_ms"]) == 2
        assert p.triangles == 2 * p.point.values["segments"] * (p.point.scene.objects[0].rings - 1)
    assert result.provenance["raster"]["gl_renderer"]
    assert "raster: " in result.provenance["line"]

    entry = sweep_outputs.write_sweep(result, tmp_path / "out")
    folder = tmp_path / "out" / "sweeps" / "tiny_shading"
    assert entry["path"] == "sweeps/tiny_shading/sweep.json"
    doc = json.loads((folder / "sweep.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"non-JSON number {c}"))
    assert len(doc["points"]) == 4 and doc["provenance"]["raster"]["gl_renderer"]
    # what the report's table reads: flat scalars per point, a device line, a list of plots
    assert doc["points"][3]["rel_mae"] == pytest.approx(err["phong", 64])
    assert {"rel_mae_highlight", "max_rel_elsewhere", "pareto"} <= set(doc["points"][0])
    assert doc["device"] == result.provenance["line"]
    assert doc["plots"] == ["sweep.svg", "convergence.svg"]
    assert set(doc["analysis"]["fits"]) == {"objects[0].shading=flat",
                                            "objects[0].shading=phong"}
    rows = list(csv.DictReader((folder / "sweep.csv").read_text().splitlines()))
    assert len(rows) == 4 and rows[0]["objects[0].shading"] == "flat"
    assert float(rows[3]["rel_mae_interior"]) == pytest.approx(err["phong", 64])
    for plot in ("sweep.svg", "convergence.svg"):
        root = ET.fromstring((folder / plot).read_bytes())
        assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert entry["plots"] == {"error_vs_cost": "sweeps/tiny_shading/sweep.svg",
                              "convergence": "sweeps/tiny_shading/convergence.svg"}


def test_mesh_reference_is_rendered_for_every_tessellation(tmp_path: Path, gl_context,
                                                           mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    path = _write(tmp_path, SPHERE.format(extra=""))
    spec = _spec(path, [("segments", [8, 32], [("rings", [4, 16])])], frames=1, warmup=0)
    refs = CountingReferences()
    result = sweeps.run_sweep(spec, references=refs)
    assert [c[2] for c in refs.calls if c[0] == "light[0]"] == [8, 32]
    # same mesh on both sides: exact up to float32 and the rasterizer (no tessellation error)
    assert all(p.metrics["interior"].rel_mae < 1e-4 for p in result.points)


def test_reference_convergence_sweep(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """Monte Carlo error of the ambient-occlusion pass falls as spp^-1/2; the converged
    reference (4096 spp, another seed) adds a factor sqrt(1 + spp / 4096) <= 1.03 here."""
    path = _write(tmp_path, AO)
    spec = _spec(path, [("reference.spp", [1, 16, 256], [])], target="ambient_occlusion",
                 converged={"reference.spp": 4096, "reference.seed": 1})
    result = sweeps.run_sweep(spec)
    rmse = result.errors("rmse")
    assert rmse[0] > rmse[1] > rmse[2] > 0
    fit = result.analysis["fits"]["all"]["interior"]["rel_mae"]["all"]
    assert fit["n"] == 3
    slope = math.log(rmse[2] / rmse[0]) / math.log(256)
    # 3 points over 576 pixels: the rmse estimate's own spread is a few percent
    assert -0.6 < slope < -0.4, slope
    assert all(p.measured_s is not None and p.measured_s > 0 for p in result.points)
    assert [p.measured_spp for p in result.points] == [1, 16, 256]
    assert sum(not p.reference_reused for p in result.points) == 1


def test_convergence_target_needs_its_pass(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    path = _write(tmp_path, SPHERE.format(extra=""))
    spec = _spec(path, [("reference.spp", [1, 4], [])], target="ambient_occlusion",
                 converged={"reference.seed": 1})
    with pytest.raises(SweepError, match="has no ambient_occlusion pass"):
        sweeps.run_sweep(spec)


def test_peak_memory_sees_an_allocation() -> None:
    from validate.memory import PeakMemory

    with PeakMemory() as small:
        pass
    with PeakMemory() as big:
        block = np.ones(64 * 2**20 // 8)  # 64 MiB, touched
        del block
    assert small.peak_bytes is not None and big.peak_bytes is not None, small.reason
    assert big.peak_bytes - small.peak_bytes > 48 * 2**20


# -- command line ---------------------------------------------------------------------------
def test_cli_sweep_writes_the_outputs(tmp_path: Path, gl_context, mitsuba_variant, capsys) -> None:  # type: ignore[no-untyped-def]
    from validate.cli.main import main

    path = _write(tmp_path, SPHERE.format(extra='reference_geometry = "analytic"'))
    code = main(["sweep", str(path), "--vary", "objects[0].shading=gouraud,phong", "--vary",
                 "segments=8,16", "--with", "rings=4,8", "--frames", "2", "--out",
                 str(tmp_path / "o"), "--regions", "interior,highlight"])
    assert code == 0
    folder = tmp_path / "o" / "sweeps" / "scene-shading-segments"
    doc = json.loads((folder / "sweep.json").read_text())
    assert doc["analysis"]["x"] == "segments"
    assert doc["analysis"]["group"] == "objects[0].shading"
    assert "rel_mae ~ segments^" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--vary", "objects[0].segmnts=8"], r"objects\[0\].segmnts: unknown key"),
    (["--with", "rings=4"], r"--with: must follow the --vary"),
    (["--vary", "segments"], r"--vary: expected KEY=V1,V2"),
    ([], r"nothing to vary"),
    (["--vary", "segments=8", "--frames", "0"], r"--frames: must be >= 1, got 0"),
])
def test_cli_sweep_bad_input_exits_2(argv, message, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    import re

    from validate.cli.main import main

    path = _write(tmp_path, SPHERE.format(extra=""))
    assert main(["sweep", str(path), *argv, "--out", str(tmp_path / "o")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert re.search(message, err), err


def test_run_includes_the_folders_sweeps(tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    from validate.cli.main import main

    scenes = tmp_path / "scenes"
    (scenes / "sweeps").mkdir(parents=True)
    _write(scenes, PLANE)
    _write(scenes / "sweeps", """
        name = "tiny"
        scene = "../scene.toml"
        frames = 1
        [[vary]]
        key = "objects[0].shading"
        values = ["flat", "phong"]
    """, "tiny.toml")
    _write(scenes / "sweeps", """
        name = "broken"
        scene = "../scene.toml"
        target = "ambient_occlusion"
        [converged]
        "reference.seed" = 1
        [[vary]]
        key = "reference.spp"
        values = [1, 2]
    """, "broken.toml")
    out = tmp_path / "run"
    code = main(["run", str(scenes), "--out", str(out), "--frames", "1", "-q"])
    assert code == 1  # the broken sweep fails the run; the scene itself passes
    data = json.loads((out / "results.json").read_text())
    assert data["summary"]["passed"] == 1
    assert data["summary"]["sweeps"] == 2 and data["summary"]["sweeps_failed"] == 1
    entries = {e["name"]: e for e in data["sweeps"]}
    assert "no ambient_occlusion pass" in entries["broken"]["error"]
    tiny = entries["tiny"]
    assert tiny["error"] is None and tiny["points"] == 2
    assert (out / tiny["path"]).is_file() and (out / tiny["plots"]["error_vs_cost"]).is_file()
    html = (out / "index.html").read_text()
    assert "Speed against error" in html and tiny["plots"]["error_vs_cost"] in html
    assert main(["run", str(scenes), "--out", str(out), "--frames", "1", "-q",
                 "--no-sweeps"]) == 0


def test_converged_reference_at_a_multiple_of_the_resolution_and_its_floor(
        tmp_path: Path, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    """A checkerboard plane: the raster's ssaa against a reference with 8 x 8 samples per
    pixel (twice the resolution at ssaa 4), whose distance to the 4 x 4 one is the floor."""
    from validate.scene import imageio

    checker = np.kron([[0.02, 0.8], [0.8, 0.02]], np.ones((1, 1)))
    imageio.write_exr(tmp_path / "c.exr", np.repeat(checker[..., None], 3, -1).astype(np.float32))
    path = _write(tmp_path, PLANE.replace('[materials.red]\nkd = [1.0, 0.0, 0.0]',
                                          '[materials.red]\nkd = 0.9\ndiffuse_map = "c.exr"\n'
                                          'texture_filter = "nearest"')
                  .replace("scale = 4.0", "scale = 4.0\nuv_scale = [8.0, 8.0]")
                  .replace("width = 32\nheight = 32", "width = 16\nheight = 16"))
    spec = _spec(path, [("render.ssaa", [1, 2], [])], frames=1, warmup=0,
                 converged={"render.width": 32, "render.height": 32, "render.ssaa": 4},
                 floor={"render.ssaa": 4},
                 analysis=sweeps.Analysis(x="render.ssaa", error_target=1e-6))
    result = sweeps.run_sweep(spec)
    p1, p2 = result.points
    assert p1.metrics["interior"].rel_mae > p2.metrics["interior"].rel_mae > 0
    assert p1.floor is not None and 0 < p1.floor.rel_mae < p2.metrics["interior"].rel_mae
    # one floor reference for the sweep (rmse is over the whole image; rel_mae over each
    # point's interior mask, which differs between ssaa 1 and 2)
    assert p2.floor is not None and p1.floor.rmse == p2.floor.rmse
    target = result.analysis["targets"]["all"]["interior"]
    assert not target["reached"] and target["below_reference_floor"]
    assert [r["kind"] for r in result.references].count("floor") == 1


def test_timed_pass_leaves_the_kernel_compilation_out(monkeypatch: pytest.MonkeyPatch) -> None:
    """The first render of a sample count compiles its kernel (ao_convergence measured
    0.33-0.48 s for spp 1-4 against 0.038 s for a cached spp 8): its time is not the cost."""
    from types import SimpleNamespace

    from validate.reference.mitsuba import adapter
    from validate.sweeps import run as sweep_run

    times = iter([0.4, 0.01, 0.012, 0.011, 0.013, 0.014])  # compile, then steady renders
    calls = []

    def fake(scene, spec, variant=None):  # type: ignore[no-untyped-def]
        calls.append(spec)
        return SimpleNamespace(time_s=next(times), rgb=None)

    monkeypatch.setattr(adapter, "render_pass", fake)
    image, timing = sweep_run._timed_pass(None, "pass", None)  # type: ignore[arg-type]
    assert image.time_s == 0.4  # the first render's image is the one measured
    assert timing["median_s"] == 0.012  # the median of the PASS_REPEATS timed renders after it
    assert len(calls) == 1 + sweep_run.PASS_REPEATS
def test_a_warm_convergence_sweep_renders_nothing(tmp_path: Path, gl_context, mitsuba_variant,
                                                  monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Warm runs touch no reference renderer: the timed passes of a convergence sweep come from
    the cache with the timing measured when they were rendered; --retime measures again."""
    from validate.reference import sources
    from validate.reference.cache import ReferenceCache
    from validate.reference.mitsuba import adapter

    path = _write(tmp_path, AO)
    spec = _spec(path, [("reference.spp", [1, 4], [])], target="ambient_occlusion",
                 converged={"reference.spp": 64, "reference.seed": 1})
    cold_cache = ReferenceCache.open(tmp_path / "cache")
    cold = sweeps.run_sweep(spec, references=cold_cache)
    assert cold_cache.stats.rendered > 0

    calls: list[str] = []
    real = adapter.render_pass

    def spy(scene, spec, **kw):  # type: ignore[no-untyped-def]
        calls.append(spec.name)
        return real(scene, spec, **kw)

    monkeypatch.setattr(adapter, "render_pass", spy)
    monkeypatch.setattr(sources, "render_pass", spy)
    warm_cache = ReferenceCache.open(tmp_path / "cache")
    warm = sweeps.run_sweep(spec, references=warm_cache)
    assert calls == [] and warm_cache.stats.rendered == 0
    assert [p.measured_s for p in warm.points] == [p.measured_s for p in cold.points]
    assert all(p.measured_s is not None and p.measured_s > 0 for p in warm.points)
    for a, b in zip(warm.points, cold.points, strict=True):
        assert a.metrics["interior"].to_dict() == b.metrics["interior"].to_dict()
    assert sum(e["kind"] == "timed ambient_occlusion" and e["cached"] for e in warm.references) == 2

    retimed_cache = ReferenceCache.open(tmp_path / "cache")
    sweeps.run_sweep(spec, references=retimed_cache, retime=True)
    # one JIT warm-up at 1 spp, then each point's timed renders; the converged reference and the
    # coverage pass still come from the cache
    assert calls and set(calls) == {"ambient_occlusion"}
    assert retimed_cache.stats.rendered == 2


def test_analysis_may_name_the_dotted_key_a_bare_vary_key_resolved_to(tmp_path: Path) -> None:
    """Found by a probe: ``key = "segments"`` with ``analysis.x = "objects[0].segments"`` (the
    key it resolves to, as the sweep's own output names it) was refused as 'not a varied key'.
    A bare key that resolves to several keys is still named only as written."""
    path = _write(tmp_path, SPHERE.format(extra=""))
    spec = _spec(path, [("objects[0].shading", ["flat", "phong"], []),
                        ("segments", [8, 16], [("rings", [4, 8])])],
                 analysis=sweeps.Analysis(x="objects[0].segments", group="objects[0].shading"))
    assert spec.analysis.x == "segments" and spec.analysis.group == "objects[0].shading"
    extra = '[[objects]]\nshape = "sphere"\nmaterial = "gold"\nsegments = 24\nposition = [2, 0, 0]'
    two = _write(tmp_path, SPHERE.format(extra=extra), "two.toml")
    with pytest.raises(SweepError, match=r"analysis.x: 'objects\[0\].segments' is not a varied"):
        _spec(two, [("segments", [8, 16], [])],
              analysis=sweeps.Analysis(x="objects[0].segments"))
