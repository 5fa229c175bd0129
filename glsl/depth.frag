#version 430 core
// Depth only (colour writes are masked off): the early depth pre-pass and the sharp suns' shadow
// maps. Cut fragments (inputs.glsl: opacityThreshold > 0, opacity below it) are discarded.
#include "inputs.glsl"

in vec2 v_st;

void main() {
    if (material_cut(v_st)) {
        discard;
    }
}
