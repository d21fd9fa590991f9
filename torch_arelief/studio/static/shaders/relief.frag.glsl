#version 300 es
// The descriptor per pixel (torch_arelief.relief, rasterizer._assemble, styles.exaggerated) from the
// G-buffer and the two blur passes:
//   n~ = F / max(M, MASS_EPS) on the grown grid (the second blur pass's output); J = central differences of n~ (kornia's "diff",
//   [-1/2, 0, 1/2]); L = |J|_F (0 where |J|^2 <= NORM_EPS^2) on foreground pixels;
//   D = w(|K|) K / |K| with the planar ramp w = smoothstep(t / 2, 3 t / 2, |K|) (convexity.planar_ramp);
//   S = D tanh(L / L0).
// Exaggerated shading (N_EXTRA > 0): n_i = normalize(R x_i) per scale, base = n_b . l,
// detail = sum_{i<b} k_i clamp(a n_i . l_{i+1}, -1, 1) / k_b (views._exaggerated_terms).
// Targets: in0 = (s1, s2, mask, base), in1 = (n.xyz, detail); in2 = (depth, k1, k2, 0) is the
// G-buffer's second target itself - the inputs
// of view.frag.glsl and the styles' shaders, in the library's row order (row 0 = the image top; the
// G-buffer and the blur passes are in GL's, bottom first).
// FIT_L0 (a variant): in0 = (L, 0, mask, 0), read back once to fit L0 (relief.auto_scale).
precision highp float;
precision highp int;
precision highp sampler2D;

#ifndef N_EXTRA
#define N_EXTRA 0
#endif
#ifndef FIT_L0
#define FIT_L0 0
#endif

uniform sampler2D u_g0;      // (n.xyz, m)
uniform sampler2D u_g1;      // (depth, k1, k2, 0)
uniform sampler2D u_blur;    // (n~, 0) = (F / max(M, MASS_EPS), 0) on the grown grid (texel = pixel + 1; blur.frag.glsl)
uniform float u_scale;       // L0
uniform float u_threshold;   // the mesh's planar threshold t
#if N_EXTRA > 0
#if N_EXTRA > 0
uniform sampler2D u_extra0;
#endif
#if N_EXTRA > 1
uniform sampler2D u_extra1;
#endif
#if N_EXTRA > 2
uniform sampler2D u_extra2;
#endif
#if N_EXTRA > 3
uniform sampler2D u_extra3;
#endif
#if N_EXTRA > 4
uniform sampler2D u_extra4;
#endif
#if N_EXTRA > 5
uniform sampler2D u_extra5;
#endif
uniform mat3 u_rot;          // world -> camera rotation (the view matrix's 3x3)
uniform vec3 u_light;
uniform float u_contrast;
uniform int u_scales;        // b
uniform float u_k[8];        // the scale weights k_0 .. k_b
#endif

layout(location = 0) out vec4 o_in0;
layout(location = 1) out vec4 o_in1;

const float NORM_EPS = 1e-6;
const float DIRECTION_EPS = 1e-6;

vec3 smoothedAt(ivec2 q) {
    return texelFetch(u_blur, q + 1, 0).xyz;
}

vec3 safeNormalize(vec3 x) {
    return x * inversesqrt(max(dot(x, x), DIRECTION_EPS * DIRECTION_EPS));
}

void main() {
    // the output row counts from the top; the G-buffer's from the bottom
    ivec2 p = ivec2(gl_FragCoord.xy);  // the G-buffer's rows count from the top too
    vec4 g0 = texelFetch(u_g0, p, 0);
    vec4 g1 = texelFetch(u_g1, p, 0);
    vec3 n = g0.xyz;
    float mask = g0.w;
    if (mask == 0.0) {
        o_in0 = vec4(0.0);
        o_in1 = vec4(0.0);
        return;
    }
    vec3 gx = 0.5 * (smoothedAt(p + ivec2(1, 0)) - smoothedAt(p - ivec2(1, 0)));
    vec3 gy = 0.5 * (smoothedAt(p + ivec2(0, 1)) - smoothedAt(p - ivec2(0, 1)));
    float sq = dot(gx, gx) + dot(gy, gy);
    float L = sq > NORM_EPS * NORM_EPS ? sqrt(sq) : 0.0;
#if FIT_L0
    o_in0 = vec4(L, 0.0, mask, 0.0);
    o_in1 = vec4(n, 0.0);
#else
    vec2 K = g1.yz;
    float lk = length(K);
    float w = u_threshold > 0.0 ? smoothstep(0.5 * u_threshold, 1.5 * u_threshold, lk) : float(lk > 0.0);
    vec2 D = (lk > 0.0 && w > 0.0) ? K * (w / lk) : vec2(0.0);
    // tanh(x) for x >= 0 without the overflow of (e^x - e^-x) / (e^x + e^-x): SwiftShader's tanh
    // returned 0.77 for tanh(40) (measured); tanh(9) is 1 in float32.
    float x = L / u_scale;
    float ln = x > 9.0 ? 1.0 : 1.0 - 2.0 / (exp(2.0 * x) + 1.0);
    vec2 s = D * ln;
    float base = 0.0, detail = 0.0;
#if N_EXTRA > 0
    float ch[4 * N_EXTRA];
    // sampler arrays take only constant indices in GLSL ES 3.00: one fetch per slot
#if N_EXTRA > 0
    { vec4 e = texelFetch(u_extra0, p, 0); ch[0] = e.x; ch[1] = e.y; ch[2] = e.z; ch[3] = e.w; }
#endif
#if N_EXTRA > 1
    { vec4 e = texelFetch(u_extra1, p, 0); ch[4] = e.x; ch[5] = e.y; ch[6] = e.z; ch[7] = e.w; }
#endif
#if N_EXTRA > 2
    { vec4 e = texelFetch(u_extra2, p, 0); ch[8] = e.x; ch[9] = e.y; ch[10] = e.z; ch[11] = e.w; }
#endif
#if N_EXTRA > 3
    { vec4 e = texelFetch(u_extra3, p, 0); ch[12] = e.x; ch[13] = e.y; ch[14] = e.z; ch[15] = e.w; }
#endif
#if N_EXTRA > 4
    { vec4 e = texelFetch(u_extra4, p, 0); ch[16] = e.x; ch[17] = e.y; ch[18] = e.z; ch[19] = e.w; }
#endif
#if N_EXTRA > 5
    { vec4 e = texelFetch(u_extra5, p, 0); ch[20] = e.x; ch[21] = e.y; ch[22] = e.z; ch[23] = e.w; }
#endif
    vec3 nb = safeNormalize(u_rot * vec3(ch[3 * u_scales], ch[3 * u_scales + 1], ch[3 * u_scales + 2]));
    base = dot(nb, u_light);
    vec3 fine = safeNormalize(u_rot * vec3(ch[0], ch[1], ch[2]));
    for (int i = 0; i < u_scales; i++) {
        int j = 3 * (i + 1);
        vec3 coarse = safeNormalize(u_rot * vec3(ch[j], ch[j + 1], ch[j + 2]));
        vec3 lp = safeNormalize(u_light - coarse * dot(coarse, u_light));
        detail += u_k[i] * clamp(u_contrast * dot(fine, lp), -1.0, 1.0);
        fine = coarse;
    }
    detail /= u_k[u_scales];
#endif
    o_in0 = vec4(s, mask, base);
    o_in1 = vec4(n, detail);
#endif
}
