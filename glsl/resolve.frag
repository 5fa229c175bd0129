#version 430 core
// Multisample resolve of the auxiliary AOVs (the colour is resolved by a blit: dome.frag,
// prtusd/render/passes.py).
//
// Per pixel, over the samples that hit geometry (depth below 1, the clear value):
//   normal  normalized sum of the geometry samples' normals (0 if none)
//   depth   eye-space depth (distance along the camera's -Z, scene units) of
//           the nearest geometry sample; +inf where no sample hit
//   prim    render-prim index of that nearest sample; -1 where none hit
// MSAA_SAMPLES 1 reads plain textures (multisampling off).

#include "common.glsl"

in vec2 v_ndc;

#if MSAA_SAMPLES > 1
layout(binding = UNIT_MS_NORMAL) uniform sampler2DMS u_normal_ms;
layout(binding = UNIT_MS_PRIM) uniform isampler2DMS u_prim_ms;
layout(binding = UNIT_MS_DEPTH) uniform sampler2DMS u_depth_ms;
#define FETCH(tex, s) texelFetch(tex, ivec2(gl_FragCoord.xy), s)
#else
layout(binding = UNIT_MS_NORMAL) uniform sampler2D u_normal_ms;
layout(binding = UNIT_MS_PRIM) uniform isampler2D u_prim_ms;
layout(binding = UNIT_MS_DEPTH) uniform sampler2D u_depth_ms;
#define FETCH(tex, s) texelFetch(tex, ivec2(gl_FragCoord.xy), 0)
#endif

uniform mat4 u_inv_proj;         // clip -> eye

layout(location = 0) out vec4 o_normal;
layout(location = 1) out float o_depth;
layout(location = 2) out int o_prim;

void main() {
    vec3 normal = vec3(0.0);
    float nearest = 2.0;
    int prim = -1;
    for (int s = 0; s < MSAA_SAMPLES; ++s) {
        float z = FETCH(u_depth_ms, s).r;
        if (z >= 1.0) {
            continue;
        }
        normal += FETCH(u_normal_ms, s).xyz;
        if (z < nearest) {
            nearest = z;
            prim = FETCH(u_prim_ms, s).r;
        }
    }
    o_normal = vec4(unit(normal), 0.0);
    if (prim >= 0) {
        vec4 e = u_inv_proj * vec4(v_ndc, nearest * 2.0 - 1.0, 1.0);
        o_depth = -e.z / e.w;
    } else {
        o_depth = uintBitsToFloat(0x7F800000u);
    }
    o_prim = prim;
}
