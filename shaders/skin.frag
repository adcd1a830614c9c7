#version 330
// Key light + sky/ground hemisphere ambient + rim light + a soft specular highlight
// (the capsules' lighting, limb.frag), on the skinned mesh's interpolated normal.
uniform vec3 u_eye;
uniform vec3 u_light_dir;

in vec3 v_world;
in vec3 v_normal;
in vec4 v_color;
out vec4 f_color;

void main() {
    vec3 n = normalize(v_normal);
    vec3 v = normalize(u_eye - v_world);
    if (dot(n, v) < 0.0) n = -n;  // a back face (double-sided material) or a silhouette
    float key = max(dot(n, u_light_dir), 0.0);
    float hemi = 0.5 + 0.5 * n.y;
    vec3 ambient = mix(vec3(0.22, 0.20, 0.19), vec3(0.42, 0.45, 0.52), hemi);
    float rim = pow(1.0 - max(dot(n, v), 0.0), 3.0);
    vec3 h = normalize(u_light_dir + v);
    float spec = pow(max(dot(n, h), 0.0), 32.0) * 0.18;
    vec3 c = v_color.rgb * (ambient + 0.85 * key) + vec3(0.25, 0.28, 0.35) * rim + spec;
    f_color = vec4(c, 1.0);
}
