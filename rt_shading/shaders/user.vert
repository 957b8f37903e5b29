// The suite's vertex stage for users' fragment shaders (docs/own-shaders.md): object -> world
// -> clip, on the unindexed tangent mesh (rt_shading/normalmaps.py). Normals go through the
// inverse transpose of the object's linear transform and are unit at the vertices (the
// interpolated v_normal_world is not: the fragment stage renormalises it).

in vec3 in_position;   // object space
in vec3 in_normal;     // object space
in vec2 in_uv;
in vec3 in_dp_du;      // object space, metres per unit u, the same at a triangle's 3 corners
in vec3 in_dp_dv;      // object space, metres per unit v, likewise
in vec3 in_tangent;    // object space, unit, per vertex
in vec3 in_face_normal; // object space, unit cross(p1 - p0, p2 - p0), the same at 3 corners

uniform mat4 world_from_object;
uniform mat3 world_normal_from_object;   // inverse transpose of world_from_object's 3x3
uniform mat4 clip_from_world;

out vec3 v_position_world;   // world space, metres
out vec3 v_normal_world;     // world space, unit per vertex, interpolated (not unit)
out vec2 v_uv;               // texture coordinates, (0, 0) = top-left of the image
out vec3 v_tangent_world;    // world space, per-vertex tangent along dp/du, interpolated
flat out vec3 v_dp_du_world; // world space, the triangle's dp/du (Mitsuba's frame: s)
flat out vec3 v_dp_dv_world; // world space, the triangle's dp/dv
flat out vec3 v_face_normal_world; // world space, unit: the triangle's geometric normal

vec3 unit_or_zero(vec3 x) {
    float len2 = dot(x, x);
    return len2 > 0.0 ? x * inversesqrt(len2) : vec3(0.0);
}

void main() {
    vec4 position_world = world_from_object * vec4(in_position, 1.0);
    mat3 world_linear_from_object = mat3(world_from_object);
    v_position_world = position_world.xyz;
    v_normal_world = unit_or_zero(world_normal_from_object * in_normal);
    v_uv = in_uv;
    v_tangent_world = world_linear_from_object * in_tangent;
    v_dp_du_world = world_linear_from_object * in_dp_du;
    v_dp_dv_world = world_linear_from_object * in_dp_dv;
    v_face_normal_world = unit_or_zero(world_normal_from_object * in_face_normal);
    gl_Position = clip_from_world * position_world;
}
