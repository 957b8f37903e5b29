"""The cache's acceptance scenarios, with the numbers they produce (tests/test_cache_processes.py
asserts the same behaviour on a smaller scene set):

1. a reference render is killed with SIGKILL halfway through writing its cache entry; the next
   run finds no entry, renders it, and leaves an intact cache;
2. two `validate run` processes are released at the same moment on one empty cache (each waits
   for a "go" file after start-up); their results and reference images must be identical, each
   pass rendered once, and the cache intact.

    .venv/bin/python benchmarks/cache_faults.py [SCENES...]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.test_cache_processes import _HALF_WRITER, _RUNNER, _wait_for  # noqa: E402
from validate.reference import cache as c  # noqa: E402
from validate.scene import imageio  # noqa: E402
from validate.scene.loader import load_scene, scene_files  # noqa: E402
from validate.scene.passes import model_passes  # noqa: E402


def kill_mid_write(tmp: Path, scene_file: Path) -> None:
    root, ready = tmp / "fault-cache", tmp / "ready"
    proc = subprocess.Popen([sys.executable, "-c", _HALF_WRITER, str(root), str(scene_file),
                             str(ready)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    _wait_for(ready, proc)
    full = int(ready.read_text())
    cache = c.ReferenceCache.open(root)
    scene = load_scene(scene_file)
    spec = model_passes(scene)[0]
    entry = cache.path(cache.key(scene, spec).digest)
    tmps = list(entry.parent.glob(f".{entry.name}.*.tmp"))
    on_disk = tmps[0].stat().st_size if tmps else 0
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    print(f"[fault] writer killed by signal {-proc.returncode} with {on_disk} of {full} bytes "
          f"in {len(tmps)} temporary file(s); entry present: {entry.exists()}")
    start = time.perf_counter()
    _ref, cached = cache.get(scene, spec)
    print(f"[fault] next run: cached={cached}, rendered in {time.perf_counter() - start:.2f} s "
          f"(the dead writer's lock was free); temporary files left: "
          f"{len(list(entry.parent.glob('*.tmp')))}; corrupt entries: {len(cache.verify())}; "
          f"a new reader gets cached={c.ReferenceCache.open(root).get(scene, spec)[1]}")


def two_runs(tmp: Path, scenes: list[str]) -> None:
    root, go = tmp / "shared-cache", tmp / "go"
    procs = [subprocess.Popen(
        [sys.executable, "-c", _RUNNER, str(root), str(tmp / f"out{i}"), str(tmp / f"ready{i}"),
         str(go), str(tmp / f"log{i}.json"), *scenes],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for i in (1, 2)]
    for i, proc in enumerate(procs, 1):
        _wait_for(tmp / f"ready{i}", proc, timeout=300)
    go.write_text("go")
    for proc in procs:
        _out, err = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(err.decode()[-3000:])
    logs = [json.loads((tmp / f"log{i}.json").read_text()) for i in (1, 2)]
    runs = [json.loads((tmp / f"out{i}" / "results.json").read_text()) for i in (1, 2)]
    t0 = min(log["start"] for log in logs)
    overlap = min(log["end"] for log in logs) - max(log["start"] for log in logs)
    for i, (log, run) in enumerate(zip(logs, runs, strict=True), 1):
        s = run["cache"]
        print(f"[concurrent] run {i}: {log['start'] - t0:.3f} s -> {log['end'] - t0:.2f} s, "
              f"exit {log['code']}, {s['rendered']} rendered, {s['hits']} read from the cache, "
              f"{s['waited_s']:.2f} s waiting for the other's locks")
    same_metrics = all(a["metrics"] == b["metrics"] and a["status"] == b["status"]
                       for a, b in zip(runs[0]["scenes"], runs[1]["scenes"], strict=True))
    same_images = all(np.array_equal(
        imageio.read_exr_rgb(tmp / "out1" / a["images"]["reference_exr"]),
        imageio.read_exr_rgb(tmp / "out2" / b["images"]["reference_exr"]))
        for a, b in zip(runs[0]["scenes"], runs[1]["scenes"], strict=True))
    store = c.ReferenceCache.open(root)
    print(f"[concurrent] overlap {overlap:.2f} s; {len(runs[0]['scenes'])} scenes; identical "
          f"metrics: {same_metrics}; identical reference images: {same_images}; "
          f"{len(store.entries())} entries, {len(store.verify())} corrupt, "
          f"{len(list(root.glob('references/*/*.tmp')))} temporary files left")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", default=[str(ROOT / "reference_scenes")])
    args = parser.parse_args()
    files = [str(p) for p in scene_files(args.scenes)]
    with tempfile.TemporaryDirectory(prefix="cache-faults-") as tmp:
        kill_mid_write(Path(tmp), Path(files[0]))
        two_runs(Path(tmp), files)


if __name__ == "__main__":
    main()
