// Surface fragment stage: per-sample (Phong) shading of DESIGN.md's model in world space.
// Outputs: out_radiance.rgb = linear radiance; out_sample = (object id = index + 1 (0 is the
// cleared background), flags: 1 = near a discontinuity of the model (g_near_discontinuity),
// 2 = the sample sees the triangle's back side, 4 = the radiance exceeded the framebuffer's
// largest finite value and was clamped to it, 8 = a NaN was replaced by 0 (a bug guard: no
// path of the model produces one; docs/numerical-notes.md); framebuffer.glsl).

#include "lighting.glsl"
#include "framebuffer.glsl"
#if HAS_REFLECTION
#include "environment.glsl"
uniform vec3 kr;                 // reflection-mapping weight
#endif
#if HAS_DIFFUSE_MAP || NORMAL_MAP > 0 || BUMP_MAP > 0
#include "textures.glsl"
uniform vec2 uv_scale;
// The two renderers' interpolated uv (per unit uv, before uv_scale) differ by up to
// uv_agreement * max(1, uv density x distance) / |n.v| (rt_shading/textures.py, measured by
// tests/test_texture_bounds.py and tests/test_uv_agreement.py)
uniform float uv_agreement;
#if UV_SHIFT
uniform vec2 uv_shift;
#endif
#endif
#if HAS_DIFFUSE_MAP
uniform sampler2D diffuse_map;   // linear RGB (or sRGB decoded by the GPU), texel (0,0) = top-left
#endif
#if NORMAL_MAP > 0 || BUMP_MAP > 0
#include "normalmaps.glsl"
#endif

uniform vec3 camera_position_world;
uniform float object_id;
uniform bool mirrored;   // world_from_object has a negative determinant (flips the winding)

in vec3 v_position_world;
in vec3 v_normal_world;
in vec2 v_uv;
#if NORMAL_MAP > 0 || BUMP_MAP > 0
flat in vec3 v_dp_du_world;
flat in vec3 v_dp_dv_world;
flat in vec3 v_face_normal_world;
in vec3 v_tangent_world;
in vec3 v_barycentric;
#endif

layout(location = 0) out vec4 out_radiance;
layout(location = 1) out vec2 out_sample;

void main() {
    // Shading frame at this sample, world space
    vec3 n = safe_normalize(v_normal_world);
    vec3 v = safe_normalize(camera_position_world - v_position_world);
    float n_dot_v = dot(n, v);
    // Every term jumps to zero where n.v <= 0, and at grazing views the shading point is
    // ill-conditioned: a sub-pixel shift of the sample (vertex snapping, float32 hit points)
    // moves it by that shift / n.v along the surface. Such samples are edge samples.
    if (abs(n_dot_v) < GRAZING_COS) g_near_discontinuity = 1.0;
    vec3 n_front = n;
#if TWO_SIDED
    if (n_dot_v < 0.0) { n = -n; n_dot_v = -n_dot_v; }
#endif
#if HAS_DIFFUSE_MAP || NORMAL_MAP > 0 || BUMP_MAP > 0
    // uv and its screen derivatives in uniform control flow (GPU filters need them), and how
    // far the other renderer's uv may be from it (scaled uv units)
#if FLIP_TEXTURE_V
    vec2 uv = vec2(v_uv.x, 1.0 - v_uv.y) * uv_scale;   // diagnostics: the other uv convention
#else
    vec2 uv = v_uv * uv_scale;
#endif
    vec2 duv_dx = dFdx(uv);
    vec2 duv_dy = dFdy(uv);
    // The hit points' float32 error along the surface grows with the distance to the eye, and
    // moves uv by that times the uv density (uv per metre, from the screen derivatives): the
    // agreement, measured where density x distance is of order one, scales with it above one
    // (a thin limb's dense uv: tests/test_uv_agreement.py)
    float metres_x = length(dFdx(v_position_world));
    float metres_y = length(dFdy(v_position_world));
    vec2 uv_x = abs(dFdx(v_uv));
    vec2 uv_y = abs(dFdy(v_uv));
    float density = max(metres_x > 0.0 ? max(uv_x.x, uv_x.y) / metres_x : 0.0,
                        metres_y > 0.0 ? max(uv_y.x, uv_y.y) / metres_y : 0.0);
    float spread = max(1.0, density * length(camera_position_world - v_position_world));
    vec2 uv_reach = uv_agreement * spread * abs(uv_scale) / max(abs(n_dot_v), GRAZING_COS);
#if UV_SHIFT
    // every lookup moved by uv_shift times that reach: the image the other renderer's uv could
    // give (validate.judge.texture_budget), derivatives and reach kept from the unmoved uv
    uv += uv_shift * uv_reach;
#endif
#endif
#if NORMAL_MAP == 1 || BUMP_MAP > 0
    // The per-triangle frame (dp_du, dp_dv, geometric normal) jumps at triangle edges: mark
    // samples the other renderer may attribute to the neighbouring triangle. The uv reach,
    // mapped back to the screen through the inverse of d(uv)/d(sample), bounds how far the
    // other renderer's hit point is; the barycentrics' screen gradients turn that into reach.
    mark_near_triangle_edge(v_barycentric, uv, uv_reach);
#endif
    vec3 n_base = n;
#if NORMAL_MAP > 0 || BUMP_MAP > 0
    // The perturbed normal decides what the viewer sees (Mitsuba checks nothing else)
    n = perturbed_normal(n_front, n_base, v, v_dp_du_world, v_dp_dv_world, v_face_normal_world,
                         v_tangent_world, uv, duv_dx, duv_dy, uv_reach);
    n_dot_v = dot(n, v);
    mark_if_near_perturbed(n_dot_v);   // every term jumps to zero at n.v = 0
#endif
    vec3 radiance = vec3(0.0);
    // Every term is zero where the viewer is below the shading normal
    if (n_dot_v > 0.0) {
        vec3 kd_eff = kd;
#if HAS_DIFFUSE_MAP
#if DIFFUSE_MAP_DECODED_TWICE
        // diagnostics: the linear texel decoded again as if it were display-encoded
        kd_eff *= pow(max(sample_map(diffuse_map, uv, duv_dx, duv_dy).rgb, 0.0), vec3(2.2));
#else
        kd_eff *= sample_map(diffuse_map, uv, duv_dx, duv_dy).rgb;
#endif
#if FILTER_NEAREST
        // a nearest lookup jumps at texel edges
        vec2 size = vec2(textureSize(diffuse_map, 0));
        mark_near_texel_edge(uv * size, lookup_reach(uv, size, uv_reach));
#endif
#endif
        radiance = shade(v_position_world, n, n_base, v, kd_eff);
#if HAS_REFLECTION
        // Reflection mapping: the environment at infinity along the mirror direction of the
        // view vector about the (perturbed) shading normal, world space
        vec3 r = reflect(-v, n);
#if NORMAL_MAP > 0 || BUMP_MAP > 0
        // Mitsuba's normalmap / bumpmap keep a sampled direction only above the unperturbed
        // shading normal too (the double cutoff)
        mark_if_near(dot(n_base, r), 0.0);
        bool reflects = dot(n_base, r) > 0.0;
#else
        bool reflects = true;
#endif
#if ENVIRONMENT_LOOKUP == 2
        radiance = reflects ? environment_radiance(r) : vec3(0.0);   // diagnostics: r alone
#else
        if (reflects) radiance += kr * environment_radiance(r);
#endif
#endif
    }
    bool back_side = gl_FrontFacing == mirrored;
    // Keep the output finite: clamp what the framebuffer cannot hold (an overflowing I / r^2,
    // or HDR values beyond half float), and never let a NaN through
    float flags = g_near_discontinuity + (back_side ? 2.0 : 0.0);
    radiance = finite_radiance(radiance, flags);
    out_radiance = vec4(radiance, 1.0);
    out_sample = vec2(object_id, flags);
}
