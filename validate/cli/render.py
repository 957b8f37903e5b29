"""``validate render``: one scene, one renderer, one image file.

The file's extension picks the format: ``.exr`` (linear float32 RGB; the raster's also carries
the ``interior`` mask channel, docs/compare.md says how other tools treat it) or ``.png``
(8-bit sRGB at exposure 0, clamped: for looking at, not for measuring). Any other extension is
refused before anything is rendered, as is an ``--out`` that is a folder or lies below a
file.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from validate.cli.common import (
    EXIT_OK,
    make_console,
    nonneg_int,
    renderer_options,
    renderer_under_test,
    variant_options,
)

OUTPUT_FORMATS = (".exr", ".png")


def cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    from validate.errors import ValidateError
    from validate.scene import imageio
    from validate.scene.loader import load_scene

    fmt = Path(args.out).suffix.lower()
    if fmt not in OUTPUT_FORMATS:
        raise ValidateError(f"{args.out}: --out: unknown image format {fmt or '(none)'!r} "
                            f"(use {' or '.join(OUTPUT_FORMATS)})")
    _check_out_file(args.out)
    scene = load_scene(args.scene)
    console = make_console()

    def write(rgb: np.ndarray, extra: dict[str, np.ndarray] | None = None) -> None:
        if fmt == ".png":
            imageio.write_png(args.out, imageio.to_srgb8(rgb))
        else:
            imageio.write_exr(args.out, rgb, extra)

    if args.shader is not None and args.renderer != "raster":
        raise ValidateError("--shader renders with the raster: use --renderer raster")
    if args.renderer == "raster":
        import rt_shading

        shader = renderer_under_test(args)  # a user's shader (compiled first), or None
        options = rt_shading.RenderOptions(timing_frames=args.frames,
                                           user_shader=shader.shader if shader else None)
        if shader is not None:
            from validate.scene.features import not_applicable

            why = not_applicable(scene, shader.shader.features)
            if why:
                raise ValidateError(f"{args.shader} cannot render this scene: {why}")
        img = rt_shading.render(scene, options)
        write(img.rgb, {"interior": img.interior.astype(np.float32)})
        what = f"shader {args.shader}" if shader is not None else "raster"
        console.print(f"wrote {args.out} ({scene.render.width}x{scene.render.height}, "
                      f"{what} {img.timing.median_ms:.2f} ms on {img.meta['gl_renderer']})")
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
        write(total.astype(np.float32))
        console.print(f"wrote {args.out} ({scene.render.width}x{scene.render.height}, "
                      f"Mitsuba {variant} {seconds:.2f} s)")
    return EXIT_OK


def _check_out_file(out: str) -> None:
    """Refuse, before anything renders, an ``--out`` that cannot become an image file: an
    existing folder (or a name ending in a separator), or a path below an existing file."""
    import os

    from validate.errors import ValidateError

    path = Path(out)
    if path.is_dir() or out.endswith(("/", os.sep)):
        raise ValidateError(f"{out}: --out: is a folder; name the image file to write "
                            f"(e.g. {path / ('image' + path.suffix.lower())})")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValidateError(f"{out}: --out: {parent} is a file, not a folder")
            break


def add_parser(sub: Any) -> None:
    p = sub.add_parser("render", help="render one scene to a linear float EXR (or a PNG)",
                       description="Render one scene with one renderer to a linear float32 EXR "
                                   "(the raster's also carries an 'interior' mask channel), or "
                                   "to an 8-bit sRGB PNG when --out ends in .png.")
    p.add_argument("scene", metavar="SCENE.toml")
    p.add_argument("--renderer", choices=("raster", "mitsuba"), required=True)
    p.add_argument("--out", required=True, metavar="FILE.exr|FILE.png",
                   help="output image; its extension picks the format")
    variant_options(p, "Mitsuba variant (mitsuba renderer only)")
    p.add_argument("--frames", type=nonneg_int, default=0, metavar="N",
                   help="timed raster frames (raster renderer only; default 0)")
    renderer_options(p, command=False)
    p.set_defaults(func=cmd_render)
