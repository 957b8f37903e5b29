"""Raster cost of every reference scene at 512x512 against a trivial fill shader.

For each scene (resolution forced to 512x512, its own ssaa kept) the frame is drawn with the
specialized model shader and with a constant-colour shader on the same context and geometry;
both are timed as draw + ctx.finish() (GL_TIME_ELAPSED too). The two are measured in turn,
``--rounds`` times (fill, model, fill, model, ...), each round the median of
``--frames / --rounds`` frames after a warm-up frame; the scene's ratio model / fill is the
median of the rounds' ratios, so that a machine whose speed drifts (other processes) moves
both sides of each ratio alike. The ratio says what the shading costs above rasterizing the
same triangles.

    .venv/bin/python benchmarks/bench_raster.py [--frames 30] [--rounds 3] [SCENES...]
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
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    info = gl_info()
    print(f"GL: {info['gl_renderer']} ({info['gl_version']})")
    print(f"{'scene':<32} {'ssaa':>4} {'lights':>6} {'tris':>7} {'model ms':>9} {'fill ms':>8} "
          f"{'ratio':>6} {'gpu model':>9} {'gpu fill':>8}")
    ratios_one_light = []
    ratios_plain = []  # one-light scenes without maps or an environment (the split)
    for path in scene_files(args.scenes):
        data = tomllib.loads(path.read_text())
        data.setdefault("render", {}).update(width=args.size, height=args.size)
        scene = parse_scene(data, path.name, path.parent)
        frames = max(1, args.frames // max(1, args.rounds))
        times: dict[str, list[float]] = {"model": [], "constant": []}
        gpu: dict[str, list[float]] = {"model": [], "constant": []}
        ratios = []
        for _ in range(max(1, args.rounds)):
            for shader in ("constant", "model"):
                img = rt_shading.render(scene, rt_shading.RenderOptions(
                    timing_frames=frames, warmup_frames=1, shader=shader))
                times[shader].append(img.timing.median_ms)
                gpu[shader].extend(img.timing.gpu_ms)
            ratios.append(times["model"][-1] / times["constant"][-1])
        ratio = statistics.median(ratios)
        model_ms, fill_ms = statistics.median(times["model"]), statistics.median(times["constant"])
        lights = len(scene.delta_lights)
        if lights == 1:
            ratios_one_light.append(ratio)
            mapped = any(scene.material_of(o).has_maps for o in scene.objects)
            if not mapped and scene.environment is None:
                ratios_plain.append(ratio)
        gm = statistics.median(gpu["model"]) if gpu["model"] else float("nan")
        gf = statistics.median(gpu["constant"]) if gpu["constant"] else float("nan")
        print(f"{scene.name:<32} {scene.render.ssaa:>4} {lights:>6} {img.meta['triangles']:>7} "
              f"{model_ms:>9.2f} {fill_ms:>8.2f} {ratio:>6.2f} {gm:>9.2f} {gf:>8.2f}", flush=True)
    if ratios_one_light:
        print(f"one-light scenes: model/fill median {statistics.median(ratios_one_light):.2f}, "
              f"max {max(ratios_one_light):.2f} (aim: within 1.5)")
    if ratios_plain:
        print(f"  of which without maps or an environment ({len(ratios_plain)} scenes): median "
              f"{statistics.median(ratios_plain):.2f}, max {max(ratios_plain):.2f}")


if __name__ == "__main__":
    main()
