"""Shared launches against one launch per pass (validate.reference.mitsuba.aov_passes).

Default: for every batchable pass of every scene, the image of the scene's shared launch
against the pass's own launch: bit-identical or not, rel_mae and max_rel (DESIGN.md's metrics,
validate.judge.metrics), with a summary per pass kind.

``--time``: renders every batchable pass of the scenes both ways, each way in a fresh process
with an empty Dr.Jit kernel cache (DRJIT_CACHE_DIR), then again with the kernels it compiled
(warm), and prints the seconds and the number of kernels compiled. Timings on a shared machine
are noisy: quote ratios from one sitting.

    .venv/bin/python benchmarks/reference_launches.py [--time] [SCENE.toml|DIR ...]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
_TIME = r"""
import sys, time
from validate.reference.mitsuba import adapter
from validate.scene.loader import load_scene, scene_files
start = time.perf_counter()
n = 0
for f in scene_files(sys.argv[2:]):
    scene = load_scene(f)
    specs = adapter.batch_specs(scene)
    n += len(specs)
    if sys.argv[1] == "shared":
        adapter.render_passes(scene, specs)
    else:
        for s in specs:
            adapter.render_pass(scene, s)
print(n, time.perf_counter() - start)
"""


def compare(paths: list[str]) -> None:
    from validate.judge import metrics as m
    from validate.reference.mitsuba import adapter
    from validate.scene.loader import load_scene, scene_files

    kinds: dict[str, list[tuple[bool, float, float]]] = defaultdict(list)
    for f in scene_files(paths):
        scene = load_scene(f)
        specs = adapter.batch_specs(scene)
        if not specs:
            continue
        shared = adapter.render_passes(scene, specs)
        for spec in specs:
            own = adapter.render_pass(scene, spec).rgb
            got = shared[spec.name].rgb
            same = bool(np.array_equal(own, got, equal_nan=True))
            metrics = m.compute(got, own)
            kinds[spec.kind].append((same, metrics.rel_mae, metrics.max_rel))
            print(f"{scene.name:40s} {spec.name:12s} {'identical' if same else 'differs':9s} "
                  f"rel_mae {metrics.rel_mae:.3g} max_rel {metrics.max_rel:.3g}", flush=True)
    print("\nkind          passes  bit-identical  max rel_mae  max max_rel")
    for kind, rows in kinds.items():
        print(f"{kind:12s} {len(rows):7d} {sum(r[0] for r in rows):14d} "
              f"{max(r[1] for r in rows):12.3g} {max(r[2] for r in rows):12.3g}")


def timing(paths: list[str]) -> None:
    for way in ("own", "shared"):
        with tempfile.TemporaryDirectory() as kernels:
            env = {**os.environ, "DRJIT_CACHE_DIR": kernels}
            for state in ("cold", "warm"):
                start = time.perf_counter()
                out = subprocess.run([sys.executable, "-c", _TIME, way, *paths], env=env,
                                     cwd=ROOT, capture_output=True, text=True, check=True)
                passes, seconds = out.stdout.split()[-2:]
                print(f"{way:6s} launches, {state} kernels: {passes} passes, render "
                      f"{float(seconds):.1f} s, process {time.perf_counter() - start:.1f} s, "
                      f"{len(os.listdir(kernels))} kernels cached")


def main(argv: list[str]) -> None:
    paths = [a for a in argv if a != "--time"] or [str(ROOT / "reference_scenes")]
    (timing if "--time" in argv else compare)(paths)


if __name__ == "__main__":
    main(sys.argv[1:])
