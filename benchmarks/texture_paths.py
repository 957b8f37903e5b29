#!/usr/bin/env python3
"""The exact texture path next to the native 8-bit one, on every exact textured reference scene.

    .venv/bin/python benchmarks/texture_paths.py [--frames N]

For each reference scene whose textured materials use the exact path (nearest / bilinear,
texture_mode = "exact", no supersampled reference), the scene is run as is (validate's runner:
agreed interior mask, metrics against the Mitsuba reference) and again with every textured
material switched to texture_mode = "native" (8-bit / sRGB GPU textures and samplers) against
the same reference. Prints interior rel_mae, max_rel, max_rel beyond the float32 budget, and the
raster time (median of --frames frames of draw + finish, on this machine's GL; compare times
within one run only).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from validate.runner import RunSettings, run_scene  # noqa: E402
from validate.scene.loader import load_scene, scene_files  # noqa: E402
from validate.scene.model import Scene  # noqa: E402


def exact_textured(scene: Scene) -> bool:
    maps = [m for m in scene.materials.values() if m.diffuse_map or m.normal_map or m.bump_map]
    return bool(maps) and scene.reference.supersample == 1 and all(
        m.texture_mode == "exact" and m.texture_filter in ("nearest", "bilinear") for m in maps)


def native(scene: Scene) -> Scene:
    materials = {k: dataclasses.replace(m, texture_mode="native")
                 if (m.diffuse_map or m.normal_map or m.bump_map) else m
                 for k, m in scene.materials.items()}
    return dataclasses.replace(scene, materials=materials)


class _SameReference:
    """References of the original scene, whatever texture mode the raster uses."""

    def __init__(self, original: Scene) -> None:
        from validate.reference.sources import DirectReferences

        self.original = original
        self.direct = DirectReferences()

    def get(self, scene, spec, *, spp=None):  # type: ignore[no-untyped-def]
        return self.direct.get(self.original, spec, spp=spp)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10)
    args = parser.parse_args(argv)
    from rt_shading.context import gl_info

    settings = RunSettings(timing_frames=args.frames, deviations=False)
    print(f"raster on {gl_info()['gl_renderer']}, median of {args.frames} frames\n")
    print("| scene | path | rel_mae | max_rel | max_rel beyond budget | raster ms |")
    print("|---|---|---:|---:|---:|---:|")
    for path in scene_files([ROOT / "reference_scenes"]):
        scene = load_scene(path)
        if not exact_textured(scene):
            continue
        for label, variant in (("exact", scene), ("native", native(scene))):
            r = run_scene(variant, settings, _SameReference(scene))
            m = r.metrics
            if m is None:
                print(f"| {scene.name} | {label} | error: {r.error.splitlines()[0]} |")
                continue
            print(f"| {scene.name} | {label} | {m.rel_mae:.3g} | {m.max_rel:.3g} | "
                  f"{r.max_rel_excess:.3g} | {r.raster.timing.median_ms:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
