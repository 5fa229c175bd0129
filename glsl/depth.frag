#version 430 core
// Early depth pre-pass and the sharp suns' shadow maps: depth only (colour writes are masked off).
// Cut and translucent materials draw with depth_cut.frag instead.
void main() {
}
