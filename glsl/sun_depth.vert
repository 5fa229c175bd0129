#version 430 core
// The sharp suns' shadow-map depth pass (prtusd/render/shadow.py): world
// positions through the sun's orthographic world -> clip matrix; depth only
// (depth.frag, which discards cut fragments at v_st).

layout(location = 0) in vec3 a_position;   // world space
layout(location = 3) in vec2 a_st;

uniform mat4 u_light_clip;

out vec2 v_st;

void main() {
    gl_Position = u_light_clip * vec4(a_position, 1.0);
    v_st = a_st;
}
