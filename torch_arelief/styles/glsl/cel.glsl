// Cel shading (torch_arelief.styles.cel): the relief value (or the ARM's colour) is the pixel;
// a 4-channel ARM's alpha multiplies the coverage. Also the descriptor style (the colour-code ARM).
// The page splices this file into shaders/view.frag.glsl: a = (s1, s2, mask, base), b = (nx, ny, nz, detail),
// r = ARM(S), mask = coverage (inout).
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
#if ARM_C == 1
    return vec3(clamp(r.r, 0.0, 1.0));
#else
#if ARM_C == 4
    mask *= clamp(r.a, 0.0, 1.0);
#endif
    return clamp(r.rgb, 0.0, 1.0);
#endif
}
