"""``validate run --jobs N`` (validate.jobs): scenes and sweeps in worker processes give the same
results.json verdicts and metrics as one process, in the same order, with the reference cache's
counts added up over the workers; a worker that dies fails only its own scene, named; an error
of the renderer under test still ends the run; --jobs and $VALIDATE_JOBS are checked."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REFERENCE_SCENES
from validate.cli import main as cli
from validate.errors import ValidateError
from validate.jobs import JOBS_VAR, RunJobs, default_jobs, parse_jobs
from validate.reference.cache import ReferenceCache
from validate.renderers import BuiltinRaster, ExternalCommand
from validate.runner import RunSettings
from validate.scene.loader import load_scene
from validate.scene.model import Scene

pytestmark = pytest.mark.usefixtures("gl_context", "mitsuba_variant")

# two exact scenes, an environment scene judged by the cube-map resampling model, a sweep
SCENES = ("point_plane_red.toml", "spot_plane_cone.toml", "env_mirror_sphere.toml")
SWEEP = """\
name = "tiny_ssaa"
description = "ssaa 1, 2 against 4 on the red plane"
scene = "../point_plane_red.toml"

[converged]
"render.ssaa" = 4

[[vary]]
key = "render.ssaa"
values = [1, 2]
"""


def _results_diff() -> Any:
    """benchmarks/results_diff.py: the comparison the speed work is accepted by."""
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "results_diff.py"
    spec = importlib.util.spec_from_file_location("results_diff", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _results(folder: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((folder / "results.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """A cold run in two workers (they render the references and models into one cache at
    once), then a warm run in one process and a warm one in two."""
    root = tmp_path_factory.mktemp("jobs")
    scenes = root / "scenes"
    (scenes / "sweeps").mkdir(parents=True)
    for name in SCENES:
        shutil.copy(REFERENCE_SCENES / name, scenes / name)
    for asset in ("envmaps",):
        shutil.copytree(REFERENCE_SCENES / asset, scenes / asset)
    (scenes / "sweeps" / "tiny_ssaa.toml").write_text(SWEEP)
    common = [str(scenes), "--cache-dir", str(root / "cache"), "--frames", "0", "-q",
              "--no-baseline"]
    codes = {name: cli.main(["run", *common, "--out", str(root / name), "--jobs", jobs])
             for name, jobs in (("cold2", "2"), ("serial", "1"), ("warm2", "2"))}
    return root, codes


def test_parallel_runs_equal_the_serial_run(runs) -> None:  # type: ignore[no-untyped-def]
    root, codes = runs
    diff = _results_diff().diff
    serial = _results(root / "serial")
    assert codes["serial"] == serial["summary"]["exit_code"] == 0
    assert [e["name"] for e in serial["scenes"]] == [load_scene(REFERENCE_SCENES / n).name
                                                     for n in sorted(SCENES)]
    for name in ("cold2", "warm2"):
        other = _results(root / name)
        assert codes[name] == codes["serial"]
        assert diff(serial, other) == [], name
        assert [e["name"] for e in other["scenes"]] == [e["name"] for e in serial["scenes"]]
        # the sweep's own file: the same points with the same metrics
        sj, oj = (json.loads((root / n / other["sweeps"][0]["path"]).read_text())
                  for n in ("serial", name))
        assert [p["metrics"] for p in oj["points"]] == [p["metrics"] for p in sj["points"]]
    env = next(e for e in serial["scenes"] if e["name"] == "env_mirror_sphere")
    assert env["error_model"]["name"] == "cubemap_resampling"
    # the cube-map model was computed once, by the cold run, and read back by the others
    assert list((root / "cache" / "models").glob("*/*.npz"))


def test_the_cache_counts_add_up_over_the_workers(runs) -> None:  # type: ignore[no-untyped-def]
    root, _ = runs
    cold, serial, warm = (_results(root / n)["cache"] for n in ("cold2", "serial", "warm2"))
    assert cold["rendered"] > 0
    # every request of a warm run is a hit, whatever the worker count
    assert serial["hits"] == warm["hits"]
    # a cold run renders every requested pass it did not find; a shared launch may also render
    # a deterministic pass of the same scene that no caller asks for (a sweep's scene has
    # deviation passes the sweep never reads: validate.reference.shared_launch), so >=
    assert cold["rendered"] + cold["hits"] >= serial["hits"]
    assert serial["rendered"] == warm["rendered"] == 0  # a warm run renders no reference


@dataclasses.dataclass
class CrashOn(BuiltinRaster):
    """The built-in raster, except that the process dies on one scene (a driver crash)."""

    crash: str = ""

    def full_frame(self, scene: Scene, timing_frames: int, warmup_frames: int) -> Any:
        if scene.name == self.crash:
            os._exit(3)
        return super().full_frame(scene, timing_frames, warmup_frames)


def _small(name: str) -> Scene:
    scene = load_scene(REFERENCE_SCENES / name)
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, width=32,
                                                                 height=24))


def test_a_dying_worker_fails_its_own_scene_only(tmp_path: Path) -> None:
    scenes = [_small(n) for n in ("point_plane_red.toml", "spot_plane_cone.toml",
                                  "directional_plane_tilted.toml")]
    settings = RunSettings(timing_frames=0, warmup_frames=0,
                           renderer=CrashOn(crash="spot_plane_cone"))
    references = ReferenceCache.open(tmp_path / "cache")
    with RunJobs(scenes, [], settings, references, jobs=2) as work:
        results = list(work.scenes())
    assert [r.scene.name for r in results] == [s.name for s in scenes]
    crashed = results[1]
    assert crashed.status == "fail" and "worker process rendering this scene died" in crashed.error
    assert "--jobs 1" in crashed.error
    assert all(r.passed and not r.error for r in (results[0], results[2])), [
        r.verdict.reasons for r in results]


def test_a_renderer_error_still_ends_the_run(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    text = (REFERENCE_SCENES / "point_plane_red.toml").read_text()
    for name in ("red1", "red2"):
        (tmp_path / f"{name}.toml").write_text(text.replace('name = "point_plane_red"',
                                                            f'name = "{name}"'))
    command = f"{sys.executable} -c pass {{scene}} {{out}}"  # writes nothing
    messages = []
    for jobs in ("1", "2"):
        code = cli.main(["run", str(tmp_path / "red1.toml"), str(tmp_path / "red2.toml"),
                         "--renderer-cmd", command, "--jobs",
                         jobs, "--out", str(tmp_path / f"out{jobs}"), "--no-sweeps",
                         "--no-cache", "-q", "--keep-going"])
        err = capsys.readouterr().err
        assert code == 2 and "wrote nothing" in err and "Traceback" not in err
        assert not (tmp_path / f"out{jobs}").exists()
        messages.append(err)
    assert messages[0] == messages[1]


def test_jobs_are_a_positive_number_or_auto(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    assert parse_jobs("3") == 3 and parse_jobs("auto") is None
    for bad in ("0", "-1", "two"):
        with pytest.raises(ValidateError, match="a number of workers"):
            parse_jobs(bad)
    with pytest.raises(SystemExit) as info:  # argparse's usage error
        cli.main(["run", str(REFERENCE_SCENES / "point_plane_red.toml"), "--jobs", "0",
                  "--out", str(tmp_path / "o")])
    assert info.value.code == 2 and "--jobs: '0': a number of workers" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    monkeypatch.delenv(JOBS_VAR, raising=False)
    assert default_jobs(RunSettings()) == max(1, os.cpu_count() or 1)
    assert default_jobs(RunSettings(renderer=ExternalCommand("x {out}"))) == 1
    monkeypatch.setenv(JOBS_VAR, "5")
    assert default_jobs(RunSettings()) == 5
    monkeypatch.setenv(JOBS_VAR, "many")
    with pytest.raises(ValidateError, match="'many'"):
        default_jobs(RunSettings())
    # the message names the variable: nothing on the command line said "many"
    capsys.readouterr()
    assert cli.main(["run", str(REFERENCE_SCENES / "point_plane_red.toml"),
                     "--out", str(tmp_path / "o"), "--no-sweeps"]) == 2
    assert "$VALIDATE_JOBS: 'many': a number of workers" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_workers_write_the_folder_the_parent_would(tmp_path: Path) -> None:
    """Each worker writes its own scene's files into the staging folder: the scenes' files are
    byte for byte those the parent writes afterwards (``write_run``), results.json is the
    same apart from timings, the folder names are the parent's (unique, in run order), and
    the results come back without their images; a scene whose worker died has no files."""
    from validate.report.results import RunFolder, write_run

    red = _small("point_plane_red.toml")
    scenes = [red, _small("spot_plane_cone.toml"), dataclasses.replace(red, name="point plane?"),
              dataclasses.replace(red, name="point_plane_red"),
              dataclasses.replace(red, name="crash")]
    settings = RunSettings(timing_frames=0, warmup_frames=0, renderer=CrashOn(crash="crash"))
    references = ReferenceCache.open(tmp_path / "cache")
    with RunJobs(scenes[:-1], [], settings, references, jobs=1) as work:
        kept = list(work.scenes())
    write_run(tmp_path / "parent", kept, settings)
    with RunFolder(tmp_path / "workers", [s.name for s in scenes]) as folder:
        with RunJobs(scenes, [], settings, references, jobs=2, folder=folder) as work:
            light = list(work.scenes())
        assert len(work.files) == len(scenes)
        assert work.files[-1] == ({}, None) and "worker process" in light[-1].error
        folder.finish(light[:-1], settings, None, (), work.files[:-1])
    assert light[0].raster.rgb is None and light[0].reference_rgb is None
    assert all(p.raster_rgb is None and p.reference.rgb is None
               for p in light[0].passes.values())
    parent, workers = _files(tmp_path / "parent"), _files(tmp_path / "workers")
    scene_files = sorted(k for k in parent if k.startswith("scenes/"))
    assert {k.split("/")[1] for k in scene_files} == {
        "point_plane_red", "spot_plane_cone", "point_plane", "point_plane_red-2"}
    assert scene_files == sorted(k for k in workers if k.startswith("scenes/"))
    assert all(parent[k] == workers[k] for k in scene_files)
    assert not list((tmp_path / "workers" / "scenes").glob("crash*"))
    assert _results_diff().diff(_results(tmp_path / "parent"), _results(tmp_path / "workers")) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "parent", "workers"]


def test_an_error_leaves_no_staging_folder(tmp_path: Path) -> None:
    """The staging folder exists from the start of the run; an error (here: a scene's files
    cannot be written) removes it, waits for the workers, and keeps the previous folder."""
    from validate.report.results import RunFolder

    scenes = [_small("point_plane_red.toml"), _small("spot_plane_cone.toml")]
    settings = RunSettings(timing_frames=0, warmup_frames=0)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "results.json").write_text("{}")  # a previous run's folder
    for jobs in (1, 2):
        with pytest.raises(ValidateError, match="exrs"):
            with RunFolder(tmp_path / "out", [s.name for s in scenes], exrs="some") as folder:
                with RunJobs(scenes, [], settings, None, jobs=jobs, folder=folder) as work:
                    list(work.scenes())
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out"], jobs
        assert [p.name for p in (tmp_path / "out").iterdir()] == ["results.json"]


def test_a_killed_runs_hidden_folders_are_removed_by_the_next_run(tmp_path: Path) -> None:
    """A run killed outright (SIGKILL: no cleanup runs) leaves its staging folder (and maybe the
    renamed previous folder) beside the destination; the next run into the same destination
    removes those of dead processes on this host, and keeps a live process's and another
    host's (a shared disk: that run may be writing)."""
    import subprocess
    import sys

    from validate.report.results import RunFolder, owned_prefix, remove_abandoned

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    dead = child.pid  # its process is gone (a reused pid would only keep its folder)
    out = tmp_path / "run"
    abandoned = [tmp_path / f"{owned_prefix('run', dead)}k3x9_a", tmp_path / f"{owned_prefix('run', dead)}old"]
    kept = [tmp_path / f"{owned_prefix('run')}live",              # this (live) process
            tmp_path / f".run.other-host-{dead}.q1",               # another machine's
            tmp_path / f"{owned_prefix('run.x', dead)}z7"]        # another destination's
    for folder in abandoned + kept:
        (folder / "scenes").mkdir(parents=True)
    assert sorted(remove_abandoned(out)) == sorted(abandoned)
    assert sorted(p for p in tmp_path.iterdir()) == sorted(kept)

    abandoned[0].mkdir()
    with RunFolder(out, []) as folder:
        assert not abandoned[0].exists()
        assert folder.staging.name.startswith(owned_prefix("run"))
    assert sorted(p for p in tmp_path.iterdir()) == sorted(kept)


_ORPHAN_PARENT = """
import multiprocessing, os, signal, sys
from concurrent.futures import ProcessPoolExecutor
from validate.jobs import exit_with_parent
if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=exit_with_parent, initargs=(0.1,))
    with open(sys.argv[1], "w") as f:
        f.write(str(pool.submit(os.getpid).result()))
    os.kill(os.getpid(), signal.SIGKILL)  # no shutdown: the worker is left to itself
"""


def test_workers_end_when_the_parent_is_killed(tmp_path: Path) -> None:
    """`validate run` killed by SIGTERM or SIGKILL left its --jobs workers blocked for ever on
    the pool's call queue (orphans holding the GL context and the terminal's pipe)."""
    import subprocess
    import time

    script = tmp_path / "parent.py"
    script.write_text(_ORPHAN_PARENT)
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(root), *filter(None, [os.environ.get("PYTHONPATH")])]))
    pid_file = tmp_path / "worker.pid"
    # no pipes: an orphan holding one would keep subprocess.run waiting for its end
    subprocess.run([sys.executable, str(script), str(pid_file)], stdin=subprocess.DEVNULL,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120,
                   cwd=root, env=env, check=False)
    worker = int(pid_file.read_text())
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.kill(worker, 9)
    pytest.fail(f"worker {worker} outlived its killed parent")
