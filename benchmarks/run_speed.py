"""Issue 14's acceptance numbers: wall time of cold and warm `validate run` (min / median / max
over N runs each), what a warm run rendered (it must render no reference), and the run folder's
size, split into view data, EXRs, PNGs and the rest.

Each run is a fresh process (`python -m validate.cli run ...`), so its time includes Python,
Mitsuba and GL start-up: what a user waits for. A cold run starts with an empty reference cache
(references and cube faces), an empty variant-probe cache ($VALIDATE_CACHE_DIR points at the
same fresh folder) and an empty Dr.Jit kernel cache (DRJIT_CACHE_DIR; --keep-drjit-cache keeps
it); the warm run after it reuses that folder and Dr.Jit's kernels. Cold and warm runs alternate, so
both see the same machine load. Quote the medians, measured on a quiet machine in one sitting;
run the baseline commit the same way in the same sitting for "before" (the machine is shared
and absolute times vary with other load).

    .venv/bin/python benchmarks/run_speed.py [-n 3] [--frames 10] [--no-sweeps] [--no-baseline]
                                              [--shard K/N] [--jobs N]
                                              [--warm-only --cache-dir DIR]
                                              [SCENES...]

``--warm-only --cache-dir DIR`` times warm runs only, against a cache folder an earlier run
filled (it is read, and written only where an entry is missing): a cold run takes minutes, the
warm run is what issue 14's aim is about. ``--jobs N`` is passed on (default: the runs' own
default, one worker per CPU); ``--jobs 1`` times the one-process path.

Nothing here is asserted by a test: speed is measured, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(scenes: list[str], cache: Path, out: Path, extra: list[str],
         drjit_home: Path | None = None) -> tuple[float, dict]:  # type: ignore[type-arg]
    cmd = [sys.executable, "-m", "validate.cli", "run", *scenes, "--cache-dir", str(cache),
           "--out", str(out), "-q", *extra]
    env = {**os.environ, "VALIDATE_CACHE_DIR": str(cache)}
    if drjit_home is not None:
        # Dr.Jit keeps its compiled kernels in $HOME/.drjit unless DRJIT_CACHE_DIR names another
        # folder: an empty one makes "cold" what issue 14 says (no references, no kernels)
        drjit_home.mkdir(parents=True, exist_ok=True)
        env["DRJIT_CACHE_DIR"] = str(drjit_home)
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False, env=env)
    wall = time.perf_counter() - start
    if proc.returncode not in (0, 1, 3):
        raise SystemExit(f"validate run failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return wall, json.loads((out / "results.json").read_text())


def folder_size(folder: Path) -> dict[str, int]:
    """Bytes under ``folder`` by kind: view data (view.js), EXRs, PNGs, everything else."""
    sizes = {"view data": 0, "EXR": 0, "PNG": 0, "other": 0}
    for p in folder.rglob("*"):
        if not p.is_file():
            continue
        kind = ("view data" if p.name == "view.js" else "EXR" if p.suffix == ".exr"
                else "PNG" if p.suffix == ".png" else "other")
        sizes[kind] += p.stat().st_size
    return sizes


def _stats(name: str, values: list[float]) -> str:
    return (f"{name:<24} min {min(values):8.2f} s   median {statistics.median(values):8.2f} s   "
            f"max {max(values):8.2f} s   (n = {len(values)})")


def _rendered(data: dict) -> tuple[int, int]:  # type: ignore[type-arg]
    cache = data.get("cache") or {}
    return int(cache.get("rendered", 0)), int(cache.get("hits", 0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", default=[str(ROOT / "reference_scenes")])
    parser.add_argument("-n", "--runs", type=int, default=3, help="cold and warm runs each")
    parser.add_argument("--frames", type=int, default=10, help="timed raster frames per scene")
    parser.add_argument("--no-sweeps", action="store_true", help="pass --no-sweeps to the runs")
    parser.add_argument("--no-baseline", action="store_true",
                        help="pass --no-baseline to the runs (e.g. while the baseline is of an "
                             "older format)")
    parser.add_argument("--shard", default=None, metavar="K/N", help="time one shard only")
    parser.add_argument("--jobs", default=None, help="pass --jobs N to the runs")
    parser.add_argument("--warm-only", action="store_true",
                        help="time warm runs only, against --cache-dir")
    parser.add_argument("--cache-dir", default=None, type=Path,
                        help="with --warm-only: the filled cache folder to run against")
    parser.add_argument("--keep-drjit-cache", action="store_true",
                        help="cold runs keep Dr.Jit's kernel cache; by default each cold run "
                             "starts with an empty one (DRJIT_CACHE_DIR)")
    args = parser.parse_args()
    if args.warm_only != (args.cache_dir is not None):
        parser.error("--warm-only and --cache-dir go together")
    extra = ["--frames", str(args.frames)]
    if args.no_sweeps:
        extra.append("--no-sweeps")
    if args.no_baseline:
        extra.append("--no-baseline")
    if args.shard:
        extra += ["--shard", args.shard]
    if args.jobs:
        extra += ["--jobs", args.jobs]
    if args.warm_only:
        _warm_only(args, extra)
        return
    cold, warm = [], []
    warm_rendered: list[int] = []
    with tempfile.TemporaryDirectory(prefix="run-speed-") as tmp:
        last_out = None
        for i in range(args.runs):
            cache = Path(tmp) / f"cache{i}"
            home = None if args.keep_drjit_cache else Path(tmp) / f"kernels{i}"
            t_cold, d_cold = _run(args.scenes, cache, Path(tmp) / f"cold{i}", extra, home)
            last_out = Path(tmp) / f"warm{i}"
            t_warm, d_warm = _run(args.scenes, cache, last_out, extra)
            cold.append(t_cold)
            warm.append(t_warm)
            warm_rendered.append(_rendered(d_warm)[0])
            print(f"run {i + 1}/{args.runs}: cold {t_cold:.2f} s ({_rendered(d_cold)[0]} "
                  f"references rendered), warm {t_warm:.2f} s ({_rendered(d_warm)[0]} rendered, "
                  f"{_rendered(d_warm)[1]} cache hits)", flush=True)
        assert last_out is not None
        sizes = folder_size(last_out)
        scenes = len(d_warm["scenes"])
    print()
    print(f"validate run over {scenes} scenes ({' '.join(extra)}), {sys.executable}")
    what = "empty reference cache" + ("" if args.keep_drjit_cache else " and Dr.Jit kernel cache")
    print(_stats("cold", cold) + f"  [{what}]")
    print(_stats("warm", warm))
    print(f"{'warm runs rendered':<24} {warm_rendered} reference passes (issue 14: must be 0)")
    total = sum(sizes.values())
    print(f"{'run folder':<24} {total / 1e6:.1f} MB: "
          + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sizes.items()))


def _warm_only(args: argparse.Namespace, extra: list[str]) -> None:
    warm: list[float] = []
    rendered: list[int] = []
    with tempfile.TemporaryDirectory(prefix="run-speed-") as tmp:
        for i in range(args.runs):
            t, data = _run(args.scenes, args.cache_dir, Path(tmp) / f"warm{i}", extra)
            warm.append(t)
            rendered.append(_rendered(data)[0])
            print(f"run {i + 1}/{args.runs}: warm {t:.2f} s ({rendered[-1]} rendered, "
                  f"{_rendered(data)[1]} cache hits)", flush=True)
        sizes = folder_size(Path(tmp) / f"warm{args.runs - 1}")
        scenes = len(data["scenes"])
    print()
    print(f"validate run over {scenes} scenes ({' '.join(extra)}), cache {args.cache_dir}, "
          f"{sys.executable}")
    print(_stats("warm", warm))
    print(f"{'warm runs rendered':<24} {rendered} reference passes (issue 14: must be 0)")
    total = sum(sizes.values())
    print(f"{'run folder':<24} {total / 1e6:.1f} MB: "
          + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sizes.items()))


if __name__ == "__main__":
    main()
