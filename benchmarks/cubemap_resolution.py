#!/usr/bin/env python3
"""Cube-map resolution against error and cost: mirror sphere and mirror cube in the sharp marker
sky, mipmaps off, cube_size 32 .. 1024, against Mitsuba's envmap; the lat-long baseline (the
same lookups without a cube map) is the floor the curve falls toward.

    .venv/bin/python benchmarks/cubemap_resolution.py [--sizes 32,64,...] [--frames 10]
        [--out reports/benchmarks]

Per scene and size: rel_mae / max_rel of the reflection pass (mirror interior, interior_core)
and of the background pass (background_mask) against the same Mitsuba passes, LDR FLIP of the
whole frame (flip-evaluator, both images clipped to [0, 1] and sRGB-encoded), raster_ms (draw +
finish of one frame, median of --frames after warm-up, as results.json), the cube map's GPU
memory (its RGB32F texels, all six faces; llvmpipe has no memory query, so this is computed)
and the CPU conversion time. Writes cubemap_resolution.json and .md into --out. Timings on a
shared machine are noisy: compare sizes within one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SCENES = ("env_mirror_sphere", "env_mirror_cube")
SIZES = (32, 64, 128, 256, 512, 1024)


def ldr_flip(reference: np.ndarray, test: np.ndarray) -> float:
    import flip_evaluator

    from validate.scene import imageio

    def prep(img: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(imageio.linear_to_srgb(img), np.float32)

    _, mean, _ = flip_evaluator.evaluate(prep(reference), prep(test), "LDR", applyMagma=False)
    return float(mean)


def measure(scene, refs, lookup: str, frames: int) -> dict[str, object]:  # type: ignore[no-untyped-def]
    import rt_shading
    from rt_shading.passes import raster_options_for
    from validate.judge import metrics as m
    from validate.judge.masks import pass_mask
    from validate.scene.passes import PassSpec

    t0 = time.perf_counter()
    full = rt_shading.render(scene, rt_shading.RenderOptions(
        timing_frames=frames, warmup_frames=3, environment_lookup=lookup))  # type: ignore[arg-type]
    first_s = time.perf_counter() - t0
    out: dict[str, object] = {
        "raster_ms": full.timing.median_ms,
        "first_frame_s": first_s,
        "texture_bytes": full.meta.get("environment_texture_bytes"),
        "cube_build_ms": full.meta.get("cube_build_ms"),
    }
    for name in ("reflection", "background"):
        spec = PassSpec(name, name)  # type: ignore[arg-type]
        raster = rt_shading.render(scene, raster_options_for(spec, lookup))
        got = m.compute(raster.rgb, refs[name], pass_mask(spec, raster))
        out[name] = {"rel_mae": got.rel_mae, "max_rel": got.max_rel, "pixels": got.pixels}
    out["flip_ldr"] = ldr_flip(refs["reflection"] + refs["background"], full.rgb)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)))
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "benchmarks")
    parser.add_argument("--mipmaps", action="store_true",
                        help="mipmaps on instead (an approximation: Mitsuba has no mipmaps)")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]

    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.loader import load_scene
    from validate.scene.passes import PassSpec

    results: dict[str, object] = {"sizes": sizes, "scenes": {}}
    lines = []
    for name in SCENES:
        scene = load_scene(ROOT / "reference_scenes" / f"{name}.toml")
        assert scene.environment is not None
        scene = replace(scene, environment=replace(scene.environment, mipmaps=args.mipmaps))
        refs = {p: render_pass(scene, PassSpec(p, p)).rgb  # type: ignore[arg-type]
                for p in ("reflection", "background")}
        rows: dict[str, object] = {}
        for n in sizes:
            sized = replace(scene, environment=replace(scene.environment, cube_size=n))
            rows[str(n)] = measure(sized, refs, "cube", args.frames)
        rows["latlong_baseline"] = measure(scene, refs, "latlong", args.frames)
        results["scenes"][name] = rows  # type: ignore[index]
        lines.append(f"\n### {name} ({scene.render.width}x{scene.render.height}, ssaa "
                     f"{scene.render.ssaa}; mipmaps {'on' if args.mipmaps else 'off'})\n")
        lines.append("| cube_size | reflection rel_mae | reflection max_rel | background rel_mae "
                     "| background max_rel | FLIP (LDR) | raster ms | GPU MiB | build ms |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for key, r in rows.items():
            r = dict(r)  # type: ignore[arg-type]
            refl, bg = r["reflection"], r["background"]
            mib = (r["texture_bytes"] or 0) / 2**20
            build = f"{r['cube_build_ms']:.0f}" if r.get("cube_build_ms") is not None else "-"
            lines.append(f"| {key} | {refl['rel_mae']:.3g} | {refl['max_rel']:.3g} | "
                         f"{bg['rel_mae']:.3g} | {bg['max_rel']:.3g} | {r['flip_ldr']:.4f} | "
                         f"{r['raster_ms']:.2f} | {mib:.2f} | {build} |")
        print("\n".join(lines[-len(rows) - 3:]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "cubemap_resolution" + ("_mipmaps" if args.mipmaps else "")
    (args.out / f"{stem}.json").write_text(json.dumps(results, indent=2))
    (args.out / f"{stem}.md").write_text(
        "# Cube-map resolution against error and cost\n\n"
        "Mitsuba envmap reference; `latlong_baseline` = the same lookups in the lat-long map "
        "(no cube map). GPU MiB: the cube map's RGB32F texels (computed). Build: CPU "
        "lat-long -> cube conversion, once per map and size (the second scene reuses the "
        "first one's cube).\n" + "\n".join(lines) + "\n")
    print(f"wrote {args.out / stem}.json and .md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
