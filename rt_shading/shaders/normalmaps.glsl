// Perturbed shading normals: tangent-space normal maps and bump maps as Mitsuba's `normalmap`
// and `bumpmap` BSDFs compute them (src/bsdfs/normalmap.cpp, bumpmap.cpp), in WORLD space.
// Needs textures.glsl. Specialized by:
//   NORMAL_MAP: 0 none, 1 Mitsuba's per-triangle frame, 2 per-vertex interpolated tangents
//   BUMP_MAP:   0 none, 1 exact gradient of the bilinear interpolant, 2 forward differences
//   TWO_SIDED:  the back side mirrors the perturbation through the tangent plane (Mitsuba's
//               `twosided` mirrors wi and wo in the local frame before the nested wrapper)

#if NORMAL_MAP > 0
uniform sampler2D normal_map;   // raw data, rgb = (2 m - 1) in (s, t, n); texel (0,0) top-left
#endif
#if BUMP_MAP > 0
uniform sampler2D bump_map;     // raw data, r = height (per unit of bump_scale)
uniform float bump_scale;       // height per unit uv, Mitsuba's bumpmap `scale`
#endif
// How fast the perturbed normal turns across the map: radians per texel (the steepest step
// between neighbouring texels, rt_shading/normalmaps.py), for g_normal_uncertainty.
uniform float normal_step;

// Mitsuba's flip_invalid_normals: where the viewer v sees the unperturbed normal n and the
// perturbed m from different sides (or edge-on), m is mirrored about n, i.e. its tangent
// components (x, y in the local frame) are negated. |m| is unchanged. The cut at v.m = 0 is a
// discontinuity.
vec3 flip_invalid(vec3 m, vec3 n, vec3 v) {
    mark_if_near_perturbed(dot(v, m) * inversesqrt(max(dot(m, m), 1e-30)));
    if (dot(v, n) * dot(v, m) <= 0.0) m = 2.0 * dot(m, n) * n - m;
    return m;
}

// Mark the sample if the other renderer's hit point, uv_reach away in (scaled) uv, may lie
// across an edge of the triangle: b = barycentrics, uv = scaled uv (both affine over the
// triangle, differentiated per sample in screen space). Call in uniform control flow.
void mark_near_triangle_edge(vec3 b, vec2 uv, vec2 uv_reach) {
    mat2 duv_dscreen = mat2(dFdx(uv), dFdy(uv));   // columns: d(uv)/dx, d(uv)/dy
    float det = abs(determinant(duv_dscreen));
    // |inverse|_F = |J|_F / |det J| bounds the screen distance per unit uv
    float frob = sqrt(dot(duv_dscreen[0], duv_dscreen[0]) + dot(duv_dscreen[1], duv_dscreen[1]));
    float screen_reach = det > 0.0 ? length(uv_reach) * frob / det : 1e30;
    vec3 b_reach = screen_reach * (abs(dFdx(b)) + abs(dFdy(b)));
    if (any(lessThan(b, b_reach))) g_near_discontinuity = 1.0;
}

const float UV_CONDITION_MIN = 1e-2;   // sin(angle between dp_du and dp_dv): eps / 1e-2 ~ 6e-6

// Mitsuba's fallback where a triangle's uv map is degenerate (zero uv area: det = 0; the
// raster's per-triangle dp_du = dp_dv = 0 there, rt_shading/normalmaps.py): dp_du, dp_dv =
// coordinate_system(si.n), the orthonormal basis of Duff et al. (JCGT 6(1), 2017) around the
// unit geometric normal n (world space). The basis jumps where n.z changes sign: samples of a
// triangle whose n.z is within round-off of 0 are flagged.
void degenerate_uv_basis(vec3 n, out vec3 dpdu, out vec3 dpdv) {
    if (abs(n.z) < DISCONTINUITY_EPS) g_near_discontinuity = 1.0;
    float sign_z = n.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (sign_z + n.z);
    float b = n.x * n.y * a;
    dpdu = vec3(sign_z * (n.x * n.x * a) + 1.0, sign_z * b, -sign_z * n.x);
    dpdv = vec3(b, n.y * (n.y * a) + sign_z, -n.y);
}

// The unit perturbed normal, world space.
//   n_front: interpolated unit vertex normal (the unflipped side), world
//   n_base:  the normal shading uses before perturbation (n_front, or -n_front on the back of
//            a two-sided material), world
//   v:       unit direction to the viewer, world
//   dp_du, dp_dv, n_face: the triangle's dp/du, dp/dv and unit geometric normal, world
//   tangent: the interpolated per-vertex tangent, world (NORMAL_MAP == 2 only)
//   uv:      texture coordinates times uv_scale; duv_dx/dy their screen derivatives
//   uv_reach: how far the other renderer's uv may be (scaled uv units, lookup_reach)
// Sets g_normal_uncertainty and marks the discontinuities it meets.
vec3 perturbed_normal(vec3 n_front, vec3 n_base, vec3 v, vec3 dp_du_tri, vec3 dp_dv_tri,
                      vec3 n_face, vec3 tangent, vec2 uv, vec2 duv_dx, vec2 duv_dy,
                      vec2 uv_reach) {
    vec3 m;
    vec3 dp_du = dp_du_tri;
    vec3 dp_dv = dp_dv_tri;
    if (all(equal(dp_du, vec3(0.0))) && all(equal(dp_dv, vec3(0.0))))
        degenerate_uv_basis(n_face, dp_du, dp_dv);   // zero uv area: Mitsuba's arbitrary frame
#if NORMAL_MAP > 0
    vec2 size = vec2(textureSize(normal_map, 0));
#else
    vec2 size = vec2(textureSize(bump_map, 0));
#endif
    vec2 reach = lookup_reach(uv, size, uv_reach);
    g_normal_uncertainty = normal_step * max(reach.x, reach.y);
#if NORMAL_MAP > 0
#if FILTER_NEAREST
    mark_near_texel_edge(uv * size, reach);   // a nearest lookup jumps at texel edges
#endif
    // Shading frame (s, t, n): Mitsuba's initialize_sh_frame, s = dp_du made orthogonal to n
#if NORMAL_MAP == 2
    vec3 s_dir = tangent;
#else
    vec3 s_dir = dp_du;
#endif
    vec3 s = safe_normalize(s_dir - n_front * dot(n_front, s_dir));
    vec3 t = cross(n_front, s);
    vec3 c = sample_map(normal_map, uv, duv_dx, duv_dy).rgb;
    vec3 m_local = 2.0 * c - 1.0;     // in (s, t, n); not yet normalized (as Mitsuba)
#if NORMAL_MAP_UNDECODED
    m_local = c;   // diagnostics: the raw texel used as the normal (no * 2 - 1)
#endif
#if FLIP_NORMAL_MAP_GREEN
    m_local.y = -m_local.y;   // diagnostics: the other convention (green = down in the image)
#endif
    m = m_local.x * s + m_local.y * t + m_local.z * n_front;
#else
    // Bump map: tilt dp_du and dp_dv along n by the scaled height gradient, n = their cross
    // product on the geometric normal's side (Mitsuba's bumpmap frame())
#if BUMP_MAP == 2
    vec2 grad = finite_difference_gradient(bump_map, uv, duv_dx, duv_dy);
#else
    vec2 grad = bilinear_gradient(bump_map, uv);
    // the bilinear gradient jumps where the texel cell changes: integer uv * size - 0.5
    mark_near_texel_edge(uv * size - 0.5, reach);
#endif
    grad *= bump_scale * uv_scale;    // chain rule of uv * uv_scale, then Mitsuba's `scale`
    // A nearly degenerate uv map (dp_du and dp_dv close to parallel, e.g. uvs almost on a
    // line): the bump normal, a cross product of the two, loses about eps / sin(angle) to
    // cancellation in each renderer. Below UV_CONDITION_MIN the sample is ill-conditioned.
    float sin_uv = length(cross(dp_du, dp_dv)) / (length(dp_du) * length(dp_dv));
    if (!(sin_uv >= UV_CONDITION_MIN)) g_near_discontinuity = 1.0;
    vec3 dpdu_b = dp_du + n_front * (grad.x - dot(n_front, dp_du));
    vec3 dpdv_b = dp_dv + n_front * (grad.y - dot(n_front, dp_dv));
    m = safe_normalize(cross(dpdu_b, dpdv_b));
    if (dot(n_face, m) < 0.0) m = -m;
#endif
#if TWO_SIDED
    // Back side: the perturbation mirrored through the tangent plane (n component negated)
    if (dot(n_base, n_front) < 0.0) m -= 2.0 * dot(m, n_front) * n_front;
#endif
    return safe_normalize(flip_invalid(m, n_base, v));
}
