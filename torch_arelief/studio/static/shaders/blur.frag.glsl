#version 300 es
// One separable pass of the curvedness's normalised convolution (torch_arelief.relief.smoothed_stack):
// the sampled Gaussian g (filters.gaussian_kernels1d, radius ceil(truncate sigma)) correlated with
// [m, m n] along one axis, zero outside the image. The output grid is the image grown by one pixel
// on each side (the library pads by one before filtering, for the central differences at the border).
//   u_pass 0: input = the G-buffer's normal target (W x H; m = |n| > 0), output (W + 2) x H, along x;
//   u_pass 1: input = pass 0's output, output (W + 2) x (H + 2), along y.
precision highp float;
precision highp int;
precision highp sampler2D;

uniform sampler2D u_src;
uniform int u_pass;
uniform int u_radius;
uniform ivec2 u_size;      // (W, H) of the image
uniform float u_g[97];     // g[0 .. 2 r], radius up to 48 pixels
out vec4 o_color;

vec4 sourceAt(ivec2 q) {
    if (u_pass == 0) {
        if (q.x < 0 || q.x >= u_size.x) return vec4(0.0);
        vec3 n = texelFetch(u_src, q, 0).xyz;
        float m = dot(n, n) > 0.0 ? 1.0 : 0.0;
        return vec4(m, m * n);
    }
    if (q.y < 0 || q.y >= u_size.y) return vec4(0.0);
    return texelFetch(u_src, ivec2(q.x + 1, q.y), 0);  // pass 0's output is shifted by one column
}

void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    ivec2 p = u_pass == 0 ? ivec2(t.x - 1, t.y) : ivec2(t.x - 1, t.y - 1);
    ivec2 axis = u_pass == 0 ? ivec2(1, 0) : ivec2(0, 1);
    vec4 acc = vec4(0.0);
    for (int k = 0; k <= 2 * u_radius; k++) {
        acc += u_g[k] * sourceAt(p + (k - u_radius) * axis);
    }
    o_color = acc;
}
