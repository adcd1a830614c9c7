#version 330
// Ray-cast capsule impostors: each body capsule (a "round cone": spheres of radius ra at
// A and rb at B joined by a tangent cone) is drawn as its bounding box (12 triangles);
// limb.frag intersects the view ray with the exact capsule. One static box mesh is
// replicated per capsule slot and reads its capsule from uniform arrays, so the whole
// body is one draw call of a few hundred triangles (the triangle count, not the pixel
// count, is what costs on Mesa's CPU rasterizer).
#define MAX_CAPS 64
uniform mat4 u_viewproj;
uniform vec4 u_a[MAX_CAPS];      // xyz = end A (world, metres), w = radius at A
uniform vec4 u_b[MAX_CAPS];      // xyz = end B, w = radius at B
uniform vec3 u_color[MAX_CAPS];

in vec3 in_corner;      // box corner in [-1, 1]^3 (y along the capsule axis)
in float in_cap;        // capsule slot

out vec3 v_world;
flat out vec4 v_a;
flat out vec4 v_b;
flat out vec3 v_color;

void main() {
    int c = int(in_cap + 0.5);
    vec4 A = u_a[c];
    vec4 B = u_b[c];
    vec3 d = B.xyz - A.xyz;
    float len = length(d);
    vec3 w = len > 1e-6 ? d / len : vec3(0.0, 1.0, 0.0);
    vec3 helper = abs(w.y) < 0.95 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 u = normalize(cross(helper, w));
    vec3 v = cross(w, u);
    float r = max(A.w, B.w) * 1.02;
    vec3 mid = 0.5 * (A.xyz + B.xyz);
    vec3 p = mid + u * (in_corner.x * r) + w * (in_corner.y * (0.5 * len + r)) + v * (in_corner.z * r);
    v_world = p;
    v_a = A;
    v_b = B;
    v_color = u_color[c];
    gl_Position = u_viewproj * vec4(p, 1.0);
}
