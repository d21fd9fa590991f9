#version 300 es
// The G-buffer's visibility pass, vertex stage: one vertex per triangle corner (drawArrays(3 F), no
// attributes), its position read from the mesh texture and taken to clip space with the library's
// matrices (render/shaders/gbuffer.vert.glsl). Coverage is decided in the fragment stage as the
// library's rasteriser decides it (gbuffer.frag.glsl): so that the GPU's own, coarser coverage never
// misses a pixel that test keeps, each triangle is grown by DILATE pixels on screen. The triangle's
// index and its three window positions snapped to 1/256 pixel go to the fragment stage, flat.
precision highp float;
precision highp int;
precision highp usampler2D;

uniform mat4 u_view;            // world -> camera
uniform mat4 u_proj;            // camera -> clip
uniform highp sampler2D u_vtx;  // per vertex, STRIDE texels: (p.xyz, k1), (n.xyz, k2), extra slots...
uniform usampler2D u_faces;     // per triangle: (i0, i1, i2, -)
uniform vec2 u_viewport;        // (W, H)
const float DILATE = 0.25;      // pixels; SwiftShader snaps vertices to 1/16 pixel

flat out int v_tri;
flat out vec4 v_s01;            // snapped window positions of corners 0 and 1
flat out vec2 v_s2;             // ... and corner 2

ivec2 texel(int i) { return ivec2(i % TEX_WIDTH, i / TEX_WIDTH); }
vec4 clipOf(uint v) { return u_proj * (u_view * vec4(texelFetch(u_vtx, texel(int(v) * STRIDE), 0).xyz, 1.0)); }
vec2 windowOf(vec4 c) { return (c.xy / c.w * 0.5 + 0.5) * u_viewport; }
vec2 snap(vec2 s) { return floor(s * 256.0 + 0.5) / 256.0; }

void main() {
    int tri = gl_VertexID / 3, corner = gl_VertexID - 3 * tri;
    uvec4 f = texelFetch(u_faces, texel(tri), 0);
    vec4 c0 = clipOf(f.x), c1 = clipOf(f.y), c2 = clipOf(f.z);
    v_tri = tri;
    // this corner (i), the previous (j) and the next (k) in the triangle's winding
    vec4 ci = corner == 0 ? c0 : corner == 1 ? c1 : c2;
    vec4 cj = corner == 0 ? c2 : corner == 1 ? c0 : c1;
    vec4 ck = corner == 0 ? c1 : corner == 1 ? c2 : c0;
    gl_Position = ci;
    v_s01 = vec4(-1e9);
    v_s2 = vec2(-1e9);
    if (c0.w <= 0.0 || c1.w <= 0.0 || c2.w <= 0.0) return;  // crosses the eye plane: clipped as it is
    v_s01 = vec4(snap(windowOf(c0)), snap(windowOf(c1)));
    v_s2 = snap(windowOf(c2));
    vec2 si = windowOf(ci), sj = windowOf(cj), sk = windowOf(ck);
    vec2 e1 = si - sj, e2 = sk - si;
    float area = e1.x * e2.y - e1.y * e2.x;   // > 0: counter-clockwise, front-facing
    if (area <= 0.0 || dot(e1, e1) == 0.0 || dot(e2, e2) == 0.0) return;
    vec2 n1 = normalize(vec2(e1.y, -e1.x)), n2 = normalize(vec2(e2.y, -e2.x));  // outward edge normals
    vec2 off = DILATE * (n1 + n2) / max(1.0 + dot(n1, n2), 0.05);
    float len = length(off);
    if (len > 4.0) off *= 4.0 / len;  // a needle's tip: long enough, the exact test discards the rest
    vec2 ndc = (si + off) / u_viewport * 2.0 - 1.0;
    gl_Position = vec4(ndc * ci.w, ci.z, ci.w);
}
