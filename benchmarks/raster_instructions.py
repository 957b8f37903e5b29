"""Instructions per raster frame under callgrind: a cost measure that other load cannot move.

bench_raster.py times frames, and on a shared 2-core machine its ratios move by 10 % or more
with what else runs. This counts the instructions llvmpipe executes per frame instead: each
scene (512 x 512, its own ssaa, as bench_raster) is rendered in a child process under
``valgrind --tool=callgrind`` twice, with 0 and with ``--frames`` timed frames, and the
difference divided by ``--frames`` is one frame's count (start-up, compilation and the first
frame cancel). llvmpipe rasterizes on the calling thread (LP_NUM_THREADS=0), and Mesa's shader
cache is off, so that both runs compile the same programs.

    .venv/bin/python benchmarks/raster_instructions.py [--frames 4] [--shader model constant]
                                                        SCENE.toml ...

Instructions are not time (memory traffic, division and square-root latency are not in them),
so quote them beside bench_raster's ratios, not instead of them. Needs valgrind.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CHILD = """
import sys, tomllib
from pathlib import Path
import rt_shading
from validate.scene.loader import parse_scene
path = Path(sys.argv[1])
data = tomllib.loads(path.read_text())
data.setdefault("render", {}).update(width=int(sys.argv[4]), height=int(sys.argv[4]))
scene = parse_scene(data, path.name, path.parent)
rt_shading.render(scene, rt_shading.RenderOptions(
    timing_frames=int(sys.argv[3]), warmup_frames=0, shader=sys.argv[2]))
"""


def instructions(scene: Path, shader: str, frames: int, size: int) -> int:
    """Instructions callgrind collected for the child process rendering ``frames`` frames."""
    env = {**os.environ, "LP_NUM_THREADS": "0", "MESA_SHADER_CACHE_DISABLE": "true"}
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out",
             sys.executable, "-c", _CHILD, str(scene), shader, str(frames), str(size)],
            cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    found = re.search(r"Collected : (\d+)", proc.stderr)
    if proc.returncode != 0 or found is None:
        raise SystemExit(f"{scene}: callgrind run failed ({proc.returncode}):\n"
                         f"{proc.stderr[-2000:]}")
    return int(found.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="+", type=Path)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--shader", nargs="+", default=["constant", "model"],
                        choices=["constant", "model"])
    args = parser.parse_args()
    print(f"{'scene':<32} " + " ".join(f"{s + ' M/frame':>16}" for s in args.shader)
          + ("   model/constant" if len(args.shader) == 2 else ""))
    for scene in args.scenes:
        per_frame = []
        for shader in args.shader:
            base = instructions(scene, shader, 0, args.size)
            timed = instructions(scene, shader, args.frames, args.size)
            per_frame.append((timed - base) / args.frames / 1e6)
        ratio = f"   {per_frame[1] / per_frame[0]:>15.2f}" if len(per_frame) == 2 else ""
        print(f"{scene.stem:<32} " + " ".join(f"{v:>16.1f}" for v in per_frame) + ratio,
              flush=True)


if __name__ == "__main__":
    main()
