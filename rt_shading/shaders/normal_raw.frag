// Diagnostic fill shader: the interpolated world-space vertex normal of each sample as the
// rasterizer interpolates it, NOT renormalised (its length is below 1 inside a triangle whose
// vertex normals differ), with the same sample outputs as surface.frag
// (validate.judge.diagnosis models a shader that forgets to renormalise it).
uniform float object_id;
uniform bool mirrored;
in vec3 v_normal_world;
layout(location = 0) out vec4 out_radiance;
layout(location = 1) out vec2 out_sample;
void main() {
    out_radiance = vec4(v_normal_world, 1.0);
    out_sample = vec2(object_id, gl_FrontFacing == mirrored ? 2.0 : 0.0);
}
