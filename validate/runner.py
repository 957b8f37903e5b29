"""Running a scene end to end: raster (timed) and per-pass renders, the Mitsuba passes, the
comparison and the verdict. ``run_scene`` returns a ``SceneResult``; ``validate.report.results``
turns results into files.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rt_shading.user_shaders import UserShaderError
from validate.errors import ExternalRendererError, ValidateError
from validate.judge import bounds, spot_ramps, texture_budget
from validate.judge import metrics as m
from validate.judge import tolerances as compare
from validate.judge.masks import background_mask, coverage_masks, erode, pass_mask
from validate.judge.noise import SPP_REMEDY, SUPERSAMPLE_REMEDY, NoiseCheck
from validate.reference.mitsuba.adapter import ReferenceImage
from validate.reference.sources import DirectReferences, ReferenceSource, model_sum
from validate.renderers import BuiltinRaster, NotApplicableError, RendererUnderTest
from validate.scene.model import Scene
from validate.scene.passes import COVERAGE, PassSpec, deviation_passes, model_passes


@dataclass(frozen=True)
class RunSettings:
    """Resolved once (command line, then scene file, then defaults)."""

    variant: str | None = None  # Mitsuba variant (None: llvm_ad_rgb if it probes fine)
    timing_frames: int = 10  # timed raster frames (median reported)
    warmup_frames: int = 3
    reference_spp: int | None = None  # override scene.reference.spp for stochastic passes
    deviations: bool = True  # render the shadowed / occluded passes
    renderer: Any = None  # the renderer under test (validate.renderers; None: BuiltinRaster)
    diagnose: bool = True  # fit the failing passes' error (validate.judge.diagnosis)

    def test_renderer(self) -> RendererUnderTest:
        return self.renderer if self.renderer is not None else BuiltinRaster()


@dataclass
class PassResult:
    spec: PassSpec
    metrics: m.Metrics
    reference: ReferenceImage
    cached: bool
    raster_rgb: np.ndarray
    noise: NoiseCheck | None = None  # stochastic passes: raster pass vs reference, with noise

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": self.spec.kind,
            "metrics": self.metrics.to_dict(),
            "reference_s": 0.0 if self.cached else self.reference.time_s,
            # what the reference took when it was rendered: this run, or the run that cached it
            "reference_render_s": self.reference.time_s,
            "cached": self.cached,
            "spp": self.reference.spp,
            "seed": self.reference.seed,
            "stochastic": self.reference.stochastic,
            "noise": self.noise.to_dict() if self.noise is not None else None,
        }


@dataclass
class SceneResult:
    scene: Scene
    verdict: compare.Verdict
    tolerance: compare.Tolerance | None
    metrics: m.Metrics | None = None
    silhouette: m.Metrics | None = None
    background: m.Metrics | None = None  # full frame over the background mask (environments)
    environment: dict[str, Any] | None = None  # environment_diagnostics()
    max_rel_excess: float | None = None  # max_rel beyond each pixel's float32 budget
    # rel_mae beyond the budget and the spot ramps' (only where rel_mae alone breaks its bound
    # and the scene has a soft spot: validate.judge.spot_ramps)
    rel_mae_excess: float | None = None
    amplifiers: tuple[str, ...] = ()  # what that budget draws: "spot ramps", "map lookups"
    # the spot ramps' and map lookups' budgets once drawn (``_scene_amplifiers``): the scene's
    # judgement and its diagnosis read the same drawing
    drawn_amplifiers: list[tuple[str, np.ndarray]] | None = field(default=None, repr=False)
    interior: np.ndarray | None = None  # (H, W) bool: the mask both renderers agree on
    mask_counts: dict[str, int] = field(default_factory=dict)
    passes: dict[str, PassResult] = field(default_factory=dict)
    deviations: dict[str, compare.Deviation] = field(default_factory=dict)
    deviation_images: dict[str, np.ndarray] = field(default_factory=dict)
    raster: Any = None  # rt_shading.RasterImage of the full, timed frame
    reference_rgb: np.ndarray | None = None
    reference_s: float = 0.0  # the reference passes' render time in this run (0 when cached)
    # their render time whether rendered now or read back from the cache with its timing (the
    # cost of the reference, for speed against error; reference_s is what this run spent)
    reference_render_s: float = 0.0
    reference_meta: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    noise: NoiseCheck | None = None  # full frame, when a model pass is stochastic
    judged: bounds.JudgedFraction | None = None  # judged share of the covered pixels
    edges: bounds.EdgeCheck | None = None  # the edge pixels against their sub-pixel bound
    model: dict[str, Any] | None = None  # the approximation's error model and its check

    def _judged_excess(self) -> tuple[float | None, float | None]:
        """(max_rel, rel_mae) as the checks judge them, where that is not the raw metric:
        beyond the float32 budget (and the spot ramps'), or, against a stochastic reference,
        beyond what the reference's own noise scores (``NoiseCheck.excess``): a bound's use is
        not taken from the noise (a pass at "211 % of its bound" said otherwise)."""
        if self.noise is not None and self.noise.excess:
            return (max(self.noise.excess.get("max_rel", 0.0), 0.0),
                    max(self.noise.excess.get("rel_mae", 0.0), 0.0))
        return self.max_rel_excess, self.rel_mae_excess

    @property
    def bound_use(self) -> bounds.BoundUse | None:
        return bounds.bound_use(self.scene, self.tolerance, self.metrics,
                                *self._judged_excess(), edges=self.edges,
                                background=self.background,
                                background_tol=(compare.background_tolerance(self.scene)
                                                if self.background is not None else None))

    @property
    def judgement(self) -> bounds.SceneJudgement:
        """pass, warn or fail, and why (``validate.judge.bounds.scene_verdict``);
        not_applicable, with the reason, for a scene the renderer under test cannot render."""
        if self.not_applicable:
            return bounds.SceneJudgement("not_applicable",
                                         f"not applicable: {self.not_applicable}",
                                         bounds.scene_class(self.scene))
        excess, mae_excess = self._judged_excess()
        return bounds.scene_verdict(self.scene, self.verdict, self.bound_use, self.metrics,
                                    excess, self.judged, mae_excess)
    not_applicable: str = ""  # why the renderer under test cannot be judged on this scene
    diagnosis: list[dict[str, Any]] = field(default_factory=list)  # most likely first

    @property
    def passed(self) -> bool:
        return self.verdict.passed and not self.not_applicable

    @property
    def status(self) -> str:
        """"pass", "fail", "too_noisy" (a stochastic reference could not decide) or
        "not_applicable" (the renderer under test lacks a feature the scene needs)."""
        return "not_applicable" if self.not_applicable else self.verdict.status

    @property
    def cached(self) -> bool:
        return bool(self.passes) and all(p.cached for p in self.passes.values())




def reference_spp(spec: PassSpec, settings: RunSettings) -> int | None:
    """The spp override a pass is requested with (``--reference-spp`` applies to the stochastic
    passes only, so that it does not change the cache keys of deterministic ones)."""
    return settings.reference_spp if spec.info.stochastic else None


def reference_requests(scene: Scene, settings: RunSettings) -> list[tuple[PassSpec, int | None]]:
    """Every reference pass ``run_scene`` asks for, with its spp override (``validate refs``
    builds exactly these)."""
    specs = [COVERAGE, *model_passes(scene),
             *(deviation_passes(scene) if settings.deviations else [])]
    return [(spec, reference_spp(spec, settings)) for spec in specs]


def guarded_baselines(scene: Scene) -> tuple[str, ...]:
    """The environment passes whose lat-long baseline must meet the exact rel_mae bound. Not
    the reflection of a normal- or bump-mapped mirror: the two renderers' float32 uv, read
    through the map's steep texel-to-texel normal changes, tilt their reflection directions
    apart by up to ~2e-4 rad (median 5e-7; env_normalmap_mirror, validate.judge.lookups), more
    than the lookups themselves ever differ. Its baseline is reported, not judged."""
    perturbed = any(scene.material_of(o).has_reflection
                    and (scene.material_of(o).normal_map or scene.material_of(o).bump_map)
                    for o in scene.objects)
    return ("background",) if perturbed else ("reflection", "background")


def run_scene(scene: Scene, settings: RunSettings | None = None,
              references: ReferenceSource | None = None) -> SceneResult:
    """Render, compare and judge one scene. Errors inside become a failed result, except those
    of the renderer under test itself (a user shader that does not compile, an external
    command that fails): they end the run (``UserShaderError``, ``ExternalRendererError``)."""
    settings = settings or RunSettings()
    references = references or DirectReferences(settings.variant)
    tol = compare.scene_tolerance(scene)
    result = SceneResult(scene=scene, verdict=compare.Verdict(), tolerance=tol)
    result.not_applicable = settings.test_renderer().not_applicable(scene)
    if result.not_applicable:
        return result
    try:
        _run(scene, settings, references, result)
        if settings.diagnose and result.verdict.reasons and result.passes:
            from validate.judge.diagnosis import diagnose

            result.diagnosis = diagnose(scene, result.passes, result.interior,
                                        result.tolerance,
                                        within=_passes_within_budget(scene, result),
                                        failing=_passes_beyond_model(result))
    except NotApplicableError as err:
        result.not_applicable = str(err)
    except (UserShaderError, ExternalRendererError):
        raise
    except ValidateError as err:
        result.error = str(err)
        result.verdict.fail(f"error: {err}")
    except Exception as err:  # a bug or a library failure: report it, keep the run going
        result.error = f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=6)}"
        result.verdict.fail(f"internal error: {type(err).__name__}: {err}")
    return result


def _run(scene: Scene, settings: RunSettings, references: ReferenceSource,
         result: SceneResult) -> None:
    renderer = settings.test_renderer()
    full = renderer.full_frame(scene, settings.timing_frames, settings.warmup_frames)
    result.raster = full
    masks = coverage_masks(scene, full, references, result.mask_counts)
    interior = masks.interior
    result.interior = interior
    nan_replaced = full.meta.get("nan_replaced_samples", 0)
    nan_replaced = nan_replaced if isinstance(nan_replaced, int) else 0
    if nan_replaced:
        result.verdict.fail(f"raster: {nan_replaced} samples produced NaN (replaced by 0 and "
                            "flagged): a bug in rt_shading")
    if result.mask_counts.get("saturated"):
        limit = "65504 (half float)" if scene.render.framebuffer == "f16" else "float32 max"
        result.verdict.fail(f"raster: {result.mask_counts['saturated']} pixels exceed the "
                            f"framebuffer's largest value {limit} and were clamped")
    detect_bias = scene.expect.detect_bias
    noise_total = np.zeros_like(full.rgb, dtype=np.float64)
    sd_total = np.zeros_like(noise_total)  # sum of standard deviations of the stochastic passes
    stochastic: list[ReferenceImage] = []
    summed = model_sum(scene, references, lambda spec: reference_spp(spec, settings))
    for spec, ref, cached in summed.passes:
        raster_pass = renderer.pass_image(scene, spec)
        check = None
        if ref.stochastic:
            # judged where the pixel area is one surface (see the deviations below)
            check = compare.noise_check(spec.name, raster_pass, ref, erode(interior),
                                        result.tolerance, detect_bias,
                                        remedy=noise_remedy(spec))
            stochastic.append(ref)
            if ref.variance is not None:
                sd_total += np.sqrt(ref.variance)
            if ref.noise_sample is not None:
                noise_total += ref.noise_sample
        result.passes[spec.name] = PassResult(
            spec, m.compute(raster_pass, ref.rgb, pass_mask(spec, full, interior)), ref, cached,
            raster_pass, check)
    ref_time = summed.seconds
    render_time = summed.render_seconds
    result.reference_meta = summed.meta
    reference = summed.rgb
    result.reference_rgb = reference
    result.metrics = m.compute(full.rgb, reference, interior)
    edges = ~interior & ~full.background
    result.silhouette = m.compute(full.rgb, reference, edges)
    displacement = _displacement(scene, full)
    budget = _pixel_budget(scene, reference, interior, displacement)
    result.max_rel_excess, _ = compare.excess_error(full.rgb, reference, interior, budget)
    if not stochastic:
        _judge_amplified(scene, full.rgb, reference, interior, budget, result)
        nothing = ("" if result.mask_counts.get("covered", 1) else
                   " (nothing in view: no object covers any pixel, the camera sees only the "
                   "background)")
        compare.check_metrics("interior", result.metrics, result.tolerance, result.verdict,
                              result.max_rel_excess, result.rel_mae_excess,
                              amplifiers=result.amplifiers, empty_why=nothing)
        _judge_edges(scene, full.rgb, reference, masks, displacement, result)
        _judge_model(scene, full, reference, interior, budget, displacement, result)
    else:
        # a stochastic reference samples the pixel area, not the k x k grid: no sub-pixel bound
        result.mask_counts["edges_stochastic_reference"] = result.mask_counts["judged_edges"]
        result.mask_counts["judged_edges"] = 0
    result.judged = bounds.judged_fraction(scene, result.mask_counts)
    if not result.judged.ok:
        result.verdict.fail(result.judged.reason() + _flag_sources(scene, full))
    if stochastic:
        # A noisy sum of passes: the noise-aware verdict replaces the fixed thresholds. The
        # passes share a seed, so their errors may be correlated: the standard deviation of
        # the sum is bounded by the sum of the standard deviations (Cauchy-Schwarz).
        if result.metrics.nonfinite:
            compare.check_metrics("interior", result.metrics, result.tolerance, result.verdict)
        whole = ReferenceImage(
            rgb=reference, variance=(sd_total**2).astype(np.float32), time_s=0.0,
            spp=min(r.spp for r in stochastic), seed=stochastic[0].seed, stochastic=True,
            noise_sample=(noise_total.astype(np.float32)
                          if all(r.noise_sample is not None for r in stochastic) else None))
        if any(r.variance is None for r in stochastic):
            whole.variance = None
        # a stochastic pass samples the whole pixel area: judge it where that is one surface
        result.noise = compare.noise_check(
            "interior", full.rgb, whole, erode(interior), result.tolerance, detect_bias,
            remedy=" and ".join(dict.fromkeys(noise_remedy(s) for s, r, _ in summed.passes
                                              if r.stochastic)) or SPP_REMEDY)
        if result.tolerance is None:
            compare.check_metrics("interior", result.metrics, None, result.verdict)
        else:
            result.verdict.record(result.noise)
    if "background" in result.passes and background_mask(full).any():
        # The background is part of the raster's image: the same bounds apply to it
        result.background = m.compute(full.rgb, reference, background_mask(full))
        compare.check_metrics("background", result.background,
                              compare.background_tolerance(scene), result.verdict)
    if scene.environment is not None:
        from validate.judge.lookups import environment_diagnostics

        result.environment = environment_diagnostics(scene, full, result.passes, interior)
        for name in guarded_baselines(scene):
            baseline = result.environment.get(name, {}).get("latlong_baseline")
            # The baseline does Mitsuba's lookups: apart from float32 it is exact, so the exact
            # scenes' rel_mae bound holds (max_rel does not: validate.judge.lookups, texel steps)
            if baseline is not None and not baseline["rel_mae"] <= compare.EXACT_REL_MAE:
                result.verdict.fail(
                    f"{name}: the lat-long baseline differs from Mitsuba by rel_mae "
                    f"{baseline['rel_mae']:.3g} > {compare.EXACT_REL_MAE:g}: a convention "
                    "mismatch between the lookups (orientation, texel centres, scale)")

    if settings.deviations:
        for spec in deviation_passes(scene):
            assert spec.model_pass is not None
            real, cached = references.get(scene, spec, spp=reference_spp(spec, settings))
            ref_time += 0.0 if cached else real.time_s
            render_time += real.time_s
            expectation = getattr(scene.expect, str(spec.info.expectation))
            model = result.passes[spec.model_pass].reference.rgb
            # A stochastic pass samples the whole pixel area, not the k x k grid: compare it
            # only where the pixel and its neighbours are interior (the area is one surface).
            mask = erode(interior) if real.stochastic else interior
            dev = compare.deviation(spec.name, spec.model_pass, model, real.rgb, mask,
                                    expectation, result.tolerance, reference=real,
                                    detect_bias=detect_bias, remedy=noise_remedy(spec))
            result.deviations[spec.name] = dev
            result.deviation_images[spec.name] = real.rgb
            if dev.status == "fail":
                result.verdict.fail(dev.reason)
            elif dev.status == "too_noisy":
                result.verdict.undecided(dev.reason)
    result.reference_s = ref_time
    result.reference_render_s = render_time


def _displacement(scene: Scene, raster: Any) -> float:
    """How far a sample may move by float32 (``tolerances.sample_displacement_px``), with the
    raster's sub-pixel precision where its meta states it."""
    bits = str(raster.meta.get("subpixel_bits", ""))
    return compare.sample_displacement_px(scene, int(bits) if bits.isdigit() else None)


def _pixel_budget(scene: Scene, reference: np.ndarray, mask: np.ndarray,
                  displacement: float) -> np.ndarray:
    """Each pixel's float32 budget: the image-space budget and the colour buffer's rounding."""
    return (compare.float32_budget(scene, reference, mask, displacement)
            + compare.framebuffer_budget(scene, reference))


def _scene_amplifiers(scene: Scene, result: SceneResult) -> list[tuple[str, np.ndarray]]:
    """(name, absolute budget) of the scene's amplifiers that the model draws: soft spot ramps
    and exact map lookups; drawn once per scene (it renders the frame a few times more)."""
    if result.drawn_amplifiers is None:
        result.drawn_amplifiers = [
            (name, b) for name, b in (("spot ramps", spot_ramps.ramp_budget(scene)),
                                      ("map lookups", texture_budget.lookup_budget(scene)))
            if b is not None]
    return result.drawn_amplifiers


def _judge_amplified(scene: Scene, test: np.ndarray, reference: np.ndarray,
                     interior: np.ndarray, budget: np.ndarray, result: SceneResult) -> None:
    """Where a metric breaks its bound, judge it beyond the float32 error that the scene's
    amplifiers may add: a narrow spot ramp (``validate.judge.spot_ramps``), exact lookups
    of a detailed map (``validate.judge.texture_budget``), each pixel's share drawn by the
    model, and, where the radiance lies near float32's smallest normal numbers, their flush to
    zero (``tolerances.underflow_budget``). rel_mae's fixed bound and the image-space budget
    assume unamplified round-off. Only computed then (it draws the frame a few times more): a
    scene within its bounds is judged as it is."""
    tol = result.tolerance
    metrics = result.metrics
    if tol is None or metrics is None or not metrics.pixels:
        return
    mae_over = not metrics.rel_mae <= tol.rel_mae
    max_over = not (metrics.max_rel <= tol.max_rel
                    or (result.max_rel_excess is not None
                        and result.max_rel_excess <= tol.max_rel))
    if not (mae_over or max_over):
        return
    underflow = (np.full(reference.shape, compare.underflow_budget(scene))
                 if compare.underflow_matters(scene, reference, interior) else None)
    drawn = _scene_amplifiers(scene, result) + (
        [("subnormal values", underflow)] if underflow is not None else [])
    if not drawn:
        return
    result.amplifiers = tuple(name for name, _ in drawn)
    parts = [b for _, b in drawn]
    amplified = np.sum(parts, axis=0)
    result.rel_mae_excess = compare.mean_excess(test, reference, interior, amplified)
    result.max_rel_excess, _ = compare.excess_error(test, reference, interior,
                                                    budget + amplified)


def _passes_beyond_model(result: SceneResult) -> set[str]:
    """The model passes to diagnose because the scene's error model failed (``_judge_model``)
    where their own metrics stay within the scene's stated bounds: the passes whose max_rel
    exceeds the model's limit (the exact scenes' max_rel). A scene whose `[expect]` bounds are
    loose is failed by the per-pixel model alone (a rotated or mirrored cube map, say), and
    its diagnosis must still look for the bug."""
    model = result.model or {}
    if not any(isinstance(model.get(region), dict) and model[region].get("failed")
               for region in ("interior", "background")):
        return set()
    limit = float(model.get("max_rel", 0.0))
    return {name for name, p in result.passes.items()
            if not p.reference.stochastic and not p.metrics.max_rel <= limit}


def _passes_within_budget(scene: Scene, result: SceneResult) -> set[str]:
    """The model passes whose raw metrics break the scene's bounds but whose error beyond
    their float32 budget, and the scene's amplifiers' (spot ramps, map lookups), does not: as
    the scene's own metrics are judged. The diagnosis leaves them out: a spot pass within its
    ramp's budget, beside a failing point-light pass, was fitted with a wrong exponent."""
    tol = result.tolerance
    if tol is None or result.interior is None or result.raster is None:
        return set()
    over = {name: p for name, p in result.passes.items()
            if not p.reference.stochastic and not p.metrics.nonfinite
            and not (p.metrics.rel_mae <= tol.rel_mae and p.metrics.max_rel <= tol.max_rel)}
    if not over:
        return set()
    displacement = _displacement(scene, result.raster)
    parts = [b for _, b in _scene_amplifiers(scene, result)]
    amplified = np.sum(parts, axis=0) if parts else 0.0
    within = set()
    for name, p in over.items():
        mask = pass_mask(p.spec, result.raster, result.interior)
        ref = p.reference.rgb
        budget = _pixel_budget(scene, ref, mask, displacement)
        beyond_max, _ = compare.excess_error(p.raster_rgb, ref, mask, budget + amplified)
        beyond_mae = (compare.mean_excess(p.raster_rgb, ref, mask, amplified) if parts
                      else p.metrics.rel_mae)
        if beyond_max <= tol.max_rel and beyond_mae <= tol.rel_mae:
            within.add(name)
    return within


def _flag_sources(scene: Scene, full: Any) -> str:
    """Which delta light's pass flags the pixels left unjudged near a discontinuity (for the
    judged-fraction failure): each light drawn alone by rt_shading's model, which sets the
    flags for every renderer under test. A light whose n.l = 0 cut or spot edge crosses the
    whole surface (a light in its plane, a directional light along it) flags nearly all; the
    n.v = 0 band is in every pass alike. "" when no such flags were counted."""
    flagged = np.asarray(getattr(full, "flagged", np.zeros((0, 0), bool)), bool)
    total = int(np.count_nonzero(flagged))
    lights = [s for s in model_passes(scene) if s.kind == "delta"]
    if total == 0 or len(lights) == 0:
        return ""
    import rt_shading
    from rt_shading.passes import raster_options_for

    # the flags no light sets: grazing views (|n.v| < GRAZING_COS), the n.v = 0 cut, texel and
    # triangle-frame edges of the maps; a light's own pass repeats them, so they are named apart
    from rt_shading.renderer import RenderOptions

    bare = rt_shading.render(scene, RenderOptions(lights=(), ambient=False, reflection=False,
                                                  background=False)).flagged
    common = (f"{int(np.count_nonzero(bare & flagged))} flagged without any light (grazing "
              "views |n.v| < 0.05, the n.v = 0 cut, map texel and triangle edges); "
              if bare.shape == flagged.shape and np.any(bare & flagged) else "")
    counts = []
    for spec in lights:
        own = rt_shading.render(scene, raster_options_for(spec)).flagged
        if own.shape == flagged.shape:
            light = scene.lights[spec.light_index] if spec.light_index is not None else None
            kind = f" ({light.type})" if light is not None else ""
            counts.append(f"{spec.name}{kind} {int(np.count_nonzero(own & flagged))}")
    return (f"; of the {total} pixels near a discontinuity, {common}each light's own pass "
            f"flags: {', '.join(counts)}") if counts else ""


def _judge_edges(scene: Scene, test: np.ndarray, reference: np.ndarray, masks: Any,
                 displacement: float, result: SceneResult) -> None:
    """Judge the edge pixels against the coverage-weighted reference: what is left beyond
    their sub-pixel bound (``validate.judge.bounds.edge_budget``) must be within max_rel."""
    budget = (bounds.edge_budget(scene, reference, displacement)
              + compare.framebuffer_budget(scene, reference) + compare.underflow_budget(scene))
    result.edges = bounds.check_edges(test, reference, masks.edges, masks.interior, budget)
    tol = result.tolerance
    if tol is None and result.edges.pixels:
        # an approximate scene without bounds (failed by check_metrics): expect.max_rel will
        # bound the edge pixels too, so say what they measure beside the interior's numbers
        result.verdict.fail(
            f"edges: {result.edges.pixels} edge pixels, max_rel {result.edges.max_rel_excess:.3g} "
            f"beyond the sub-pixel bound at pixel {result.edges.pixel} (expect.max_rel bounds "
            "it too)")
    if tol is not None and result.edges.pixels and not result.edges.max_rel_excess <= tol.max_rel:
        result.verdict.fail(
            f"edges: {result.edges.pixels} edge pixels, max_rel {result.edges.max_rel_excess:.3g} "
            f"beyond the sub-pixel bound > {tol.max_rel:.3g} at pixel {result.edges.pixel}")


def _judge_model(scene: Scene, full: Any, reference: np.ndarray, interior: np.ndarray,
                 budget: np.ndarray, displacement: float, result: SceneResult) -> None:
    """Where the scene's approximation has an error model (``validate.judge.models``), every
    interior and background pixel must lie within the model's bound plus its float32 budget,
    to the exact scenes' max_rel: a per-pixel check beside the scene's stated bounds."""
    from validate.judge.models import error_model
    from validate.scene.classes import exact_bounds

    model = error_model(scene)
    if model is None:
        return
    limit = exact_bounds(scene).max_rel
    record: dict[str, Any] = {"name": model.name, "why": model.why, "max_rel": limit}
    _, peak = m.relative_error(full.rgb, reference, interior)
    denominator = np.maximum(np.abs(reference.astype(np.float64)), m.TAU * peak)
    regions = [("interior", interior, budget)]
    bg = background_mask(full)
    if bg.any():
        regions.append(("background", bg, compare.float32_budget(scene, reference, bg,
                                                                   displacement)))
    for name, mask, base in regions:
        excess, pixel = compare.excess_error(full.rgb, reference, mask, base + model.bound)
        err = np.abs(full.rgb.astype(np.float64) - reference)
        # a black reference and a zero bound (environment.scale = 0) are a relative bound of 0
        relative = np.divide(model.bound, denominator, out=np.zeros_like(model.bound),
                             where=denominator > 0)
        record[name] = {
            "max_rel_excess": excess, "pixel": list(pixel) if pixel else None,
            # the model's mean relative bound, and the share of it the error uses
            "rel_mae_bound": float(relative[mask].mean()),
            "use": float(err[mask].sum() / max(float((model.bound + base)[mask].sum()), 1e-300)),
            "failed": not excess <= limit,
        }
        if not excess <= limit:
            result.verdict.fail(f"{name}: max_rel {excess:.3g} beyond the {model.name} model's "
                                f"bound > {limit:.3g} at pixel {pixel} ({model.why})")
    result.model = record


def run_scenes(scenes: Sequence[Scene], settings: RunSettings | None = None,
               references: ReferenceSource | None = None,
               progress: Callable[[Scene, int], None] | None = None) -> list[SceneResult]:
    settings = settings or RunSettings()
    references = references or DirectReferences(settings.variant)
    out = []
    for i, scene in enumerate(scenes):
        if progress:
            progress(scene, i)
        start = time.perf_counter()
        r = run_scene(scene, settings, references)
        r.reference_meta.setdefault("wall_s", time.perf_counter() - start)
        out.append(r)
    return out


def noise_remedy(spec: PassSpec) -> str:
    """What raises a stochastic pass's sample count: ``[reference] spp`` for the passes sampled
    with the independent sampler (ambient occlusion), ``[reference] supersample`` for the others,
    which are stochastic only through supersampling (the adapter's ``stratified_sampler``: their
    (ssaa * supersample)^2 jittered strata do not depend on spp)."""
    return SPP_REMEDY if spec.info.stochastic else SUPERSAMPLE_REMEDY


# -- the run's verdict ------------------------------------------------------------------------
# Exit status of ``validate run`` per verdict (the CLI exits with it; results.json records both)
RUN_EXIT_CODES = {"pass": 0, "fail": 1, "regressed": 1, "error": 2, "too_noisy": 3}


def run_verdict(results: Sequence[SceneResult], regressed: int = 0,
                sweeps_failed: int = 0, scene_errors: int = 0) -> tuple[str, int]:
    """(verdict, exit status) of a run: "error" when a scene could not be rendered or judged (an
    exception inside, reported in its result) or a scene file did not load (``--keep-going``),
    else "fail" when a scene failed or a sweep could not run, else "regressed" when a scene
    regressed against the baseline, else "too_noisy" when a stochastic reference could not
    decide, else "pass"."""
    if scene_errors or any(r.error for r in results):
        verdict = "error"
    elif any(r.status == "fail" for r in results) or sweeps_failed:
        verdict = "fail"
    elif regressed:
        verdict = "regressed"
    elif any(r.status == "too_noisy" for r in results):
        verdict = "too_noisy"
    else:
        verdict = "pass"
    return verdict, RUN_EXIT_CODES[verdict]
