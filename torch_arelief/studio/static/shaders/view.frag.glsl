#version 300 es
// The ARM lookup and the compositing, per pixel, with the torch modules' math
// (torch_arelief.arm.arm_lookup, compose.composite). Each style's own math is its registry entry's
// shader (torch_arelief/styles/glsl/NAME.glsl, sent in /api/config), spliced in at the marker line below as
// vec3 shadeStyle(a, b, r, inout mask). The page compiles one variant per style and channel count
// (READS_ARM, ARM_C, TOON_C, HW_FILTER, HOVER are #defined in front of this file).
precision highp float;
precision highp int;
precision highp sampler2D;

#ifndef READS_ARM
#define READS_ARM 1    // 0: the style reads no ARM (r = 0)
#endif
#ifndef ARM_C
#define ARM_C 1        // ARM channels: 1, 3 or 4
#endif
#ifndef TOON_C
#define TOON_C 1
#endif
#ifndef HW_FILTER
#define HW_FILTER 0    // 1: the sampler's bilinear filter (float textures, LINEAR); 0: four texelFetch
#endif
#ifndef OUTLINE
#define OUTLINE 0      // 1: the outline (styles/glsl/outline.glsl, spliced at // @OUTLINE) as the last step
#endif
#ifndef HOVER
#define HOVER 0        // 1: tint the pixels whose S lies under the ARM brush (u_hover)
#endif
#ifndef RELIEF_PASS
#define RELIEF_PASS 0  // 1: no style: write (fg r, fg, 0, 0), r = clamp(ARM(S), 0, 1), the input of the relief
                       // value's smoothing passes (shaders/relief_blur.frag.glsl; styles/glsl/relief_smooth.glsl)
#endif

uniform sampler2D u_in0;   // (s1, s2, mask, base), row 0 = image top (pipeline.js); NEAREST, read with texelFetch
uniform sampler2D u_in1;   // (nx, ny, nz, detail)
uniform sampler2D u_in2;   // (depth, k1, k2, 0)
uniform int u_height;      // image rows (gl_FragCoord.y counts from the bottom)
uniform sampler2D u_arm;   // ARM, row 0 = k2 = +1, column 0 = k1 = -1
uniform sampler2D u_toon;  // X-Toon texture, row 0 = full detail, column 0 = tone 0
uniform vec3 u_light;      // unit, camera space, towards the light
uniform vec3 u_bg;         // background colour
uniform float u_ambient;   // lambert ambient / exaggerated floor
uniform float u_detailWeight; // exaggerated: sum_{i<b} k_i / k_b (renormalised weights)
uniform float u_temperature; // counter-shading: <= 0 hard threshold, else sigmoid((I - 0.5) / t)
uniform vec4 u_hover;      // (s1, s2, radius, -): the ARM brush, for HOVER
uniform vec4 u_armUV;      // HW_FILTER: grid g -> texture uv = g * xy + zw (texel centres on -1, +1)
uniform vec4 u_toonUV;
uniform float u_outlineWidth;  // pixels (the style's registry default)
uniform float u_outlineTau;    // the relative depth jump where interior lines start
uniform vec3 u_outlineColour;
out vec4 o_color;

// grid_sample(mode="bilinear", padding_mode="border", align_corners=True) at grid point g:
// x = -1 is column 0, x = +1 the last column (texel centres on -1 and +1), likewise y for rows.
vec4 gridSample(sampler2D tex, vec2 g, vec4 uv) {
#if HW_FILTER
    // Texel i sits at i = (g + 1) / 2 (size - 1), its centre at uv = (i + 0.5) / size: one affine map
    // (uv below). Beyond the edge texels' centres CLAMP_TO_EDGE blends an edge texel with itself,
    // which is grid_sample's border padding.
    return texture(tex, g * uv.xy + uv.zw);
#else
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
#endif
}

// @STYLE

#if OUTLINE
// @OUTLINE
#endif

void main() {
    ivec2 px = ivec2(int(gl_FragCoord.x), u_height - 1 - int(gl_FragCoord.y));
    vec4 a = texelFetch(u_in0, px, 0);
    vec4 b = texelFetch(u_in1, px, 0);
    vec2 s = a.xy;
    float mask = a.z;
#if READS_ARM
    // The one S -> grid mapping (arm._descriptor_to_grid): rows are k2 decreasing.
    vec4 r = gridSample(u_arm, vec2(s.x, -s.y), u_armUV);
#else
    vec4 r = vec4(0.0);
#endif
#if RELIEF_PASS
    float fg = mask > 0.0 ? 1.0 : 0.0;
    o_color = vec4(clamp(r.r, 0.0, 1.0) * fg, fg, 0.0, 0.0);
#else
    vec3 img = shadeStyle(a, b, r, mask);
    vec3 c = img * mask + u_bg * (1.0 - mask);
#if OUTLINE
    // the last step of every style (StyleBase): coverage from in0.z, depth from in2.x
    c = outlineOver(c, outlineInk(u_in0, vec4(0.0, 0.0, 1.0, 0.0), u_in2, vec4(1.0, 0.0, 0.0, 0.0), true, px,
                                  u_outlineWidth, u_outlineTau), u_outlineColour);
#endif
#if HOVER
    if (mask > 0.0 && distance(s, u_hover.xy) <= u_hover.z) {
        c = mix(c, vec3(1.0, 0.42, 0.0), 0.55);
    }
#endif
    o_color = vec4(c, 1.0);
#endif
}
