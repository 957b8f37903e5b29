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

# The metric's floor (DESIGN.md). Its home is validate.scene.classes.TAU, where the loader's
# bounds use it; it is repeated here so that ``validate compare`` does not import the scene
# model (~15 ms of its start-up), and tests/test_metrics.py holds the two equal. (Moving it to a
# lighter module of validate.scene would change that package's source, which keys every
# reference cache entry: validate.reference.cache.REFERENCE_CODE.)
TAU = 1e-3

__all__ = ["TAU", "Metrics", "compute", "compute_with_relative_error", "peak", "relative_error"]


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
    nonfinite_test: int  # non-finite channel values anywhere in the image, mask or not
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
    """(H, W, C) float64 view of ``a`` (a copy only when it is not float64): read, never
    written, here."""
    a = np.asarray(a)
    if a.ndim == 2:
        a = a[..., None]
    return a.astype(np.float64, copy=False)


def _relative_error(t: np.ndarray, r: np.ndarray, mask: np.ndarray, finite: np.ndarray,
                    tau: float) -> tuple[np.ndarray, float, np.ndarray]:
    """``relative_error`` of float64 (H, W, C) arrays whose finite entries are ``finite``, and
    |t - r| (a new array; NaN or inf where an entry is not finite)."""
    sel = mask[..., None] & finite
    denom = np.abs(r)
    peak = float(np.max(denom, where=sel, initial=0.0)) if sel.any() else 0.0
    np.maximum(denom, tau * peak, out=denom)  # max(|r|, tau P)
    # non-finite entries (inf - inf) end up NaN and are counted, not computed with: no warnings
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = np.subtract(t, r)
        np.abs(diff, out=diff)
        rel = diff / denom
    zero = ~(denom > 0)  # (or NaN): 0 / 0 is no error, d / 0 an infinite one
    if zero.any():
        rel[zero] = np.where(diff[zero] > 0, np.inf, 0.0)
    rel[~finite] = np.nan
    return rel, peak, diff


def peak(ref: np.ndarray, mask: np.ndarray) -> float:
    """P: the largest finite |ref| over the mask and all channels (0 when there is none), as
    ``relative_error`` takes it where the test is finite too."""
    r = _as3(ref)
    sel = mask[..., None] & np.isfinite(r)
    return float(np.max(np.abs(r), where=sel, initial=0.0)) if sel.any() else 0.0


def relative_error(test: np.ndarray, ref: np.ndarray, mask: np.ndarray,
                   tau: float = TAU) -> tuple[np.ndarray, float]:
    """(per pixel-channel relative error (H, W, C) float64, P). Non-finite entries give NaN."""
    t, r = _as3(test), _as3(ref)
    rel, peak, _ = _relative_error(t, r, mask, np.isfinite(t) & np.isfinite(r), tau)
    return rel, peak


def compute(test: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None,
            tau: float = TAU) -> Metrics:
    """Metrics of ``test`` against ``ref`` over ``mask`` (all pixels when None)."""
    return compute_with_relative_error(test, ref, mask, tau)[0]


def compute_with_relative_error(test: np.ndarray, ref: np.ndarray,
                                mask: np.ndarray | None = None,
                                tau: float = TAU) -> tuple[Metrics, np.ndarray]:
    """``compute``, and the (H, W, C) float64 ``relative_error`` array it was computed from
    (``validate compare``'s thresholds count over it too)."""
    t, r = _as3(test), _as3(ref)
    if t.shape != r.shape:
        from validate.errors import ComparisonError

        raise ComparisonError(f"image sizes differ: reference {r.shape}, test {t.shape}")
    if mask is None:
        mask = np.ones(t.shape[:2], bool)
    finite_t, finite_r = np.isfinite(t), np.isfinite(r)
    nonfinite_t = t.size - int(np.count_nonzero(finite_t))
    nonfinite_r = r.size - int(np.count_nonzero(finite_r))
    both = finite_t & finite_r
    rel, peak, diff = _relative_error(t, r, mask, both, tau)
    sel = mask[..., None] & ~np.isnan(rel)
    sel = np.broadcast_to(sel, rel.shape)
    pixels = int(np.count_nonzero(mask))
    if np.any(sel):
        # every entry selected (no mask, all finite): the same values in the same order, uncopied
        everything = bool(sel.all())
        values = rel.reshape(-1) if everything else rel[sel]
        rel_mae = float(values.mean())
        masked = rel if everything else np.where(sel, rel, -1.0)
        flat = int(np.argmax(masked))
        y, x, c = np.unravel_index(flat, rel.shape)
        max_rel = float(masked[y, x, c])
        where: tuple[int, int] | None = (int(x), int(y))
        at: tuple[float, float] | None = (float(r[y, x, c]), float(t[y, x, c]))
    else:
        # an empty mask: 0 (callers read ``pixels``); pixels but no pair of finite values in
        # them: undefined (NaN), not "no error"
        undefined = math.nan if pixels else 0.0
        rel_mae, max_rel, where, at = undefined, undefined, None, None
    diff2 = diff  # (t - r)^2 where both are finite, else 0: in place, diff is not used again
    with np.errstate(over="ignore"):
        np.multiply(diff, diff, out=diff2)
    diff2[~both] = 0.0
    n = int(np.count_nonzero(both))
    rmse = float(math.sqrt(diff2.sum() / n)) if n else math.nan
    ref_peak = float(np.max(r, where=finite_r, initial=-np.inf)) if n else 0.0
    if not n:
        psnr = math.nan
    elif rmse == 0.0:
        psnr = math.inf
    elif ref_peak <= 0.0:
        psnr = -math.inf
    else:
        psnr = 20.0 * math.log10(ref_peak / rmse)
    metrics = Metrics(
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
    return metrics, rel
