#!/usr/bin/env python3
"""Make the procedural environments of reference_scenes/envmaps/ (deterministic).

    .venv/bin/python tools/make_envmaps.py [--out reference_scenes/envmaps] [--width 1024]

Writes (all linear float32 EXR, lat-long in Mitsuba's envmap convention, validate/environments.py):
- ``sky_markers.exr`` (W x (W/2 + 1)): an HDR sky, SHARP on purpose - a sun disc (radiance
  SUN_RADIANCE, angular radius SUN_RADIUS_DEG, a one-texel edge), a sharp horizon (sky above
  y = 0, dark ground below, a one-texel step), a smooth glow around the sun (so that no two
  side faces are alike: +X, toward the sun, is brighter than -X) and labelled axis markers: the
  text "+X", "-X",
  "+Y", "-Y", "+Z", "-Z" drawn at each axis direction, upright for a viewer at the centre looking
  along the axis (up = +Y for the side axes; up = -Z looking at +Y, +Z looking at -Y), coloured
  X red, Y green, Z blue. A flipped, rotated or swapped cube face is visible at a glance.
- ``gradient.exr`` (W/4 x (W/8 + 1)): a smooth environment, GRADIENT_RGB(d) below, positive
  everywhere; the float32-exact case for the diagnostic baseline.
- ``gradient_faces/{px,nx,py,ny,pz,nz}.exr`` (FACE_SIZE^2 each): the same function sampled at
  the texel centres of the six cube faces in OpenGL's layout (the ``environment.faces`` input).

- ``courtyard.exr``, ``sunset.exr``: copies of two CC0 lat-long HDRs of ../shared/envmaps (Greg
  Zaal, HDRI Haven, via Debian's blender-data; see that folder's README) with ``--shared``.
  Their lossy DWAB compression left a few slightly negative values (courtyard: 1818 texels down
  to -3.2e-3, sunset: 5 down to -3.4e-4); radiance cannot be negative and the scene loader
  rejects it, so the copies clamp them to 0. They are stored as half floats (ZIP, lossless from
  then on; relative rounding <= 2^-11, sunset's peak 6520 fits).

Every texel is the function evaluated at its own direction (columns texel-centred, rows
align-corners), so the two pole rows are constant and the map describes one continuous function
of direction apart from the intended steps.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from validate.scene import (  # noqa: E402
    environments,
    imageio,
)

SUN_DIRECTION = np.array([0.55, 0.5, -0.67])  # elevation ~30 degrees, between +X and -Z
SUN_RADIUS_DEG = 3.0
SUN_RADIANCE = (100.0, 92.0, 80.0)
SUN_GLOW = np.array([3.0, 2.2, 1.2])  # smooth halo around the sun, e-folding SUN_GLOW_RAD
SUN_GLOW_RAD = 0.5
SKY_HORIZON = np.array([0.85, 0.9, 1.0])
SKY_ZENITH = np.array([0.15, 0.3, 0.75])
GROUND_HORIZON = np.array([0.14, 0.11, 0.08])
GROUND_NADIR = np.array([0.05, 0.04, 0.03])
LABEL_HALF_ANGLE_DEG = 12.0  # each label covers a square of +-tan(12 deg) on the tangent plane
LABEL_COLORS = {"X": (4.0, 0.3, 0.25), "Y": (0.3, 4.0, 0.3), "Z": (0.35, 0.45, 4.0)}
FACE_SIZE = 64
FACE_FILES = ("px", "nx", "py", "ny", "pz", "nz")
SHARED_MAPS = ("courtyard.exr", "sunset.exr")


def gradient_rgb(d: np.ndarray) -> np.ndarray:
    """(n, 3) smooth positive radiance of unit directions d (n, 3)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    return np.stack([0.6 + 0.35 * x + 0.1 * y * z,
                     0.6 + 0.35 * y,
                     0.6 + 0.35 * z + 0.15 * x * y], axis=1)


def _label_bitmap(text: str, size: int = 96) -> np.ndarray:
    """(size, size) bool glyph mask of ``text``, centred, row 0 = top (binarized)."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=int(size * 0.55))
    im = Image.new("L", (size, size))
    draw = ImageDraw.Draw(im)
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    draw.text(((size - (right - left)) / 2 - left, (size - (bottom - top)) / 2 - top), text,
              fill=255, font=font)
    return np.asarray(im) >= 128


def _label_frames() -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(text, forward, right, up) per axis marker, world space, for a viewer at the centre."""
    out = []
    ups = {"+X": (0, 1, 0), "-X": (0, 1, 0), "+Z": (0, 1, 0), "-Z": (0, 1, 0),
           "+Y": (0, 0, -1), "-Y": (0, 0, 1)}
    for name, forward in zip(environments.FACE_NAMES, environments.FACE_FRAMES[:, 0],
                             strict=True):
        up = np.array(ups[name], np.float64)
        right = np.cross(forward, up)
        out.append((name, forward, right, up))
    return out


def sky_rgb(d: np.ndarray) -> np.ndarray:
    """(n, 3) radiance of the sharp marker sky at unit directions d (n, 3)."""
    y = d[:, 1]
    up = np.sqrt(np.clip(y, 0.0, 1.0))[:, None]
    down = np.sqrt(np.clip(-y, 0.0, 1.0))[:, None]
    sun = SUN_DIRECTION / np.linalg.norm(SUN_DIRECTION)
    glow = np.exp(-np.arccos(np.clip(d @ sun, -1.0, 1.0)) / SUN_GLOW_RAD)[:, None]
    sky = SKY_HORIZON * (1 - up) + SKY_ZENITH * up + SUN_GLOW * glow
    ground = GROUND_HORIZON * (1 - down) + GROUND_NADIR * down
    out = np.where((y >= 0.0)[:, None], sky, ground)
    in_sun = d @ sun >= np.cos(np.radians(SUN_RADIUS_DEG))
    out[in_sun] = SUN_RADIANCE
    half = np.tan(np.radians(LABEL_HALF_ANGLE_DEG))
    for name, forward, right, up_axis in _label_frames():
        glyph = _label_bitmap(name)
        cos_f = d @ forward
        ahead = cos_f > 0.5
        # Gnomonic projection onto the tangent plane at ``forward`` (as the viewer sees it)
        a = np.where(ahead, (d @ right) / np.where(ahead, cos_f, 1.0), 9.0)
        b = np.where(ahead, (d @ up_axis) / np.where(ahead, cos_f, 1.0), 9.0)
        inside = (np.abs(a) < half) & (np.abs(b) < half)
        n = glyph.shape[0]
        col = np.clip(((a / half + 1) * 0.5 * n).astype(np.int64), 0, n - 1)
        row = np.clip(((1 - b / half) * 0.5 * n).astype(np.int64), 0, n - 1)
        hit = inside & glyph[row, col]
        out[hit] = LABEL_COLORS[name[1]]
        # a thin dark frame around each label, so its extent and orientation show too
        frame = inside & ((np.abs(a) > 0.94 * half) | (np.abs(b) > 0.94 * half))
        out[frame] = 0.02
    return out


def latlong_of(fn, width: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    height = width // 2 + 1
    d = environments.latlong_texel_directions(height, width).reshape(-1, 3)
    return fn(d).reshape(height, width, 3).astype(np.float32)


def faces_of(fn, size: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    d = environments.face_texel_directions(size).reshape(-1, 3)
    return fn(d).reshape(6, size, size, 3).astype(np.float32)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "reference_scenes" / "envmaps")
    parser.add_argument("--width", type=int, default=1024, help="sky_markers.exr width")
    parser.add_argument("--face-size", type=int, default=FACE_SIZE)
    parser.add_argument("--shared", type=Path, default=None, metavar="DIR",
                        help="also copy the CC0 maps from DIR (e.g. ../shared/envmaps)")
    args = parser.parse_args(argv)
    out: Path = args.out
    imageio.write_exr(out / "sky_markers.exr", latlong_of(sky_rgb, args.width))
    imageio.write_exr(out / "gradient.exr", latlong_of(gradient_rgb, args.width // 4))
    faces = faces_of(gradient_rgb, args.face_size)
    for name, face in zip(FACE_FILES, faces, strict=True):
        imageio.write_exr(out / "gradient_faces" / f"{name}.exr", face)
    print(f"wrote sky_markers.exr, gradient.exr and gradient_faces/ into {out}")
    if args.shared is not None:
        for name in SHARED_MAPS:
            data = imageio.read_exr_rgb(args.shared / name)
            negative = int(np.count_nonzero(data < 0))
            imageio.write_exr(out / name, np.maximum(data, 0.0), half=True)
            print(f"copied {name}: {data.shape[1]}x{data.shape[0]}, peak {data.max():g}, "
                  f"{negative} negative values clamped to 0")
    return 0


if __name__ == "__main__":
    sys.exit(main())
