#version 300 es
// One point per view pixel, for the incremental redraw after a brush dab: only the pixels whose
// S reads an ARM texel the dab changed are drawn again (the rest of the frame is kept).
layout(location = 0) in uint a_pixel;  // y * width + x, row 0 = the image top
uniform ivec2 u_size;   // (width, height)
void main() {
    int i = int(a_pixel);
    int x = i % u_size.x, y = i / u_size.x;
    vec2 ndc = vec2((float(x) + 0.5) / float(u_size.x) * 2.0 - 1.0, 1.0 - (float(y) + 0.5) / float(u_size.y) * 2.0);
    gl_Position = vec4(ndc, 0.0, 1.0);
    gl_PointSize = 1.0;
}
