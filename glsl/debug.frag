#version 430 core
// Debug views of the bake (`render --aov ao|bands|stale`, prtusd/render/debugviews.py): the shading
// pass writes one value per fragment into o_color (rgb = value, a = 1); the resolve and readback are the
// colour AOV's (no MSAA for these views: a band count or a state must not be averaged).
//   DEBUG_VIEW 1  ao     T_00 / (sqrt(pi) / 2): 1 where nothing occludes, 0 fully occluded. A mesh with
//                        no texture (analytic or unbaked) has the unshadowed transfer: exactly 1
//   DEBUG_VIEW 2  bands  u_debug_value: the mesh's transfer bands (0: no texture)
//   DEBUG_VIEW 3  stale  u_debug_value: 0 fresh, 1 stale, 2 unbaked
//   DEBUG_VIEW 4  charts u_debug_map at the transfer UV (nearest): the texel's chart, 1…; 0 off every chart;
//                        g = the texel grid's weight: 1 on a texel boundary of the map (a line about a pixel
//                        wide, from the UV's screen derivatives), fading to 0 as a texel shrinks from 4 to 2 px
//   DEBUG_VIEW 5  density u_debug_map likewise: texels per world unit
// The AOVs of WRITE_AUX are shade.frag's.

#include "common.glsl"
#include "transfer.glsl"

in vec3 v_position;
in vec3 v_normal;
centroid in vec2 v_transfer_uv;
in vec2 v_st;

uniform int u_prim_id;
uniform int u_double_sided;
uniform float u_debug_value;
#if DEBUG_VIEW >= 4
layout(binding = UNIT_DEBUG) uniform sampler2D u_debug_map;
#endif

#ifndef WRITE_AUX
#define WRITE_AUX 1
#endif

layout(location = 0) out vec4 o_color;
#if WRITE_AUX
layout(location = 1) out vec4 o_normal;
layout(location = 2) out int o_prim;
#endif

void main() {
    vec3 n = normalize(v_normal);
    if (u_double_sided != 0 && !gl_FrontFacing) {
        n = -n;
    }
#if DEBUG_VIEW == 1
    vec4 t[SH_VEC4];
    transfer_at(v_transfer_uv, n, t);
    float value = t[0].x / (0.5 * sqrt(PI));
#elif DEBUG_VIEW >= 4
    float value = texture(u_debug_map, v_transfer_uv).r;
#else
    float value = u_debug_value;
#endif
    o_color = vec4(vec3(value), 1.0);
#if DEBUG_VIEW == 4
    vec2 p = v_transfer_uv * vec2(textureSize(u_debug_map, 0));   // texel units of the map
    vec2 step_px = max(fwidth(p), vec2(1e-6));                    // texels per pixel along x, y
    vec2 edge = min(fract(p), 1.0 - fract(p)) / step_px;          // pixels to the nearest texel boundary
    float line = 1.0 - smoothstep(0.5, 1.0, min(edge.x, edge.y));
    o_color.g = line * smoothstep(2.0, 4.0, 1.0 / max(step_px.x, step_px.y));
#endif
#if WRITE_AUX
    o_normal = vec4(n, 0.0);
    o_prim = u_prim_id;
#endif
}
