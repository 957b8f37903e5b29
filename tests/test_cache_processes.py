"""The reference cache across processes: a writer killed with SIGKILL in the middle of writing an
entry, and two runs started at the same moment on the same empty cache."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from tests.conftest import REFERENCE_SCENES, ROOT
from validate.reference import cache as c
from validate.reference.mitsuba.adapter import batch_specs
from validate.scene import imageio
from validate.scene.loader import load_scene
from validate.scene.passes import model_passes

SCENE = REFERENCE_SCENES / "point_sphere_falloff.toml"

# Child: render one reference into the cache, but stop halfway through writing its bytes (the
# cache's single write call), tell the parent, and wait to be killed.
_HALF_WRITER = textwrap.dedent("""
    import os, pathlib, sys, time
    from validate.reference import cache as c
    from validate.scene.passes import model_passes
    from validate.scene.loader import load_scene

    ready = pathlib.Path(sys.argv[3])

    def half_write(f, data):
        f.write(data[: len(data) // 2])
        f.flush()
        os.fsync(f.fileno())
        part = ready.with_name(ready.name + ".part")  # the parent must never see it empty
        part.write_text(str(len(data)))
        part.rename(ready)
        time.sleep(600)

    c._write_all = half_write
    scene = load_scene(sys.argv[2])
    c.ReferenceCache.open(sys.argv[1]).get(scene, model_passes(scene)[0])
    """)


def _wait_for(path: Path, proc: subprocess.Popen[bytes], timeout: float = 180.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            _out, err = proc.communicate()
            raise AssertionError(f"child exited with {proc.returncode}: {err.decode()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"child did not reach {path.name} in {timeout} s")
        time.sleep(0.01)


def test_kill_mid_write_leaves_no_entry_and_the_next_run_recovers(tmp_path, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "cache"
    ready = tmp_path / "ready"
    proc = subprocess.Popen([sys.executable, "-c", _HALF_WRITER, str(root), str(SCENE),
                             str(ready)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    _wait_for(ready, proc)
    full_size = int(ready.read_text())
    cache = c.ReferenceCache.open(root)
    scene = load_scene(SCENE)
    spec = model_passes(scene)[0]
    entry = cache.path(cache.key(scene, spec).digest)
    partial = list(entry.parent.glob(f".{entry.name}.*.tmp"))
    assert len(partial) == 1 and 0 < partial[0].stat().st_size < full_size
    assert not entry.exists()  # the half-written bytes never sit at the entry's path
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert cache.entries() == []

    # the next run: the dead writer's lock is gone with its process, the entry is rendered,
    # the temporary file removed
    ref, cached = cache.get(scene, spec)
    assert not cached
    assert not list(entry.parent.glob("*.tmp"))
    # (the pass's shared launch rendered the scene's other deterministic passes too)
    assert cache.verify() == [] and len(cache.entries()) == len(batch_specs(scene))
    again, cached = c.ReferenceCache.open(root).get(scene, spec)
    assert cached and np.array_equal(again.rgb, ref.rgb)


# Child: everything loaded and warmed up, then wait for the parent's "go" and run `validate run`.
_RUNNER = textwrap.dedent("""
    import json, pathlib, sys, time
    from validate.cli import main as cli
    from validate.reference.mitsuba import variants
    import rt_shading.context

    variants.activate()
    rt_shading.context.get_context()
    cache_dir, out, ready, go, log = sys.argv[1:6]
    scenes = sys.argv[6:]
    pathlib.Path(ready).write_text("ready")
    while not pathlib.Path(go).exists():
        time.sleep(0.001)
    start = time.time()
    code = cli.main(["run", *scenes, "--cache-dir", cache_dir, "--out", out, "--exrs", "main",
                     "--frames", "0",
                     "--no-baseline", "-q"])
    pathlib.Path(log).write_text(json.dumps({"start": start, "end": time.time(), "code": code}))
    """)


def test_two_runs_on_one_empty_cache_agree_and_leave_it_intact(tmp_path, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "cache"
    scenes = [str(REFERENCE_SCENES / n) for n in ("point_sphere_falloff.toml",
                                                  "spot_plane_cone.toml")]
    go = tmp_path / "go"
    procs = []
    for i in (1, 2):
        procs.append(subprocess.Popen(
            [sys.executable, "-c", _RUNNER, str(root), str(tmp_path / f"out{i}"),
             str(tmp_path / f"ready{i}"), str(go), str(tmp_path / f"log{i}.json"), *scenes],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    for i, proc in enumerate(procs, 1):
        _wait_for(tmp_path / f"ready{i}", proc)
    go.write_text("go")  # both are waiting: release them together
    for proc in procs:
        _out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err.decode()[-2000:]
    logs = [json.loads((tmp_path / f"log{i}.json").read_text()) for i in (1, 2)]
    assert all(log["code"] == 0 for log in logs)
    # they really overlapped
    assert max(log["start"] for log in logs) < min(log["end"] for log in logs)

    runs = [json.loads((tmp_path / f"out{i}" / "results.json").read_text()) for i in (1, 2)]
    for a, b in zip(runs[0]["scenes"], runs[1]["scenes"], strict=True):
        assert a["name"] == b["name"] and a["metrics"] == b["metrics"]
        ra = imageio.read_exr_rgb(tmp_path / "out1" / a["images"]["reference_exr"])
        rb = imageio.read_exr_rgb(tmp_path / "out2" / b["images"]["reference_exr"])
        assert np.array_equal(ra, rb)
    # every pass rendered exactly once between them; the other run read it
    cache = c.ReferenceCache.open(root)
    entries = cache.entries()
    # each scene: the coverage pass (interior mask), its model and its deviation passes
    n = sum(1 + len(r["passes"]) + len(r["deviations"]) for r in runs[0]["scenes"])
    assert len(entries) == n
    rendered = sum(r["cache"]["rendered"] for r in runs)
    hits = sum(r["cache"]["hits"] for r in runs)
    assert rendered == n and hits == n, [r["cache"] for r in runs]
    assert cache.verify() == []
    assert not list(root.glob("references/*/*.tmp"))
