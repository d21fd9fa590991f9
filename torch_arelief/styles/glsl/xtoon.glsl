// X-Toon (torch_arelief.styles.xtoon): the toon texture at tone = clamp(n . l, 0, 1) (columns) and
// detail = r (rows, row 0 = full detail).
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    float t = clamp(dot(b.xyz, u_light), 0.0, 1.0);
    float d = clamp(r.r, 0.0, 1.0);
    vec4 tv = gridSample(u_toon, vec2(2.0 * t - 1.0, 1.0 - 2.0 * d), u_toonUV);
#if TOON_C == 1
    return vec3(tv.r);
#else
    return tv.rgb;
#endif
}
