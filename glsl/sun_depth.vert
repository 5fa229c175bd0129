#version 430 core
// The sharp suns' shadow-map depth pass (prtusd/render/shadow.py): world
// positions through the sun's orthographic world -> clip matrix; depth only
// (depth.frag).

layout(location = 0) in vec3 a_position;   // world space

uniform mat4 u_light_clip;

void main() {
    gl_Position = u_light_clip * vec4(a_position, 1.0);
}
