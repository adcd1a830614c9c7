#version 330
// Blob coverage (0..1) of one capsule; softer and fainter the higher it is above the floor.
uniform float u_floor_y;
in vec2 v_q;
flat in vec4 v_a;
flat in vec4 v_b;
out vec4 f_color;
void main() {
    vec2 ab = v_b.xz - v_a.xz;
    float l2 = dot(ab, ab);
    float t = l2 > 1e-8 ? clamp(dot(v_q - v_a.xz, ab) / l2, 0.0, 1.0) : 0.0;
    float d = length(v_q - (v_a.xz + t * ab));
    float r = mix(v_a.w, v_b.w, t);
    float h = max(mix(v_a.y, v_b.y, t) - u_floor_y, 0.0);
    float soft = r * 0.8 + h * 0.3 + 0.02;
    float s = (1.0 - smoothstep(r * 0.2, r + soft, d)) * mix(1.0, 0.3, clamp(h / 1.4, 0.0, 1.0));
    f_color = vec4(s, s, s, 1.0);
}
