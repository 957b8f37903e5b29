"""Per-pixel variance of stochastic reference passes, in linear RGB.

Why RGB moments from our own wrapper, not Mitsuba's ``moment`` integrator: ``moment`` reports the
first and second moments in CIE XYZ, per channel. Every other number of the suite (the images,
the DESIGN.md metrics, the tolerances) is per linear-RGB channel, and RGB variances cannot be
recovered from per-channel XYZ second moments (that would need the cross moments). Estimating
RGB variance from K independent renders instead gives only K - 1 degrees of freedom per pixel,
far too few for a per-pixel test. So ``rt_moments`` wraps the pass's integrator and adds the
per-sample squares of R, G and B as three AOVs; the box filter makes each pixel the plain mean
of its samples, so the film holds m1 = mean(L) and m2 = mean(L^2) per pixel and channel, and the
variance of the pixel mean is (m2 - m1^2) / spp with spp - 1 degrees of freedom. (This is valid
for independent samples and a box filter only; for a stratified sampler it overestimates the
variance, which makes the noise-aware test conservative.)

The pass is rendered as two independent halves A and B (seeds ``seed`` and ``seed + 1``: the
PCG32 samplers scramble seed and lane index with TEA, so consecutive seeds give independent
streams), with n_A + n_B = spp samples. The reference is their sample-weighted mean (what one
render of spp samples would be), and

    noise_sample = (A - B) * sqrt(n_A n_B) / spp

has exactly the variance of the reference's own error and is uncorrelated with the reference
(Cov(mean, A - B) = 0 for any split). It is what the "excess error" is measured against
(``validate.judge.noise``).

Float32: m2 - m1^2 cancels where the variance is small against m1^2 (a pixel whose samples are
all equal); negative values are clamped to 0. The pixel mean itself carries the film's float32
accumulation error, at most (spp - 1) * eps relative; ``validate.judge.noise`` allows for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

MOMENT_AOVS = ("m2.R", "m2.G", "m2.B")
SEED_B_OFFSET = 1  # half B is rendered with seed + 1

_registered: set[str] = set()


def register() -> None:
    """Register ``rt_moments`` for the current variant (idempotent)."""
    import drjit as dr  # noqa: F401  (the plugin module needs drjit loaded)
    import mitsuba as mi

    variant = str(mi.variant())
    if variant in _registered:
        return

    class RtMoments(mi.SamplingIntegrator):
        """The nested integrator's radiance, plus its per-sample R^2, G^2, B^2 as AOVs."""

        def __init__(self, props: mi.Properties) -> None:
            mi.SamplingIntegrator.__init__(self, props)
            self.nested = props["nested"]

        def sample(self, scene, sampler, ray, medium=None, active=True):
            radiance, valid, aovs = self.nested.sample(scene, sampler, ray, medium, active)
            squares = [radiance[0] * radiance[0], radiance[1] * radiance[1],
                       radiance[2] * radiance[2]]
            return radiance, valid, squares + list(aovs)

        def aov_names(self):
            return list(MOMENT_AOVS) + list(self.nested.aov_names())

        def to_string(self) -> str:
            return f"RtMoments[nested={self.nested}]"

    mi.register_integrator("rt_moments", lambda props: RtMoments(props))
    _registered.add(variant)


@dataclass(frozen=True)
class MomentImage:
    """One render through ``rt_moments``.

    mean   : (H, W, 3) float64 linear RGB, the pixel means m1
    second : (H, W, 3) float64, the pixel means of the per-sample squares m2
    spp    : samples per pixel
    """

    mean: np.ndarray
    second: np.ndarray
    spp: int


def accepted_sample_count(sampler: str, spp: int) -> int:
    """The smallest sample count >= ``spp`` that Mitsuba's ``sampler`` takes as it is (the
    stratified sampler rounds any other count up to a square, with a warning)."""
    if sampler == "stratified":
        side = math.isqrt(spp - 1) + 1 if spp > 1 else 1
        return side * side
    return spp


def render_moments(scene_dict: dict[str, Any], spp: int, seed: int) -> MomentImage:
    """Render ``scene_dict`` with its integrator wrapped in ``rt_moments``, with at least ``spp``
    samples per pixel; ``MomentImage.spp`` is the count the sampler actually took."""
    import mitsuba as mi

    register()
    d = dict(scene_dict)
    d["integrator"] = {"type": "rt_moments", "nested": scene_dict["integrator"]}
    count = accepted_sample_count(str(scene_dict["sensor"]["sampler"]["type"]), spp)
    mi_scene = mi.load_dict(d)
    mi.render(mi_scene, spp=count, seed=seed)  # type: ignore[arg-type]
    taken = int(mi_scene.sensors()[0].sampler().sample_count())
    bitmap = mi_scene.sensors()[0].film().bitmap()
    channels = dict(bitmap.split())
    mean = np.array(channels["<root>"], dtype=np.float64)[..., :3]
    second = np.array(channels["m2"], dtype=np.float64)[..., :3]
    return MomentImage(mean, second, taken)


@dataclass(frozen=True)
class VarianceEstimate:
    """The two halves combined.

    rgb          : (H, W, 3) float32 linear RGB, the mean of all spp samples
    variance     : (H, W, 3) float32, variance of each pixel's MEAN, (m2 - m1^2) / spp
    noise_sample : (H, W, 3) float32, an independent draw of the reference's own error
    spp          : the samples per pixel both halves took together
    """

    rgb: np.ndarray
    variance: np.ndarray
    noise_sample: np.ndarray
    spp: int


def combine(a: MomentImage, b: MomentImage) -> VarianceEstimate:
    """Pool two independent renders of the same pass (see the module docstring)."""
    n = a.spp + b.spp
    wa, wb = a.spp / n, b.spp / n
    mean = wa * a.mean + wb * b.mean
    second = wa * a.second + wb * b.second
    per_sample = np.maximum(second - mean * mean, 0.0)  # clamp float32 cancellation
    noise = (a.mean - b.mean) * (math.sqrt(a.spp * b.spp) / n)
    return VarianceEstimate(
        rgb=np.ascontiguousarray(mean, np.float32),
        variance=np.ascontiguousarray(per_sample / n, np.float32),
        noise_sample=np.ascontiguousarray(noise, np.float32),
        spp=n,
    )


def render_with_variance(scene_dict: dict[str, Any], spp: int, seed: int) -> VarianceEstimate:
    """Render a stochastic pass as two independent halves (needs spp >= 2). Each half takes at
    least half of ``spp`` (a stratified sampler's halves are rounded up to squares, so the
    estimate may hold more samples than asked for: ``VarianceEstimate.spp`` says how many)."""
    if spp < 2:
        raise ValueError("a variance estimate needs at least 2 samples per pixel")
    spp_a = (spp + 1) // 2
    a = render_moments(scene_dict, spp_a, seed)
    b = render_moments(scene_dict, spp - spp_a, seed + SEED_B_OFFSET)
    return combine(a, b)
