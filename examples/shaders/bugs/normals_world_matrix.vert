#version 330 core
// BUG (normals_world_matrix): normals go through world_from_object itself instead of its
// inverse transpose: wrong under non-uniform scale. Use with examples/shaders/phong.frag
// (--vertex); otherwise the suite's own vertex stage (docs/own-shaders.md). It writes every
// output phong.frag reads (the tangent frame too, as user.vert does), so that it runs on every
// scene: an input the fragment stage reads and this stage does not write is refused.
in vec3 in_position;   // object space
in vec3 in_normal;     // object space
in vec2 in_uv;
in vec3 in_tangent;
in vec3 in_dp_du;
in vec3 in_dp_dv;
in vec3 in_face_normal;

uniform mat4 world_from_object;
uniform mat3 world_normal_from_object;
uniform mat4 clip_from_world;

out vec3 v_position_world;
out vec3 v_normal_world;
out vec2 v_uv;
out vec3 v_tangent_world;
flat out vec3 v_dp_du_world;
flat out vec3 v_dp_dv_world;
flat out vec3 v_face_normal_world;

void main() {
    vec4 position_world = world_from_object * vec4(in_position, 1.0);
    mat3 linear = mat3(world_from_object);
    v_position_world = position_world.xyz;
    v_normal_world = normalize(linear * in_normal);   // BUG: not the inverse transpose
    v_uv = in_uv;
    v_tangent_world = linear * in_tangent;
    v_dp_du_world = linear * in_dp_du;
    v_dp_dv_world = linear * in_dp_dv;
    v_face_normal_world = normalize(world_normal_from_object * in_face_normal);
    gl_Position = clip_from_world * position_world;
}
