#!/usr/bin/env python3
"""How wrong "the environment is at infinity" gets as a neighbour approaches a mirror.

    .venv/bin/python benchmarks/parallax_sweep.py [--gaps 2,1.4,...] [--out reports/benchmarks]

A mirror sphere (radius 0.75) in the marker sky and one neighbour of radius 0.3 on the side
facing the camera, at a surface gap g (centre distance 0.75 + 0.3 + g). Two neighbours: a gold
MIRROR (Mitsuba's path tracer shows the sky through it, the model shows the sky instead of it)
and a red MATTE ball (black in the environment pass: it occludes the sky and reflects none of
it; its own lit shading seen in the mirror belongs to light paths camera-mirror-ball-light,
which no pass of this suite models). On the big mirror's interior pixels (interior_core):

- model error: Mitsuba's reflection pass (rt_unshadowed, environment at infinity, exactly the
  raster's model) against Mitsuba's parallax pass (path tracing, max depth 8): fraction of
  pixels over 1 %, mean |relative| deviation, mean signed deviation;
- raster error: the raster's cube-map reflection against the same path-traced pass;
- the neighbour's share of the sky seen from the mirror's centre, (1 - sqrt(1 - (r/d)^2)) / 2.

Writes parallax_sweep.json, .md and .png (matplotlib) into --out.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

GAPS = (2.0, 1.4, 1.0, 0.7, 0.5, 0.35, 0.25, 0.15, 0.08, 0.04)
MAIN_RADIUS = 0.75
NEIGHBOUR_RADIUS = 0.3
DIRECTION = np.array([0.75, 0.25, 0.62]) / np.linalg.norm([0.75, 0.25, 0.62])

SCENE = """
name = "parallax_sweep"
[render]
width = 128
height = 128
ssaa = 2
[camera]
position = [0.0, 0.6, 3.4]
target = [0.0, 0.0, 0.0]
fov = 50.0
[materials.mirror]
kd = 0.0
kr = 1.0
[materials.gold_mirror]
kd = 0.0
kr = [1.0, 0.78, 0.35]
[materials.red]
kd = [0.8, 0.05, 0.05]
[[objects]]
shape = "sphere"
material = "mirror"
radius = {main}
segments = 128
rings = 64
[[objects]]
shape = "sphere"
material = "{neighbour}"
radius = {r}
position = [{x}, {y}, {z}]
segments = 64
rings = 32
[environment]
map = "sky_markers.exr"
cube_size = 256
"""


def sweep_point(folder: Path, neighbour: str, gap: float) -> dict[str, float]:
    import rt_shading
    from rt_shading.passes import raster_options_for
    from validate.judge import metrics as m
    from validate.judge.masks import interior_core
    from validate.reference.mitsuba.adapter import render_pass
    from validate.scene.loader import load_scene
    from validate.scene.passes import PassSpec

    centre = DIRECTION * (MAIN_RADIUS + NEIGHBOUR_RADIUS + gap)
    path = folder / f"{neighbour}_{gap:g}.toml"
    path.write_text(SCENE.format(main=MAIN_RADIUS, neighbour=neighbour, r=NEIGHBOUR_RADIUS,
                                 x=centre[0], y=centre[1], z=centre[2]))
    scene = load_scene(path)
    model = render_pass(scene, PassSpec("reflection", "reflection")).rgb
    real = render_pass(scene, PassSpec("parallax", "parallax", None, "reflection")).rgb
    raster = rt_shading.render(scene, raster_options_for(PassSpec("reflection", "reflection")))
    k = scene.render.ssaa
    h, w = raster.interior.shape
    first = raster.object_ids.reshape(h, k, w, k)[:, 0, :, 0]
    mirror = interior_core(raster) & (first == 1)
    rel, _ = m.relative_error(model, real, mirror)
    signed = (model.astype(np.float64) - real) / np.maximum(np.abs(real), m.TAU * float(
        np.abs(real[mirror]).max()))
    raster_err = m.compute(raster.rgb, real, mirror)
    d = MAIN_RADIUS + NEIGHBOUR_RADIUS + gap
    return {
        "gap": gap,
        "centre_distance": d,
        "sky_fraction": 0.5 * (1.0 - math.sqrt(1.0 - (NEIGHBOUR_RADIUS / d) ** 2)),
        "mirror_pixels": int(mirror.sum()),
        "model_fraction_over_1pct": float(np.any(rel[mirror] > 0.01, axis=-1).mean()),
        "model_mean_abs_rel": float(rel[mirror].mean()),
        "model_mean_signed_rel": float(signed[mirror].mean()),
        "raster_rel_mae": raster_err.rel_mae,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gaps", default=",".join(map(str, GAPS)))
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "benchmarks")
    args = parser.parse_args(argv)
    gaps = [float(g) for g in args.gaps.split(",")]
    import shutil
    import tempfile

    curves: dict[str, list[dict[str, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        shutil.copy(ROOT / "reference_scenes" / "envmaps" / "sky_markers.exr", folder)
        for neighbour in ("gold_mirror", "red"):
            curves[neighbour] = []
            for gap in gaps:
                row = sweep_point(folder, neighbour, gap)
                curves[neighbour].append(row)
                print(f"{neighbour:12s} gap {gap:5.2f}  sky share {row['sky_fraction']:.4f}  "
                      f"model: >1% on {100 * row['model_fraction_over_1pct']:5.2f}% of the "
                      f"mirror, mean |rel| {row['model_mean_abs_rel']:.4f}, signed "
                      f"{row['model_mean_signed_rel']:+.4f}; raster rel_mae "
                      f"{row['raster_rel_mae']:.4f}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "parallax_sweep.json").write_text(json.dumps(curves, indent=2))
    lines = ["# Parallax: the environment-at-infinity error as a neighbour approaches", "",
             "Mirror sphere r = 0.75, neighbour r = 0.3; model = Mitsuba rt_unshadowed "
             "(environment at infinity), real = Mitsuba path (depth 8).", ""]
    for neighbour, rows in curves.items():
        lines += [f"## neighbour: {neighbour}", "",
                  "| gap | sky share | mirror pixels > 1 % | mean abs rel | mean signed rel "
                  "| raster rel_mae vs real |", "|---|---|---|---|---|---|"]
        lines += [f"| {r['gap']:g} | {r['sky_fraction']:.4f} | "
                  f"{100 * r['model_fraction_over_1pct']:.2f} % | {r['model_mean_abs_rel']:.4f} "
                  f"| {r['model_mean_signed_rel']:+.4f} | {r['raster_rel_mae']:.4f} |"
                  for r in rows]
        lines.append("")
    (args.out / "parallax_sweep.md").write_text("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for neighbour, rows in curves.items():
        g = [r["gap"] for r in rows]
        ax.plot(g, [100 * r["model_fraction_over_1pct"] for r in rows], "o-",
                label=f"{neighbour}: mirror pixels > 1 %")
        ax.plot(g, [100 * r["model_mean_abs_rel"] for r in rows], "s--",
                label=f"{neighbour}: mean |rel| (%)")
    ax.set_xscale("log")
    ax.set_xlabel("surface gap to the neighbour (m)")
    ax.set_ylabel("%")
    ax.set_title("reflection mapping vs path-traced mirror")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "parallax_sweep.png", dpi=120)
    print(f"wrote {args.out / 'parallax_sweep.json'}, .md and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
