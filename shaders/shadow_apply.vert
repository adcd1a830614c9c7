#version 330
// One floor quad over the shadow square; its fragments multiply the floor colour.
uniform mat4 u_viewproj;
uniform vec2 u_center;
uniform vec2 u_half;           // half extents (x, z) of the covered floor rectangle, metres
uniform float u_floor_y;
out vec2 v_uv;
void main() {
    int ids[6] = int[6](0, 1, 2, 0, 2, 3);
    int k = ids[gl_VertexID];
    vec2 c = vec2((k == 1 || k == 2) ? 1.0 : -1.0, (k >= 2) ? 1.0 : -1.0);
    v_uv = c * 0.5 + 0.5;
    vec2 q = u_center + c * u_half;
    gl_Position = u_viewproj * vec4(q.x, u_floor_y, q.y, 1.0);
}
