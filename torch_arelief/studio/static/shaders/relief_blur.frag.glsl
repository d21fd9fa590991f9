#version 300 es
// One axis of the relief value's screen-scale smoothing (torch_arelief.styles.relief_filter.smooth_relief),
// for the styles that read their neighbours' r (the registry's `neighbours`): the view pass's RELIEF_PASS
// variant writes (fg r, fg, 0, 0); this pass correlates both channels with the 9 weights
// exp(-o^2 / (2 * 1.5^2)), o = -4 .. 4 (relief_filter.SMOOTHING, SMOOTHING_RADIUS) along u_dir, taps
// outside the image counting as nothing (torch's zero padding). Run along x, then along y (F.conv2d's
// order); the style reads r_s = x / y where fg > 0 (styles/glsl/relief_smooth.glsl).
precision highp float;
precision highp int;
precision highp sampler2D;

uniform sampler2D u_src;
uniform ivec2 u_dir;
out vec4 o_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    ivec2 size = textureSize(u_src, 0);
    vec2 acc = vec2(0.0);
    for (int o = -4; o <= 4; ++o) {
        ivec2 q = px + u_dir * o;
        if (q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) continue;
        float x = float(o);
        acc += exp(-(x * x) / (2.0 * 1.5 * 1.5)) * texelFetch(u_src, q, 0).xy;
    }
    o_color = vec4(acc, 0.0, 0.0);
}
