#version 300 es
// The G-buffer's visibility pass, fragment stage: coverage as the library's rasteriser (llvmpipe)
// decides it - the pixel centre against the triangle's edges, the vertices snapped to 1/256 pixel,
// a shared edge owned by one side (a top-left rule) - and the visible triangle's index + 1 (0: background).
// SwiftShader snaps to 1/16 pixel: measured at 160x120, 6 silhouette pixels of one view were covered
// by one rasteriser only, and each moved L in its whole filter window.
precision highp float;
precision highp int;

flat in int v_tri;
flat in vec4 v_s01;
flat in vec2 v_s2;
layout(location = 0) out vec4 o_id;

// Whether the pixel centre q lies inside edge a -> b of a counter-clockwise triangle (on the edge:
// the side that sees it going up, or going left when horizontal, so one of two triangles owns it).
bool inside(vec2 a, vec2 b, vec2 q) {
    vec2 d = b - a, r = q - a;
    float e = d.x * r.y - d.y * r.x;
    return e > 0.0 || (e == 0.0 && (d.y > 0.0 || (d.y == 0.0 && d.x < 0.0)));
}

void main() {
    vec2 q = gl_FragCoord.xy;
    if (v_s2.x > -1e8 && !(inside(v_s01.xy, v_s01.zw, q) && inside(v_s01.zw, v_s2, q) && inside(v_s2, v_s01.xy, q))) discard;
    o_id = vec4(float(v_tri + 1), 0.0, 0.0, 0.0);
}
