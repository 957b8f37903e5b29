"""``validate render``: one scene, one renderer, one linear EXR."""

from __future__ import annotations

import argparse
from typing import Any

from validate.cli.common import (
    EXIT_OK,
    make_console,
    variant_options,
)


def cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    from validate.scene import imageio
    from validate.scene.loader import load_scene

    scene = load_scene(args.scene)
    console = make_console()
    if args.renderer == "raster":
        import rt_shading

        img = rt_shading.render(scene, rt_shading.RenderOptions(timing_frames=args.frames))
        imageio.write_exr(args.out, img.rgb, {"interior": img.interior.astype(np.float32)})
        console.print(f"wrote {args.out} ({scene.render.width}x{scene.render.height}, "
                      f"raster {img.timing.median_ms:.2f} ms on {img.meta['gl_renderer']})")
    else:
        from validate.reference.mitsuba.adapter import render_pass
        from validate.scene.passes import model_passes

        total = np.zeros((scene.render.height, scene.render.width, 3))
        seconds = 0.0
        variant = ""
        for spec in model_passes(scene):
            ref = render_pass(scene, spec, variant=args.variant)
            total += ref.rgb
            seconds += ref.time_s
            variant = ref.meta["variant"]
        imageio.write_exr(args.out, total.astype(np.float32))
        console.print(f"wrote {args.out} ({scene.render.width}x{scene.render.height}, "
                      f"Mitsuba {variant} {seconds:.2f} s)")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    p = sub.add_parser("render", help="render one scene to a linear float EXR",
                       description="Render one scene with one renderer to a linear float32 EXR "
                                   "(the raster's also carries an 'interior' mask channel).")
    p.add_argument("scene", metavar="SCENE.toml")
    p.add_argument("--renderer", choices=("raster", "mitsuba"), required=True)
    p.add_argument("--out", required=True, metavar="FILE.exr")
    variant_options(p, "Mitsuba variant (mitsuba renderer only)")
    p.add_argument("--frames", type=int, default=0, metavar="N",
                   help="timed raster frames (raster renderer only; default 0)")
    p.set_defaults(func=cmd_render)
