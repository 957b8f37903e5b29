"""The custom Mitsuba BSDF ``rt_phong`` against the GLSL formula at the same directions, and its
sampling against Mitsuba's chi2 test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_shading.programs import shader_source
from tests import oracle

FLOAT32 = oracle.FLOAT32  # derived in tests/oracle.py


def _directions(count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(wi, wo) pairs, unit vectors in the local shading frame (n = +Z), both hemispheres."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(2, count, 3))
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    v[0, :, 2] = np.abs(v[0, :, 2]) * np.where(np.arange(count) % 7 == 0, -1, 1)  # some wi below
    return v[0], v[1]


def _glsl_brdf_cos(wi: np.ndarray, wo: np.ndarray, kd, ks, n: float, model: str,
                   specular_norm: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Evaluate lighting.glsl's brdf_cos(n = +Z, l = wo, v = wi) on the GPU, one texel each."""
    import moderngl

    from rt_shading.context import get_context

    ctx = get_context()
    count = wi.shape[0]
    defines = {"NUM_POINT": 0, "NUM_SPOT": 0, "NUM_DIRECTIONAL": 0, "HAS_AMBIENT": 0,
               "HAS_SPECULAR": 1, "MODEL_BLINN": int(model == "blinn-phong")}
    header = "#version 330 core\n" + "".join(f"#define {k} {v}\n" for k, v in defines.items())
    frag = header + shader_source("lighting.glsl") + """
uniform sampler2D wi_tex;
uniform sampler2D wo_tex;
out vec4 result;
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    vec3 wi = texelFetch(wi_tex, t, 0).xyz;
    vec3 wo = texelFetch(wo_tex, t, 0).xyz;
    // The renderer's caller rule: every term is zero where n.v <= 0
    result = vec4(wi.z > 0.0 ? brdf_cos(vec3(0.0, 0.0, 1.0), wo, wi, kd) : vec3(0.0), 1.0);
}
"""
    vert = "#version 330 core\nin vec2 p; void main() { gl_Position = vec4(p, 0.0, 1.0); }"
    prog = ctx.program(vertex_shader=vert, fragment_shader=frag)
    prog["kd"].value = tuple(kd)
    prog["ks"].value = tuple(ks)
    prog["shininess"].value = n
    prog["specular_norm"].value = specular_norm
    tex = [ctx.texture((count, 1), 3, a.astype(np.float32).tobytes(), dtype="f4") for a in (wi, wo)]
    for unit, (name, t) in enumerate(zip(("wi_tex", "wo_tex"), tex, strict=True)):
        t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        t.use(unit)
        prog[name].value = unit
    target = ctx.texture((count, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    quad = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "p")])
    fbo.use()
    fbo.clear()
    vao.render(moderngl.TRIANGLES)
    out = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(count, 4)[:, :3]
    for obj in (vao, quad, fbo, target, *tex, prog):
        obj.release()
    return out.astype(np.float64)


def _mitsuba_eval(wi: np.ndarray, wo: np.ndarray, props: dict) -> np.ndarray:  # type: ignore[type-arg]
    import mitsuba as mi

    bsdf = mi.load_dict({"type": "rt_phong", **props})
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(wi.T.astype(np.float32))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    value = bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(wo.T.astype(np.float32)))
    return np.array(value).T.astype(np.float64).reshape(-1, 3)


def _numpy_formula(wi, wo, kd, ks, n, model, s) -> np.ndarray:  # type: ignore[no-untyped-def]
    cos_o = wo[:, 2]
    if model == "blinn-phong":
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        x = np.maximum(h[:, 2], 0)
    else:
        r = wo * np.array([-1, -1, 1])
        x = np.maximum(np.einsum("ij,ij->i", r, wi), 0)
    lobe = np.ones_like(x) if n == 0 else np.where(x > 0, x ** n, 0)
    value = np.asarray(kd) / math.pi * cos_o[:, None] + np.asarray(ks) * s * lobe[:, None]
    ok = (wi[:, 2] > 0) & (cos_o > 0)
    return np.where(ok[:, None], value, 0.0)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n", [0.0, 1.0, 10.0, 100.0, 1000.0])
def test_mitsuba_bsdf_equals_glsl_formula(model: str, n: float, gl_context, mitsuba_variant) -> None:  # type: ignore[no-untyped-def]
    wi, wo = _directions(4096, seed=int(n) + len(model))
    kd, ks = (0.6, 0.4, 0.2), (0.3, 0.35, 0.4)
    s = (n + 2) / (2 * math.pi) if model == "phong" else (n + 8) / (8 * math.pi)
    props = {"kd": {"type": "rgb", "value": list(kd)}, "kd_mean": 0.4,
             "ks": __import__("mitsuba").ScalarColor3f(*ks), "shininess": n,
             "specular_norm": s, "model": model}
    glsl = _glsl_brdf_cos(wi, wo, kd, ks, n, model, s)
    mitsuba = _mitsuba_eval(wi, wo, props)
    exact = _numpy_formula(wi, wo, kd, ks, n, model, s)
    # pow() of a float32 cosine loses about n * eps relative; tiny values need an absolute floor
    rtol = max(FLOAT32, n * 2e-7)
    atol = 1e-6 * exact.max()
    np.testing.assert_allclose(glsl, exact, rtol=rtol, atol=atol, err_msg="GLSL vs closed form")
    np.testing.assert_allclose(mitsuba, exact, rtol=rtol, atol=atol,
                               err_msg="Mitsuba rt_phong vs closed form")
    # each side's round-off adds in their difference
    np.testing.assert_allclose(mitsuba, glsl, rtol=2 * rtol, atol=2 * atol,
                               err_msg="Mitsuba rt_phong vs GLSL")
    # the masks agree exactly: zero below either horizon in both
    assert np.array_equal(glsl.sum(axis=1) == 0, mitsuba.sum(axis=1) == 0)


@pytest.mark.parametrize("model", ["phong", "blinn-phong"])
@pytest.mark.parametrize("n, wi_z", [(1.0, 0.9), (20.0, 0.6), (200.0, 0.3)])
def test_sampling_passes_chi2(model: str, n: float, wi_z: float, mitsuba_variant) -> None:
    import mitsuba as mi

    props = {"type": "rt_phong", "kd": {"type": "rgb", "value": 0.5}, "kd_mean": 0.5,
             "ks": mi.ScalarColor3f(0.5), "shininess": n, "model": model}
    wi = [math.sqrt(1 - wi_z**2), 0.0, wi_z]
    sample_func, pdf_func = mi.chi2.BSDFAdapter("rt_phong", props, wi=wi)
    test = mi.chi2.ChiSquareTest(domain=mi.chi2.SphericalDomain(), sample_func=sample_func,
                                 pdf_func=pdf_func, sample_dim=3, sample_count=400_000,
                                 res=101, ires=16)
    assert test.run(), test.messages


def test_chi2_catches_a_wrong_pdf(mitsuba_variant, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Test of the test: a pdf off by a factor of 1.5 must fail."""
    import mitsuba as mi

    monkeypatch.chdir(tmp_path)  # a failing chi2 test writes chi2_data.py into the cwd

    props = {"type": "rt_phong", "kd": {"type": "rgb", "value": 0.5}, "kd_mean": 0.5,
             "ks": mi.ScalarColor3f(0.5), "shininess": 20.0, "model": "phong"}
    sample_func, pdf_func = mi.chi2.BSDFAdapter("rt_phong", props, wi=[0.6, 0.0, 0.8])

    def wrong_pdf(*args):  # type: ignore[no-untyped-def]
        return pdf_func(*args) * 1.5

    test = mi.chi2.ChiSquareTest(domain=mi.chi2.SphericalDomain(), sample_func=sample_func,
                                 pdf_func=wrong_pdf, sample_dim=3, sample_count=200_000,
                                 res=101, ires=8)
    assert not test.run()


def test_sample_weight_is_eval_over_pdf(mitsuba_variant) -> None:
    import mitsuba as mi

    bsdf = mi.load_dict({"type": "rt_phong", "kd": {"type": "rgb", "value": 0.4}, "kd_mean": 0.4,
                         "ks": mi.ScalarColor3f(0.6), "shininess": 30.0, "model": "phong"})
    rng = np.random.default_rng(3)
    count = 10_000
    si = mi.SurfaceInteraction3f()
    wi = np.array([0.5, 0.2, 0.84])
    wi /= np.linalg.norm(wi)
    si.wi = mi.Vector3f(np.tile(wi, (count, 1)).T.astype(np.float32))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    ctx = mi.BSDFContext()
    bs, weight = bsdf.sample(ctx, si, mi.Float(rng.random(count).astype(np.float32)),
                             mi.Point2f(rng.random((2, count)).astype(np.float32)))
    value, pdf = bsdf.eval_pdf(ctx, si, bs.wo)
    weight, value, pdf = (np.array(a) for a in (weight, value, pdf))
    ok = pdf > 0
    assert ok.mean() > 0.8
    np.testing.assert_allclose(weight[:, ok], value[:, ok] / pdf[ok], rtol=1e-5)
    assert np.all(weight[:, ~ok] == 0)
