// Lines (torch_arelief.styles.lines): iso-contours of the relief value r = ARM(S) at the levels
// u_lineLevels (u_lineLevelCount of them; 0: the registry's 0.25, 0.75), u_lineWidth pixels wide
// (<= 0: the registry's 1.5): d = |r - level| / max(|grad r|, 1e-3), grad r the mean of the available
// one-sided differences per axis (a neighbour counts where its coverage > 0; clamp-to-edge borders),
// E = max_level clamp(width / 2 + 1/2 - d, 0, 1), pixel = paper (1 - E) + ink E (black on white).
// The outline (styles/glsl/outline.glsl) is drawn over it as for every style. The neighbours' r are
// looked up here from their S (u_in0.xy) through the same ARM lookup as the page's main().
uniform vec4 u_lineLevels;
uniform int u_lineLevelCount;
uniform float u_lineWidth;

float lineRelief(ivec2 q, out float fg) {
    ivec2 size = textureSize(u_in0, 0);
    vec4 t = texelFetch(u_in0, clamp(q, ivec2(0), size - 1), 0);
    fg = t.z > 0.0 ? 1.0 : 0.0;
#if READS_ARM
    return clamp(gridSample(u_arm, vec2(t.x, -t.y), u_armUV).r, 0.0, 1.0) * fg;
#else
    return 0.0;
#endif
}

vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    ivec2 px = ivec2(int(gl_FragCoord.x), u_height - 1 - int(gl_FragCoord.y));
    float fg = mask > 0.0 ? 1.0 : 0.0;
    float r0 = clamp(r.r, 0.0, 1.0) * fg;
    float fe, fw, fs, fn;
    float re = lineRelief(px + ivec2(1, 0), fe);
    float rw = lineRelief(px - ivec2(1, 0), fw);
    float rs = lineRelief(px + ivec2(0, 1), fs);   // the row below (rows count from the top)
    float rn = lineRelief(px - ivec2(0, 1), fn);
    float gx = (fe * (re - r0) + fw * (r0 - rw)) / max(fe + fw, 1.0);
    float gy = (fs * (rs - r0) + fn * (r0 - rn)) / max(fs + fn, 1.0);
    float g = max(length(vec2(gx, gy)), 1e-3);
    float w = u_lineWidth > 0.0 ? u_lineWidth : 1.5;
    int n = u_lineLevelCount > 0 ? min(u_lineLevelCount, 4) : 2;
    vec4 lv = u_lineLevelCount > 0 ? u_lineLevels : vec4(0.25, 0.75, 0.0, 0.0);
    float e = 0.0;
    for (int i = 0; i < 4; ++i) {
        if (i >= n) break;
        e = max(e, clamp(0.5 * w + 0.5 - abs(r0 - lv[i]) / g, 0.0, 1.0));
    }
    return vec3(1.0 - e * fg);
}
