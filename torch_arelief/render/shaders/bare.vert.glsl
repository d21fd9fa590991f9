#version 330
// Baseline for benchmarks/bench_gbuffer.py: the least a renderer must do to get
// camera-space normals and depth.
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 a_position;
in vec3 a_normal;
out vec3 v_normal;
out float v_depth;
void main() {
    vec4 p = u_view * vec4(a_position, 1.0);
    v_normal = mat3(u_view) * a_normal;
    v_depth = -p.z;
    gl_Position = u_proj * p;
}
