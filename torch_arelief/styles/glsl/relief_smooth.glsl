// The relief value at the screen scale (torch_arelief.styles.relief_filter.smooth_relief), spliced into a
// style's shader by its "// #include relief_smooth.glsl" line (registry.StyleSpec.glsl_source):
// r_s(p) = sum_q w(q - p) fg(q) r(q) / sum_q w(q - p) fg(q), w(o) = exp(-|o|^2 / (2 * 1.5^2)) for
// |o.x|, |o.y| <= 4 (relief_filter.SMOOTHING, SMOOTHING_RADIUS; taps outside the image count as nothing,
// as torch's zero-padded convolution), fg = coverage > 0, r(q) = clamp(ARM(S(q)).r, 0, hi) looked up from the
// neighbour's S (u_in0.xy) through the same ARM lookup as the page's main(); 0 on the background.
#define RELIEF_SMOOTH_R 4

float reliefSmoothWeight(int o) {
    float x = float(o);
    return exp(-(x * x) / (2.0 * 1.5 * 1.5));
}

float smoothedRelief(ivec2 px, float hi) {
    ivec2 size = textureSize(u_in0, 0);
    if (texelFetch(u_in0, px, 0).z <= 0.0) return 0.0;
    float num = 0.0, den = 0.0;
    for (int dy = -RELIEF_SMOOTH_R; dy <= RELIEF_SMOOTH_R; ++dy) {
        int y = px.y + dy;
        if (y < 0 || y >= size.y) continue;
        float wy = reliefSmoothWeight(dy);
        for (int dx = -RELIEF_SMOOTH_R; dx <= RELIEF_SMOOTH_R; ++dx) {
            int x = px.x + dx;
            if (x < 0 || x >= size.x) continue;
            vec4 t = texelFetch(u_in0, ivec2(x, y), 0);
            if (t.z <= 0.0) continue;
            float w = wy * reliefSmoothWeight(dx);
#if READS_ARM
            num += w * clamp(gridSample(u_arm, vec2(t.x, -t.y), u_armUV).r, 0.0, hi);
#endif
            den += w;
        }
    }
    return num / max(den, 1e-12);
}
