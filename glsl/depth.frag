#version 430 core
// Depth only (colour writes are masked off): the early depth pre-pass and the sharp suns' shadow
// maps. Cut fragments (inputs.glsl: opacityThreshold > 0, opacity below it) are discarded; a
// translucent one (threshold 0, opacity below 1) keeps the samples of its coverage (coverage.glsl).
#include "inputs.glsl"
#include "coverage.glsl"

in vec2 v_st;

void main() {
    if (material_cut(v_st)) {
        discard;
    }
    int mask = material_coverage(v_st);
    if (mask != -1) {
        gl_SampleMask[0] = mask;
    }
}
