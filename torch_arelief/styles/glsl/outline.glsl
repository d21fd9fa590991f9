// The outline (torch_arelief.styles.outline, whose module docstring holds the formula): a band of
// `width` pixels centred on the coverage edge and on the relative depth jumps, antialiased, over the
// integer offsets |o| < rho + 1, rho = width / 2, q = p + o:
//   D_in  = min_{m(q) > 0} |o| + 1/2 - m(q),   D_out = min_{m(q) < 1} |o| + 1/2 - (1 - m(q))   (rho + 2 if none)
//   E_c   = clamp(rho + 1/2 - max(D_in, D_out), 0, 1)
//   E_z   = max_o k(o) [m(p) > 0] [m(q) > 0] smoothstep(tau, 2 tau, |z(q) - z(p)| / max(min(z(q), z(p)), 1e-12)),
//           k(o) = clamp(rho + 1 - |o|, 0, 1)
//   E = max(E_c, E_z);  colour' = colour (1 - E) + c E  (outlineOver; straight alpha: outlineOverRGBA)
// A function the page calls after shading, in the same pass or a second full-screen pass. The coverage
// and depth are read with texelFetch at clamped integer pixels (clamp-to-edge borders, as torch's
// replicate padding), row 0 = image top: `px` is the pixel in that convention and `sel` picks the
// channel of `cov` / `dep` (for example vec4(0, 0, 1, 0) for the mask in u_in0.z). useDepth = false
// gives the silhouette alone (the torch module without a depth input).
#ifndef OUTLINE_MAX_R
#define OUTLINE_MAX_R 9   // floor(rho + 1) for the widest outline (torch_arelief.styles.outline.MAX_OUTLINE_WIDTH = 16)
#endif

float outlineInk(sampler2D cov, vec4 covSel, sampler2D dep, vec4 depSel, bool useDepth, ivec2 px,
                 float width, float tau) {
    if (width <= 0.0) return 0.0;
    ivec2 size = textureSize(cov, 0);
    float rho = 0.5 * width;
    int r = int(floor(rho + 1.0));
    float m0 = dot(texelFetch(cov, clamp(px, ivec2(0), size - 1), 0), covSel);
    float z0 = useDepth ? dot(texelFetch(dep, clamp(px, ivec2(0), size - 1), 0), depSel) : 0.0;
    float fg0 = m0 > 0.0 ? 1.0 : 0.0;
    z0 *= fg0;
    float dIn = rho + 2.0, dOut = rho + 2.0, ez = 0.0;
    for (int dy = -OUTLINE_MAX_R; dy <= OUTLINE_MAX_R; ++dy) {
        if (dy < -r || dy > r) continue;
        for (int dx = -OUTLINE_MAX_R; dx <= OUTLINE_MAX_R; ++dx) {
            if (dx < -r || dx > r) continue;
            float dist = length(vec2(float(dx), float(dy)));
            float k = clamp(rho + 1.0 - dist, 0.0, 1.0);
            if (k <= 0.0) continue;
            ivec2 q = clamp(px + ivec2(dx, dy), ivec2(0), size - 1);
            float m = dot(texelFetch(cov, q, 0), covSel);
            if (m > 0.0) dIn = min(dIn, dist + 0.5 - m);
            if (m < 1.0) dOut = min(dOut, dist - 0.5 + m);
            if (useDepth) {
                float fo = m > 0.0 ? 1.0 : 0.0;
                float z = dot(texelFetch(dep, q, 0), depSel) * fo;
                float jump = abs(z - z0) / max(min(z, z0), 1e-12);
                ez = max(ez, k * fo * fg0 * smoothstep(tau, 2.0 * tau, jump));
            }
        }
    }
    return max(clamp(rho + 0.5 - max(dIn, dOut), 0.0, 1.0), ez);
}

// Over an opaque (composited) colour.
vec3 outlineOver(vec3 colour, float ink, vec3 lineColour) {
    return colour * (1.0 - ink) + lineColour * ink;
}

// Over straight-alpha RGBA (a transparent background): alpha' = E + alpha (1 - E).
vec4 outlineOverRGBA(vec4 rgba, float ink, vec3 lineColour) {
    float a = ink + rgba.a * (1.0 - ink);
    vec3 c = a > 0.0 ? (lineColour * ink + rgba.rgb * rgba.a * (1.0 - ink)) / a : vec3(0.0);
    return vec4(c, a);
}
