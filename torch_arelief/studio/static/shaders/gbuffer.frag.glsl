#version 300 es
// The G-buffer's attribute pass, one full-screen pass after the visibility pass (which left each
// pixel's visible triangle in u_id), with the library's conventions (render/shaders/gbuffer.frag.glsl):
//   o_normal   = (n.xyz, 1)    unit normal facing the eye and the mask: (n, m) is also the curvedness's
//                              blur input (m, m n) read swizzled (blur.frag.glsl), so no third target
//   o_attr     = (depth, k1, k2, 0)   depth = -z in camera space, interpolated k1, k2 (in2's layout)
//   o_extra_i  = the interpolated extra attributes (smoothed normals, renormalised later)
// Background keeps the clear value 0.
//
// Every attribute is interpolated with the barycentric coordinates of the point where the ray
// through the pixel centre meets the triangle (camera space, float32): that is what perspective-
// correct interpolation computes, without the GPU's sub-pixel snapping of vertex positions.
// SwiftShader snaps to 1/16 pixel, llvmpipe (the library's rasteriser here) to 1/256: the
// interpolated normals differed by 1.4e-3 at the 90th percentile (measured at 160x120), enough to
// move D across its planar ramp; evaluated at the exact pixel centre they agree to the snapping
// of the reference alone.
// Coverage is the visibility step's (js/visibility.js or visibility.frag.glsl).
precision highp float;
precision highp int;
precision highp usampler2D;

uniform mat4 u_view;
uniform vec3 u_eye;             // the eye in the mesh's space
uniform vec2 u_focal;           // (P[0][0], P[1][1]) of the projection matrix
uniform ivec2 u_size;           // (W, H)
uniform highp sampler2D u_vtx;
uniform usampler2D u_faces;
uniform highp sampler2D u_id;   // the visibility pass: triangle index + 1, 0 on background


layout(location = 0) out vec4 o_normal;
layout(location = 1) out vec4 o_attr;
// @EXTRA_DECL

// Interpolated normals that point away from the eye are bent until n . v = FACING_EPS.
const float FACING_EPS = 1e-3;

// TEX_WIDTH = 1 << TEX_SHIFT: a mask and a shift (SwiftShader runs integer division lane by lane)
#ifdef TEX_SHIFT
ivec2 texel(int i) { return ivec2(i & (TEX_WIDTH - 1), i >> TEX_SHIFT); }
#else
ivec2 texel(int i) { return ivec2(i % TEX_WIDTH, i / TEX_WIDTH); }
#endif
vec4 vtx(int v, int j) { return texelFetch(u_vtx, texel(v * STRIDE + j), 0); }

void main() {
    // the G-buffer's rows count from the image top (in0's order, pipeline.js); the visibility's and
    // gl_FragCoord's here from the bottom: fc = the window position in GL's rows
    vec2 fc = vec2(gl_FragCoord.x, float(u_size.y) - gl_FragCoord.y);
    int id = int(texelFetch(u_id, ivec2(fc), 0).x + 0.5);
    if (id == 0) {  // background: every target keeps 0
        o_normal = vec4(0.0);
        o_attr = vec4(0.0);
        // @EXTRA_ZERO
        return;
    }
    uvec4 f = texelFetch(u_faces, texel(id - 1), 0);
    int i0 = int(f.x), i1 = int(f.y), i2 = int(f.z);
    mat3 rot = mat3(u_view);
    vec4 a0 = vtx(i0, 0), a1 = vtx(i1, 0), a2 = vtx(i2, 0);
    // the ray from the eye through the pixel centre, in
    // camera space (dir) and turned into the mesh's space (the triangle is not transformed: dot and
    // cross products are the same in both)
    vec2 ndc = fc / vec2(u_size) * 2.0 - 1.0;
    vec3 dir = vec3(ndc.x / u_focal.x, ndc.y / u_focal.y, -1.0);
    vec3 dirw = dir * rot;  // transpose(rot) * dir
    // Moller-Trumbore: p0 + u e1 + v e2 = eye + t dir
    vec3 e1 = a1.xyz - a0.xyz, e2 = a2.xyz - a0.xyz;
    vec3 h = cross(dirw, e2);
    float inv = 1.0 / dot(e1, h);  // 1 / det
    vec3 s = u_eye - a0.xyz;
    float u = dot(s, h) * inv;
    vec3 q = cross(s, e1);
    float w = dot(dirw, q) * inv;
    float depth = dot(e2, q) * inv;  // t: the camera-space hit point is t dir, its depth -z = t
    vec3 b = vec3(1.0 - u - w, u, w);
    vec4 c0 = vtx(i0, 1), c1 = vtx(i1, 1), c2 = vtx(i2, 1);
    vec3 vn = rot * (b.x * c0.xyz + b.y * c1.xyz + b.z * c2.xyz);
    vec2 k = b.x * vec2(a0.w, c0.w) + b.y * vec2(a1.w, c1.w) + b.z * vec2(a2.w, c2.w);
    vec3 v = normalize(-dir);
    vec3 n;
    if (dot(vn, vn) > 1e-20) {
        n = normalize(vn);  // back faces are culled: every visible triangle faces the eye
    } else {
        // Vertex normals cancelled out: the face normal, towards the eye.
        n = normalize(rot * cross(e1, e2));
        if (dot(n, v) < 0.0) n = -n;
    }
    float c = dot(n, v);
    if (c < FACING_EPS) n = normalize(n + (FACING_EPS - c) * v);
    o_normal = vec4(n, 1.0);
    o_attr = vec4(depth, k, 0.0);
    // @EXTRA_COPY
}
