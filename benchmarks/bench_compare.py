"""Time ``validate compare`` on two EXRs, metric by metric, and as a whole process against
OpenImageIO's ``idiff`` on the same pair.

    .venv/bin/python benchmarks/bench_compare.py [--size 1024] [--repeats 3]
        [--process-size 256] [--process-runs 9]

The pair is render-like: a shaded disc with a specular highlight on a black background
(35 % of the pixels; black backgrounds set HDR-FLIP's exposure range, hence its cost) and a
test image with 1 % noise and a shifted highlight. Each metric's time is the median over
``--repeats`` runs of ``compare_images`` (its own per-metric clock); "load" reads both EXRs;
"whole CLI" is the ``validate compare`` command in-process (load + metrics + JSON), with and
without HDR-FLIP.
"Whole process" starts ``validate compare A B`` (non-FLIP metrics, its default) and
``idiff A B`` as separate processes on a ``--process-size`` pair, in turn (A B A B ...), and
prints the median wall time of each and the median of the pair-by-pair ratios: start-up and
imports included, which is what a user waits for. ``validate`` runs as ``python -m
validate.cli`` with this checkout first on PYTHONPATH (its code, whatever an editable install
points at), byte-compiled first as an installed package is (with PYTHONDONTWRITEBYTECODE set,
every run would otherwise compile validate's modules again). ``idiff`` comes from the
OpenImageIO wheel (``pip install -e .[bench]``); without it that part is skipped.
Times on a shared machine are noisy: compare the ratios within one run.
"""

from __future__ import annotations

import argparse
import compileall
import contextlib
import io
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from validate.cli import main as cli
from validate.judge import imagecompare as ic
from validate.scene import imageio

REPO = Path(__file__).resolve().parent.parent  # the checkout whose validate is timed


def make_pair(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(reference, test): (n, n, 3) float32 linear radiance."""
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n * 2.0 - 1.0
    r2 = x * x + y * y
    inside = r2 < 0.64
    nz = np.sqrt(np.clip(0.64 - r2, 0.0, None)) / 0.8
    light = np.array([0.4, 0.5, 0.77])
    nl = np.clip(x / 0.8 * light[0] - y / 0.8 * light[1] + nz * light[2], 0.0, None)

    def shade(shift: float) -> np.ndarray:
        hx, hy = 0.3 + shift, -0.35
        spec = np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / 0.004) * 6.0
        rgb = nl[..., None] * np.array([0.8, 0.6, 0.2]) + spec[..., None]
        return np.where(inside[..., None], rgb, 0.0)

    rng = np.random.default_rng(0)
    ref = shade(0.0)
    test = shade(0.01) * (1.0 + 0.01 * rng.standard_normal(ref.shape))
    return ref.astype(np.float32), np.clip(test, 0.0, None).astype(np.float32)


def _tool(name: str) -> str | None:
    """A console script beside this interpreter (the venv's bin/), else on PATH."""
    here = Path(sys.executable).parent / name
    return str(here) if here.is_file() else shutil.which(name)


def whole_process(size: int, runs: int) -> None:
    """validate compare vs idiff as whole processes, in turn, on a size x size pair."""
    idiff = _tool("idiff")
    # Bytecode for this checkout's modules, as an installed package (pip compiles it) or any
    # first run has: with PYTHONDONTWRITEBYTECODE set and none cached, every run would compile
    # validate's modules again (about 10 ms of a 256 x 256 comparison), which no user waits for.
    compiled = compileall.compile_dir(REPO / "validate", quiet=1)
    # this checkout's code, whatever the environment's editable install points at
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    validate = [sys.executable, "-m", "validate.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        ref_path, test_path = Path(tmp) / "ref.exr", Path(tmp) / "test.exr"
        ref, test = make_pair(size)
        imageio.write_exr(ref_path, ref)
        imageio.write_exr(test_path, test)
        commands = {"validate compare": [*validate, "compare", str(ref_path), str(test_path)]}
        if idiff is not None:
            commands["idiff"] = [idiff, str(ref_path), str(test_path)]
        times: dict[str, list[float]] = {name: [] for name in commands}
        for i in range(runs + 1):  # the first round warms the file caches, untimed
            for name, cmd in commands.items():
                start = time.perf_counter()
                subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               check=False, env=env)
                if i:
                    times[name].append(time.perf_counter() - start)
    print(f"whole process on two {size}x{size} EXRs (median of {runs}, run in turn; "
          f"{REPO / 'validate'} {'byte-compiled' if compiled else 'NOT byte-compiled'})")
    for name, values in times.items():
        print(f"  {name:<28} {statistics.median(values) * 1e3:9.1f} ms "
              f"(min {min(values) * 1e3:.1f}, max {max(values) * 1e3:.1f})")
    if idiff is None:
        print("  idiff: not installed (pip install -e .[bench]); no ratio")
        return
    ratios = [a / b for a, b in zip(times["validate compare"], times["idiff"], strict=True)]
    print(f"  validate compare / idiff: median {statistics.median(ratios):.2f} "
          f"(min {min(ratios):.2f}, max {max(ratios):.2f}; aim: within 1.5)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--process-size", type=int, default=256)
    ap.add_argument("--process-runs", type=int, default=9)
    ap.add_argument("--process-only", action="store_true",
                    help="only the whole-process timing against idiff")
    args = ap.parse_args()
    whole_process(args.process_size, args.process_runs)
    if args.process_only:
        return
    with tempfile.TemporaryDirectory() as tmp:
        ref_path, test_path = Path(tmp) / "ref.exr", Path(tmp) / "test.exr"
        ref, test = make_pair(args.size)
        imageio.write_exr(ref_path, ref)
        imageio.write_exr(test_path, test)
        loads, per_metric, results = [], {}, None
        for _ in range(args.repeats):
            start = time.perf_counter()
            a, b = ic.load_image(ref_path), ic.load_image(test_path)
            loads.append(time.perf_counter() - start)
            results = ic.compare_images(a, b)
            for name, seconds in results.timings_s.items():
                per_metric.setdefault(name, []).append(seconds)
        clis: dict[str, list[float]] = {"--json": [], "--json --flip --no-hdr-flip": [],
                                        "--json --flip": []}
        for _ in range(args.repeats):
            for flags, times in clis.items():
                start = time.perf_counter()
                with contextlib.redirect_stdout(io.StringIO()):
                    cli.main(["compare", str(ref_path), str(test_path), *flags.split()])
                times.append(time.perf_counter() - start)
    assert results is not None
    print(f"validate compare on two {args.size}x{args.size} EXRs "
          f"(median of {args.repeats}; HDR-FLIP used {results.flip_hdr.parameters['numExposures'] if results.flip_hdr else '-'} exposures)")
    rows = [("load both EXRs", statistics.median(loads))]
    rows += [(name, statistics.median(v)) for name, v in per_metric.items()]
    total = sum(t for _, t in rows)
    for name, seconds in rows:
        print(f"  {name:<28} {seconds * 1e3:9.1f} ms  {100 * seconds / total:5.1f} %")
    print(f"  {'sum':<28} {total * 1e3:9.1f} ms")
    for flags, times in clis.items():
        print(f"  {'whole CLI ' + flags:<28} {statistics.median(times) * 1e3:9.1f} ms")


if __name__ == "__main__":
    main()
