#version 330
// The floor: a radial mesh (and grid lines) in the plane y = u_floor_y. All shading is
// per vertex (spotlight pool, distance fog, grid fade), so the fragment shader is a
// pass-through: the floor covers most of the screen and llvmpipe shades on the CPU.
uniform mat4 u_viewproj;
uniform float u_floor_y;
uniform vec2 u_origin;       // mesh origin (x, z), metres: snapped grid for lines
uniform vec2 u_center;       // floor point under the dancer (x, z)
uniform vec3 u_eye;
uniform vec3 u_base_color;   // floor (mesh) or grid-line colour
uniform vec3 u_fog_color;
uniform float u_alpha;       // 1 for the floor, grid-line opacity for lines
in vec2 in_xz;               // vertex offset from u_origin, metres
out vec4 v_color;
void main() {
    vec3 w = vec3(u_origin.x + in_xz.x, u_floor_y, u_origin.y + in_xz.y);
    vec2 dq = w.xz - u_center;
    float pool = 1.0 / (1.0 + 0.12 * dot(dq, dq));
    float dist = length(w - u_eye);
    float fog = clamp((dist - 4.0) / 18.0, 0.0, 1.0);
    vec3 col = mix(u_base_color * (0.55 + 0.6 * pool), u_fog_color, fog);
    v_color = vec4(col, u_alpha * (1.0 - fog) * (0.35 + 0.65 * pool));
    gl_Position = u_viewproj * vec4(w, 1.0);
}
