"""False-colour pictures of errors and their legends.

One place for the colour scales the suite shows: the run folder's ``error.png`` and
``flip.png``, ``validate compare --heatmap`` and the HTML report (which gets the same
colour tables as lookup arrays, so a colour means the same value everywhere).

Scales (``Scale``):
- ``relative``: log10 of DESIGN.md's relative error (the worst of the 3 channels), viridis,
  default range 1e-7 .. 1e-1 (float32 round-off .. a visible 10 %);
- ``absolute``: |test - reference| (worst channel, linear units), inferno, 0 .. its maximum;
- ``flip``: FLIP error 0 .. 1, magma (FLIP's own convention).
Pixels outside the mask are mid grey, non-finite values magenta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

ERROR_LOG10_RANGE = (-7.0, -1.0)
OUTSIDE_MASK_RGB = (110, 110, 110)  # a grey that none of the three colour maps contains
NONFINITE_RGB = (255, 0, 255)

ScaleKind = Literal["relative", "absolute", "flip"]


@dataclass(frozen=True)
class Scale:
    """Maps a value to [0, 1] along a colour map: linear in ``value`` or in log10(value)."""

    kind: ScaleKind
    label: str
    cmap: str
    lo: float  # value (or log10 value) at the bottom of the map
    hi: float
    log: bool

    def normalise(self, values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, dtype=np.float64)
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.log10(np.maximum(v, 10.0**self.lo))
        span = self.hi - self.lo
        t = (v - self.lo) / span if span > 0 else np.zeros_like(v)
        return np.clip(t, 0.0, 1.0)

    def ticks(self) -> list[tuple[float, str]]:
        """(position in [0, 1], label) for a legend."""
        if self.log:
            first, last = math.ceil(self.lo), math.floor(self.hi)
            return [((e - self.lo) / (self.hi - self.lo), f"1e{e:d}")
                    for e in range(first, last + 1)]
        return [(i / 4, f"{self.lo + (self.hi - self.lo) * i / 4:.3g}") for i in range(5)]

    def to_dict(self) -> dict[str, object]:
        return {"kind": self.kind, "label": self.label, "cmap": self.cmap, "lo": self.lo,
                "hi": self.hi, "log": self.log}


def relative_scale(log10_range: tuple[float, float] = ERROR_LOG10_RANGE) -> Scale:
    return Scale("relative", "relative error |t - r| / max(|r|, tau P), worst channel",
                 "viridis", float(log10_range[0]), float(log10_range[1]), True)


def absolute_scale(max_value: float) -> Scale:
    hi = float(max_value) if math.isfinite(max_value) and max_value > 0 else 1.0
    return Scale("absolute", "absolute error |t - r|, worst channel", "inferno", 0.0, hi, False)


def flip_scale() -> Scale:
    return Scale("flip", "FLIP error", "magma", 0.0, 1.0, False)


def lut(cmap: str, n: int = 256) -> np.ndarray:
    """(n, 3) uint8 sRGB colours of matplotlib's colour map ``cmap``."""
    from matplotlib import colormaps

    rgba = colormaps[cmap](np.linspace(0.0, 1.0, n))
    return np.round(rgba[:, :3] * 255.0).astype(np.uint8)


def colorize(values: np.ndarray, scale: Scale, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 false colour of (H, W) ``values``; grey outside ``mask``, NaN magenta."""
    v = np.asarray(values, dtype=np.float64)
    table = lut(scale.cmap)
    t = scale.normalise(np.where(np.isnan(v), 0.0, v))  # +-inf clip to the scale's ends
    rgb = table[np.round(t * (len(table) - 1)).astype(np.intp)]
    if mask is not None:
        rgb[~np.asarray(mask, bool)] = OUTSIDE_MASK_RGB
    rgb[np.isnan(v)] = NONFINITE_RGB
    return rgb


def worst_relative_error(test: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W) float64: the largest of the 3 channels' relative errors (DESIGN.md's definition).

    NaN where an input value is non-finite; +inf where the reference is 0 over the whole mask
    (tau P = 0) and the test is not.
    """
    from validate.judge import metrics as m

    rel, _ = m.relative_error(test, ref, mask)
    worst = np.max(np.where(np.isnan(rel), -1.0, rel), axis=-1)
    worst[np.any(np.isnan(rel), axis=-1)] = np.nan
    return worst


def relative_error_image(test: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 false colour of the worst-channel relative error (a run's error.png)."""
    return colorize(worst_relative_error(test, ref, mask), relative_scale(), mask)


def with_legend(image_u8: np.ndarray, scale: Scale, *, title: str = "",
                masked: bool = False, min_width: int = 256) -> np.ndarray:
    """``image_u8`` (H, W, 3) above a labelled colour bar, as one (H', W', 3) uint8 picture.

    Images narrower than ``min_width`` are enlarged by an integer factor (nearest neighbour,
    so every image pixel stays one flat square). Rendered with matplotlib's Agg canvas
    directly (no pyplot, no global backend state).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    factor = max(1, -(-min_width // image_u8.shape[1]))
    img = np.repeat(np.repeat(np.asarray(image_u8), factor, axis=0), factor, axis=1)
    h, w = img.shape[:2]
    dpi = 100.0
    legend_h = 104
    width = max(w, 480)
    total_h = h + legend_h
    fig = Figure(figsize=(width / dpi, total_h / dpi), dpi=dpi)
    fig.patch.set_facecolor("white")
    FigureCanvasAgg(fig)
    fig.figimage(np.ascontiguousarray(img), xo=(width - w) // 2, yo=legend_h, origin="upper")

    def y(px: float) -> float:  # figure fraction of a height in pixels from the bottom
        return px / total_h

    ax = fig.add_axes((0.05, y(56), 0.90, y(14)))
    ax.imshow(np.linspace(0.0, 1.0, 256)[None, :], aspect="auto",
              cmap=ListedColormap(lut(scale.cmap) / 255.0), extent=(0.0, 1.0, 0.0, 1.0))
    ax.set_yticks([])
    pos, labels = zip(*scale.ticks(), strict=True)
    ax.set_xticks(list(pos), list(labels), fontsize=7)
    ax.set_xlim(0.0, 1.0)
    if title:
        fig.text(0.5, y(86), title, ha="center", va="center", fontsize=7)
    fig.text(0.5, y(26), scale.label, ha="center", va="center", fontsize=7)
    if masked:
        fig.text(0.5, y(10), "grey: outside the mask    magenta: non-finite", ha="center",
                 va="center", fontsize=7)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
    return np.ascontiguousarray(rgba[..., :3])
