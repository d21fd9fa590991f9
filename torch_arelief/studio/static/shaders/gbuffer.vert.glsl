#version 300 es
// The G-buffer's vertex stage: one vertex per triangle corner (drawArrays(3 F), no attributes),
// its position read from the mesh textures and taken to clip space with the library's matrices
// (render/shaders/gbuffer.vert.glsl). The triangle's index goes to the fragment stage, which
// evaluates every attribute at the pixel centre itself (gbuffer.frag.glsl says why).
precision highp float;
precision highp int;
precision highp usampler2D;

uniform mat4 u_view;            // world -> camera
uniform mat4 u_proj;            // camera -> clip
uniform highp sampler2D u_vtx;  // per vertex, STRIDE texels: (p.xyz, k1), (n.xyz, k2), extra slots...
uniform usampler2D u_faces;     // per triangle: (i0, i1, i2, -)

flat out int v_tri;

ivec2 texel(int i) { return ivec2(i % TEX_WIDTH, i / TEX_WIDTH); }

void main() {
    int tri = gl_VertexID / 3, corner = gl_VertexID - 3 * tri;
    uvec4 f = texelFetch(u_faces, texel(tri), 0);
    int v = int(corner == 0 ? f.x : corner == 1 ? f.y : f.z);
    vec3 p = texelFetch(u_vtx, texel(v * STRIDE), 0).xyz;
    v_tri = tri;
    gl_Position = u_proj * (u_view * vec4(p, 1.0));
}
