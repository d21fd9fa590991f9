#version 300 es
// The G-buffer's vertex stage: one vertex per triangle corner (drawArrays(3 F), no attributes),
// its position read from the mesh textures and taken to clip space with the library's matrices
// (render/shaders/gbuffer.vert.glsl). The triangle's index goes to the fragment stage, which
// decides coverage and evaluates every attribute at the pixel centre itself (gbuffer.frag.glsl
// says why); so that the GPU's own, coarser coverage never misses a pixel the exact test keeps,
// each triangle is grown by DILATE pixels on screen (its fragments outside are discarded).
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

ivec2 texel(int i) { return ivec2(i % TEX_WIDTH, i / TEX_WIDTH); }

vec4 clipOf(uint v) { return u_proj * (u_view * vec4(texelFetch(u_vtx, texel(int(v) * STRIDE), 0).xyz, 1.0)); }

void main() {
    int tri = gl_VertexID / 3, corner = gl_VertexID - 3 * tri;
    uvec4 f = texelFetch(u_faces, texel(tri), 0);
    // this corner (i), the previous (j) and the next (k) in the triangle's winding
    uint vi = corner == 0 ? f.x : corner == 1 ? f.y : f.z;
    uint vj = corner == 0 ? f.z : corner == 1 ? f.x : f.y;
    uint vk = corner == 0 ? f.y : corner == 1 ? f.z : f.x;
    vec4 ci = clipOf(vi), cj = clipOf(vj), ck = clipOf(vk);
    v_tri = tri;
    gl_Position = ci;
    if (ci.w <= 0.0 || cj.w <= 0.0 || ck.w <= 0.0) return;  // crosses the eye plane: clipped as it is
    vec2 si = (ci.xy / ci.w * 0.5 + 0.5) * u_viewport;
    vec2 sj = (cj.xy / cj.w * 0.5 + 0.5) * u_viewport;
    vec2 sk = (ck.xy / ck.w * 0.5 + 0.5) * u_viewport;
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
