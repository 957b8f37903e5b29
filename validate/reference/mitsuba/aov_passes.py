"""The one-launch reference passes (``validate.reference.mitsuba.adapter.render_passes``):
several deterministic passes of a scene in ONE Mitsuba launch, each written to its own AOV.

Imported once a variant is active (its classes subclass that variant's ``mi.BSDF``).

``render_launch(scene, specs)`` builds one Mitsuba scene holding every emitter and, on each
object, an ``rt_select`` BSDF whose slots are the BSDFs the passes give that object (the model's,
the ambient one, the mirror); the ``rt_passes`` integrator traces each camera ray once and
evaluates every pass from that one intersection, writing pass 0 to the film's R, G, B and pass j
to its AOV channels ``pass{j}.R/G/B``. Each pass reproduces, operation for operation,
what its own launch computes (``validate.reference.mitsuba.adapter.scene_dict``):

- ``delta`` (``light[i]``) and ``ambient``, ``reflection``: ``rt_unshadowed`` restricted to
  that pass's one emitter;
- ``shadow[i]``: Mitsuba's ``direct`` with emitter_samples 1 and bsdf_samples 0 for a scene
  whose only emitter is light i (one emitter: the selection weight and pdf are 1);
- ``background``: ``path`` with max_depth 1 (the environment where the camera ray misses);
- ``parallax``: ``path`` with PARALLAX_MAX_DEPTH, rr_depth = max_depth and hidden emitters,
  over all-delta BSDFs (so there is no emitter sampling and no Russian roulette).

Why the result is the same image: every pass's camera rays are the same (the same stratified,
unjittered sampler and seed give the same pixel positions), the intersection is the same
function of the same ray and geometry, and the passes' values do not depend on the sampler's
later dimensions (delta lights and delta BSDFs ignore their samples; the ambient pass's one
cosine sample has weight ka and looks up a constant emitter). AOV channels are accumulated and
normalised by the film exactly as its RGB channels are, in the same order when the film's
channel count is a power of two of at most 16 (``padding``, MAX_PASSES_PER_LAUNCH).
tests/test_aov_passes.py checks the images against separate launches;
benchmarks/reference_launches.py compares them over every scene (bit-identical where measured).

What is not batched (``adapter.batchable``): stochastic passes (ambient occlusion, and any pass
of a supersampled scene: they keep their two-halves variance estimate), the coverage pass
(another film size and integrator), passes with an spp override, and scalar variants.
"""

from __future__ import annotations

import time
from typing import Any

import drjit as dr
import mitsuba as mi
import numpy as np

from validate.errors import MitsubaError
from validate.reference.mitsuba import adapter, variants
from validate.scene import shapes
from validate.scene.lights import LIGHT_TYPES
from validate.scene.model import Scene
from validate.scene.passes import PassSpec

# The BSDF slots of ``rt_select``, chosen through ``BSDFContext.component``
MODEL, AMBIENT, MIRROR = 0, 1, 2
# What each pass kind's own launch uses, for the provenance
REPRODUCES = {"delta": "rt_unshadowed", "ambient": "rt_unshadowed",
              "reflection": "rt_unshadowed", "shadow": "direct", "background": "path",
              "parallax": "path"}
_ALL_COMPONENTS = 0xFFFFFFFF  # BSDFContext's "every component"


def _context(slot: int | None = None) -> Any:
    ctx = mi.BSDFContext()
    if slot is not None:
        ctx.component = slot
    return ctx


class RtSelect(mi.BSDF):
    """Holds one BSDF per slot (properties ``slot<k>``) and forwards each call to the one whose
    index is the context's ``component``, with a default context: the nested BSDF sees exactly
    what it would as the shape's only BSDF. Only ``rt_passes`` sets the component."""

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        self.slots: dict[int, Any] = {}
        for name in props.keys():
            if not name.startswith("slot"):
                raise MitsubaError(f"rt_select: unexpected property {name!r}")
            self.slots[int(name[4:])] = props.get(name)
        flags = 0
        for bsdf in self.slots.values():
            flags |= int(bsdf.flags())
        self.m_flags = flags
        self.m_components = [flags]

    def _pick(self, ctx: Any) -> tuple[Any, Any]:
        """The slot's BSDF and the default context. A call with another component comes from a
        render of ANOTHER scene while this one is alive: Dr.Jit traces a virtual call for every
        live instance of the variant, not only for those the scene holds. Its result is never
        used (no sample points at this BSDF), but it must trace: it gets the first slot."""
        bsdf = self.slots.get(int(ctx.component))
        if bsdf is None:
            bsdf = self.slots[min(self.slots)]
        return bsdf, _context()

    def eval(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        bsdf, ctx = self._pick(ctx)
        return bsdf.eval(ctx, si, wo, active)

    def pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        bsdf, ctx = self._pick(ctx)
        return bsdf.pdf(ctx, si, wo, active)

    def eval_pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        bsdf, ctx = self._pick(ctx)
        return bsdf.eval_pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):  # type: ignore[no-untyped-def]
        bsdf, ctx = self._pick(ctx)
        return bsdf.sample(ctx, si, sample1, sample2, active)

    def to_string(self) -> str:
        return f"RtSelect[slots={sorted(self.slots)}]"


MAX_PASSES_PER_LAUNCH = 5  # 3 + 3 * 4 AOVs + the weight: 16 channels (see ``padding``)
FILM_BASE_CHANNELS = 4  # R, G, B and the weight (hdrfilm without alpha)


def padding(aovs: int) -> int:
    """Unused AOV channels that make the film's channel count a power of two. The film
    accumulates a pixel's samples with Dr.Jit's packet scatter-add of that many channels: with
    a power of two (as without AOVs: R, G, B, W) the samples are summed in the same order as a
    pass's own launch sums them, with another count in another order (1-ulp differences,
    measured); so with 32 channels or more at 256 x 256 (not at 128 x 128), whence
    MAX_PASSES_PER_LAUNCH."""
    channels = FILM_BASE_CHANNELS + aovs
    return (1 << (channels - 1).bit_length()) - channels


def _mis_weight(pdf_a: Any, pdf_b: Any) -> Any:
    """path.cpp's mis_weight (power heuristic), operation for operation."""
    pdf_a = pdf_a * pdf_a
    pdf_b = pdf_b * pdf_b
    w = pdf_a / (pdf_a + pdf_b)
    return dr.select(dr.isfinite(w), w, 0.0)


class RtPasses(mi.SamplingIntegrator):
    """Every pass of ``passes`` (a list of (kind, emitter)) from one camera ray, pass j in the
    AOV channels ``pass{j}.R/G/B`` (see the module docstring for what each kind reproduces)."""

    def __init__(self, props: mi.Properties) -> None:
        mi.SamplingIntegrator.__init__(self, props)
        self.passes: list[tuple[str, Any]] = []

    def aov_names(self):  # type: ignore[no-untyped-def]
        names = [f"pass{j}.{c}" for j in range(1, len(self.passes)) for c in "RGB"]
        return names + [f"pad{j}" for j in range(padding(len(names)))]

    def sample(self, scene, sampler, ray, medium=None, active=True):  # type: ignore[no-untyped-def]
        active = mi.Bool(active)
        si = scene.ray_intersect(ray, active)
        valid = active & si.is_valid()
        bsdf = si.bsdf(ray)
        values = [getattr(self, f"_{kind}")(scene, sampler, ray, si, valid, bsdf, emitter,
                                            active) for kind, emitter in self.passes]
        aovs = [v[c] for v in values[1:] for c in range(3)]
        return values[0], valid, aovs + [mi.Float(0.0)] * padding(len(aovs))

    # -- rt_unshadowed, one emitter ----------------------------------------------------
    def _delta(self, scene, sampler, ray, si, valid, bsdf, emitter, active):  # type: ignore[no-untyped-def]
        ds, value = emitter.sample_direction(si, sampler.next_2d(valid), valid)
        wo = si.to_local(ds.d)
        result = mi.Spectrum(0.0)
        result += dr.select(valid, bsdf.eval(_context(MODEL), si, wo, valid) * value, 0.0)
        return result

    def _environment_like(self, slot, sampler, si, valid, bsdf, emitter):  # type: ignore[no-untyped-def]
        bs, weight = bsdf.sample(_context(slot), si, sampler.next_1d(valid),
                                 sampler.next_2d(valid), valid)
        hit = dr.zeros(mi.SurfaceInteraction3f)
        hit.wi = -si.to_world(bs.wo)
        ok = valid & (bs.pdf > 0)
        result = mi.Spectrum(0.0)
        result += dr.select(ok, weight * emitter.eval(hit, ok), 0.0)
        return result

    def _ambient(self, scene, sampler, ray, si, valid, bsdf, emitter, active):  # type: ignore[no-untyped-def]
        return self._environment_like(AMBIENT, sampler, si, valid, bsdf, emitter)

    def _reflection(self, scene, sampler, ray, si, valid, bsdf, emitter, active):  # type: ignore[no-untyped-def]
        return self._environment_like(MIRROR, sampler, si, valid, bsdf, emitter)

    # -- direct, one delta emitter, emitter_samples 1, bsdf_samples 0 -------------------
    def _shadow(self, scene, sampler, ray, si, valid, bsdf, emitter, active):  # type: ignore[no-untyped-def]
        # (no environment or area emitter in the pass's own scene: nothing is directly visible;
        # the model BSDFs are all smooth, so every valid hit samples the emitter)
        sample_emitter = valid
        ds, spec = emitter.sample_direction(si, sampler.next_2d(sample_emitter), sample_emitter)
        ok = sample_emitter & (ds.pdf != 0.0)
        occluded = scene.ray_test(si.spawn_ray_to(ds.p), ok)
        spec = dr.select(occluded, 0.0, spec)
        pdf = dr.select(occluded, 0.0, ds.pdf)
        active_e = sample_emitter & (pdf != 0.0)
        wo = si.to_local(ds.d)
        bsdf_val, _ = bsdf.eval_pdf(_context(MODEL), si, wo, active_e)
        result = mi.Spectrum(0.0)
        return dr.select(active_e, result + bsdf_val * spec, result)  # the MIS weight of a delta light: 1

    # -- path ----------------------------------------------------------------------------
    def _background(self, scene, sampler, ray, si, valid, bsdf, emitter, active):  # type: ignore[no-untyped-def]
        prev_si = dr.zeros(mi.Interaction3f)
        ds = mi.DirectionSample3f(scene, si, prev_si)
        em_pdf = scene.pdf_emitter_direction(prev_si, ds, mi.Bool(False))
        mis = _mis_weight(mi.Float(1.0), em_pdf)
        return dr.fma(mi.Spectrum(1.0), ds.emitter.eval(si, active) * mis, mi.Spectrum(0.0))

    def _parallax(self, scene, sampler, ray, si, valid, bsdf, emitter, active):  # type: ignore[no-untyped-def]
        # path.cpp's loop, a symbolic loop as there (one copy of the body in the kernel). Its
        # emitter sampling and Russian roulette are left out: every BSDF is delta only (checked
        # by _check_flags) and rr_depth = max_depth. Delta BSDFs ignore their samples.
        max_depth = adapter.PARALLAX_MAX_DEPTH
        ray = mi.Ray3f(ray)
        state = (ray, scene.ray_intersect_preliminary(ray, coherent=True, active=active),
                 mi.Spectrum(1.0), mi.Spectrum(0.0), mi.Float(1.0), mi.UInt32(0),
                 mi.Bool(False),  # valid_ray: hide_emitters hides the camera ray's environment
                 dr.zeros(mi.Interaction3f), mi.Float(1.0), mi.Bool(True), mi.Bool(active))

        def body(ray, pi, throughput, result, eta, depth, valid_ray, prev_si, prev_pdf,  # type: ignore[no-untyped-def]
                 prev_delta, act):
            si = pi.compute_surface_interaction(ray, mi.RayFlags.All)
            ds = mi.DirectionSample3f(scene, si, prev_si)
            em_pdf = scene.pdf_emitter_direction(prev_si, ds, ~prev_delta)
            mis = _mis_weight(prev_pdf, em_pdf)
            result = dr.fma(throughput, ds.emitter.eval(si, prev_pdf > 0) * mis, result)
            active_next = (depth + 1 < max_depth) & si.is_valid()
            bs, weight = si.bsdf(mi.RayDifferential3f(ray)).sample(
                _context(MIRROR), si, mi.Float(0.5), mi.Point2f(0.5))
            ray = si.spawn_ray(si.to_world(bs.wo))
            throughput = throughput * weight
            eta = eta * bs.eta
            valid_ray |= si.is_valid() & ~mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null)
            prev_si = mi.Interaction3f(si)
            prev_pdf = bs.pdf
            prev_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            depth = dr.select(si.is_valid(), depth + 1, depth)
            act = active_next & (dr.max(throughput) != 0.0)
            pi = scene.ray_intersect_preliminary(ray, coherent=False, active=act)
            return (ray, pi, throughput, result, eta, depth, valid_ray, prev_si, prev_pdf,
                    prev_delta, act)

        state = dr.while_loop(state, lambda *s: s[-1], body)
        return dr.select(state[6], state[3], 0.0)


_registered: set[str] = set()


def register() -> None:
    variant = mi.variant()
    if variant in _registered:
        return
    mi.register_bsdf("rt_select", lambda props: RtSelect(props))
    _registered.add(variant)


def build(scene: Scene, specs: list[PassSpec]) -> tuple[dict[str, Any], RtPasses]:
    """(Mitsuba scene dict, integrator) rendering ``specs`` in one launch (camera-relative, as
    ``adapter.scene_dict``)."""
    scene = shapes.camera_relative(scene)
    kinds = {s.kind for s in specs}
    d: dict[str, Any] = {"type": "scene",
                         "sensor": adapter.sensor_dict(scene, adapter.stratified_sampler(scene))}
    lights: dict[int, Any] = {}
    for s in specs:
        if s.kind in ("delta", "shadow"):
            assert s.light_index is not None
            light = scene.lights[s.light_index]
            if not LIGHT_TYPES[light.type].delta:
                raise MitsubaError(f"{scene.file}: pass {s.name}: not a delta light")
            if s.light_index not in lights:
                lights[s.light_index] = mi.load_dict(adapter.emitter_dict(light))
                d[f"light_{s.light_index}"] = lights[s.light_index]
    env = None
    if kinds & {"reflection", "background", "parallax"}:
        if scene.environment is None:
            raise MitsubaError(f"{scene.file}: passes {sorted(kinds)} need an environment")
        env = mi.load_dict(adapter.envmap_dict(scene.environment))
        d["environment"] = env
    constant = None
    if "ambient" in kinds:  # (held by the integrator: a scene takes one environment emitter)
        constant = mi.load_dict({"type": "constant",
                                 "radiance": adapter._rgb(scene.ambient_radiance)})
    for obj in scene.objects:
        material = scene.material_of(obj)
        slots: dict[str, Any] = {}
        if kinds & {"delta", "shadow"}:
            slots[f"slot{MODEL}"] = adapter.model_bsdf(material, obj)
        if "ambient" in kinds:
            slots[f"slot{AMBIENT}"] = adapter.ambient_bsdf(material, obj)
        if kinds & {"reflection", "parallax"}:
            slots[f"slot{MIRROR}"] = adapter.reflection_bsdf(material, obj)
        if not slots:  # background only: what the camera ray hits is black
            slots[f"slot{MODEL}"] = {"type": "diffuse",
                                     "reflectance": adapter._rgb((0.0, 0.0, 0.0))}
        d[f"object_{obj.index}"] = adapter.object_shape(obj, {"type": "rt_select", **slots},
                                                        adapter.refine_length(scene))
    integrator = RtPasses(mi.Properties())
    for s in specs:
        emitter = (lights.get(s.light_index) if s.kind in ("delta", "shadow")  # type: ignore[arg-type]
                   else constant if s.kind == "ambient" else env)
        integrator.passes.append((s.kind, emitter))
    return d, integrator


class NotShareable(MitsubaError):
    """A pass's shortcut does not hold for this scene (``adapter.render_passes`` then renders
    each pass of the launch on its own)."""


def _check_flags(mi_scene: Any, specs: list[PassSpec]) -> None:
    """The passes' shortcuts hold: model BSDFs smooth (direct samples the light), mirror BSDFs
    delta only (path samples no emitter); else ``NotShareable``."""
    kinds = {s.kind for s in specs}
    for shape in mi_scene.shapes():
        sel = shape.bsdf()
        for slot, bsdf in sel.slots.items():
            smooth = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            if slot == MODEL and "shadow" in kinds and not smooth:
                raise NotShareable(f"shadow pass: BSDF {bsdf} is not smooth")
            if slot == MIRROR and "parallax" in kinds and smooth:
                raise NotShareable(f"parallax pass: BSDF {bsdf} is not delta only")


def render_launch(scene: Scene, specs: list[PassSpec], *, variant: str | None = None
                  ) -> dict[str, adapter.ReferenceImage]:
    """Render ``specs`` (all ``batchable``) of ``scene`` in one Mitsuba launch: pass name ->
    image. Each image's ``time_s`` is an equal share of the launch; its meta has the launch's
    whole time and the passes it produced."""
    choice = variants.activate(variant)
    register()
    start = time.perf_counter()
    d, integrator = build(scene, specs)
    try:
        mi_scene = mi.load_dict(d)
        _check_flags(mi_scene, specs)
        image = np.array(mi.render(mi_scene, integrator=integrator, seed=scene.reference.seed,
                                   spp=scene.render.ssaa**2), dtype=np.float32)
    except RuntimeError as err:
        raise MitsubaError(f"{scene.file}: passes {[s.name for s in specs]}: Mitsuba failed: "
                           f"{err}") from None
    elapsed = time.perf_counter() - start
    out = {}
    for j, s in enumerate(specs):  # pass 0 in the film's R, G, B, pass j in AOVs 3j..3j+2
        out[s.name] = adapter.ReferenceImage(
            rgb=np.ascontiguousarray(image[..., 3 * j:3 * j + 3]),
            variance=None, noise_sample=None, time_s=elapsed / len(specs),
            spp=scene.render.ssaa**2, seed=scene.reference.seed, stochastic=False,
            meta={"variant": choice.variant, "llvm_version": choice.llvm_version,
                  "reference_target": choice.target_label, "integrator": "rt_passes",
                  "reproduces": REPRODUCES[s.kind], "sampler": "stratified",
                  "supersample": scene.reference.supersample, "pass": s.name, "variance": None,
                  "launch": {"seconds": elapsed, "passes": [x.name for x in specs],
                             "time_s": "an equal share of the launch"}})
    return out
