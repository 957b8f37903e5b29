// Surface vertex stage: object -> world -> clip. Normals go through the inverse transpose of
// the object's linear transform (non-uniform scale) and are renormalized per vertex.
// NORMAL_MAP / BUMP_MAP: the mesh is unindexed (rt_shading/normalmaps.py) and each corner also
// carries its triangle's dp_du, dp_dv and geometric normal and its per-vertex tangent.

in vec3 in_position;   // object space
in vec3 in_normal;     // object space
in vec2 in_uv;
#if NORMAL_MAP > 0 || BUMP_MAP > 0
in vec3 in_dp_du;        // object space, metres per unit u, the same at a triangle's 3 corners
in vec3 in_dp_dv;        // object space, metres per unit v, likewise
in vec3 in_face_normal;  // object space, unit, likewise
in vec3 in_tangent;      // object space, unit, per vertex
in vec3 in_barycentric;  // the corner's barycentric coordinates in its triangle
#endif

uniform mat4 world_from_object;
uniform mat3 world_normal_from_object;   // inverse transpose of world_from_object's 3x3
uniform mat4 clip_from_world;

out vec3 v_position_world;
out vec3 v_normal_world;
out vec2 v_uv;
#if NORMAL_MAP > 0 || BUMP_MAP > 0
flat out vec3 v_dp_du_world;        // tangent vectors: the linear part of world_from_object
flat out vec3 v_dp_dv_world;
flat out vec3 v_face_normal_world;  // a normal: the inverse transpose
out vec3 v_tangent_world;
out vec3 v_barycentric;
#endif

vec3 safe_normalize_vs(vec3 x) {
    float len2 = dot(x, x);
    return len2 > 0.0 ? x * inversesqrt(len2) : vec3(0.0);
}

void main() {
    vec4 position_world = world_from_object * vec4(in_position, 1.0);
    v_position_world = position_world.xyz;
#if VERTEX_NORMALS_UNNORMALISED
    v_normal_world = world_normal_from_object * in_normal;   // diagnostics: not unit per vertex
#else
    v_normal_world = safe_normalize_vs(world_normal_from_object * in_normal);
#endif
    v_uv = in_uv;
#if NORMAL_MAP > 0 || BUMP_MAP > 0
    mat3 world_linear_from_object = mat3(world_from_object);
    v_dp_du_world = world_linear_from_object * in_dp_du;
    v_dp_dv_world = world_linear_from_object * in_dp_dv;
    v_face_normal_world = safe_normalize_vs(world_normal_from_object * in_face_normal);
    v_tangent_world = world_linear_from_object * in_tangent;
    v_barycentric = in_barycentric;
#endif
    gl_Position = clip_from_world * position_world;
}
