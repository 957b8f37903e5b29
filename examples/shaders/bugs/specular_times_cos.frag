#version 330 core
// BUG (specular_times_cos): n.l multiplied into the specular term (the model's lobe has none)
// A copy of examples/shaders/phong.frag with this one classic bug, for the diagnosis test (tools/make_bug_shaders.py).
// Per-pixel Phong / Blinn-Phong with point, spot, directional and ambient lights, a diffuse
// map, a tangent-space normal map or a bump map, two-sided materials and cube-map reflection:
// the model of
// DESIGN.md, written against the own-shader interface alone (docs/own-shaders.md). Every
// vector is in WORLD space; radiance is linear RGB (W / (m^2 sr)).
#pragma rt_features point spot directional ambient phong blinn diffuse_map normal_map
#pragma rt_features bump_map reflection two_sided

// ---- inputs from the suite's vertex stage ----------------------------------------------
in vec3 v_position_world;   // metres
in vec3 v_normal_world;     // interpolated vertex normal: renormalise before use
in vec2 v_uv;               // (0, 0) = top-left of the texture image
#if HAS_NORMAL_MAP || HAS_BUMP_MAP
flat in vec3 v_dp_du_world; // the triangle's dp/du: the tangent s of Mitsuba's frame
in vec3 v_tangent_world;    // the interpolated vertex tangent (tangent_frame = "vertex")
flat in vec3 v_dp_dv_world; // the triangle's dp/dv
flat in vec3 v_face_normal_world;   // the triangle's geometric normal
#endif

// ---- camera and material -----------------------------------------------------------------
uniform vec3 camera_position_world;
uniform vec3 ka;
uniform vec3 kd;
uniform vec3 ks;
uniform float shininess;
uniform float specular_norm;   // S: 1/pi, or the normalisation of the lobe
#if HAS_DIFFUSE_MAP
uniform sampler2D diffuse_map; // linear RGB
#endif
#if HAS_NORMAL_MAP
uniform sampler2D normal_map;  // raw: rgb = (m + 1) / 2, m in the frame (s, t, n)
#endif
#if HAS_BUMP_MAP
uniform sampler2D bump_map;    // raw: r = height (per unit of bump_scale)
uniform float bump_scale;      // height per unit uv
#endif
#if HAS_DIFFUSE_MAP || HAS_NORMAL_MAP || HAS_BUMP_MAP
uniform vec2 uv_scale;
#endif
#if HAS_REFLECTION
uniform vec3 kr;
uniform samplerCube environment_cube;   // OpenGL cube-map faces, world-space lookup
uniform float environment_scale;
#endif

// ---- lights (arrays sized by the NUM_<TYPE> defines of this pass) --------------------------
#if NUM_POINT > 0
uniform vec3 point_position_world[NUM_POINT];
uniform vec3 point_intensity[NUM_POINT];          // W/sr
#endif
#if NUM_SPOT > 0
uniform vec3 spot_position_world[NUM_SPOT];
uniform vec3 spot_axis_world[NUM_SPOT];           // unit, light -> target
uniform vec3 spot_intensity[NUM_SPOT];            // W/sr on the axis
uniform float spot_cutoff_rad[NUM_SPOT];
uniform float spot_inv_transition_rad[NUM_SPOT];  // 1 / (cutoff - beam_width), radians
uniform float spot_cos_cutoff[NUM_SPOT];
uniform float spot_cos_beam[NUM_SPOT];
#endif
#if NUM_DIRECTIONAL > 0
uniform vec3 directional_to_light_world[NUM_DIRECTIONAL];   // unit, toward the light
uniform vec3 directional_irradiance[NUM_DIRECTIONAL];       // W/m^2
#endif
#if HAS_AMBIENT
uniform vec3 ambient_radiance;
#endif

layout(location = 0) out vec4 out_radiance;

const float PI = 3.14159265358979323846;

vec3 unit_or_zero(vec3 x) {
    float len2 = dot(x, x);
    return len2 > 0.0 ? x * inversesqrt(len2) : vec3(0.0);
}

vec3 n_base;   // the shading normal before the normal map perturbed it

#if HAS_NORMAL_MAP || HAS_BUMP_MAP
// Mitsuba's coordinate_system(n) (Duff et al. 2017): the frame of a triangle with no uv area
void coordinate_system(vec3 n, out vec3 s, out vec3 t) {
    float sign_z = n.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (sign_z + n.z);
    float b = n.x * n.y * a;
    s = vec3(sign_z * (n.x * n.x * a) + 1.0, sign_z * b, -sign_z * n.x);
    t = vec3(b, n.y * (n.y * a) + sign_z, -n.y);
}
#endif

#if HAS_BUMP_MAP
ivec2 wrap_texel(ivec2 i, ivec2 size) {
#if WRAP_MODE == 2
    return clamp(i, ivec2(0), size - 1);
#else
    vec2 f = vec2(i);
#if WRAP_MODE == 1
    vec2 period = 2.0 * vec2(size);
    vec2 m = f - period * floor(f / period);
    m = mix(m, period - 1.0 - m, greaterThanEqual(m, vec2(size)));
#else
    vec2 m = f - vec2(size) * floor(f / vec2(size));
#endif
    return ivec2(m);
#endif
}

// d height / d uv of the bilinear interpolant (Mitsuba's bumpmap differentiates exactly that)
vec2 height_gradient(vec2 uv) {
#if FILTER_NEAREST
    return vec2(0.0);   // a nearest lookup is piecewise constant
#else
    ivec2 size = textureSize(bump_map, 0);
    vec2 pos = uv * vec2(size) - 0.5;   // texel centres at (i + 0.5) / size
    vec2 p0 = floor(pos);
    ivec2 i0 = ivec2(p0);
    vec2 w1 = pos - p0;
    vec2 w0 = 1.0 - w1;
    float h00 = texelFetch(bump_map, wrap_texel(i0, size), 0).r;
    float h10 = texelFetch(bump_map, wrap_texel(i0 + ivec2(1, 0), size), 0).r;
    float h01 = texelFetch(bump_map, wrap_texel(i0 + ivec2(0, 1), size), 0).r;
    float h11 = texelFetch(bump_map, wrap_texel(i0 + ivec2(1, 1), size), 0).r;
    return vec2(size) * vec2(w0.y * (h10 - h00) + w1.y * (h11 - h01),
                             w0.x * (h01 - h00) + w1.x * (h11 - h10));
#endif
}
#endif

// f * cos for one light of irradiance e arriving from unit direction l
vec3 brdf_cos(vec3 n, vec3 l, vec3 v, vec3 kd_eff, vec3 e) {
    float n_dot_l = dot(n, l);
    // diffuse and specular: zero below the horizon of the shading normal, and (a normal map's
    // double cutoff) below the horizon of the unperturbed one
    if (n_dot_l <= 0.0 || dot(n_base, l) <= 0.0) return vec3(0.0);
    vec3 f_cos = kd_eff * (n_dot_l / PI);
#if HAS_SPECULAR
#if MODEL_BLINN
    float x = max(dot(n, normalize(l + v)), 0.0);
#else
    float x = max(dot(reflect(-l, n), v), 0.0);
#endif
    // x^0 = 1 (GLSL's pow(0, 0) is undefined); no n.l factor on the lobe
    float lobe = shininess == 0.0 ? 1.0 : (x > 0.0 ? pow(x, shininess) : 0.0);
    f_cos += ks * (specular_norm * lobe * n_dot_l);   // BUG: n.l on the lobe
#endif
    return f_cos * e;
}

void main() {
    // Shading frame at this sample, world space
    vec3 n = unit_or_zero(v_normal_world);
    vec3 v = normalize(camera_position_world - v_position_world);
    vec3 n_front = n;   // the interpolated normal, before any flip toward the viewer
#if TWO_SIDED
    if (dot(n, v) < 0.0) n = -n;
#endif
    n_base = n;
#if HAS_NORMAL_MAP
    // Tangent frame (Mitsuba's): s = dp/du made orthogonal to n, t = n x s
#if TANGENT_VERTEX
    vec3 s_dir = v_tangent_world;
#else
    vec3 s_dir = v_dp_du_world;
#endif
    vec3 unused;
    if (dot(s_dir, s_dir) == 0.0) coordinate_system(v_face_normal_world, s_dir, unused);
    vec3 s = unit_or_zero(s_dir - n_front * dot(n_front, s_dir));
    vec3 t = cross(n_front, s);
    vec3 m_local = 2.0 * texture(normal_map, v_uv * uv_scale).rgb - 1.0;
    vec3 m = m_local.x * s + m_local.y * t + m_local.z * n_front;
#elif HAS_BUMP_MAP
    // Mitsuba's bumpmap: displace the surface by the height along n, differentiate
    vec3 dp_du = v_dp_du_world;
    vec3 dp_dv = v_dp_dv_world;
    if (dot(dp_du, dp_du) == 0.0 && dot(dp_dv, dp_dv) == 0.0)
        coordinate_system(v_face_normal_world, dp_du, dp_dv);   // zero uv area
    vec2 grad = height_gradient(v_uv * uv_scale) * (bump_scale * uv_scale);   // per unit uv
    vec3 dpdu_b = dp_du + n_front * (grad.x - dot(n_front, dp_du));
    vec3 dpdv_b = dp_dv + n_front * (grad.y - dot(n_front, dp_dv));
    vec3 m = unit_or_zero(cross(dpdu_b, dpdv_b));
    if (dot(v_face_normal_world, m) < 0.0) m = -m;   // on the geometric normal's side
#endif
#if HAS_NORMAL_MAP || HAS_BUMP_MAP
#if TWO_SIDED
    if (dot(n_base, n_front) < 0.0) m -= 2.0 * dot(m, n_front) * n_front;   // back side
#endif
    // Mitsuba's flip_invalid_normals: the viewer must see n_base and m from the same side
    if (dot(v, n_base) * dot(v, m) <= 0.0) m = 2.0 * dot(m, n_base) * n_base - m;
    n = unit_or_zero(m);
#endif
    vec3 radiance = vec3(0.0);
    if (dot(n, v) > 0.0) {   // every term is zero where the viewer is below the normal
        vec3 p = v_position_world;
        vec3 kd_eff = kd;
#if HAS_DIFFUSE_MAP
        kd_eff *= texture(diffuse_map, v_uv * uv_scale).rgb;
#endif
#if NUM_POINT > 0
        for (int i = 0; i < NUM_POINT; ++i) {
            vec3 d = point_position_world[i] - p;
            float r2 = dot(d, d);
            radiance += brdf_cos(n, d * inversesqrt(r2), v, kd_eff, point_intensity[i] / r2);
        }
#endif
#if NUM_SPOT > 0
        for (int i = 0; i < NUM_SPOT; ++i) {
            vec3 d = spot_position_world[i] - p;
            float r2 = dot(d, d);
            vec3 l = d * inversesqrt(r2);
            // Mitsuba's ramp: 1 inside the beam, linear in ANGLE to 0 at the cutoff
            float cos_theta = dot(-l, spot_axis_world[i]);
            float falloff = 0.0;
            if (cos_theta > spot_cos_cutoff[i])
                falloff = cos_theta >= spot_cos_beam[i] ? 1.0
                    : (spot_cutoff_rad[i] - rt_acos(cos_theta)) * spot_inv_transition_rad[i];
            radiance += brdf_cos(n, l, v, kd_eff, spot_intensity[i] * (falloff / r2));
        }
#endif
#if NUM_DIRECTIONAL > 0
        for (int i = 0; i < NUM_DIRECTIONAL; ++i)
            radiance += brdf_cos(n, directional_to_light_world[i], v, kd_eff,
                                 directional_irradiance[i]);
#endif
#if HAS_AMBIENT
        radiance += ka * ambient_radiance;
#endif
#if HAS_REFLECTION
        vec3 r = reflect(-v, n);
        if (dot(n_base, r) > 0.0)   // the double cutoff again (always true without a map)
            radiance += kr * texture(environment_cube, r).rgb * environment_scale;
#endif
    }
    out_radiance = vec4(radiance, 1.0);
}
