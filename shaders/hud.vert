#version 330
// HUD quads in pixels (origin top-left).
uniform vec2 u_screen;
in vec2 in_pos;
in vec2 in_uv;
in vec4 in_color;
in float in_mode;   // 0: glyph from the font atlas, 1: solid, 2: disc
out vec2 v_uv;
out vec4 v_color;
flat out int v_mode;
void main() {
    vec2 ndc = vec2(in_pos.x / u_screen.x * 2.0 - 1.0, 1.0 - in_pos.y / u_screen.y * 2.0);
    v_uv = in_uv;
    v_color = in_color;
    v_mode = int(in_mode + 0.5);
    gl_Position = vec4(ndc, 0.0, 1.0);
}
