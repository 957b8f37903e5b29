// Which triangle each sample shows: the model's vertex stage and vertex stream with this
// fragment stage (rt_shading.renderer, RenderOptions.primitive_ids), so that the same fragments
// win the depth test as in the model's frame. out_sample = (object id, index of the triangle in
// its object's mesh: gl_PrimitiveID counts the draw's triangles in the mesh's order, exact in
// float32 below 2^24).
uniform float object_id;
layout(location = 0) out vec4 out_radiance;
layout(location = 1) out vec2 out_sample;
void main() {
    out_radiance = vec4(0.0, 0.0, 0.0, 1.0);
    out_sample = vec2(object_id, float(gl_PrimitiveID));
}
