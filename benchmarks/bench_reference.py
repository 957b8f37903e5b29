"""The custom unshadowed reference pass (rt_unshadowed + rt_phong) against Mitsuba's built-in
`direct` integrator on the same scene, per delta-light pass; first call (JIT compile) apart.

Each pass is rendered `--repeat` times with each integrator in the same process; the first
render of each includes kernel compilation (and the drjit kernel cache may already be warm
from an earlier process: the column says what this run saw).

    .venv/bin/python benchmarks/bench_reference.py [--repeat 5] [SCENES...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from validate.reference.mitsuba import adapter, variants
from validate.scene.loader import load_scene, scene_files
from validate.scene.passes import model_passes

ROOT = Path(__file__).resolve().parent.parent


def _time(scene_dict: dict, spp: int, repeat: int) -> tuple[float, float]:  # type: ignore[type-arg]
    import mitsuba as mi

    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        image = mi.render(mi.load_dict(scene_dict), spp=spp)
        np.asarray(image)
        times.append(time.perf_counter() - start)
    return times[0], statistics.median(times[1:]) if len(times) > 1 else times[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", default=[str(ROOT / "reference_scenes")])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    choice = variants.activate()
    print(f"Mitsuba variant {choice.variant} (LLVM {choice.llvm_version or '-'})")
    print(f"{'scene / pass':<44} {'custom first':>12} {'custom':>8} {'direct first':>12} "
          f"{'direct':>8} {'ratio':>6}")
    ratios = []
    for path in scene_files(args.scenes):
        scene = load_scene(path)
        for spec in model_passes(scene):
            if spec.kind != "delta":
                continue
            d, spp, _, _ = adapter.scene_dict(scene, spec)
            custom = _time(d, spp, args.repeat)
            d, spp, _, _ = adapter.scene_dict(scene, spec)
            d["integrator"] = {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}
            direct = _time(d, spp, args.repeat)
            ratio = custom[1] / direct[1]
            ratios.append(ratio)
            print(f"{scene.name + ' ' + spec.name:<44} {custom[0]:>12.3f} {custom[1]:>8.3f} "
                  f"{direct[0]:>12.3f} {direct[1]:>8.3f} {ratio:>6.2f}")
    print(f"custom / direct (after warm-up): median {statistics.median(ratios):.2f}, "
          f"max {max(ratios):.2f} (aim: within 2)")


if __name__ == "__main__":
    main()
