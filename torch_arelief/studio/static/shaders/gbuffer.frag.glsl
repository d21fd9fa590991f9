#version 300 es
// The G-buffer's fragment stage, with the library's conventions (render/shaders/gbuffer.frag.glsl):
//   o_normal   = (n.xyz, k1)   unit normal facing the eye, interpolated k1
//   o_position = (p.xyz, k2)   camera space, interpolated k2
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
//
// Coverage, too, is decided here, as the library's rasteriser decides it: the pixel centre against
// the triangle's edges, the vertices snapped to 1/256 pixel (llvmpipe's sub-pixel grid), a shared
// edge owned by one side (a top-left rule); the vertex stage grew the triangle so that the GPU's
// coarser coverage (SwiftShader: 1/16 pixel) offers every such pixel. Measured at 160x120: 6
// silhouette pixels of one view were covered by one rasteriser only, and each moved L in its
// whole filter window.
precision highp float;
precision highp int;
precision highp usampler2D;

uniform mat4 u_view;
uniform vec2 u_focal;           // (P[0][0], P[1][1]) of the projection matrix
uniform ivec2 u_size;           // (W, H)
uniform highp sampler2D u_vtx;
uniform usampler2D u_faces;
uniform mat4 u_proj;

flat in int v_tri;

layout(location = 0) out vec4 o_normal;
layout(location = 1) out vec4 o_position;
// @EXTRA_DECL

// Interpolated normals that point away from the eye are bent until n . v = FACING_EPS.
const float FACING_EPS = 1e-3;

ivec2 texel(int i) { return ivec2(i % TEX_WIDTH, i / TEX_WIDTH); }
vec4 vtx(int v, int j) { return texelFetch(u_vtx, texel(v * STRIDE + j), 0); }

// Window position of a camera-space point, snapped to 1/256 pixel.
vec2 snapped(vec3 p) {
    vec4 c = u_proj * vec4(p, 1.0);
    vec2 s = (c.xy / c.w * 0.5 + 0.5) * vec2(u_size);
    return floor(s * 256.0 + 0.5) / 256.0;
}

// Whether the pixel centre q lies inside edge a -> b of a counter-clockwise triangle (on the edge:
// the side that sees it going up, or going left when horizontal, so one of two triangles owns it).
bool inside(vec2 a, vec2 b, vec2 q) {
    vec2 d = b - a, r = q - a;
    float e = d.x * r.y - d.y * r.x;
    return e > 0.0 || (e == 0.0 && (d.y > 0.0 || (d.y == 0.0 && d.x < 0.0)));
}

void main() {
    uvec4 f = texelFetch(u_faces, texel(v_tri), 0);
    int i0 = int(f.x), i1 = int(f.y), i2 = int(f.z);
    mat3 rot = mat3(u_view);
    vec4 a0 = vtx(i0, 0), a1 = vtx(i1, 0), a2 = vtx(i2, 0);
    vec3 p0 = (u_view * vec4(a0.xyz, 1.0)).xyz, p1 = (u_view * vec4(a1.xyz, 1.0)).xyz, p2 = (u_view * vec4(a2.xyz, 1.0)).xyz;
    if (p0.z < 0.0 && p1.z < 0.0 && p2.z < 0.0) {
        vec2 s0 = snapped(p0), s1 = snapped(p1), s2 = snapped(p2), q = gl_FragCoord.xy;
        if (!(inside(s0, s1, q) && inside(s1, s2, q) && inside(s2, s0, q))) discard;
    }
    // the ray from the eye through the pixel centre (row 0 of gl_FragCoord is the image bottom)
    vec2 ndc = gl_FragCoord.xy / vec2(u_size) * 2.0 - 1.0;
    vec3 dir = vec3(ndc.x / u_focal.x, ndc.y / u_focal.y, -1.0);
    // Moller-Trumbore: p0 + u e1 + v e2 = t dir
    vec3 e1 = p1 - p0, e2 = p2 - p0;
    vec3 h = cross(dir, e2);
    float det = dot(e1, h);
    vec3 s = -p0;
    float u = dot(s, h) / det;
    vec3 q = cross(s, e1);
    float w = dot(dir, q) / det;
    vec3 b = vec3(1.0 - u - w, u, w);
    vec4 c0 = vtx(i0, 1), c1 = vtx(i1, 1), c2 = vtx(i2, 1);
    vec3 pos = b.x * p0 + b.y * p1 + b.z * p2;
    vec3 vn = rot * (b.x * c0.xyz + b.y * c1.xyz + b.z * c2.xyz);
    vec2 k = b.x * vec2(a0.w, c0.w) + b.y * vec2(a1.w, c1.w) + b.z * vec2(a2.w, c2.w);
    vec3 v = normalize(-pos);
    vec3 n;
    if (dot(vn, vn) > 1e-20) {
        n = normalize(vn);
        if (!gl_FrontFacing) n = -n;
    } else {
        // Vertex normals cancelled out: the face normal, towards the eye.
        n = normalize(cross(e1, e2));
        if (dot(n, v) < 0.0) n = -n;
    }
    float c = dot(n, v);
    if (c < FACING_EPS) n = normalize(n + (FACING_EPS - c) * v);
    o_normal = vec4(n, k.x);
    o_position = vec4(pos, k.y);
    // @EXTRA_COPY
}
