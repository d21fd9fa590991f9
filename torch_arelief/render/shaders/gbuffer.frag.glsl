#version 330
// G-buffer fragment stage: every channel in one pass, two float32 targets.
//   o_normal    = (n.xyz, k1)         n unit, facing the eye; interpolated k1
//   o_position  = (p.xyz, k2)         camera space; interpolated k2
// Everything else is derived after read-back, where it costs less than a third
// render target costs llvmpipe: coverage = (n != 0), depth = -p.z, and
// D = planar_weight(K, t) * K / |K| with the smooth planar ramp below (the same
// formula as torch_arelief.convexity.planar_ramp). D is formed from K after the
// supersampled K is averaged, so it is not written here; planar_weight is the
// GLSL statement of the rule for shaders that shade on the GPU.
//   o_extra[i]  = raw interpolated extra attributes; channels flagged in
//                 u_extra_normal are negated on back faces (two-sided), the
//                 rotation / renormalisation happens after read-back.
// Background is never written, so it keeps the clear value 0.

uniform bool u_ortho;          // view vector: (0,0,1) if orthographic, else towards the eye

in vec3 v_position;
in vec3 v_normal;
in vec2 v_curvature;

layout(location = 0) out vec4 o_normal;
layout(location = 1) out vec4 o_position;

#if N_EXTRA > 0
uniform vec4 u_extra_normal[N_EXTRA];   // 1 on channels that belong to a normal group
in vec4 v_extra[N_EXTRA];
layout(location = 2) out vec4 o_extra[N_EXTRA];
#endif

// Interpolated normals that point away from the eye (grazing front faces at
// silhouettes, where vertex normals and the face disagree) are bent until
// n . v = FACING_EPS: the smallest change that makes them face the eye.
const float FACING_EPS = 1e-3;

// Weight of D at curvature K: 0 below t / 2, 1 above 1.5 t, C1 between.
float planar_weight(vec2 K, float t) {
    return t > 0.0 ? smoothstep(0.5 * t, 1.5 * t, length(K)) : float(length(K) > 0.0);
}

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

    o_normal = vec4(n, v_curvature.x);
    o_position = vec4(v_position, v_curvature.y);
#if N_EXTRA > 0
    float s = gl_FrontFacing ? 1.0 : -1.0;
    for (int i = 0; i < N_EXTRA; ++i)
        o_extra[i] = v_extra[i] * mix(vec4(1.0), vec4(s), u_extra_normal[i]);
#endif
}
