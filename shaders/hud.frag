#version 330
// HUD: glyphs from the font atlas, solid quads and anti-aliased discs. u_solid = 1 for the
// opaque panels pass: a uniform branch, so those many pixels never touch the texture.
uniform sampler2D u_font;
uniform int u_solid;
in vec2 v_uv;
in vec4 v_color;
flat in int v_mode;
out vec4 f_color;
void main() {
    if (u_solid == 1) {
        f_color = v_color;
        return;
    }
    float a;
    if (v_mode == 0) {
        a = texture(u_font, v_uv).r;
    } else if (v_mode == 2) {
        float d = length(v_uv * 2.0 - 1.0);
        a = 1.0 - smoothstep(1.0 - 2.0 * fwidth(d), 1.0, d);
    } else {
        a = 1.0;
    }
    f_color = vec4(v_color.rgb, v_color.a * a);
}
