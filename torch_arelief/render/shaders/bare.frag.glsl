#version 330
// Baseline for benchmarks/bench_gbuffer.py: normal + depth into one target.
in vec3 v_normal;
in float v_depth;
layout(location = 0) out vec4 o_normal_depth;
void main() {
    o_normal_depth = vec4(normalize(v_normal), v_depth);
}
