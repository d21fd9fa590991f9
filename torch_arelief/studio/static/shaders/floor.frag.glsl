#version 300 es
// The latency floor: a bare full-screen pass that samples one texture.
precision highp float;
precision highp sampler2D;
uniform sampler2D u_tex;
out vec4 o_color;
void main() {
    o_color = texelFetch(u_tex, ivec2(gl_FragCoord.xy), 0);
}
