// Lines (torch_arelief.styles.lines): iso-contours of the relief value r = ARM(S) at the levels
// u_lineLevels (u_lineLevelCount of them; 0: the registry's 0.25, 0.75), u_lineWidth pixels wide
// (<= 0: the registry's 1.5). r is first smoothed at the screen scale (r_s, styles.relief_filter). Then
// d = |r_s - level| / max(|grad r_s|, 1e-3), grad r_s the mean of the available one-sided differences per
// axis (a neighbour counts where its coverage > 0; clamp-to-edge borders),
// E = max_level clamp(width / 2 + 1/2 - d, 0, 1), pixel = paper (1 - E) + ink E (black on white).
// The outline (styles/glsl/outline.glsl) is drawn over it as for every style. r_s comes from the page's
// smoothing passes (styles/glsl/relief_smooth.glsl).
uniform vec4 u_lineLevels;
uniform int u_lineLevelCount;
uniform float u_lineWidth;

// #include relief_smooth.glsl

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
    float f[5];
    f[0] = fg;
    for (int i = 1; i < 5; ++i) f[i] = texelFetch(u_in0, c[i], 0).z > 0.0 ? 1.0 : 0.0;
    float rs[5];
    for (int i = 0; i < 5; ++i) rs[i] = smoothedRelief(c[i]);  // 0 where f[i] = 0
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
