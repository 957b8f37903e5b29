"""Image metrics as DESIGN.md defines them (shared by pytest, the CLI and the report).

- relative error of one pixel channel: |test - ref| / max(|ref|, tau * P), tau = 1e-3,
  P = max of the reference over the mask and all three channels;
- rel_mae: mean of that over the mask and the 3 channels; max_rel: its maximum (and where);
- rmse over the whole image; psnr with peak = the reference's maximum;
- non-finite values in either image are counted (and excluded from the sums): a comparison
  with any of them fails (``validate.judge.tolerances``).
Images are (H, W, 3) float arrays; masks (H, W) bool.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from validate.scene.classes import TAU

__all__ = ["TAU", "Metrics", "compute", "relative_error"]


@dataclass(frozen=True)
class Metrics:
    pixels: int  # pixels in the mask
    rel_mae: float
    max_rel: float
    max_rel_pixel: tuple[int, int] | None  # (x, y) of max_rel, row 0 = top
    max_rel_values: tuple[float, float] | None  # (reference, test) at that pixel channel
    rmse: float
    psnr: float
    peak: float  # P: the reference maximum over the mask
    nonfinite_test: int
    nonfinite_reference: int

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["max_rel_pixel"] = list(self.max_rel_pixel) if self.max_rel_pixel else None
        d["max_rel_values"] = list(self.max_rel_values) if self.max_rel_values else None
        return d

    @property
    def nonfinite(self) -> int:
        return self.nonfinite_test + self.nonfinite_reference


def _as3(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 2:
        a = a[..., None]
    return a.astype(np.float64)


def relative_error(test: np.ndarray, ref: np.ndarray, mask: np.ndarray,
                   tau: float = TAU) -> tuple[np.ndarray, float]:
    """(per pixel-channel relative error (H, W, C) float64, P). Non-finite entries give NaN."""
    t, r = _as3(test), _as3(ref)
    finite = np.isfinite(t) & np.isfinite(r)
    sel = mask[..., None] & finite
    peak = float(np.max(np.abs(r), where=sel, initial=0.0)) if sel.any() else 0.0
    floor = tau * peak
    denom = np.maximum(np.abs(r), floor)
    # non-finite entries (inf - inf) end up NaN and are counted, not computed with: no warnings
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = np.abs(t - r)
        rel = diff / denom
    rel = np.where(denom > 0, rel, np.where(diff > 0, np.inf, 0.0))
    rel[~finite] = np.nan
    return rel, peak


def compute(test: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None,
            tau: float = TAU) -> Metrics:
    """Metrics of ``test`` against ``ref`` over ``mask`` (all pixels when None)."""
    t, r = _as3(test), _as3(ref)
    if t.shape != r.shape:
        from validate.errors import ComparisonError

        raise ComparisonError(f"image sizes differ: reference {r.shape}, test {t.shape}")
    if mask is None:
        mask = np.ones(t.shape[:2], bool)
    nonfinite_t = int(np.count_nonzero(~np.isfinite(t)))
    nonfinite_r = int(np.count_nonzero(~np.isfinite(r)))
    rel, peak = relative_error(t, r, mask, tau)
    sel = mask[..., None] & ~np.isnan(rel)
    sel = np.broadcast_to(sel, rel.shape)
    pixels = int(np.count_nonzero(mask))
    if np.any(sel):
        values = rel[sel]
        rel_mae = float(values.mean())
        masked = np.where(sel, rel, -1.0)
        flat = int(np.argmax(masked))
        y, x, c = np.unravel_index(flat, rel.shape)
        max_rel = float(masked[y, x, c])
        where: tuple[int, int] | None = (int(x), int(y))
        at: tuple[float, float] | None = (float(r[y, x, c]), float(t[y, x, c]))
    else:
        rel_mae, max_rel, where, at = 0.0, 0.0, None, None
    both = np.isfinite(t) & np.isfinite(r)
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite entries are excluded
        diff2 = np.where(both, (t - r) ** 2, 0.0)
    n = int(np.count_nonzero(both))
    rmse = float(math.sqrt(diff2.sum() / n)) if n else 0.0
    ref_peak = float(np.max(np.where(np.isfinite(r), r, -np.inf))) if n else 0.0
    if rmse == 0.0:
        psnr = math.inf
    elif ref_peak <= 0.0:
        psnr = -math.inf
    else:
        psnr = 20.0 * math.log10(ref_peak / rmse)
    return Metrics(
        pixels=pixels,
        rel_mae=rel_mae,
        max_rel=max_rel,
        max_rel_pixel=where,
        max_rel_values=at,
        rmse=rmse,
        psnr=psnr,
        peak=peak,
        nonfinite_test=nonfinite_t,
        nonfinite_reference=nonfinite_r,
    )
