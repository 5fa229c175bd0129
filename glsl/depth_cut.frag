#version 430 core
// Depth only, for the draws of cut and translucent materials (depth.frag draws the rest, so their
// depth tests stay early): the depth pre-pass and the sharp suns' shadow maps. Cut fragments
// (inputs.glsl: opacityThreshold > 0, opacity below it) are discarded; a translucent one (threshold
// 0, opacity below 1) keeps the samples of its coverage (coverage.glsl). The shading pass needs no
// discard: its depth test EQUAL fails where this pass wrote nothing.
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
