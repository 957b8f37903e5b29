#!/usr/bin/env python3
"""How long a 10-point sweep of a 256x256 scene takes, end to end (grid, renders, references,
metrics, JSON/CSV/plots), in three shapes:

  raster-only : phong x segments 8..256 against the analytic sphere (one reference render)
  per-point   : segments 8..256 against Mitsuba's render of the SAME mesh (10 reference renders)
  both sides  : render.ssaa 1..10 with the reference at the same ssaa (10 renders, 1..100 spp)

Run: .venv/bin/python benchmarks/sweep_speed.py [--frames N]
Columns: Mitsuba renders (references, the specular-only highlight reference, the coverage pass of
the interior mask) and their seconds; the timed raster frames' seconds; the rest (warm-up and
first frames, read-back, per-pixel mask renders, metrics, JSON/CSV/plots).
Times are wall clock on this machine under whatever else it is running; compare ratios within
one run. The GL renderer and CPU are printed with the numbers.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from validate import sweeps
from validate.sweeps import outputs as sweep_outputs

ROOT = Path(__file__).resolve().parent.parent
SPHERE = ROOT / "reference_scenes" / "sphere_highlight.toml"
SEGMENTS = [8, 12, 16, 24, 32, 48, 64, 96, 128, 256]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10)
    args = parser.parse_args()
    cases = {
        "raster-only": dict(axes=[("objects[0].segments", SEGMENTS,
                                   [("objects[0].rings", [s // 2 for s in SEGMENTS])])],
                            set_values={"objects[0].reference_geometry": "analytic"}),
        "per-point": dict(axes=[("objects[0].segments", SEGMENTS,
                                 [("objects[0].rings", [s // 2 for s in SEGMENTS])])]),
        "both sides": dict(axes=[("render.ssaa", list(range(1, 11)), [])]),
    }
    print("case         points  wall_s  mitsuba renders  mitsuba_s  timed raster_s  rest_s")
    line = ""
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in cases.items():
            spec = sweeps.make_spec(name=name.replace(" ", "_"), file="benchmark",
                                    scene_path=SPHERE, frames=args.frames, warmup=3,
                                    **kw)  # type: ignore[arg-type]
            start = time.perf_counter()
            result = sweeps.run_sweep(spec)
            sweep_outputs.write_sweep(result, tmp)
            wall = time.perf_counter() - start
            ref_s = sum(r["time_s"] for r in result.references)
            raster = sum(sum(p.raster["frame_ms"]) for p in result.points) / 1e3
            print(f"{name:<12} {len(result.points):>6} {wall:>7.2f} {len(result.references):>16} "
                  f"{ref_s:>10.2f} {raster:>15.2f} {wall - ref_s - raster:>7.2f}")
            line = result.provenance["line"]
    print(line)


if __name__ == "__main__":
    main()
