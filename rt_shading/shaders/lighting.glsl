// Shading model of DESIGN.md. Every vector here is in WORLD space, unit length unless named
// otherwise; radiometric quantities are linear RGB. Specialized at compile time by #defines:
//   NUM_POINT, NUM_SPOT, NUM_DIRECTIONAL (array sizes; 0 compiles the light type out),
//   HAS_AMBIENT, HAS_SPECULAR, MODEL_BLINN (else Phong).

#include "math.glsl"

// ---- material --------------------------------------------------------------------------
uniform vec3 ka;
uniform vec3 kd;
uniform vec3 ks;
uniform float shininess;
uniform float specular_norm;   // S: 1/pi, or the normalization factor of the lobe

// ---- lights ----------------------------------------------------------------------------
#if NUM_POINT > 0
uniform vec3 point_position_world[NUM_POINT];
uniform vec3 point_intensity[NUM_POINT];          // W/sr
#endif
#if NUM_SPOT > 0
uniform vec3 spot_position_world[NUM_SPOT];
uniform vec3 spot_axis_world[NUM_SPOT];           // unit, from the light toward its target
uniform vec3 spot_intensity[NUM_SPOT];            // W/sr on the axis
uniform float spot_cos_cutoff[NUM_SPOT];
uniform float spot_cos_beam[NUM_SPOT];
uniform float spot_cutoff_rad[NUM_SPOT];
uniform float spot_inv_transition_rad[NUM_SPOT];  // 1 / (cutoff - beam_width)
#endif
#if NUM_DIRECTIONAL > 0
uniform vec3 directional_to_light_world[NUM_DIRECTIONAL];   // -direction of travel
uniform vec3 directional_irradiance[NUM_DIRECTIONAL];       // W/m^2
#endif
#if HAS_AMBIENT
uniform vec3 ambient_radiance;                    // sum of the scene's ambient lights
#endif

// Set to 1 when this sample lies within float32 reach of a discontinuity of the model (the
// specular term's cut at n.l = 0, the cut at n.v = 0, a hard spot edge): a renderer whose hit
// point differs by round-off may land on the other side, so the sample's pixel is measured
// with the edge pixels, not the interior (validate.judge.tolerances). DISCONTINUITY_EPS bounds the
// float32 uncertainty of those cosines (about 1e-6 for the hit points of both renderers).
const float DISCONTINUITY_EPS = 1e-5;
const float GRAZING_COS = 0.05;   // n.v below this: within ~3 degrees of a grazing view
float g_near_discontinuity = 0.0;

void mark_if_near(float x, float threshold) {
    if (abs(x - threshold) < DISCONTINUITY_EPS) g_near_discontinuity = 1.0;
}

#if NORMAL_MAP > 0 || BUMP_MAP > 0
// A perturbed normal is less certain than a hit point: the renderers' float32 uv differ, so
// its map lookup moves (textures.glsl, lookup_reach) and the normal turns by up to
// g_normal_uncertainty radians (set per sample by the caller before shading). Cosines with it
// are uncertain by that on top of DISCONTINUITY_EPS.
float g_normal_uncertainty = 0.0;
void mark_if_near_perturbed(float cosine) {
    if (abs(cosine) < DISCONTINUITY_EPS + g_normal_uncertainty) g_near_discontinuity = 1.0;
}
#endif

// normalize() that maps a zero vector to zero instead of NaN.
vec3 safe_normalize(vec3 x) {
    float len2 = dot(x, x);
    return len2 > 0.0 ? x * inversesqrt(len2) : vec3(0.0);
}

// ---- float32 guards (docs/numerical-notes.md) ------------------------------------------
const float FLT_MIN_NORMAL = 1.17549435e-38;   // smallest normal float32
const float FLT_EPS = 1.1920929e-7;            // float32 machine epsilon (ulp of 1)
// A shading point is interpolated from vertex coordinates of magnitude up to
// coordinate_scale_world, so it is known to about that many ulps; a light closer than
// SINGULAR_ULPS of them (plus its own rounding) sits ON the point to float32 precision.
const float SINGULAR_ULPS = 4.0;
uniform float coordinate_scale_world;   // max |world coordinate| of the object's vertices

float max_abs(vec3 x) { vec3 a = abs(x); return max(max(a.x, a.y), a.z); }

// True when a point or spot light at world position light_world sits on the shading point p:
// d = light - p then carries no direction and E = I / r^2 is singular (Mitsuba returns NaN at
// r = 0). Such a light adds nothing to this sample, and the sample is flagged.
bool light_at_point(vec3 light_world, vec3 p) {
    vec3 d = light_world - p;
    float r_min = SINGULAR_ULPS * FLT_EPS * (coordinate_scale_world + max_abs(light_world));
    float dist2 = dot(d, d);
    if (dist2 < FLT_MIN_NORMAL || dist2 <= r_min * r_min) {
        g_near_discontinuity = 1.0;
        return true;
    }
    return false;
}

// f_cos * E per channel without 0 * inf: a channel with f_cos = 0 (the light is below the
// horizon, or kd and ks are zero in it) contributes 0 even where E = I / r^2 overflowed.
vec3 light_term(vec3 f_cos, vec3 e) {
    return mix(f_cos * e, vec3(0.0), equal(f_cos, vec3(0.0)));
}

// x^shininess for x = max(cos, 0) >= 0, with x^0 = 1 (GLSL's pow(0, 0) is undefined).
float specular_lobe(float x) {
    if (shininess == 0.0) return 1.0;
    return x > 0.0 ? pow(x, shininess) : 0.0;
}

// f * cos for one light: kd/pi * (n.l) + ks * S * lobe. Zero where n.l <= 0 (both terms),
// and where n_base.l <= 0: n_base is the normal before a normal or bump map perturbed it into n
// (Mitsuba's normalmap / bumpmap need cos(wo) * cos(perturbed wo) > 0); n_base = n otherwise.
vec3 brdf_cos(vec3 n, vec3 n_base, vec3 l, vec3 v, vec3 kd_eff) {
    float n_dot_l = dot(n, l);
#if NORMAL_MAP > 0 || BUMP_MAP > 0
#if HAS_SPECULAR
    mark_if_near_perturbed(n_dot_l);   // the specular term jumps to zero here
#endif
    mark_if_near(dot(n_base, l), 0.0);   // every term jumps to zero here
#elif HAS_SPECULAR
    mark_if_near(n_dot_l, 0.0);   // the specular term jumps to zero here
#endif
    if (n_dot_l <= 0.0 || dot(n_base, l) <= 0.0) return vec3(0.0);
    vec3 value = kd_eff * (n_dot_l / PI);
#if HAS_SPECULAR
#if MODEL_BLINN
    vec3 h = safe_normalize(l + v);
    float x = max(dot(n, h), 0.0);
#else
    vec3 r = reflect(-l, n);
    float r_dot_v = dot(r, v);
    // For 0 < shininess < 1, x^shininess has an unbounded slope at x = 0: within float32
    // reach of the cut r.v = 0 the lobe rises from 0 to DISCONTINUITY_EPS^shininess (3e-3 at
    // 0.5, 0.99 at 0.001), a jump to float32, which the other renderer's round-off may take
    // either way. (Blinn-Phong's n.h = (n.l + n.v) / |l + v| never reaches 0 where lit.)
    if (shininess > 0.0 && shininess < 1.0) mark_if_near(r_dot_v, 0.0);
    float x = max(r_dot_v, 0.0);
#endif
    value += ks * (specular_norm * specular_lobe(x));
#endif
    return value;
}

// Sum over the delta lights (and the ambient term) at world position p, shading normal n
// (unperturbed: n_base) and view direction v, with n.v > 0 already established by the caller.
vec3 shade(vec3 p, vec3 n, vec3 n_base, vec3 v, vec3 kd_eff) {
    vec3 radiance = vec3(0.0);
#if NUM_POINT > 0
    for (int i = 0; i < NUM_POINT; ++i) {
        // Direction and inverse distance to the light, in Mitsuba's order of operations
        // (a light ON the shading point adds nothing: its term is computed, then dropped, since
        // a `continue` here costs llvmpipe ~40 % of the frame)
        vec3 d = point_position_world[i] - p;
        bool singular = light_at_point(point_position_world[i], p);
        float inv_dist = inversesqrt(dot(d, d));
        vec3 l = d * inv_dist;
        if (!singular)
            radiance += light_term(brdf_cos(n, n_base, l, v, kd_eff),
                                   point_intensity[i] * (inv_dist * inv_dist));
    }
#endif
#if NUM_SPOT > 0
    for (int i = 0; i < NUM_SPOT; ++i) {
        vec3 d = spot_position_world[i] - p;
        bool singular = light_at_point(spot_position_world[i], p);
        float inv_dist = 1.0 / length(d);
        vec3 l = d * inv_dist;
        // Mitsuba's falloff: 1 inside the beam, linear in ANGLE to 0 at the cutoff
        float cos_theta = dot(-l, spot_axis_world[i]);
        float falloff = 0.0;
        if (spot_cos_beam[i] <= spot_cos_cutoff[i])
            mark_if_near(cos_theta, spot_cos_cutoff[i]);   // a hard edge (beam = cutoff)
        if (cos_theta > spot_cos_cutoff[i]) {
            falloff = cos_theta >= spot_cos_beam[i]
                ? 1.0
                : (spot_cutoff_rad[i] - acos_accurate(cos_theta)) * spot_inv_transition_rad[i];
        }
        if (falloff > 0.0 && !singular)
            radiance += light_term(brdf_cos(n, n_base, l, v, kd_eff),
                                   spot_intensity[i] * (falloff * (inv_dist * inv_dist)));
    }
#endif
#if NUM_DIRECTIONAL > 0
    for (int i = 0; i < NUM_DIRECTIONAL; ++i)
        radiance += light_term(brdf_cos(n, n_base, directional_to_light_world[i], v, kd_eff),
                               directional_irradiance[i]);
#endif
#if HAS_AMBIENT
    radiance += ka * ambient_radiance;
#endif
    return radiance;
}

// The unperturbed model (n_base = n; n_base.l > 0 then adds nothing to n.l > 0).
vec3 brdf_cos(vec3 n, vec3 l, vec3 v, vec3 kd_eff) { return brdf_cos(n, n, l, v, kd_eff); }
vec3 shade(vec3 p, vec3 n, vec3 v, vec3 kd_eff) { return shade(p, n, n, v, kd_eff); }
