#version 330
// G-buffer fragment stage: every channel in one pass, float32 targets.
//   o_normal    = (n.xyz, coverage)   n unit, facing the eye
//   o_position  = (p.xyz, depth)      camera space, depth = -p.z
//   o_curvature = (k1, k2, D1, D2)    D = K / |K|, 0 where |K| < u_planar
//   o_extra[i]  = raw interpolated extra attributes; channels flagged in
//                 u_extra_normal are negated on back faces (two-sided), the
//                 rotation / renormalisation happens after read-back.
// Background is never written, so it keeps the clear value 0.

uniform bool u_ortho;          // view vector: (0,0,1) if orthographic, else towards the eye
uniform float u_planar;        // |K| below this is planar: D = 0

in vec3 v_position;
in vec3 v_normal;
in vec2 v_curvature;

layout(location = 0) out vec4 o_normal;
layout(location = 1) out vec4 o_position;
layout(location = 2) out vec4 o_curvature;

#if N_EXTRA > 0
uniform vec4 u_extra_normal[N_EXTRA];   // 1 on channels that belong to a normal group
in vec4 v_extra[N_EXTRA];
layout(location = 3) out vec4 o_extra[N_EXTRA];
#endif

// Interpolated normals that point away from the eye (grazing front faces at
// silhouettes, where vertex normals and the face disagree) are bent until
// n . v = FACING_EPS: the smallest change that makes them face the eye.
const float FACING_EPS = 1e-3;

void main() {
    vec3 v = u_ortho ? vec3(0.0, 0.0, 1.0) : normalize(-v_position);
    vec3 n;
    if (dot(v_normal, v_normal) > 1e-20) {
        n = normalize(v_normal);
        if (!gl_FrontFacing) n = -n;
    } else {
        // Vertex normals cancelled out: fall back to the face normal.
        n = normalize(cross(dFdx(v_position), dFdy(v_position)));
        if (dot(n, v) < 0.0) n = -n;
    }
    float c = dot(n, v);
    if (c < FACING_EPS) n = normalize(n + (FACING_EPS - c) * v);

    float len_k = length(v_curvature);
    vec2 d = len_k >= u_planar && len_k > 0.0 ? v_curvature / len_k : vec2(0.0);

    o_normal = vec4(n, 1.0);
    o_position = vec4(v_position, -v_position.z);
    o_curvature = vec4(v_curvature, d);
#if N_EXTRA > 0
    float s = gl_FrontFacing ? 1.0 : -1.0;
    for (int i = 0; i < N_EXTRA; ++i)
        o_extra[i] = v_extra[i] * mix(vec4(1.0), vec4(s), u_extra_normal[i]);
#endif
}
