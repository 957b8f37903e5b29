// What the colour target can hold (docs/numerical-notes.md). FRAMEBUFFER_F16: half float,
// whose largest finite value is 65504 (drivers may turn larger values into Inf or clamp);
// else float32. Every fragment stage that writes radiance passes it through finite_radiance.
#if FRAMEBUFFER_F16
const float FRAMEBUFFER_MAX = 65504.0;          // largest finite half float
#else
const float FRAMEBUFFER_MAX = 3.40282347e38;    // largest finite float32
#endif

// The radiance made finite for the framebuffer: a NaN (no path of the model produces one: a
// bug guard) becomes 0 and adds flag 8; a value beyond FRAMEBUFFER_MAX (an overflowing I / r^2,
// HDR beyond half float) is clamped to it and adds flag 4.
// Branch-free (llvmpipe runs both sides of an `if` anyway: lighting.glsl); min() leaves a
// value at or below FRAMEBUFFER_MAX as it is.
vec3 finite_radiance(vec3 radiance, inout float flags) {
    bvec3 nan = isnan(radiance);
    radiance = mix(radiance, vec3(0.0), nan);
    bool over = any(greaterThan(radiance, vec3(FRAMEBUFFER_MAX)));
    flags += (any(nan) ? 8.0 : 0.0) + (over ? 4.0 : 0.0);
    return min(radiance, vec3(FRAMEBUFFER_MAX));
}
