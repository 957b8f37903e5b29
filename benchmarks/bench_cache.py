"""Wall time of `validate run` on the default suite with an empty reference cache (cold) and with
the cache it filled (warm), and what the cache costs per pass (key, read, write).

Each run is a fresh process (`python -m validate.cli run ...`), so the times include Python,
Mitsuba and GL start-up: what a user waits for. Cold and warm runs alternate, each cold run in a
new empty cache folder, so both see the same machine load; compare the ratio within one
invocation (the machine is shared and absolute times vary about 2x with other load).

    .venv/bin/python benchmarks/bench_cache.py [--repeat 3] [--frames 10] [SCENES...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(scenes: list[str], cache: Path, out: Path, frames: int) -> tuple[float, dict]:  # type: ignore[type-arg]
    cmd = [sys.executable, "-m", "validate.cli", "run", *scenes, "--cache-dir", str(cache),
           "--out", str(out), "--frames", str(frames), "--no-baseline", "-q"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if proc.returncode not in (0, 1, 3):
        raise SystemExit(f"validate run failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    data = json.loads((out / "results.json").read_text())
    return wall, data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", default=[str(ROOT / "reference_scenes")])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--frames", type=int, default=10, help="timed raster frames per scene")
    args = parser.parse_args()
    cold, warm = [], []
    with tempfile.TemporaryDirectory(prefix="bench-cache-") as tmp:
        for i in range(args.repeat):
            cache = Path(tmp) / f"cache{i}"
            t_cold, d_cold = _run(args.scenes, cache, Path(tmp) / f"cold{i}", args.frames)
            t_warm, d_warm = _run(args.scenes, cache, Path(tmp) / f"warm{i}", args.frames)
            cold.append(t_cold)
            warm.append(t_warm)
            c, w = d_cold["cache"], d_warm["cache"]
            ref_s = sum(s["reference_s"] for s in d_cold["scenes"])
            print(f"run {i + 1}: cold {t_cold:6.2f} s ({c['rendered']} passes rendered, "
                  f"{ref_s:.2f} s of Mitsuba render time)   warm {t_warm:6.2f} s "
                  f"({w['hits']} hits, {w['rendered']} rendered)")
            same = all(a["metrics"] == b["metrics"]
                       for a, b in zip(d_cold["scenes"], d_warm["scenes"], strict=True))
            print(f"        cold and warm metrics identical: {same}")
        entries = sorted(cache.glob("references/*/*.ref"))
        size = sum(p.stat().st_size for p in entries)
        print(f"{len(d_cold['scenes'])} scenes, {len(entries)} cache entries, "
              f"{size / 2**20:.1f} MiB")
    print(f"median cold {statistics.median(cold):.2f} s, warm {statistics.median(warm):.2f} s, "
          f"warm/cold {statistics.median(warm) / statistics.median(cold):.2f}")
    _per_pass_cost()


def _per_pass_cost() -> None:
    """Key computation and a cache read, per pass, in this process (no rendering)."""
    from validate.reference import cache as c
    from validate.runner import RunSettings, reference_requests
    from validate.scene.loader import load_scene, scene_files

    scenes = [load_scene(p) for p in scene_files([ROOT / "reference_scenes"])]
    with tempfile.TemporaryDirectory(prefix="bench-cache-") as tmp:
        store = c.ReferenceCache.open(tmp)
        requests = [(s, spec, spp) for s in scenes
                    for spec, spp in reference_requests(s, RunSettings())]
        start = time.perf_counter()
        keys = [store.key(s, spec, spp) for s, spec, spp in requests]
        t_key = (time.perf_counter() - start) / len(requests)
        import numpy as np

        from validate.reference.mitsuba.adapter import ReferenceImage

        rgb = np.zeros((256, 256, 3), np.float32)
        ref = ReferenceImage(rgb=rgb, variance=rgb, noise_sample=rgb, time_s=0.0, spp=256,
                             seed=0, stochastic=True)
        path = store.path(keys[0].digest)
        start = time.perf_counter()
        for _ in range(20):
            c.write_entry_atomic(path, c.encode_entry(keys[0], ref))
        t_write = (time.perf_counter() - start) / 20
        start = time.perf_counter()
        for _ in range(20):
            c.decode_entry(path.read_bytes(), keys[0].digest)
        t_read = (time.perf_counter() - start) / 20
    print(f"per pass: key {1e3 * t_key:.2f} ms; a 256x256 stochastic entry (rgb + variance + "
          f"noise sample): write {1e3 * t_write:.1f} ms (with fsync), read+verify "
          f"{1e3 * t_read:.1f} ms")


if __name__ == "__main__":
    main()
