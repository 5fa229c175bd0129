#version 430 core
// Test target: y_i(d) of sh.glsl for the direction stored in each texel of
// u_directions, coefficients 4*u_group .. 4*u_group+3 in RGBA (0 past SH_K).
// tests/test_render_sh.py compares it with prtusd.shmath.sh.eval_basis.

#include "common.glsl"

layout(binding = 0) uniform sampler2D u_directions;
uniform int u_group;
layout(location = 0) out vec4 o_value;

void main() {
    vec3 d = texelFetch(u_directions, ivec2(gl_FragCoord.xy), 0).xyz;
    float y[SH_K];
    sh_eval(d, y);
    vec4 q = vec4(0.0);
    for (int c = 0; c < 4; ++c) {
        int i = 4 * u_group + c;
        if (i < SH_K) q[c] = y[i];
    }
    o_value = q;
}
