#version 300 es
// One separable pass of the curvedness's normalised convolution (torch_arelief.relief.smoothed_stack):
// the sampled Gaussian g (filters.gaussian_kernels1d, radius ceil(truncate sigma)) correlated with
// [m, m n] along one axis, zero outside the image. The output grid is the image grown by one pixel
// on each side (the library pads by one before filtering, for the central differences at the border).
//   PASS 0: input = the G-buffer's normal target (n.xyz, m), read as (m, m n) = .wxyz (n = 0 on
//           background), W x H; output (W + 2) x H, along x;
//   PASS 1: input = pass 0's output, output (W + 2) x (H + 2), along y, as (n~, 0) = (F / max(M, MASS_EPS), 0).
// RADIUS (the kernel's radius) is #defined per kernel, so the loops unroll. Where the whole window
// lies inside the image (the input is linear in the taps), neighbouring taps k, k + 1
// are read as one bilinear sample between them (weights g_k + g_k+1, offset k + g_k+1 / (g_k +
// g_k+1); float32 textures filtered in float, OES_texture_float_linear): RADIUS + 1 fetches instead
// of 2 RADIUS + 1. Near the image's border the taps are fetched one by one, zero outside.
precision highp float;
precision highp int;
precision highp sampler2D;

#ifndef RADIUS
#define RADIUS 6
#endif
#ifndef PASS
#define PASS 0
#endif
#ifndef PAIRS
#define PAIRS 0        // 1: the bilinear pairs (needs linear filtering on float32 textures)
#endif
#define NPAIR ((RADIUS + 1) / 2)
#if PASS == 0
#define OUT(a) (a).wxyz   // (n, m) -> (m, m n) = (M, F.xyz)
#else
// the normalised convolution's quotient n~ = F / max(M, MASS_EPS), once per texel (not per read
// in relief.frag.glsl): (n~, 0)
const float MASS_EPS = 1e-4;
#define OUT(a) vec4((a).yzw / max((a).x, MASS_EPS), 0.0)
#endif

uniform sampler2D u_src;
uniform ivec2 u_size;             // (W, H) of the image
uniform vec2 u_srcSize;           // u_src's size in texels
uniform float u_g[2 * RADIUS + 1];
uniform float u_pw[NPAIR];        // pair j: weight g_k + g_k+1 (k = 2 j + 1; the last alone if RADIUS is odd)
uniform float u_po[NPAIR];        // ... and offset k + g_k+1 / (g_k + g_k+1)
uniform sampler2D u_spans;        // per image row p.y (texel p.y + 1, rows -1 .. H): the columns this
                                  // pass computes, (lo, hi) of pass 0 in .xy, of pass 1 in .zw (pipeline.js)
out vec4 o_color;

vec4 sourceAt(ivec2 q) {
#if PASS == 0
    if (q.x < 0 || q.x >= u_size.x) return vec4(0.0);
    return texelFetch(u_src, q, 0);
#else
    if (q.y < 0 || q.y >= u_size.y) return vec4(0.0);
    return texelFetch(u_src, ivec2(q.x + 1, q.y), 0);  // pass 0's output is shifted by one column
#endif
}

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
#if PASS == 0
    ivec2 p = ivec2(t.x - 1, t.y);
    const ivec2 axis = ivec2(1, 0);
    int c = p.x, extent = u_size.x;
#else
    ivec2 p = ivec2(t.x - 1, t.y - 1);
    const ivec2 axis = ivec2(0, 1);
    int c = p.y, extent = u_size.y;
#endif
    // Outside its row's span a pixel is either 0 exactly (pass 0: no foreground within RADIUS columns)
    // or read by nothing (no foreground pixel within one step of it, pass 1, or of the pass 1 pixels
    // that read it): 0, without a fetch.
    vec4 span = texelFetch(u_spans, ivec2(p.y + 1, 0), 0);
#if PASS == 0
    if (float(p.x) < span.x || float(p.x) > span.y) { o_color = vec4(0.0); return; }
#else
    if (float(p.x) < span.z || float(p.x) > span.w) { o_color = vec4(0.0); return; }
#endif
    vec4 acc = vec4(0.0);
#if PAIRS
    if (c - RADIUS >= 0 && c + RADIUS < extent) {
        vec2 size = u_srcSize;
#if PASS == 0
        vec2 base = (vec2(p) + 0.5) / size;
#else
        vec2 base = (vec2(p.x + 1, p.y) + 0.5) / size;
#endif
        vec2 step = vec2(axis) / size;
        acc = u_g[RADIUS] * texture(u_src, base);
        for (int j = 0; j < NPAIR; j++) {
            acc += u_pw[j] * (texture(u_src, base + u_po[j] * step) + texture(u_src, base - u_po[j] * step));
        }
        o_color = OUT(acc);
        return;
    }
#endif
    for (int k = 0; k <= 2 * RADIUS; k++) {
        acc += u_g[k] * sourceAt(p + (k - RADIUS) * axis);
    }
    o_color = OUT(acc);
}
