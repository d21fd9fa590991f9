// ARM-controlled exaggerated shading (torch_arelief.styles.exaggerated): the server sends
// base = n_b . l and detail = sum_{i<b} k_i c_i / k_b (styles.exaggerated.exaggerated_terms);
// with w = sum_{i<b} k_i / k_b (u_detailWeight) the weights sum to 1, so k_b = 1 / (1 + w) and
// E = 1/2 + 1/2 clamp(base + r sum_{i<b} k_i c_i, -1, 1).
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    float rr = max(r.r, 0.0);
    float e = 0.5 + 0.5 * clamp(a.w + rr * b.w / (1.0 + u_detailWeight), -1.0, 1.0);
    return vec3(u_ambient + (1.0 - u_ambient) * e);
}
