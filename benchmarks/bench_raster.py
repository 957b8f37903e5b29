"""Raster cost of every reference scene at 512x512 against a trivial fill shader.

For each scene (resolution forced to 512x512, its own ssaa kept) the frame is drawn with the
specialized model shader and with a constant-colour shader on the same context and geometry;
both are timed as draw + ctx.finish(), median of N frames after warm-up (GL_TIME_ELAPSED too).
The ratio model / fill says what the shading costs above rasterizing the same triangles.

    .venv/bin/python benchmarks/bench_raster.py [--frames 30] [SCENES...]
"""

from __future__ import annotations

import argparse
import statistics
import tomllib
from pathlib import Path

import rt_shading
from rt_shading.context import gl_info
from validate.scene.loader import parse_scene, scene_files

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", default=[str(ROOT / "reference_scenes")])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", type=int, default=512)
    args = parser.parse_args()
    info = gl_info()
    print(f"GL: {info['gl_renderer']} ({info['gl_version']})")
    print(f"{'scene':<32} {'ssaa':>4} {'lights':>6} {'tris':>7} {'model ms':>9} {'fill ms':>8} "
          f"{'ratio':>6} {'gpu model':>9} {'gpu fill':>8}")
    ratios_one_light = []
    for path in scene_files(args.scenes):
        data = tomllib.loads(path.read_text())
        data.setdefault("render", {}).update(width=args.size, height=args.size)
        scene = parse_scene(data, path.name, path.parent)
        timings = {}
        for shader in ("model", "constant"):
            img = rt_shading.render(scene, rt_shading.RenderOptions(
                timing_frames=args.frames, warmup_frames=5, shader=shader))
            timings[shader] = img.timing
        model, fill = timings["model"], timings["constant"]
        ratio = model.median_ms / fill.median_ms
        lights = len(scene.delta_lights)
        if lights == 1:
            ratios_one_light.append(ratio)
        gm = statistics.median(model.gpu_ms) if model.gpu_ms else float("nan")
        gf = statistics.median(fill.gpu_ms) if fill.gpu_ms else float("nan")
        print(f"{scene.name:<32} {scene.render.ssaa:>4} {lights:>6} {img.meta['triangles']:>7} "
              f"{model.median_ms:>9.2f} {fill.median_ms:>8.2f} {ratio:>6.2f} {gm:>9.2f} {gf:>8.2f}")
    if ratios_one_light:
        print(f"one-light scenes: model/fill median {statistics.median(ratios_one_light):.2f}, "
              f"max {max(ratios_one_light):.2f} (aim: within 1.5)")


if __name__ == "__main__":
    main()
