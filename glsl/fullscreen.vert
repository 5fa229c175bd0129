#version 430 core
// One triangle covering the viewport; no vertex buffer (gl_VertexID 0..2).
// FULLSCREEN_FAR 1 puts it at the far plane (window depth 1, the depth buffer's clear value).
#ifndef FULLSCREEN_FAR
#define FULLSCREEN_FAR 0
#endif
out vec2 v_ndc;
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2)) * 2.0 - 1.0;
    v_ndc = p;
    gl_Position = vec4(p, FULLSCREEN_FAR != 0 ? 1.0 : 0.0, 1.0);
}
