// ARM-controlled exaggerated shading (torch_arelief.styles.exaggerated): the server sends
// base = n_b . l and detail = sum_{i<b} k_i c_i / k_b (styles.exaggerated.exaggerated_terms);
// with w = sum_{i<b} k_i / k_b (u_detailWeight) the weights sum to 1, so k_b = 1 / (1 + w) and
// E = 1/2 + 1/2 clamp(base + r_s sum_{i<b} k_i c_i, -1, 1), r_s the relief value at the screen scale
// (the module's smooth_relief=True default; its neighbours' r are read, so a dab redraws the frame).
// #include relief_smooth.glsl
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    ivec2 px = ivec2(int(gl_FragCoord.x), u_height - 1 - int(gl_FragCoord.y));
    float rr = smoothedRelief(px);
    float e = 0.5 + 0.5 * clamp(a.w + rr * b.w / (1.0 + u_detailWeight), -1.0, 1.0);
    return vec3(u_ambient + (1.0 - u_ambient) * e);
}
