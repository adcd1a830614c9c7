#version 330
// Exact ray / round-cone intersection (after Inigo Quilez, "intersectors", MIT), then
// key light + sky/ground hemisphere ambient + rim light + a soft specular highlight.
uniform mat4 u_viewproj;
uniform vec3 u_eye;
uniform vec3 u_light_dir;   // direction towards the key light (normalised)
uniform float u_floor_y;

in vec3 v_world;
flat in vec4 v_a;
flat in vec4 v_b;
flat in vec3 v_color;
out vec4 f_color;

// returns (t, normal) of the first hit, t < 0 when the ray misses
vec4 round_cone(vec3 ro, vec3 rd, vec3 pa, vec3 pb, float ra, float rb) {
    vec3 ba = pb - pa;
    vec3 oa = ro - pa;
    vec3 ob = ro - pb;
    float rr = ra - rb;
    float m0 = dot(ba, ba);
    float m1 = dot(ba, oa);
    float m2 = dot(ba, rd);
    float m3 = dot(rd, oa);
    float m5 = dot(oa, oa);
    float m6 = dot(ob, rd);
    float m7 = dot(ob, ob);
    float d2 = m0 - rr * rr;
    if (d2 > 1e-8) {
        float k2 = d2 - m2 * m2;
        float k1 = d2 * m3 - m1 * m2 + m2 * rr * ra;
        float k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0 - m0 * ra * ra;
        float h = k1 * k1 - k0 * k2;
        if (h < 0.0) return vec4(-1.0);
        float t = (-sqrt(h) - k1) / k2;
        float y = m1 - ra * rr + t * m2;
        if (y > 0.0 && y < d2) return vec4(t, normalize(d2 * (oa + t * rd) - ba * y));
    }
    float h1 = m3 * m3 - m5 + ra * ra;
    float h2 = m6 * m6 - m7 + rb * rb;
    if (max(h1, h2) < 0.0) return vec4(-1.0);
    vec4 r = vec4(1e20);
    if (h1 > 0.0) {
        float t = -m3 - sqrt(h1);
        r = vec4(t, (oa + t * rd) / ra);
    }
    if (h2 > 0.0) {
        float t = -m6 - sqrt(h2);
        if (t < r.x) r = vec4(t, (ob + t * rd) / rb);
    }
    return r;
}

void main() {
    vec3 rd = normalize(v_world - u_eye);
    vec4 hit = round_cone(u_eye, rd, v_a.xyz, v_b.xyz, v_a.w, v_b.w);
    if (hit.x <= 0.0 || hit.x > 1e19) discard;
    vec3 p = u_eye + hit.x * rd;
    vec4 clip = u_viewproj * vec4(p, 1.0);
    gl_FragDepth = 0.5 + 0.5 * clip.z / clip.w;
    vec3 n = normalize(hit.yzw);
    vec3 view = -rd;
    float nv = max(dot(n, view), 0.0);
    float diff = max(dot(n, u_light_dir), 0.0);
    vec3 ambient = mix(vec3(0.20, 0.17, 0.16), vec3(0.42, 0.45, 0.55), 0.5 + 0.5 * n.y);
    float s = max(dot(n, normalize(u_light_dir + view)), 0.0);
    s *= s; s *= s; s *= s; s *= s; s *= s;   // ~ pow(s, 32)
    float rim = 1.0 - nv;
    rim = rim * rim * rim * 0.45;
    float ao = mix(0.55, 1.0, clamp((p.y - u_floor_y) * 6.0, 0.0, 1.0));
    vec3 col = v_color * (ambient * ao + diff * vec3(0.85, 0.81, 0.75))
             + vec3(0.3 * s) + rim * vec3(0.55, 0.65, 0.9);
    f_color = vec4(col / (1.0 + 0.25 * col), 1.0);
}
