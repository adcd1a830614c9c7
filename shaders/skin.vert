#version 330
// Linear-blend skinning: each vertex is moved by up to 4 joint matrices read from a
// float texture (4 texels per joint: the columns of its 4x4 skinning matrix).
uniform mat4 u_viewproj;
uniform sampler2D u_joints;

in vec3 in_pos;
in vec3 in_normal;
in vec4 in_color;
in vec4 in_joints;
in vec4 in_weights;

out vec3 v_world;
out vec3 v_normal;
out vec4 v_color;

mat4 joint_matrix(int j) {
    return mat4(texelFetch(u_joints, ivec2(0, j), 0), texelFetch(u_joints, ivec2(1, j), 0),
                texelFetch(u_joints, ivec2(2, j), 0), texelFetch(u_joints, ivec2(3, j), 0));
}

void main() {
    mat4 m = in_weights.x * joint_matrix(int(in_joints.x))
           + in_weights.y * joint_matrix(int(in_joints.y))
           + in_weights.z * joint_matrix(int(in_joints.z))
           + in_weights.w * joint_matrix(int(in_joints.w));
    vec4 w = m * vec4(in_pos, 1.0);
    v_world = w.xyz;
    v_normal = mat3(m) * in_normal;
    v_color = in_color;
    gl_Position = u_viewproj * w;
}
