// Lambert shading (torch_arelief.styles.lambert): ambient + (1 - ambient) max(n . l, 0).
vec3 shadeStyle(vec4 a, vec4 b, vec4 r, inout float mask) {
    float nl = dot(b.xyz, u_light);
    return vec3(u_ambient + (1.0 - u_ambient) * clamp(nl, 0.0, 1.0));
}
