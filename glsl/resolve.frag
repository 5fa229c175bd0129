#version 430 core
// Multisample resolve into the AOVs, with the dome behind the geometry.
//
// A box filter: every sample of the pixel weighs 1/MSAA_SAMPLES.
//   color   rgb = mean of the samples' radiance, where a background sample
//           (depth 1, the clear value) sees the dome in the direction through
//           the pixel centre (or black when u_background is 0);
//           a = the share of samples that hit geometry
//   normal  normalized sum of the geometry samples' normals (0 if none)
//   depth   eye-space depth (distance along the camera's -Z, scene units) of
//           the nearest geometry sample; +inf where no sample hit
//   prim    render-prim index of that nearest sample; -1 where none hit
// MSAA_SAMPLES 1 reads plain textures (multisampling off). WRITE_AUX 0
// resolves colour alone (a colour-only frame: each resolved target costs a
// full pass over the samples' memory on a software rasterizer).

#include "common.glsl"

in vec2 v_ndc;

#if MSAA_SAMPLES > 1
layout(binding = UNIT_MS_COLOR) uniform sampler2DMS u_color_ms;
layout(binding = UNIT_MS_NORMAL) uniform sampler2DMS u_normal_ms;
layout(binding = UNIT_MS_PRIM) uniform isampler2DMS u_prim_ms;
layout(binding = UNIT_MS_DEPTH) uniform sampler2DMS u_depth_ms;
#define FETCH(tex, s) texelFetch(tex, ivec2(gl_FragCoord.xy), s)
#else
layout(binding = UNIT_MS_COLOR) uniform sampler2D u_color_ms;
layout(binding = UNIT_MS_NORMAL) uniform sampler2D u_normal_ms;
layout(binding = UNIT_MS_PRIM) uniform isampler2D u_prim_ms;
layout(binding = UNIT_MS_DEPTH) uniform sampler2D u_depth_ms;
#define FETCH(tex, s) texelFetch(tex, ivec2(gl_FragCoord.xy), 0)
#endif

layout(binding = UNIT_ENV) uniform sampler2D u_env;
uniform int u_background;        // 1: the dome, 0: black
uniform vec3 u_env_scale;        // the light's intensity * 2^exposure * color
uniform mat3 u_world_to_light;
uniform mat4 u_inv_view_proj;    // clip -> world
uniform mat4 u_inv_proj;         // clip -> eye

#ifndef WRITE_AUX
#define WRITE_AUX 1
#endif

layout(location = 0) out vec4 o_color;
#if WRITE_AUX
layout(location = 1) out vec4 o_normal;
layout(location = 2) out float o_depth;
layout(location = 3) out int o_prim;
#endif

// The dome in a world direction: the latlong (latlong_st, common.glsl)
// filtered LINEAR, repeat in u, clamp to edge in t
// (prtusd.shmath.latlong.latlong_bilinear).
vec3 dome_radiance(vec3 dir_world) {
    vec3 d = normalize(u_world_to_light * dir_world);
    return texture(u_env, latlong_st(d)).rgb * u_env_scale;
}

vec3 background_radiance() {
    if (u_background == 0) {
        return vec3(0.0);
    }
    vec4 a = u_inv_view_proj * vec4(v_ndc, -1.0, 1.0);
    vec4 b = u_inv_view_proj * vec4(v_ndc, 1.0, 1.0);
    return dome_radiance(b.xyz / b.w - a.xyz / a.w);
}

void main() {
    vec3 color = vec3(0.0);
    float background_samples = 0.0;
    vec3 normal = vec3(0.0);
    float covered = 0.0;
    float nearest = 2.0;
    int prim = -1;
    for (int s = 0; s < MSAA_SAMPLES; ++s) {
        float z = FETCH(u_depth_ms, s).r;
        if (z >= 1.0) {
            background_samples += 1.0;
            continue;
        }
        color += FETCH(u_color_ms, s).rgb;
        covered += 1.0;
#if WRITE_AUX
        normal += FETCH(u_normal_ms, s).xyz;
        if (z < nearest) {
            nearest = z;
            prim = FETCH(u_prim_ms, s).r;
        }
#endif
    }
    if (background_samples > 0.0) {
        // Evaluated only where a sample sees the dome (most pixels of a frame see geometry).
        color += background_samples * background_radiance();
    }
    float inv_n = 1.0 / float(MSAA_SAMPLES);
    o_color = vec4(color * inv_n, covered * inv_n);
#if WRITE_AUX
    o_normal = vec4(unit(normal), 0.0);
    if (prim >= 0) {
        vec4 e = u_inv_proj * vec4(v_ndc, nearest * 2.0 - 1.0, 1.0);
        o_depth = -e.z / e.w;
    } else {
        o_depth = uintBitsToFloat(0x7F800000u);
    }
    o_prim = prim;
#endif
}
