"""Mitsuba plugins of the suite, registered for the active variant by ``register()``.

``rt_phong`` (BSDF): DESIGN.md's model exactly. ``eval`` returns f * cos(wo):
    kd/pi * cos_o  +  ks * S * max(r.v, 0)^n        (Phong, r = reflect(-l, n))
                   or ks * S * max(n.h, 0)^n        (Blinn-Phong, h = normalize(l + v))
zero unless cos_i > 0 and cos_o > 0 (cos_i: viewer side wi, cos_o: light side wo, local shading
frame, n = +Z). There is NO cosine on the specular term (the lecture's formula). Sampling is a
mixture of a cosine-weighted diffuse lobe and a cos^n lobe about the mirror direction (Phong)
or about n for the half vector (Blinn-Phong); it is checked with Mitsuba's chi2 test.

``rt_ambient`` (BSDF): a Lambertian whose one sample is the shading normal, for the ambient
pass of normal- and bump-mapped materials (see the class).

``rt_unshadowed`` (integrator): for each camera ray, the sum over EVERY emitter of what the
raster model computes, without visibility tests: delta lights through their own
``sample_direction`` and the BSDF's ``eval``; environment-like emitters (constant, envmap)
through one BSDF sample whose direction is looked up in the emitter (exact for a Lambertian or
a delta BSDF). Deterministic for delta lights, a Lambertian ambient term and mirrors.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

_registered: set[str] = set()


def _luminance(c: mi.ScalarColor3f | tuple[float, float, float]) -> float:
    r, g, b = (float(c[0]), float(c[1]), float(c[2]))
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


class RtPhong(mi.BSDF):
    """Phong / Blinn-Phong BSDF of DESIGN.md (properties: kd (texture), ks, shininess,
    specular_norm, model = "phong" | "blinn-phong", kd_mean (for the sampling mixture))."""

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        self.kd = props.get_texture("kd", 0.5)
        ks = props.get("ks", mi.ScalarColor3f(0.0))
        self.ks = mi.Color3f(ks)
        self.shininess = float(props.get("shininess", 1.0))
        self.specular_norm = float(props.get("specular_norm", 1.0 / math.pi))
        self.blinn = props.get("model", "phong") == "blinn-phong"
        kd_mean = float(props.get("kd_mean", 0.5))
        ks_lum = _luminance(ks)
        total = kd_mean + ks_lum
        self.p_diffuse = kd_mean / total if total > 0 else 1.0
        flags = mi.BSDFFlags.FrontSide
        if kd_mean > 0:
            flags |= mi.BSDFFlags.DiffuseReflection
        if ks_lum > 0 or kd_mean == 0:
            flags |= mi.BSDFFlags.GlossyReflection
        self.m_flags = flags
        self.m_components = [flags]

    # -- the model ---------------------------------------------------------------------
    def _lobe(self, x: mi.Float) -> mi.Float:
        """x^n for x >= 0, with x^0 = 1 (drjit's power(0, 0) would be NaN)."""
        if self.shininess == 0.0:
            return mi.Float(1.0)
        return dr.select(x > 0, dr.power(dr.maximum(x, 1e-38), self.shininess), 0.0)

    def _spec_x(self, wi: mi.Vector3f, wo: mi.Vector3f) -> mi.Float:
        if self.blinn:
            h = dr.normalize(wi + wo)
            return dr.maximum(mi.Frame3f.cos_theta(h), 0.0)
        r = mi.reflect(wo)  # reflect(-l, n) of l = wo about n = +Z: (-x, -y, z)
        return dr.maximum(dr.dot(r, wi), 0.0)

    def eval(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        cos_i = mi.Frame3f.cos_theta(si.wi)
        cos_o = mi.Frame3f.cos_theta(wo)
        active = active & (cos_i > 0) & (cos_o > 0)
        value = self.kd.eval(si, active) * (cos_o * dr.inv_pi)
        value += self.ks * (self.specular_norm * self._lobe(self._spec_x(si.wi, wo)))
        return dr.select(active, value, 0.0)

    # -- sampling ----------------------------------------------------------------------
    def _spec_axis_frame(self, si: mi.SurfaceInteraction3f) -> mi.Frame3f:
        if self.blinn:
            return mi.Frame3f(mi.Vector3f(0, 0, 1))
        return mi.Frame3f(mi.reflect(si.wi))

    def _spec_pdf(self, si: mi.SurfaceInteraction3f, wo: mi.Vector3f) -> mi.Float:
        n = self.shininess
        if self.blinn:
            h = dr.normalize(si.wi + wo)
            cos_h = mi.Frame3f.cos_theta(h)
            pdf_h = (n + 1) * dr.inv_two_pi * dr.power(dr.maximum(cos_h, 1e-38), n)
            return dr.select((cos_h > 0) & (dr.dot(wo, h) > 0),
                             pdf_h / (4.0 * dr.abs(dr.dot(wo, h))), 0.0)
        cos_a = dr.dot(wo, mi.reflect(si.wi))
        return dr.select(cos_a > 0, (n + 1) * dr.inv_two_pi
                         * dr.power(dr.maximum(cos_a, 1e-38), n), 0.0)

    def pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        cos_i = mi.Frame3f.cos_theta(si.wi)
        cos_o = mi.Frame3f.cos_theta(wo)
        active = active & (cos_i > 0) & (cos_o > 0)
        pdf = self.p_diffuse * mi.warp.square_to_cosine_hemisphere_pdf(wo)
        if self.p_diffuse < 1.0:
            pdf += (1.0 - self.p_diffuse) * self._spec_pdf(si, wo)
        return dr.select(active, pdf, 0.0)

    def sample(self, ctx, si, sample1, sample2, active=True):  # type: ignore[no-untyped-def]
        cos_i = mi.Frame3f.cos_theta(si.wi)
        active = active & (cos_i > 0)
        pick_diffuse = sample1 < self.p_diffuse
        wo_d = mi.warp.square_to_cosine_hemisphere(sample2)
        # cos^n lobe about an axis: cos a = u^(1/(n+1))
        cos_a = dr.power(dr.maximum(sample2.x, 1e-38), 1.0 / (self.shininess + 1.0))
        sin_a = dr.safe_sqrt(1.0 - cos_a * cos_a)
        s, c = dr.sincos(dr.two_pi * sample2.y)
        local = mi.Vector3f(sin_a * c, sin_a * s, cos_a)
        axis = self._spec_axis_frame(si).to_world(local)
        # Phong samples wo about the mirror direction; Blinn-Phong samples h and reflects wi
        wo_s = 2.0 * dr.dot(si.wi, axis) * axis - si.wi if self.blinn else axis
        wo = dr.select(pick_diffuse, wo_d, wo_s)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        bs.eta = 1.0
        bs.sampled_component = mi.UInt32(0)
        bs.sampled_type = dr.select(
            pick_diffuse,
            mi.UInt32(+mi.BSDFFlags.DiffuseReflection),
            mi.UInt32(+mi.BSDFFlags.GlossyReflection),
        )
        bs.pdf = self.pdf(ctx, si, wo, active)
        value = self.eval(ctx, si, wo, active)
        ok = active & (bs.pdf > 0)
        return bs, dr.select(ok, value / dr.select(ok, bs.pdf, 1.0), 0.0)

    def eval_pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def traverse(self, callback):  # type: ignore[no-untyped-def]
        callback.put("kd", self.kd, mi.ParamFlags.Differentiable)

    def to_string(self) -> str:
        model = "blinn-phong" if self.blinn else "phong"
        return f"RtPhong[model={model}, shininess={self.shininess}, S={self.specular_norm}]"


class RtAmbient(mi.BSDF):
    """A Lambertian of reflectance ``reflectance`` for the unoccluded ambient pass only: ``sample``
    returns the shading normal with weight rho, the exact hemisphere integral of rho/pi cos
    under a constant emitter. Inside ``normalmap`` / ``bumpmap`` this gives rho * La wherever
    the viewer is above the perturbed normal, where a cosine-sampled direction could fall below
    the unperturbed surface and be rejected by the wrapper. ``eval`` is the plain Lambertian.
    Its sampling is deliberately degenerate (always the normal, weight = eval / pdf there): an
    exact estimator for a CONSTANT emitter only, so it is used in the ambient model pass and
    nowhere else (Mitsuba's chi2 test would rightly reject it as a sampler)."""

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        self.reflectance = props.get_texture("reflectance", 0.5)
        self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
        self.m_components = [self.m_flags]

    def sample(self, ctx, si, sample1, sample2, active=True):  # type: ignore[no-untyped-def]
        active = active & (mi.Frame3f.cos_theta(si.wi) > 0)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = mi.Vector3f(0.0, 0.0, 1.0)
        bs.pdf = dr.select(active, dr.inv_pi, 0.0)  # the cosine pdf at the normal
        bs.eta = 1.0
        bs.sampled_component = mi.UInt32(0)
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
        return bs, dr.select(active, self.reflectance.eval(si, active), 0.0)

    def eval(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        cos_i = mi.Frame3f.cos_theta(si.wi)
        cos_o = mi.Frame3f.cos_theta(wo)
        active = active & (cos_i > 0) & (cos_o > 0)
        return dr.select(active, self.reflectance.eval(si, active) * (cos_o * dr.inv_pi), 0.0)

    def pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        return dr.select(active & (mi.Frame3f.cos_theta(si.wi) > 0),
                         mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

    def eval_pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def traverse(self, callback):  # type: ignore[no-untyped-def]
        callback.put("reflectance", self.reflectance, mi.ParamFlags.Differentiable)

    def to_string(self) -> str:
        return "RtAmbient[]"


class RtBumpMap(mi.BSDF):
    """Mitsuba 3.9's ``bumpmap`` (src/bsdfs/bumpmap.cpp: the same gradient, n' = dp_du' x
    dp_dv' on the si.n side, flip_invalid_normals, the double cutoff; no shadowing function)
    with ONE fix: its tangent s. bumpmap.cpp's frame() expresses n' in the local shading frame
    but orthogonalizes the WORLD-space si.dp_du against it, so where dp_du, read as a local
    vector, is parallel to n' (dp_du along world z on a flat stretch of the map: n' = +Z
    exactly) s = normalize(0) is NaN, every tangential component of wi and wo with it, and a
    nested BSDF that reads them (Phong's reflect, a mirror) returns 0; near that, the frame is
    not orthonormal. Here s is the local dp_du made orthogonal to n'. Properties: ``bsdf``,
    ``height`` (texture), ``scale``, ``flip_invalid_normals`` (default true)."""

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        self.nested = props["bsdf"]
        self.height = props["height"]
        self.scale = float(props.get("scale", 1.0))
        self.flip_invalid = bool(props.get("flip_invalid_normals", True))
        self.m_flags = self.nested.flags()
        self.m_components = [self.nested.flags(i) for i in range(self.nested.component_count())]

    def _perturbed(self, si: mi.SurfaceInteraction3f, active: mi.Bool
                   ) -> mi.SurfaceInteraction3f:
        grad = self.scale * self.height.eval_1_grad(si, active)
        n = si.sh_frame.n
        dp_du = dr.fma(n, grad.x - dr.dot(n, si.dp_du), si.dp_du)
        dp_dv = dr.fma(n, grad.y - dr.dot(n, si.dp_dv), si.dp_dv)
        m = dr.normalize(dr.cross(dp_du, dp_dv))
        m = dr.select(dr.dot(si.n, m) < 0, -m, m)
        m = si.to_local(m)
        if self.flip_invalid:
            flip = mi.Frame3f.cos_theta(si.wi) * dr.dot(si.wi, m) <= 0
            m = dr.select(flip, mi.Vector3f(-m.x, -m.y, m.z), m)
        du_local = si.to_local(si.dp_du)   # the fix: bumpmap.cpp uses the world si.dp_du here
        s = dr.normalize(du_local - m * dr.dot(m, du_local))
        psi = mi.SurfaceInteraction3f(si)
        psi.sh_frame = mi.Frame3f(s, dr.cross(m, s), m)
        psi.wi = psi.to_local(si.wi)
        return psi

    def sample(self, ctx, si, sample1, sample2, active=True):  # type: ignore[no-untyped-def]
        psi = self._perturbed(si, active)
        bs, weight = self.nested.sample(ctx, psi, sample1, sample2, active)
        active = active & dr.any(weight != 0)
        wo = psi.to_world(bs.wo)
        active = active & (mi.Frame3f.cos_theta(bs.wo) * mi.Frame3f.cos_theta(wo) > 0)
        bs.wo = wo
        return bs, dr.select(active, weight, 0.0)

    def _toward(self, si, wo, active):  # type: ignore[no-untyped-def]
        """(perturbed interaction, wo in its frame, active): wo kept only on the same side of
        the unperturbed and the perturbed normal (bumpmap.cpp's double cutoff)."""
        psi = self._perturbed(si, active)
        pwo = psi.to_local(wo)
        return psi, pwo, active & (mi.Frame3f.cos_theta(wo) * mi.Frame3f.cos_theta(pwo) > 0)

    def eval(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        psi, pwo, active = self._toward(si, wo, active)
        return dr.select(active, self.nested.eval(ctx, psi, pwo, active), 0.0)

    def pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        psi, pwo, active = self._toward(si, wo, active)
        return dr.select(active, self.nested.pdf(ctx, psi, pwo, active), 0.0)

    def eval_pdf(self, ctx, si, wo, active=True):  # type: ignore[no-untyped-def]
        psi, pwo, active = self._toward(si, wo, active)
        value, pdf = self.nested.eval_pdf(ctx, psi, pwo, active)
        return dr.select(active, value, 0.0), dr.select(active, pdf, 0.0)

    def traverse(self, callback):  # type: ignore[no-untyped-def]
        callback.put("nested_bsdf", self.nested, mi.ParamFlags.NonDifferentiable)
        callback.put("nested_texture", self.height, mi.ParamFlags.NonDifferentiable)

    def to_string(self) -> str:
        return f"RtBumpMap[scale={self.scale}, nested={self.nested}]"


class RtUnshadowed(mi.SamplingIntegrator):
    """The raster model's light transport: every light, no visibility tests (see module doc)."""

    def __init__(self, props: mi.Properties) -> None:
        mi.SamplingIntegrator.__init__(self, props)

    def sample(self, scene, sampler, ray, medium=None, active=True):  # type: ignore[no-untyped-def]
        si = scene.ray_intersect(ray, active)
        valid = active & si.is_valid()
        if not dr.is_array_v(valid) and not valid:
            # scalar variants: a missed ray has no shape, and si.bsdf() would dereference null
            return mi.Spectrum(0.0), False, []
        bsdf = si.bsdf(ray)
        ctx = mi.BSDFContext()
        result = mi.Spectrum(0.0)
        for emitter in scene.emitters():
            if mi.has_flag(emitter.flags(), mi.EmitterFlags.Delta):
                # Delta light: its own direction and value (I/r^2, spot falloff, E), no shadow ray
                ds, value = emitter.sample_direction(si, sampler.next_2d(valid), valid)
                wo = si.to_local(ds.d)
                result += dr.select(valid, bsdf.eval(ctx, si, wo, valid) * value, 0.0)
            else:
                # Environment-like light: one BSDF sample looked up in the emitter, unoccluded
                bs, weight = bsdf.sample(ctx, si, sampler.next_1d(valid),
                                         sampler.next_2d(valid), valid)
                hit = dr.zeros(mi.SurfaceInteraction3f)
                hit.wi = -si.to_world(bs.wo)
                ok = valid & (bs.pdf > 0)
                result += dr.select(ok, weight * emitter.eval(hit, ok), 0.0)
        return result, valid, []

    def aov_names(self):  # type: ignore[no-untyped-def]
        return []

    def to_string(self) -> str:
        return "RtUnshadowed[]"


class RtLookupDirection(mi.SamplingIntegrator):
    """Diagnostics: the world-space direction each camera sample looks the environment up in,
    as RGB = (x, y, z): the mirror direction (one BSDF sample) where the ray hits a surface and
    the sample is kept (0 where the BSDF rejects it), the ray direction where it misses. The counterpart of the raster's ``environment_lookup =
    "direction"``; with both, direction differences can be told from lookup differences."""

    def __init__(self, props: mi.Properties) -> None:
        mi.SamplingIntegrator.__init__(self, props)

    def sample(self, scene, sampler, ray, medium=None, active=True):  # type: ignore[no-untyped-def]
        si = scene.ray_intersect(ray, active)
        hit = active & si.is_valid()
        if not dr.is_array_v(hit) and not hit:
            # scalar variants: a missed ray has no shape, and si.bsdf() would dereference null
            return mi.Spectrum(ray.d.x, ray.d.y, ray.d.z), active, []
        bsdf = si.bsdf(ray)
        bs, weight = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(hit), sampler.next_2d(hit),
                                 hit)
        # a rejected sample (below the surface, a normal map's double cutoff) has no direction
        kept = hit & (dr.max(weight) > 0)
        d = dr.select(kept, si.to_world(bs.wo), dr.select(hit, mi.Vector3f(0.0), ray.d))
        return mi.Spectrum(d.x, d.y, d.z), active, []

    def aov_names(self):  # type: ignore[no-untyped-def]
        return []

    def to_string(self) -> str:
        return "RtLookupDirection[]"


def register() -> None:
    """Register the plugins for the current variant (idempotent)."""
    variant = mi.variant()
    if variant in _registered:
        return
    mi.register_bsdf("rt_phong", lambda props: RtPhong(props))
    mi.register_bsdf("rt_ambient", lambda props: RtAmbient(props))
    mi.register_bsdf("rt_bumpmap", lambda props: RtBumpMap(props))
    mi.register_integrator("rt_unshadowed", lambda props: RtUnshadowed(props))
    mi.register_integrator("rt_lookup_direction", lambda props: RtLookupDirection(props))
    _registered.add(variant)
