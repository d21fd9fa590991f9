// The relief value at the screen scale (torch_arelief.styles.relief_filter.smooth_relief), spliced into a
// style's shader by its "// #include relief_smooth.glsl" line (registry.StyleSpec.glsl_source):
// r_s(p) = sum_q w(q - p) fg(q) r(q) / sum_q w(q - p) fg(q), w(o) = exp(-|o|^2 / (2 * 1.5^2)) for
// |o.x|, |o.y| <= 4, fg = coverage > 0, 0 on the background. The page computes the two sums before the
// style's pass, for styles whose registry entry reads neighbours: r = clamp(ARM(S), 0, 1) per pixel
// (the page's ARMs, PNGs and brush strokes, lie in [0, 1], where exaggerated shading's clamp to r >= 0
// and the lines' and X-Toon's clamp to [0, 1] agree), then one separable pass per axis (shaders/relief_blur.frag.glsl),
// into u_rs: (numerator, denominator) at the fragment coordinates (row 0 = the image bottom).
uniform sampler2D u_rs;

float smoothedRelief(ivec2 px) {
    if (texelFetch(u_in0, px, 0).z <= 0.0) return 0.0;
    vec4 t = texelFetch(u_rs, ivec2(px.x, u_height - 1 - px.y), 0);
    return t.x / max(t.y, 1e-12);
}
