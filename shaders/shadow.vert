#version 330
// Soft blob shadow, one instanced quad per body capsule (light from straight above),
// drawn into a small texture that maps the floor rectangle u_center +- u_half
// (blend MAX, so overlapping limbs do not darken twice). The quad covers the capsule's
// footprint on the floor, grown by the blur radius.
uniform vec2 u_center;
uniform vec2 u_half;           // half extents (x, z) of the covered floor rectangle, metres
uniform float u_floor_y;
in vec4 in_a;   // capsule end A (world, metres), radius
in vec4 in_b;   // capsule end B, radius
out vec2 v_q;                 // floor point (x, z)
flat out vec4 v_a;
flat out vec4 v_b;

float blur(vec4 e) { return e.w * 0.8 + max(e.y - u_floor_y, 0.0) * 0.3 + 0.02; }

void main() {
    int ids[6] = int[6](0, 1, 2, 0, 2, 3);
    int k = ids[gl_VertexID];
    vec2 a = in_a.xz, b = in_b.xz;
    vec2 d = b - a;
    float l = length(d);
    vec2 u = l > 1e-5 ? d / l : vec2(1.0, 0.0);
    vec2 v = vec2(-u.y, u.x);
    float e = max(in_a.w, in_b.w) + max(blur(in_a), blur(in_b));
    vec2 c = (k == 0 || k == 3) ? a - u * e : b + u * e;
    c += ((k >= 2) ? 1.0 : -1.0) * v * e;
    v_q = c;
    v_a = in_a;
    v_b = in_b;
    gl_Position = vec4((c - u_center) / u_half, 0.0, 1.0);
}
