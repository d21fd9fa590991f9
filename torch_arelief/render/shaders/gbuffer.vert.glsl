#version 330
// G-buffer vertex stage: object -> camera space. The view matrix is rigid, so
// its upper 3x3 also rotates normals (no inverse-transpose needed).
// Defines: N_EXTRA (number of vec4 extra-attribute slots, 0 allowed).

uniform mat4 u_view;        // world -> camera
uniform mat4 u_proj;        // camera -> clip

in vec3 a_position;
in vec3 a_normal;
in vec2 a_curvature;        // (k1, k2), inverse mesh units

out vec3 v_position;        // camera space
out vec3 v_normal;          // camera space, not normalised (renormalised per pixel)
out vec2 v_curvature;

#if N_EXTRA > 0
in vec4 a_extra[N_EXTRA];
out vec4 v_extra[N_EXTRA];
#endif

void main() {
    vec4 p = u_view * vec4(a_position, 1.0);
    v_position = p.xyz;
    v_normal = mat3(u_view) * a_normal;
    v_curvature = a_curvature;
#if N_EXTRA > 0
    for (int i = 0; i < N_EXTRA; ++i) v_extra[i] = a_extra[i];
#endif
    gl_Position = u_proj * p;
}
