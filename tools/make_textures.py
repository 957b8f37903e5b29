#!/usr/bin/env python3
"""Regenerate the texture assets of reference_scenes/textures/ bit for bit.

    .venv/bin/python tools/make_textures.py            # (re)write the files
    .venv/bin/python tools/make_textures.py --check    # exit 1 if a file differs from its recipe

Every image is a pure function of the constants below: no random generator whose stream could
change between library versions (per-brick variation comes from an integer hash), no metadata
in the PNGs (no time stamps, no gamma chunks). The pixel data is therefore the same on every
machine; the file bytes are too as long as zlib compresses the same way (``--check`` compares
bytes, the test suite compares decoded pixels).

Files (row 0 = top of the image = v = 0, DESIGN.md's texture coordinates):
- ``checker_marked.png``: 256 x 256 sRGB8, 8 x 8 squares of light/dark grey whose four corner
  squares are red (top-left), green (top-right), blue (bottom-right) and yellow (bottom-left),
  so any flip, mirror or rotation of the uv mapping is visible.
- ``uv_ramp.exr``: 64 x 32 linear float32 RGB, R = u and G = v at texel centres, B = a 4 x 4
  checker in [0.2, 0.8]: the linear (EXR) colour-texture input.
- ``brick_height.png``: 256 x 256 8-bit grey height map in [0, 1] (raw data): running-bond
  bricks of 64 x 32 texels at height 1 with a smooth bevel of ``BEVEL`` texels down to the
  mortar at height 0, the tops undulating by up to ``TILT`` with a per-brick phase.
- ``brick_normal.png``: 256 x 256 RGB8 tangent-space normal map of the same height field (raw
  data), n = normalize(-STRENGTH dh/dx, +STRENGTH dh/dy, 1) with x along +u and y along
  DECREASING v (rows upward): green points "up in the image" (Mitsuba's t = n x s, the
  OpenGL / Y+ convention), encoded as round(255 (n + 1) / 2).
- ``brick_albedo.png``: 256 x 256 sRGB8 albedo of the same layout: per-brick red-brown shades,
  light grey mortar.
"""

from __future__ import annotations

import argparse
import io
import sys
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "reference_scenes" / "textures"

SIZE = 256
CHECKER_SQUARES = 8
BRICK_W, BRICK_H = 64, 32  # texels
MORTAR = 4  # mortar width, texels
BEVEL = 6.0  # width of the brick's bevel, texels
TILT = 0.15  # depth of the undulation of the brick tops (height units)
STRENGTH = 6.0  # normal map: texels per height unit (slope scale)


def _hash(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """A deterministic integer hash of two int arrays -> float64 in [0, 1)."""
    h = (i.astype(np.uint64) * np.uint64(73856093)) ^ (j.astype(np.uint64) * np.uint64(19349663))
    h = (h ^ (h >> np.uint64(13))) * np.uint64(0x5BD1E995) & np.uint64(0xFFFFFFFF)
    h = h ^ (h >> np.uint64(15))
    return (h & np.uint64(0xFFFF)).astype(np.float64) / 65536.0


def checker_marked() -> np.ndarray:
    """(SIZE, SIZE, 3) uint8 sRGB."""
    n = SIZE // CHECKER_SQUARES
    rows, cols = np.indices((SIZE, SIZE)) // n
    light = (rows + cols) % 2 == 0
    img = np.where(light[..., None], 220, 40).astype(np.uint8) * np.ones(3, np.uint8)
    last = CHECKER_SQUARES - 1
    corners = {(0, 0): (230, 30, 30), (0, last): (30, 200, 30), (last, last): (30, 30, 230),
               (last, 0): (230, 210, 30)}
    for (r, c), colour in corners.items():
        img[r * n:(r + 1) * n, c * n:(c + 1) * n] = colour
    return img


def uv_ramp() -> np.ndarray:
    """(32, 64, 3) float32 linear."""
    h, w = 32, 64
    y, x = np.indices((h, w)).astype(np.float64)
    u, v = (x + 0.5) / w, (y + 0.5) / h
    b = np.where(((x // 16) + (y // 8)) % 2 == 0, 0.8, 0.2)
    return np.stack([u, v, b], axis=-1).astype(np.float32)


def _brick_layout() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(distance to the nearest mortar line in texels, brick column id, brick row id), float64
    (SIZE, SIZE) arrays sampled at texel centres. Odd rows are offset by half a brick."""
    y, x = np.indices((SIZE, SIZE)).astype(np.float64) + 0.5
    row = np.floor(y / BRICK_H)
    xs = x + np.where(row % 2 == 1, BRICK_W / 2, 0.0)
    col = np.floor(xs / BRICK_W)
    fx = xs - col * BRICK_W  # position inside the brick cell, texels
    fy = y - row * BRICK_H
    half = MORTAR / 2.0
    inside_x = np.minimum(fx - half, BRICK_W - half - fx)
    inside_y = np.minimum(fy - half, BRICK_H - half - fy)
    return np.minimum(inside_x, inside_y), col % (SIZE // BRICK_W), row


def brick_height() -> np.ndarray:
    """(SIZE, SIZE) float64 height in [0, 1] before quantization: the bevel times a gentle
    undulation whose phase differs per brick (so brick tops are not all flat and level)."""
    d, col, row = _brick_layout()
    t = np.clip(d / BEVEL, 0.0, 1.0)
    bevel = t * t * (3.0 - 2.0 * t)  # smoothstep from the mortar (0) to the brick top (1)
    x = np.indices((SIZE, SIZE))[1].astype(np.float64) + 0.5
    phase = 2.0 * np.pi * _hash(col, row)
    wave = 0.5 + 0.5 * np.sin(4.0 * np.pi * x / SIZE + phase)  # periodic over the image
    return bevel * (1.0 - TILT * wave)


def _quantize(a: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)


def brick_normal(height: np.ndarray) -> np.ndarray:
    """(SIZE, SIZE, 3) uint8: the tangent-space normals of ``height`` (periodic differences)."""
    dh_dx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) / 2.0  # per texel, +u
    dh_drow = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) / 2.0  # +v (down)
    # x along +u, y along -v ("up in the image"): dh/dy = -dh/drow, n = (-dh/dx, -dh/dy, 1)
    n = np.stack([-STRENGTH * dh_dx, STRENGTH * dh_drow, np.ones_like(height)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return _quantize((n + 1.0) / 2.0)


def brick_albedo() -> np.ndarray:
    """(SIZE, SIZE, 3) uint8 sRGB."""
    d, col, row = _brick_layout()
    shade = 0.75 + 0.35 * _hash(col + 17, row + 5)
    brick = np.stack([0.62 * shade, 0.27 * shade, 0.18 * shade], axis=-1)
    mortar = np.array([0.78, 0.76, 0.72])
    t = np.clip(d / 1.5, 0.0, 1.0)[..., None]  # a 1.5-texel soft edge
    return _quantize(mortar + (brick - mortar) * t)


# -- writing ---------------------------------------------------------------------------------
def png_bytes(image: np.ndarray) -> bytes:
    """A PNG without metadata chunks, compressed at a fixed level."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=9, optimize=False)
    return buf.getvalue()


def exr_bytes(image: np.ndarray) -> bytes:
    import tempfile

    from validate.scene import imageio

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "a.exr"
        imageio.write_exr(path, image)
        return path.read_bytes()


def recipes() -> dict[str, np.ndarray]:
    """File name -> the exact pixel array it holds (uint8 for PNG, float32 for EXR)."""
    height = brick_height()
    return {
        "checker_marked.png": checker_marked(),
        "uv_ramp.exr": uv_ramp(),
        "brick_height.png": _quantize(height),
        "brick_normal.png": brick_normal(height),
        "brick_albedo.png": brick_albedo(),
    }


def encode(name: str, image: np.ndarray) -> bytes:
    return exr_bytes(image) if name.endswith(".exr") else png_bytes(image)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="compare the files with their recipes instead of writing them")
    parser.add_argument("--out", type=Path, default=OUT, help=f"folder (default {OUT})")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    differ = []
    for name, image in recipes().items():
        data = encode(name, image)
        path = args.out / name
        if args.check:
            if not path.is_file() or path.read_bytes() != data:
                differ.append(name)
            continue
        path.write_bytes(data)
        print(f"wrote {path} {image.shape} {image.dtype} crc32 {zlib.crc32(data):08x}")
    if differ:
        print("differ from their recipes: " + ", ".join(differ), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
