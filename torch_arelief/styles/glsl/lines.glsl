// Lines (torch_arelief.styles.lines): iso-contours of the relief value r = ARM(S) at the levels
// u_lineLevels (u_lineLevelCount of them; 0: the registry's 0.25, 0.75), u_lineWidth pixels wide
// (<= 0: the registry's 1.5). r is first smoothed: r_s(p) = sum_q w(q - p) fg(q) r(q) / sum_q w(q - p) fg(q),
// w(o) = exp(-|o|^2 / (2 * 1.5^2)) for |o.x|, |o.y| <= 4 (lines.SMOOTHING, SMOOTHING_RADIUS; taps outside
// the image count as nothing, as torch's zero-padded convolution), fg = coverage > 0. Then
// d = |r_s - level| / max(|grad r_s|, 1e-3), grad r_s the mean of the available one-sided differences per
// axis (a neighbour counts where its coverage > 0; clamp-to-edge borders),
// E = max_level clamp(width / 2 + 1/2 - d, 0, 1), pixel = paper (1 - E) + ink E (black on white).
// The outline (styles/glsl/outline.glsl) is drawn over it as for every style. The neighbours' r are
// looked up here from their S (u_in0.xy) through the same ARM lookup as the page's main().
uniform vec4 u_lineLevels;
uniform int u_lineLevelCount;
uniform float u_lineWidth;

#define LINE_SMOOTH_R 4

float lineRelief(ivec2 q, out float fg) {
    vec4 t = texelFetch(u_in0, q, 0);
    fg = t.z > 0.0 ? 1.0 : 0.0;
#if READS_ARM
    return clamp(gridSample(u_arm, vec2(t.x, -t.y), u_armUV).r, 0.0, 1.0) * fg;
#else
    return 0.0;
#endif
}

float lineWeight(int o) {
    float x = float(o);
    return exp(-(x * x) / (2.0 * 1.5 * 1.5));
}

vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    ivec2 px = ivec2(int(gl_FragCoord.x), u_height - 1 - int(gl_FragCoord.y));
    ivec2 size = textureSize(u_in0, 0);
    float fg = mask > 0.0 ? 1.0 : 0.0;
    // the smoothed r at p and at its four neighbours (east, west, the row below, the row above),
    // each clamped to the image (torch's replicate padding of r_s)
    ivec2 c[5];
    c[0] = px;
    c[1] = clamp(px + ivec2(1, 0), ivec2(0), size - 1);
    c[2] = clamp(px - ivec2(1, 0), ivec2(0), size - 1);
    c[3] = clamp(px + ivec2(0, 1), ivec2(0), size - 1);
    c[4] = clamp(px - ivec2(0, 1), ivec2(0), size - 1);
    float num[5];
    float den[5];
    for (int i = 0; i < 5; ++i) { num[i] = 0.0; den[i] = 0.0; }
    const int R = LINE_SMOOTH_R + 1;
    for (int dy = -R; dy <= R; ++dy) {
        for (int dx = -R; dx <= R; ++dx) {
            if (abs(dx) == R && abs(dy) == R) continue;  // in no window
            ivec2 q = px + ivec2(dx, dy);
            if (q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) continue;
            float fq;
            float rq = lineRelief(q, fq);
            if (fq == 0.0) continue;
            for (int i = 0; i < 5; ++i) {
                ivec2 o = q - c[i];
                if (abs(o.x) > LINE_SMOOTH_R || abs(o.y) > LINE_SMOOTH_R) continue;
                float w = lineWeight(o.x) * lineWeight(o.y);
                num[i] += w * rq;
                den[i] += w;
            }
        }
    }
    float f[5];
    f[0] = fg;
    for (int i = 1; i < 5; ++i) f[i] = texelFetch(u_in0, c[i], 0).z > 0.0 ? 1.0 : 0.0;
    float rs[5];
    for (int i = 0; i < 5; ++i) rs[i] = num[i] / max(den[i], 1e-12) * f[i];
    float gx = (f[1] * (rs[1] - rs[0]) + f[2] * (rs[0] - rs[2])) / max(f[1] + f[2], 1.0);
    float gy = (f[3] * (rs[3] - rs[0]) + f[4] * (rs[0] - rs[4])) / max(f[3] + f[4], 1.0);
    float g = max(length(vec2(gx, gy)), 1e-3);
    float w = u_lineWidth > 0.0 ? u_lineWidth : 1.5;
    int n = u_lineLevelCount > 0 ? min(u_lineLevelCount, 4) : 2;
    vec4 lv = u_lineLevelCount > 0 ? u_lineLevels : vec4(0.25, 0.75, 0.0, 0.0);
    float e = 0.0;
    for (int i = 0; i < 4; ++i) {
        if (i >= n) break;
        e = max(e, clamp(0.5 * w + 0.5 - abs(rs[0] - lv[i]) / g, 0.0, 1.0));
    }
    return vec3(1.0 - e * fg);
}
