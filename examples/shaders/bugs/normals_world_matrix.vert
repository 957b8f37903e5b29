#version 330 core
// BUG (normals_world_matrix): normals go through world_from_object itself instead of its
// inverse transpose: wrong under non-uniform scale. Use with examples/shaders/phong.frag
// (--vertex); otherwise the suite's own vertex stage (docs/own-shaders.md).
in vec3 in_position;   // object space
in vec3 in_normal;     // object space
in vec2 in_uv;

uniform mat4 world_from_object;
uniform mat4 clip_from_world;

out vec3 v_position_world;
out vec3 v_normal_world;
out vec2 v_uv;

void main() {
    vec4 position_world = world_from_object * vec4(in_position, 1.0);
    v_position_world = position_world.xyz;
    v_normal_world = normalize(mat3(world_from_object) * in_normal);   // BUG: not the inverse transpose
    v_uv = in_uv;
    gl_Position = clip_from_world * position_world;
}
