// Counter-shading (torch_arelief.styles.counter), the per-pixel formula: I = (1 - r) d + r (1 - d),
// d = clamp(n . l, 0, 1), thresholded at 1/2 (hard, or a sigmoid of temperature u_temperature > 0).
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    float d = clamp(dot(b.xyz, u_light), 0.0, 1.0);
    float rr = clamp(r.r, 0.0, 1.0);
    float I = (1.0 - rr) * d + rr * (1.0 - d);
    float v = u_temperature > 0.0 ? 1.0 / (1.0 + exp(-(I - 0.5) / u_temperature)) : (I > 0.5 ? 1.0 : 0.0);
    return vec3(v);
}
