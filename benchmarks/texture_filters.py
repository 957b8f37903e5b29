#!/usr/bin/env python3
"""Minification: every texture filter of the raster against a supersampled Mitsuba reference.

    .venv/bin/python benchmarks/texture_filters.py [SCENE.toml] [--frames N] [--out FILE.json]

For the scene (default reference_scenes/checker_horizon_minification.toml) the raster renders
its one textured material with each filter (nearest, bilinear, trilinear, anisotropic) and each
storage mode (exact float32, native 8-bit sRGB); each image is compared over the interior with
the scene's supersampled reference ([reference] supersample: (ssaa N)^2 jittered samples per
pixel of Mitsuba's bilinear bitmap, i.e. the pixel's box integral; nearest is referenced by a
nearest bitmap). The reference's own error is measured too: the same reference with another
seed, compared with the first. Errors are split into three bands of image rows over the plane
(far = nearest the horizon, where texels are most minified; near = the bottom rows).

Raster times are the median of --frames frames of draw + glFinish after warm-up, on whatever GL
the machine has (the GL renderer string is printed); compare them within one run only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from validate.judge import metrics  # noqa: E402
from validate.scene.loader import load_scene  # noqa: E402
from validate.scene.model import Scene  # noqa: E402
from validate.scene.passes import model_passes  # noqa: E402

FILTERS = ("nearest", "bilinear", "trilinear", "anisotropic")
MODES = ("exact", "native")


def with_filter(scene: Scene, texture_filter: str, mode: str) -> Scene:
    materials = {
        name: dataclasses.replace(m, texture_filter=texture_filter, texture_mode=mode)
        if m.diffuse_map is not None else m
        for name, m in scene.materials.items()
    }
    return dataclasses.replace(scene, materials=materials)


def reference(scene: Scene, seed: int | None = None) -> tuple[np.ndarray, float]:
    from validate.reference.mitsuba.adapter import render_pass

    total, seconds = 0.0, 0.0
    for spec in model_passes(scene):
        ref = render_pass(scene, spec, seed=seed)
        total = total + ref.rgb.astype(np.float64)
        seconds += ref.time_s
    return np.asarray(total, np.float32), seconds


def bands(interior: np.ndarray) -> dict[str, np.ndarray]:
    """Interior split into far / mid / near thirds of the rows the plane covers."""
    rows = np.nonzero(interior.any(axis=1))[0]
    edges = np.linspace(rows.min(), rows.max() + 1, 4).astype(int)
    out = {}
    for name, lo, hi in zip(("far", "mid", "near"), edges[:-1], edges[1:], strict=True):
        m = np.zeros_like(interior)
        m[lo:hi] = interior[lo:hi]
        out[name] = m
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene", nargs="?",
                        default=str(ROOT / "reference_scenes" / "checker_horizon_minification.toml"))
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--out", type=Path, default=None, help="also write the table as JSON")
    parser.add_argument("--supersample", type=int, default=None,
                        help="override the scene's [reference] supersample")
    args = parser.parse_args(argv)

    import rt_shading
    from rt_shading.context import gl_info
    from validate.reference.mitsuba import variants

    scene = load_scene(args.scene)
    if args.supersample:
        scene = dataclasses.replace(scene, reference=dataclasses.replace(
            scene.reference, supersample=args.supersample))
    choice = variants.activate()
    refs = {}
    for ref_filter in ("nearest", "bilinear"):
        refs[ref_filter] = reference(with_filter(scene, ref_filter, "exact"))
    second, _ = reference(with_filter(scene, "bilinear", "exact"), seed=scene.reference.seed + 1)
    interior = rt_shading.render(scene).interior
    masks = {"all": interior, **bands(interior)}

    rows = []
    self_error = {k: metrics.compute(second, refs["bilinear"][0], m).rel_mae
                  for k, m in masks.items()}
    rows.append({"filter": "reference (2nd seed)", "mode": "-", "raster_ms": None,
                 **{f"rel_mae_{k}": v for k, v in self_error.items()}})
    for mode in MODES:
        for texture_filter in FILTERS:
            variant = with_filter(scene, texture_filter, mode)
            image = rt_shading.render(variant, rt_shading.RenderOptions(
                timing_frames=args.frames, warmup_frames=3))
            ref = refs["nearest" if texture_filter == "nearest" else "bilinear"][0]
            row: dict[str, object] = {"filter": texture_filter, "mode": mode,
                                      "raster_ms": image.timing.median_ms}
            for k, m in masks.items():
                row[f"rel_mae_{k}"] = metrics.compute(image.rgb, ref, m).rel_mae
            row["max_rel"] = metrics.compute(image.rgb, ref, interior).max_rel
            rows.append(row)

    info = gl_info()
    print(f"scene {scene.name}: {scene.render.width}x{scene.render.height}, ssaa "
          f"{scene.render.ssaa}, reference supersample {scene.reference.supersample} "
          f"({(scene.render.ssaa * scene.reference.supersample) ** 2} jittered spp, Mitsuba "
          f"{choice.variant}, {refs['bilinear'][1]:.2f} s)")
    print(f"raster on {info['gl_renderer']} ({info['gl_version']}), median of {args.frames} frames")
    print()
    print("| filter | mode | raster ms | rel_mae all | far | mid | near | max_rel |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ms = f"{r['raster_ms']:.2f}" if r["raster_ms"] is not None else "-"
        mx = f"{r['max_rel']:.3g}" if "max_rel" in r else "-"
        print(f"| {r['filter']} | {r['mode']} | {ms} | {r['rel_mae_all']:.4f} | "
              f"{r['rel_mae_far']:.4f} | {r['rel_mae_mid']:.4f} | {r['rel_mae_near']:.4f} | {mx} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"scene": scene.name, "gl": info,
                                        "variant": choice.variant, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
