#version 300 es
// The G-buffer's fragment stage, as torch_arelief/render/shaders/gbuffer.frag.glsl (two float32
// targets; background keeps the clear value 0):
//   o_normal   = (n.xyz, k1)   unit normal facing the eye, interpolated k1
//   o_position = (p.xyz, k2)   camera space, interpolated k2
//   o_extra_i  = the raw interpolated extra attributes (smoothed normals, renormalised later)
precision highp float;

in vec3 v_position;
in vec3 v_normal;
in vec2 v_curvature;
// @EXTRA_DECL

layout(location = 0) out vec4 o_normal;
layout(location = 1) out vec4 o_position;

// Interpolated normals that point away from the eye are bent until n . v = FACING_EPS.
const float FACING_EPS = 1e-3;

void main() {
    vec3 v = normalize(-v_position);
    vec3 n;
    if (dot(v_normal, v_normal) > 1e-20) {
        n = normalize(v_normal);
        if (!gl_FrontFacing) n = -n;
    } else {
        n = normalize(cross(dFdx(v_position), dFdy(v_position)));
        if (dot(n, v) < 0.0) n = -n;
    }
    float c = dot(n, v);
    if (c < FACING_EPS) n = normalize(n + (FACING_EPS - c) * v);
    o_normal = vec4(n, v_curvature.x);
    o_position = vec4(v_position, v_curvature.y);
    // @EXTRA_COPY
}
