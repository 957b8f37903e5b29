// Diagnostic fill shader: the world-space position of each sample (metres) in rgb, with the
// same sample outputs as surface.frag (validate.judge.diagnosis reads the geometry from it).
// The raster draws camera-relative (rt_shading.renderer): world_origin moves it back.
uniform vec3 world_origin;
uniform float object_id;
uniform bool mirrored;
in vec3 v_position_world;
layout(location = 0) out vec4 out_radiance;
layout(location = 1) out vec2 out_sample;
void main() {
    out_radiance = vec4(v_position_world + world_origin, 1.0);
    out_sample = vec2(object_id, gl_FrontFacing == mirrored ? 2.0 : 0.0);
}
