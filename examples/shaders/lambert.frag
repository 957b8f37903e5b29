// A minimal shader: Lambert only, point and directional lights and the ambient term, in the
// style of a first course exercise (no #version line: the suite supplies it; its own PI; its
// own output name). Scenes with specular materials, spots, maps or mirrors are "not
// applicable" to it (docs/own-shaders.md).
#pragma rt_features point directional ambient

in vec3 v_position_world;
in vec3 v_normal_world;
out vec4 color;

uniform vec3 camera_position_world;
uniform vec3 ka;
uniform vec3 kd;
#if NUM_POINT > 0
uniform vec3 point_position_world[NUM_POINT];
uniform vec3 point_intensity[NUM_POINT];
#endif
#if NUM_DIRECTIONAL > 0
uniform vec3 directional_to_light_world[NUM_DIRECTIONAL];
uniform vec3 directional_irradiance[NUM_DIRECTIONAL];
#endif
#if HAS_AMBIENT
uniform vec3 ambient_radiance;
#endif

#define PI 3.141592653589793

void main() {
    vec3 N = normalize(v_normal_world);
    vec3 V = normalize(camera_position_world - v_position_world);
    vec3 L_out = vec3(0.0);
    if (dot(N, V) > 0.0) {
#if NUM_POINT > 0
        for (int i = 0; i < NUM_POINT; i++) {
            vec3 toLight = point_position_world[i] - v_position_world;
            float dist2 = dot(toLight, toLight);
            L_out += kd / PI * max(dot(N, normalize(toLight)), 0.0) * point_intensity[i] / dist2;
        }
#endif
#if NUM_DIRECTIONAL > 0
        for (int i = 0; i < NUM_DIRECTIONAL; i++)
            L_out += kd / PI * max(dot(N, directional_to_light_world[i]), 0.0)
                     * directional_irradiance[i];
#endif
#if HAS_AMBIENT
        L_out += ka * ambient_radiance;
#endif
    }
    color = vec4(L_out, 1.0);
}
