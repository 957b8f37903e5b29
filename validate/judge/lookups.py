"""Environment lookups: the diagnostic baseline of environment scenes (the same lookups done
in the lat-long map), and where its residual error against Mitsuba comes from.

The raster's environment passes (``reflection``, ``background``) sample a cube map that was
resampled from the scene's lat-long map. The BASELINE renders the same passes with
``environment_lookup = "latlong"``: the same lookups done directly in the lat-long map with
Mitsuba's texel convention, so the difference cube - baseline is the cube map's resampling error
and baseline - Mitsuba is everything else.

What remains in baseline - Mitsuba is float32, in two parts (``lookup_attribution`` separates
them per sample, docs/environments.md derives the bounds):
- DIRECTION differences: GL interpolates positions and normals across triangles, Mitsuba
  intersects rays with them; both are float32, and a mirror amplifies the difference where the
  view grazes the surface (near silhouettes the two reflection directions differ by up to
  ~1e-4 rad on a 128x64 sphere). A direction error dd moves the lat-long lookup by
  W dd / (2 pi sin theta) columns;
- LOOKUP arithmetic: both sides compute texel coordinates x = u W - 0.5 and y = v (H - 1) in
  float32 from their own atan2 / acos, which differ by a few ulp: |dx| <~ 4 W 2^-24.
Either moves the bilinear value by (local texel difference) x (coordinate shift): far below
1e-4 relative on smooth environments, and up to ~1e-3 on texels that straddle a sharp step
(a horizon, a sun disc edge), where one texel holds a jump of the map's full contrast.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rt_shading.passes import raster_options_for
from validate.judge import metrics as m
from validate.judge.masks import erode, pass_mask
from validate.scene import environments
from validate.scene.lights import EPS32
from validate.scene.model import Scene
from validate.scene.passes import PassSpec

# Texel-coordinate shift the float32 lookup arithmetic of EACH side can cause, in units of
# the map width W (x = u W - 0.5 from an atan2 good to ~2 ulp of u, then the product rounds):
LOOKUP_COORD_ULPS = 4.0
VALUE_ULPS = 4.0  # the bilinear sum and the kr / scale products, rounded on each side


def environment_diagnostics(scene: Scene, full: Any, passes: dict[str, Any],
                            interior: np.ndarray | None = None) -> dict[str, Any]:
    """results.json's ``environment`` entry: the cube map used, and for the reflection and
    background passes their metrics through the cube map and through the baseline (both
    against the same Mitsuba pass, on the pass's mask; ``interior``: the mask both renderers
    agree on, as the runner's pass metrics use it)."""
    import rt_shading

    env = scene.environment
    assert env is not None
    out: dict[str, Any] = {
        "cube_size": env.cube_size,
        "mipmaps": env.mipmaps,
        "source": "faces" if env.faces else "map",
    }
    for key in ("cube_source", "cube_build_ms", "environment_texture_bytes"):
        if key in full.meta:
            out[key] = full.meta[key]
    for name in ("reflection", "background"):
        p = passes.get(name)
        if p is None:
            continue
        mask = pass_mask(p.spec, full, interior)  # interior_core / background_mask
        baseline = rt_shading.render(scene, raster_options_for(p.spec, "latlong")).rgb
        out[name] = {
            "cube": p.metrics.to_dict(),
            "latlong_baseline": m.compute(baseline, p.reference.rgb, mask).to_dict(),
        }
    return out


def lookup_bound(latlong: np.ndarray, d: np.ndarray, shift_texels: np.ndarray) -> np.ndarray:
    """(n, 3) float64: how far the bilinear lat-long value at directions d (n, 3) can move when
    the texel coordinates move by ``shift_texels`` (n,) texels (<= 1): the largest difference
    between horizontally or vertically adjacent texels of the 4 x 4 block around the lookup,
    times the shift (the bilinear function is Lipschitz with that constant there)."""
    height, width = latlong.shape[:2]
    u, v = environments.latlong_uv_from_direction(d)
    x0 = np.floor(u * width - 0.5).astype(np.int64)
    y0 = np.minimum(np.floor(v * (height - 1)), height - 2).astype(np.int64)
    cols = np.mod(x0[:, None] + np.arange(-1, 3)[None, :], width)  # (n, 4)
    rows = np.clip(y0[:, None] + np.arange(-1, 3)[None, :], 0, height - 1)
    block = latlong[rows[:, :, None], cols[:, None, :]].astype(np.float64)  # (n, 4, 4, 3)
    gx = np.abs(np.diff(block, axis=2)).max(axis=(1, 2))
    gy = np.abs(np.diff(block, axis=1)).max(axis=(1, 2))
    return np.maximum(gx, gy) * shift_texels[:, None]


@dataclass
class Attribution:
    """Per-sample decomposition of baseline - Mitsuba on one pass (arrays over ``mask``).

    total   : baseline - Mitsuba                       (what the scene comparison sees)
    direction: CPU(d_raster) - CPU(d_mitsuba)          (the two renderers' lookup directions)
    lookup_raster: baseline - CPU(d_raster)            (GLSL lookup arithmetic)
    lookup_mitsuba: Mitsuba - CPU(d_mitsuba)           (Mitsuba's lookup arithmetic)
    CPU(d) is the float64 lookup with Mitsuba's convention (validate.scene.environments), times kr
    and the environment's scale. ``angle`` is the angle between the two directions (rad);
    ``bound_lookup`` the float32 lookup bound of each sample (both sides together).
    """

    samples: int
    rejected_by_one: int  # samples only one renderer looked up (the other rejected them)
    denominator: np.ndarray  # max(|Mitsuba|, tau P) per sample channel
    total: np.ndarray
    direction: np.ndarray
    lookup_raster: np.ndarray
    lookup_mitsuba: np.ndarray
    angle: np.ndarray
    bound_lookup: np.ndarray

    def summary(self) -> dict[str, float]:
        def rel(a: np.ndarray) -> np.ndarray:
            return np.abs(a) / self.denominator

        return {
            "samples": self.samples,
            "rejected_by_one": self.rejected_by_one,
            "total_max_rel": float(rel(self.total).max(initial=0.0)),
            "direction_max_rel": float(rel(self.direction).max(initial=0.0)),
            "lookup_raster_max_rel": float(rel(self.lookup_raster).max(initial=0.0)),
            "lookup_mitsuba_max_rel": float(rel(self.lookup_mitsuba).max(initial=0.0)),
            "lookup_excess_over_bound": float(
                (np.abs(self.lookup_raster) + np.abs(self.lookup_mitsuba)
                 - self.bound_lookup).max(initial=0.0)),
            "angle_median_rad": float(np.median(self.angle)) if self.angle.size else 0.0,
            "angle_max_rad": float(self.angle.max(initial=0.0)),
            "fraction_total_over_1e-4": float(np.mean(np.any(rel(self.total) > 1e-4, axis=-1)))
            if self.samples else 0.0,
        }


def lookup_attribution(scene: Scene, spec: PassSpec, *, variant: str | None = None
                       ) -> Attribution:
    """Render ``spec`` (reflection or background) per sample (k x k times the resolution, one
    sample per pixel) on both sides, with and without the lookup, and split baseline - Mitsuba
    into its direction and lookup parts (see ``Attribution``). Samples next to a silhouette or a
    change of object are left out (coverage can differ there)."""
    import rt_shading
    from validate.reference.mitsuba import adapter, variants

    env = scene.environment
    if env is None or spec.kind not in ("reflection", "background"):
        raise ValueError(f"{scene.file}: no environment lookups in pass {spec.name}")
    k = scene.render.ssaa
    hi = replace(scene, render=replace(scene.render, width=scene.render.width * k,
                                       height=scene.render.height * k, ssaa=1))
    options = raster_options_for(spec, "latlong")
    baseline_img = rt_shading.render(hi, options)
    d_raster = rt_shading.render(hi, replace(options, environment_lookup="direction")).rgb
    ids = baseline_img.object_ids
    mask = erode(ids == 0) if spec.kind == "background" else erode(ids > 0)

    mitsuba = adapter.render_pass(hi, spec, variant=variant).rgb
    variants.activate(variant)
    import mitsuba as mi

    d, *_ = adapter.scene_dict(hi, spec)
    d["integrator"] = {"type": "rt_lookup_direction"}
    d_mitsuba = np.array(mi.render(mi.load_dict(d)), dtype=np.float32)[..., :3]

    latlong = environments.environment_latlong(env)
    weight = np.full((*ids.shape, 3), float(env.scale))
    if spec.kind == "reflection":
        kr = np.zeros((len(scene.objects) + 1, 3))
        for obj in scene.objects:
            kr[obj.index + 1] = scene.material_of(obj).kr
        weight = weight * kr[ids]
    # both renderers must look something up: a sample one side rejects (kr = 0, a normal map's
    # double cutoff) has no direction; where only one side rejects it, that is counted apart
    has_r = np.any(d_raster != 0, axis=-1)
    has_m = np.any(d_mitsuba != 0, axis=-1)
    rejected_by_one = int((mask & (has_r != has_m)).sum())
    sel = mask & np.all(weight > 0, axis=-1) & has_r & has_m
    dr_, dm_ = d_raster[sel].astype(np.float64), d_mitsuba[sel].astype(np.float64)
    w = weight[sel]
    cpu_r = environments.sample_latlong(latlong, dr_) * w
    cpu_m = environments.sample_latlong(latlong, dm_) * w
    base = baseline_img.rgb[sel].astype(np.float64)
    mits = mitsuba[sel].astype(np.float64)
    peak = float(np.abs(mits).max(initial=0.0))
    denominator = np.maximum(np.abs(mits), m.TAU * peak)
    height, width = latlong.shape[:2]
    shift = np.full(len(dr_), LOOKUP_COORD_ULPS * EPS32 * max(width, height))
    # coordinate rounding of each side, and the rounding of the value itself (a few ulp)
    bound = ((lookup_bound(latlong, dr_, shift) + lookup_bound(latlong, dm_, shift)) * w
             + VALUE_ULPS * EPS32 * (np.abs(cpu_r) + np.abs(cpu_m)))
    cos = np.clip(np.einsum("ij,ij->i", dr_, dm_) / (np.linalg.norm(dr_, axis=1)
                                                      * np.linalg.norm(dm_, axis=1)), -1, 1)
    return Attribution(
        samples=int(sel.sum()),
        rejected_by_one=rejected_by_one,
        denominator=denominator,
        total=base - mits,
        direction=cpu_r - cpu_m,
        lookup_raster=base - cpu_r,
        lookup_mitsuba=mits - cpu_m,
        angle=np.arccos(cos),
        bound_lookup=bound,
    )
