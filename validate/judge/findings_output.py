"""The diagnosis's findings about the output image as a whole (``validate.judge.diagnosis`` has
the table of findings): the test display-encoded (``srgb_encoded``) or clamped to [0, 1]
(``output_clamped``), where its NaN / Inf
pixels lie (``non_finite``), and samples left black along triangle edges (``holes``).

Arrays as in ``validate.judge.diagnosis``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from validate.judge.diagnosis_common import EXPLAINS, MIN_PIXELS, Finding, _rms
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
    model as specified) fits worse; or, where the reference exceeds 1, clamped to [0, 1]
    (``output_clamped``: T = min(R, 1), an LDR habit in an HDR pipeline). Each pass is one program's output, so each is encoded on
    its own."""
    if mask.sum() < MIN_PIXELS:
        return None
    t, r = test[mask], ref[mask]
    scale = _rms(t)
    if scale == 0:
        return None
    fits = {k: _rms(t - f(r)) / scale for k, f in _ENCODINGS.items()}
    best = min(fits, key=fits.__getitem__)
    detail = "encoding residuals: " + ", ".join(f"{k} {v:.3g}" for k, v in fits.items())
    # like every image model, an encoding must explain the test better than a black image
    # does (EXPLAINS of its RMS, ``scale``): a probe's too-dim highlight (S left out) came
    # closer to min(R, 1) than to R, 3x the test's RMS off from both
    if (r > 1.0).any() and (t <= 1.0).all():
        # an HDR reference: the clipped sRGB curve and a plain clamp both send every value
        # above 1 to 1; where the pixels fitted are all above 1 they fit alike, and only the
        # curve below 1 tells them apart. The clamp is named unless the curve fits better.
        # A clamped output never exceeds 1 (a probe: a highlight too dim, S left out, came
        # closer to min(R, 1) than to R and was called clamped, though it rose above 1)
        clamped = _rms(t - np.clip(r, 0.0, 1.0)) / scale
        if clamped <= fits[best] and clamped <= EXPLAINS:
            return Finding("output_clamped", name, {"clamped_to": 1.0}, clamped,
                           _rms(t - r) / scale, detail + f"; clamped to [0, 1] {clamped:.3g}")
    if fits[best] > EXPLAINS:
        return None
    return Finding("srgb_encoded", name, {"encoding": best}, fits[best], _rms(t - r) / scale,
                   detail)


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
            # a light near the horizon puts r.v <= 0 under most of what it lights: the share
            # above then says little. An unclamped lobe breaks every lit sample of such a
            # base; a term of the light's own (a grazing n.l) only a part of them
            region = (g.ids > 0) & (cos > 0) & (base <= 0)
            if region.any():
                params["share_of_lit_lobe_base_le_0_nonfinite"] = float(
                    (bad & region).sum() / region.sum())
        lit_bad = bad & (cos > 0)
        if lit_bad.any():
            # where the light grazes the surface (n.l near 0 on most of them): a term that
            # breaks at grazing incidence, not below the horizon or in the lobe (the median:
            # a pixel's mean normal at a silhouette or the terminator strays from its samples')
            params["median_n_dot_l_where_nonfinite"] = float(np.median(cos[lit_bad]))
        if overflow.any():
            params["share_where_unnormalised_half_vector_pow_overflows"] = float(
                (bad & overflow).sum() / bad.sum())
    return Finding("non_finite", name, params, 0.0, 1.0,
                   "the test has non-finite pixels where the reference is finite")


# A crack is thin: at most this share of the hole pixels may have all four neighbours holes
# too (a black region is something else: a one-sided back side, a light reversed)
HOLE_REGION_SHARE = 0.25
# A hole pixel's test is the reference less whole samples: k^2 T / R within HOLE_COUNT_SLACK of
# an integer on at least HOLE_WHOLE_SHARE of them (the lost samples' radiance differs from the
# pixel's mean by the shading's variation across the pixel, a small part of one sample's share)
HOLE_COUNT_SLACK = 0.2
HOLE_WHOLE_SHARE = 0.75


def _edge_pixels(scene: Scene, spec: Any) -> np.ndarray:
    """(H, W) bool: pixels within one pixel of a sample beside another triangle or off its
    object (rt_shading's primitive ids, the 3 x 3 samples around it): where a triangle edge
    crosses the pixel or its neighbours (a gap wider than a sample spacing)."""
    import rt_shading
    from rt_shading.passes import raster_options_for

    img = rt_shading.render(scene, replace(raster_options_for(spec), primitive_ids=True))
    obj, tri = img.object_ids, img.primitive_ids
    near = np.zeros(obj.shape, bool)
    po, pt = np.pad(obj, 1, mode="edge"), np.pad(tri, 1, mode="edge")
    h, w = obj.shape
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            o, t = po[dy:dy + h, dx:dx + w], pt[dy:dy + h, dx:dx + w]
            near |= (obj > 0) & ((o != obj) | (t != tri))
    k = scene.render.ssaa
    crossed = np.pad(near.reshape(h // k, k, w // k, k).any(axis=(1, 3)), 1)
    hp, wp = h // k, w // k
    return np.any([crossed[dy:dy + hp, dx:dx + wp] for dy in range(3) for dx in range(3)], 0)


def _holes_finding(scene: Scene, spec: Any, test: np.ndarray, ref: np.ndarray,
                   good: np.ndarray) -> Finding | None:
    """Holes: samples of pixels both renderers cover that the test leaves black where the
    reference is lit (a ray slipping between two triangles, a shared edge neither claims).
    The model: T = R j / k^2 on pixels a triangle edge crosses (``_edge_pixels``), j
    the k x k samples that hit (the nearest count to k^2 T / R), T = R elsewhere; against
    T = R, over the judged pixels. Reported where some pixel lost a sample and the pixels that
    did form thin cracks (``HOLE_REGION_SHARE``), not a black region."""
    r_sum, t_sum = ref.sum(-1), test.sum(-1)
    lit = good & (r_sum > 1e-3 * float(r_sum[good].max())) if good.any() else good
    k2 = scene.render.ssaa ** 2
    hits = np.clip(np.rint(k2 * t_sum / np.where(lit, r_sum, 1.0)), 0, k2)
    if lit.sum() < MIN_PIXELS or not (lit & (hits < k2)).any():
        return None
    holes = lit & (hits < k2) & _edge_pixels(scene, spec)
    if not holes.any():
        return None
    # a lost sample takes away about one k^2-th of the pixel: the test's k^2 T / R lies near a
    # whole count on most hole pixels (HOLE_COUNT_SLACK of a sample), where a smooth darkening
    # (an unclamped negative lobe, a probe's misfire) leaves it anywhere between
    counts = k2 * t_sum / np.where(lit, r_sum, 1.0)
    whole = np.abs(counts - np.rint(counts)) <= HOLE_COUNT_SLACK
    if whole[holes].mean() < HOLE_WHOLE_SHARE:
        return None
    p = np.pad(holes, 1)
    region = holes & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    if region.sum() > HOLE_REGION_SHARE * holes.sum():
        return None
    model = np.where(holes[..., None], ref * (hits / k2)[..., None], ref)
    t = test[good]
    scale = _rms(t)
    if scale == 0:
        return None
    f = Finding("holes", spec.name, {"hole_pixels": float(holes.sum()),
                                     "samples_lost": float((k2 - hits)[holes].sum())},
                _rms(t - model[good]) / scale, _rms(t - ref[good]) / scale,
                "the test is the reference with samples along triangle edges left black")
    # Holes are all of the error: T = R off the hole pixels, and on each the model errs by the
    # lost samples' departure from the pixel's mean, at most HOLE_COUNT_SLACK of the share of
    # the pixel it restores. A score above that leaves error the holes do not explain: a
    # probe's missing highlight (reflect(l, n) on lecture_materials) came within whole samples
    # on 4 pixels by chance, scoring 0.47 as a second finding (true holes: 0.0002 to 0.02)
    return f if f.score <= HOLE_COUNT_SLACK else None
