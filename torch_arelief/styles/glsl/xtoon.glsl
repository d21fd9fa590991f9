// X-Toon (torch_arelief.styles.xtoon): the toon texture at tone = clamp(n . l, 0, 1) (columns) and
// detail = r_s (rows, row 0 = full detail), r_s the relief value at the screen scale (the module's
// smooth_relief=True default; its neighbours' r are read, so a dab redraws the frame).
// #include relief_smooth.glsl
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    ivec2 px = ivec2(int(gl_FragCoord.x), u_height - 1 - int(gl_FragCoord.y));
    float t = clamp(dot(b.xyz, u_light), 0.0, 1.0);
    float d = clamp(smoothedRelief(px), 0.0, 1.0);
    vec4 tv = gridSample(u_toon, vec2(2.0 * t - 1.0, 1.0 - 2.0 * d), u_toonUV);
#if TOON_C == 1
    return vec3(tv.r);
#else
    return tv.rgb;
#endif
}
