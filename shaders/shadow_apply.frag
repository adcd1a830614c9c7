#version 330
// Blend (DST_COLOR, ZERO): the floor is multiplied by 1 - strength * coverage.
uniform sampler2D u_shadow;
uniform float u_strength;
in vec2 v_uv;
out vec4 f_color;
void main() {
    f_color = vec4(vec3(1.0 - u_strength * texture(u_shadow, v_uv).r), 1.0);
}
