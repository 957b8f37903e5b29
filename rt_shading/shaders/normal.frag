// Diagnostic fill shader: the interpolated, renormalised world-space shading normal (before any
// normal or bump map) of each sample in rgb, with the same sample outputs as surface.frag
// (validate.judge.diagnosis reads the geometry from it).
uniform float object_id;
uniform bool mirrored;
in vec3 v_normal_world;
layout(location = 0) out vec4 out_radiance;
layout(location = 1) out vec2 out_sample;
void main() {
    float len2 = dot(v_normal_world, v_normal_world);
    out_radiance = vec4(len2 > 0.0 ? v_normal_world * inversesqrt(len2) : vec3(0.0), 1.0);
    out_sample = vec2(object_id, gl_FrontFacing == mirrored ? 2.0 : 0.0);
}
