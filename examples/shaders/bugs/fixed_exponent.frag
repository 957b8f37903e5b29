#version 330 core
// BUG (fixed_exponent): a hard-coded specular exponent of 32 instead of the material's shininess
// A copy of examples/shaders/phong.frag with this one classic bug, for the diagnosis test.
// Per-pixel Phong / Blinn-Phong with point, spot, directional and ambient lights, a diffuse
// map, a tangent-space normal map, two-sided materials and cube-map reflection: the model of
// DESIGN.md, written against the own-shader interface alone (docs/own-shaders.md). Every
// vector is in WORLD space; radiance is linear RGB (W / (m^2 sr)).
#pragma rt_features point spot directional ambient phong blinn diffuse_map normal_map
#pragma rt_features reflection two_sided

// ---- inputs from the suite's vertex stage ----------------------------------------------
in vec3 v_position_world;   // metres
in vec3 v_normal_world;     // interpolated vertex normal: renormalise before use
in vec2 v_uv;               // (0, 0) = top-left of the texture image
#if HAS_NORMAL_MAP
flat in vec3 v_dp_du_world; // the triangle's dp/du: the tangent s of Mitsuba's frame
in vec3 v_tangent_world;    // the interpolated vertex tangent (tangent_frame = "vertex")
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
#if HAS_DIFFUSE_MAP || HAS_NORMAL_MAP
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
    float lobe = x > 0.0 ? pow(x, 32.0) : 0.0;   // BUG: exponent fixed at 32
    f_cos += ks * (specular_norm * lobe);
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
    if (dot(s_dir, s_dir) == 0.0) {
        // zero uv area: Mitsuba's coordinate_system(n) (Duff et al. 2017)
        float sign_z = n_front.z >= 0.0 ? 1.0 : -1.0;
        float a = -1.0 / (sign_z + n_front.z);
        s_dir = vec3(sign_z * (n_front.x * n_front.x * a) + 1.0, sign_z * n_front.x * n_front.y * a,
                     -sign_z * n_front.x);
    }
    vec3 s = unit_or_zero(s_dir - n_front * dot(n_front, s_dir));
    vec3 t = cross(n_front, s);
    vec3 m_local = 2.0 * texture(normal_map, v_uv * uv_scale).rgb - 1.0;
    vec3 m = m_local.x * s + m_local.y * t + m_local.z * n_front;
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
