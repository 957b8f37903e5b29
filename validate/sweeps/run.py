"""Sweeps: speed against error over a grid of scene settings (``validate sweep``).

A sweep takes one scene file and varies some of its keys (``validate.scene.keys``): every point of
the grid is the scene's TOML document with those values written in, validated again by
``validate.scene.loader.parse_scene`` (the frozen ``Scene`` records are never mutated). For every
point it measures

- the error against a CONVERGED reference: the point's scene with the sweep's ``converged``
  settings applied to the reference side only (e.g. ``render.ssaa = 16`` when the raster's ssaa
  varies), rendered once per distinct reference (``reference_fingerprint``: when only
  raster-side keys vary, once for the whole sweep);
- what it cost: the raster's median frame time after warm-up (draw + ``ctx.finish()``; GPU
  timer queries beside it where the driver has them), the reference's render time, the
  process's peak memory while the point ran and the raster's GPU bytes;
- DESIGN.md's metrics over the interior mask and, on request, over the highlight (pixels whose
  reference specular term is at least ``HIGHLIGHT_FRACTION`` of its maximum) and the rest.

``target = "raster"`` (the default) measures the raster frame against the reference's sum of model
passes. ``target = "<stochastic pass>"`` (``ambient_occlusion``) measures the reference's own
convergence: that pass rendered at the point's ``reference.spp`` against the same pass rendered
with the ``converged`` settings (more samples, another seed); the cost is then the reference time.

Sweep definition files (``reference_scenes/sweeps/*.toml``, docs/sweeps.md) and the command line
(``--vary KEY=V1,V2 --with KEY=W1,W2 --set KEY=V --converged KEY=V``) build the same ``SweepSpec``.
Outputs (``validate.sweeps.outputs``): DIR/sweeps/<name>/sweep.json, sweep.csv and SVG plots.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from validate import devices
from validate.errors import ComparisonError, SweepError
from validate.judge import metrics as m
from validate.judge.masks import agreed_interior
from validate.memory import PeakMemory
from validate.reference.sources import DirectReferences, model_sum, timed_reference
from validate.scene.model import Scene
from validate.scene.passes import PassSpec, deviation_passes
from validate.sweeps.analysis import analyse
from validate.sweeps.grid import Point, per_pixel, points, reference_fingerprint, specular_only
from validate.sweeps.results import PointResult, SweepResult
from validate.sweeps.spec import SweepSpec

HIGHLIGHT_FRACTION = 1e-2  # highlight: reference specular >= this fraction of its maximum
def region_metrics(test: np.ndarray, ref: np.ndarray, interior: np.ndarray,
                   region: np.ndarray) -> m.Metrics:
    """DESIGN.md's metrics restricted to ``region`` (a subset of ``interior``) with the relative
    error's floor tau * P taken over the whole interior, so region means add up to the interior's
    (pixel-weighted)."""
    rel, peak = m.relative_error(test, ref, interior)
    full = m.compute(test, ref, region)
    sel = region[..., None] & ~np.isnan(rel)
    sel = np.broadcast_to(sel, rel.shape)
    if not sel.any():
        return dataclasses.replace(full, rel_mae=0.0, max_rel=0.0, peak=peak)
    masked = np.where(sel, rel, -1.0)
    y, x, c = np.unravel_index(int(np.argmax(masked)), rel.shape)
    return dataclasses.replace(
        full, rel_mae=float(rel[sel].mean()), max_rel=float(masked[y, x, c]),
        max_rel_pixel=(int(x), int(y)),
        max_rel_values=(float(ref[y, x, c]), float(test[y, x, c])), peak=peak)


class _References:
    """Converged references by fingerprint, rendered through a ``ReferenceSource``."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.images: dict[str, tuple[np.ndarray, float, dict[str, Any]]] = {}
        self.log: list[dict[str, Any]] = []

    def model_sum(self, scene: Scene, why: str) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        """(sum of the model passes, seconds, reused, meta) of ``scene``."""
        fp = "model:" + reference_fingerprint(scene)
        if fp in self.images:
            rgb, seconds, meta = self.images[fp]
            return rgb, seconds, True, meta
        summed = model_sum(scene, self.source)
        rgb, seconds, meta, cached_all = summed.rgb, summed.seconds, summed.meta, summed.cached
        spp = summed.passes[-1][1].spp if summed.passes else 0
        self.images[fp] = (rgb, seconds, meta)
        self.log.append({"kind": why, "time_s": seconds, "cached": cached_all, "spp": spp,
                         "ssaa": scene.render.ssaa})
        return rgb, seconds, False, meta

    def stochastic(self, scene: Scene, spec: PassSpec) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        fp = f"{spec.name}:" + reference_fingerprint(scene, stochastic=True)
        if fp in self.images:
            rgb, seconds, meta = self.images[fp]
            return rgb, seconds, True, meta
        ref, cached = self.source.get(scene, spec, spp=scene.reference.spp)
        self.images[fp] = (ref.rgb, 0.0 if cached else ref.time_s, dict(ref.meta))
        self.log.append({"kind": f"converged {spec.name}", "time_s": ref.time_s,
                         "cached": cached, "spp": ref.spp, "seed": ref.seed})
        return ref.rgb, 0.0 if cached else ref.time_s, False, dict(ref.meta)


class _CoverageCache:
    """A ``ReferenceSource`` for ``validate.judge.masks.agreed_interior`` that renders Mitsuba's
    coverage pass once per reference fingerprint (it depends on geometry, camera and ssaa)."""

    def __init__(self, source: Any, log: list[dict[str, Any]]) -> None:
        self.source = source
        self.images: dict[str, Any] = {}
        self.log = log

    def get(self, scene: Scene, spec: PassSpec, *, spp: int | None = None) -> tuple[Any, bool]:
        fp = f"{spec.name}:" + reference_fingerprint(scene)
        if fp not in self.images:
            image, cached = self.source.get(scene, spec, spp=spp)
            self.images[fp] = image
            self.log.append({"kind": f"{spec.name} (interior mask)", "time_s": image.time_s,
                             "cached": cached, "spp": image.spp, "ssaa": scene.render.ssaa})
            return image, False
        return self.images[fp], True


def _interior(point: Point, image: Any, coverage: _CoverageCache) -> np.ndarray:
    """DESIGN.md's interior as ``validate run`` uses it (both renderers agree on every sample's
    object and side, no raster sample near a discontinuity), taken from the per-pixel render of
    the point's geometry so that all shading modes are measured on the same pixels."""
    import rt_shading

    if any(o.shading != "phong" for o in point.scene.objects):
        image = rt_shading.render(per_pixel(point.scene))
    counts: dict[str, int] = {}
    return agreed_interior(point.scene, image, coverage, counts)


def _raster_fields(image: Any) -> dict[str, Any]:
    t = image.timing
    return {
        "frame_ms": list(t.frame_ms),
        "gpu_ms_median": float(np.median(t.gpu_ms)) if t.gpu_ms else None,
        "first_frame_ms": t.first_frame_ms,
        "compile_ms": t.compile_ms,
        "gpu_bytes": image.meta.get("gpu_bytes"),
        "shading": image.meta.get("shading"),
        "ssaa": image.meta.get("ssaa"),
    }


def run_sweep(spec: SweepSpec, *, variant: str | None = None, references: Any = None,
              progress: Callable[[int, int, Point], None] | None = None,
              retime: bool = False) -> SweepResult:
    """Render and measure every point of ``spec`` (see the module docstring). A pass whose own
    render time is measured (``target`` a stochastic pass) is timed once and the timing kept
    with the reference where ``references`` is a cache; ``retime`` measures it again."""
    import rt_shading

    start = time.perf_counter()
    grid = points(spec)  # every scene validated before anything renders
    refs = _References(references or DirectReferences(variant))
    coverage = _CoverageCache(refs.source, refs.log)
    results: list[PointResult] = []
    raster_meta: dict[str, Any] = {}
    reference_meta: dict[str, Any] = {}
    warmed: set[str] = set()

    def warm_then_time(scene: Scene, pass_spec: PassSpec) -> tuple[Any, dict[str, Any]]:
        from validate.reference.mitsuba.adapter import render_pass

        if pass_spec.name not in warmed:  # JIT-compile the pass's kernels outside the timing
            render_pass(scene, pass_spec, variant=variant, spp=1)
            warmed.add(pass_spec.name)
        return _timed_pass(scene, pass_spec, variant)

    for n, point in enumerate(grid):
        if progress:
            progress(n, len(grid), point)
        with PeakMemory() as memory:
            if spec.target == "raster":
                image = rt_shading.render(point.scene, rt_shading.RenderOptions(
                    timing_frames=spec.frames, warmup_frames=spec.warmup))
                ref, ref_s, reused, meta = refs.model_sum(point.reference_scene, "converged")
                test, ref_spp = image.rgb, point.reference_scene.render.ssaa ** 2
                raster_ms: float | None = image.timing.median_ms
                raster_fields = _raster_fields(image)
                measured_s: float | None = None
                measured_spp: int | None = None
            else:
                image = rt_shading.render(point.scene)  # the interior mask
                pass_spec = _stochastic_pass(point.scene, spec.target)
                measured, timing, timing_cached = timed_reference(
                    refs.source, point.scene, pass_spec,
                    functools.partial(warm_then_time, point.scene, pass_spec), retime=retime)
                measured_s = float(timing["median_s"])
                refs.log.append({"kind": f"timed {pass_spec.name}", "time_s": measured_s,
                                 "cached": timing_cached, "spp": measured.spp,
                                 "seed": measured.seed})
                ref, ref_s, reused, meta = refs.stochastic(point.reference_scene, pass_spec)
                ref_spp = point.reference_scene.reference.spp
                test, measured_spp = measured.rgb, measured.spp
                raster_ms, raster_fields = None, {}
            ref = downsample_to(ref, test.shape, spec.name)
            interior = _interior(point, image, coverage)
            metrics = {"interior": m.compute(test, ref, interior)}
            floor = None
            if point.floor_scene is not None:
                floor_rgb, _, _, _ = refs.model_sum(point.floor_scene, "floor")
                floor = m.compute(downsample_to(floor_rgb, test.shape, spec.name), ref,
                                  interior)
            if set(spec.regions) & {"highlight", "elsewhere"}:
                spec_rgb, _, _, _ = refs.model_sum(specular_only(point.reference_scene),
                                                   "specular (highlight mask)")
                level = downsample_to(spec_rgb, test.shape, spec.name).max(axis=-1)
                peak = float(level[interior].max()) if interior.any() else 0.0
                highlight = interior & (level >= HIGHLIGHT_FRACTION * peak) & (peak > 0)
                if "highlight" in spec.regions:
                    metrics["highlight"] = region_metrics(test, ref, interior, highlight)
                if "elsewhere" in spec.regions:
                    metrics["elsewhere"] = region_metrics(test, ref, interior,
                                                          interior & ~highlight)
        raster_meta = raster_meta or dict(image.meta)
        reference_meta = reference_meta or dict(meta)
        results.append(PointResult(
            point=point, triangles=int(str(image.meta.get("triangles", 0))), raster_ms=raster_ms,
            raster=raster_fields, measured_s=measured_s, measured_spp=measured_spp,
            reference_s=ref_s, reference_reused=reused, reference_spp=ref_spp,
            metrics=metrics, peak_rss_bytes=memory.peak_bytes,
            memory_note=memory.reason, floor=floor))
    provenance: dict[str, Any] = {
        "raster": devices.raster_device(raster_meta),
        "reference": devices.reference_device(reference_meta),
    }
    provenance["line"] = devices.describe(provenance["raster"], provenance["reference"])
    result = SweepResult(spec, results, refs.log, provenance, time.perf_counter() - start)
    result.analysis = analyse(result)
    return result


PASS_REPEAT_S = 0.3  # repeat a measured pass while its renders took less than this in total
PASS_REPEATS = 5


def _timed_pass(scene: Scene, spec: PassSpec, variant: str | None) -> tuple[Any, dict[str, Any]]:
    """(the pass's image, its timing: ``median_s``, the median of its render times, and those
    ``times_s``). The first render is not timed: Dr.Jit compiles a kernel per sample count (the
    count is part of the traced program), and that compilation, 0.3 s or more on llvmpipe's
    host, would otherwise be the cost of every new spp but not of one whose kernel an earlier
    run left in Dr.Jit's kernel cache, making the convergence curve's cost axis run backwards.
    Then cheap renders are repeated (up to ``PASS_REPEATS`` while their total is under
    ``PASS_REPEAT_S``) so a scheduling hiccup of the machine does not become the point's cost;
    the seed is the same, so is the image."""
    from validate.reference.mitsuba.adapter import render_pass

    first = render_pass(scene, spec, variant=variant)  # compiles this sample count's kernel
    times = [render_pass(scene, spec, variant=variant).time_s]
    while len(times) < PASS_REPEATS and sum(times) < PASS_REPEAT_S:
        times.append(render_pass(scene, spec, variant=variant).time_s)
    return first, {"median_s": float(np.median(times)), "times_s": times}


def downsample_to(image: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A reference rendered at f times the resolution, box-averaged by f x f to ``shape``. With
    the ordered sample grid, f times the resolution at ssaa k IS ssaa f * k at the original one
    (the sample positions coincide), which lets a converged reference exceed the format's ssaa
    limit. (H, W, 3) float32 in and out."""
    if image.shape == tuple(shape):
        return image
    h, w = shape[:2]
    fy, fx = image.shape[0] // h, image.shape[1] // w
    if fy != fx or fy < 1 or image.shape[0] != fy * h or image.shape[1] != fx * w:
        raise ComparisonError(f"sweep {name}: the reference is {image.shape[1]}x{image.shape[0]}"
                              f", the test {w}x{h}: converged settings may change the resolution "
                              "only by an integer factor")
    out = image.astype(np.float64).reshape(h, fy, w, fx, -1).mean(axis=(1, 3))
    return out.astype(np.float32)


def _stochastic_pass(scene: Scene, name: str) -> PassSpec:
    for spec in deviation_passes(scene):
        if spec.name == name:
            return spec
    raise SweepError(scene.file, "", f"the scene has no {name} pass (it needs an ambient light)")

