#version 300 es
// The ARM lookup and the styles, per pixel, with the torch modules' math
// (torch_arelief.arm.arm_lookup, styles.cel / lambert / xtoon / counter / exaggerated, compose.composite).
precision highp float;
precision highp int;
precision highp sampler2D;

uniform sampler2D u_in0;   // (s1, s2, mask, base), row 0 = image top; NEAREST, read with texelFetch
uniform sampler2D u_in1;   // (nx, ny, nz, detail)
uniform sampler2D u_arm;   // ARM, row 0 = k2 = +1, column 0 = k1 = -1
uniform sampler2D u_toon;  // X-Toon texture, row 0 = full detail, column 0 = tone 0
uniform int u_style;       // 0 cel / descriptor, 1 lambert, 2 xtoon, 3 counter, 4 exaggerated
uniform int u_armChannels; // 1, 3 or 4
uniform int u_toonChannels;
uniform int u_height;      // image rows (gl_FragCoord.y counts from the bottom)
uniform vec3 u_light;      // unit, camera space, towards the light
uniform vec3 u_bg;         // background colour
uniform float u_ambient;   // lambert ambient / exaggerated floor
uniform float u_temperature; // counter-shading: <= 0 hard threshold, else sigmoid((I - 0.5) / t)
uniform vec4 u_hover;      // (s1, s2, radius, on): tint the pixels whose S lies under the ARM brush
out vec4 o_color;

// grid_sample(mode="bilinear", padding_mode="border", align_corners=True) at grid point g:
// x = -1 is column 0, x = +1 the last column (texel centres on -1 and +1), likewise y for rows.
vec4 gridSample(sampler2D tex, vec2 g) {
    ivec2 size = textureSize(tex, 0);
    vec2 last = vec2(size - 1);
    vec2 i = clamp((g + 1.0) * 0.5 * last, vec2(0.0), last);
    vec2 i0 = floor(i);
    vec2 f = i - i0;
    ivec2 p0 = ivec2(i0);
    ivec2 p1 = min(p0 + 1, size - 1);  // weight 0 there when i sits on the last texel
    vec4 nw = texelFetch(tex, p0, 0);
    vec4 ne = texelFetch(tex, ivec2(p1.x, p0.y), 0);
    vec4 sw = texelFetch(tex, ivec2(p0.x, p1.y), 0);
    vec4 se = texelFetch(tex, p1, 0);
    return nw * ((1.0 - f.x) * (1.0 - f.y)) + ne * (f.x * (1.0 - f.y)) + sw * ((1.0 - f.x) * f.y) + se * (f.x * f.y);
}

void main() {
    ivec2 px = ivec2(int(gl_FragCoord.x), u_height - 1 - int(gl_FragCoord.y));
    vec4 a = texelFetch(u_in0, px, 0);
    vec4 b = texelFetch(u_in1, px, 0);
    vec2 s = a.xy;
    float mask = a.z;
    vec3 n = b.xyz;
    // The one S -> grid mapping (arm._descriptor_to_grid): rows are k2 decreasing.
    vec4 r = gridSample(u_arm, vec2(s.x, -s.y));
    float nl = dot(n, u_light);
    vec3 img;
    if (u_style == 0) {
        if (u_armChannels == 1) {
            img = vec3(r.r);
        } else {
            img = r.rgb;
            if (u_armChannels == 4) mask *= r.a;
        }
    } else if (u_style == 1) {
        img = vec3(u_ambient + (1.0 - u_ambient) * max(nl, 0.0));
    } else if (u_style == 2) {
        float t = clamp(nl, 0.0, 1.0);
        float d = clamp(r.r, 0.0, 1.0);
        vec4 tv = gridSample(u_toon, vec2(2.0 * t - 1.0, 1.0 - 2.0 * d));
        img = u_toonChannels == 1 ? vec3(tv.r) : tv.rgb;
    } else if (u_style == 3) {
        float d = clamp(nl, 0.0, 1.0);
        float rr = clamp(r.r, 0.0, 1.0);
        float I = (1.0 - rr) * d + rr * (1.0 - d);
        float v = u_temperature > 0.0 ? 1.0 / (1.0 + exp(-(I - 0.5) / u_temperature)) : (I > 0.5 ? 1.0 : 0.0);
        img = vec3(v);
    } else {
        float e = 0.5 + 0.5 * (a.w + r.r * b.w);
        img = vec3(u_ambient + (1.0 - u_ambient) * e);
    }
    vec3 c = img * mask + u_bg * (1.0 - mask);
    if (u_hover.w > 0.0 && mask > 0.0 && distance(s, u_hover.xy) <= u_hover.z) {
        c = mix(c, vec3(1.0, 0.42, 0.0), 0.55);
    }
    o_color = vec4(c, 1.0);
}
