#version 300 es
// The G-buffer's vertex stage, as torch_arelief/render/shaders/gbuffer.vert.glsl: object -> camera
// space with the library's view matrix (rigid, so its 3x3 also turns normals). The page declares
// the extra per-vertex vec4 slots (multi-scale smoothed normals) at the marker line below.
precision highp float;

uniform mat4 u_view;   // world -> camera
uniform mat4 u_proj;   // camera -> clip

layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec2 a_curvature;   // (k1, k2), inverse mesh units

out vec3 v_position;   // camera space
out vec3 v_normal;     // camera space, not normalised
out vec2 v_curvature;
// @EXTRA_DECL

void main() {
    vec4 p = u_view * vec4(a_position, 1.0);
    v_position = p.xyz;
    v_normal = mat3(u_view) * a_normal;
    v_curvature = a_curvature;
    // @EXTRA_COPY
    gl_Position = u_proj * p;
}
