"""The diagnosis's findings about the output image as a whole (``validate.judge.diagnosis`` has
the table of findings): the test display-encoded (``srgb_encoded``), and where its NaN / Inf
pixels lie (``non_finite``).

Arrays as in ``validate.judge.diagnosis``.
"""

from __future__ import annotations

import numpy as np

from validate.judge.diagnosis_common import MIN_PIXELS, Finding, _rms
from validate.judge.pixel_geometry import Geometry, LightField
from validate.scene.imageio import SRGB_LINEAR_MAX, linear_to_srgb
from validate.scene.model import Scene

FLOAT32_MAX = float(np.finfo(np.float32).max)


def _srgb_unclipped(x: np.ndarray) -> np.ndarray:
    high = 1.055 * np.power(np.maximum(x, SRGB_LINEAR_MAX), 1.0 / 2.4) - 0.055
    return np.where(x > SRGB_LINEAR_MAX, high, 12.92 * x)


_ENCODINGS = {
    "sRGB, clipped to [0, 1]": lambda x: np.asarray(linear_to_srgb(x), np.float64),
    "sRGB curve, unclipped": _srgb_unclipped,
    "gamma 1/2.2": lambda x: np.power(np.maximum(x, 0.0), 1.0 / 2.2),
}


def _encoding_finding(name: str, test: np.ndarray, ref: np.ndarray, mask: np.ndarray
                      ) -> Finding | None:
    """The output display-encoded: T = encode(R) for an sRGB or gamma curve, where T = R (the
    model as specified) fits worse. Each pass is one program's output, so each is encoded on
    its own."""
    if mask.sum() < MIN_PIXELS:
        return None
    t, r = test[mask], ref[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    fits = {k: _rms(t - f(r)) / scale for k, f in _ENCODINGS.items()}
    best = min(fits, key=fits.__getitem__)
    return Finding("srgb_encoded", name, {"encoding": best}, fits[best], _rms(t - r) / scale,
                   "encoding residuals: " + ", ".join(f"{k} {v:.3g}" for k, v in fits.items()))


def _nonfinite_finding(scene: Scene, name: str, test: np.ndarray, interior: np.ndarray,
                       g: Geometry, light: LightField | None) -> Finding | None:
    """Where the test's NaN / Inf pixels lie: below the light's horizon (n.l <= 0), where
    the specular lobe's base (r.v or n.h of the declared model) is <= 0, the places an
    unguarded pow, division or normalize breaks, or (Blinn) where the base of an unnormalised
    half vector, n.(l + v), raised to the shininess exceeds float32's largest value: pow
    overflowing."""
    bad = ~np.isfinite(test).all(-1)  # anywhere: the pass's metrics count them all
    if not bad.any():
        return None
    params: dict[str, float | str] = {"nonfinite_pixels": float(bad.sum()),
                                      "in_interior": float((bad & interior).sum())}
    bad &= g.ids > 0  # where the geometry is known
    if light is not None and bad.any():
        cos = np.einsum("...i,...i", g.normal, light.to_light)
        params["share_where_n_dot_l_le_0"] = float((bad & (cos <= 0)).sum() / bad.sum())
        rv = np.einsum("...i,...i", 2.0 * cos[..., None] * g.normal - light.to_light, g.view)
        h = light.to_light + g.view
        h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-30)
        base = np.full(cos.shape, np.nan)
        overflow = np.zeros(cos.shape, bool)
        nv = np.einsum("...i,...i", g.normal, g.view)
        for obj in scene.objects:
            m = scene.material_of(obj)
            if m.has_specular:
                sel = g.ids == obj.index + 1
                base[sel] = (np.einsum("...i,...i", g.normal, h) if m.model == "blinn-phong"
                             else rv)[sel]
                if m.model == "blinn-phong":
                    with np.errstate(divide="ignore", invalid="ignore"):
                        log_lobe = m.shininess * np.log(np.maximum(cos + nv, 0.0))
                    overflow |= sel & (cos > 0) & (log_lobe > np.log(FLOAT32_MAX))
        if np.isfinite(base[bad]).any():
            params["share_where_lobe_base_le_0"] = float((bad & (base <= 0)).sum() / bad.sum())
        if overflow.any():
            params["share_where_unnormalised_half_vector_pow_overflows"] = float(
                (bad & overflow).sum() / bad.sum())
    return Finding("non_finite", name, params, 0.0, 1.0,
                   "the test has non-finite pixels where the reference is finite")
