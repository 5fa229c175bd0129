#version 430 core
// Shading pass (depth test EQUAL against the pre-pass): colour and the AOVs.
//
// Outputs, all world space / linear:
//   0 o_color   rgb = Lo, a = 1 (coverage; the resolve turns it into alpha)
//               Lo = max(0, prt_combine(terms, albedo, n, v)) (prt.glsl), the terms
//               from this fragment's transfer, or interpolated from the
//               corners' (SHADING_VERTEX 1); Fresnel always per fragment;
//               BOUNCES 1 adds this fragment's T1 (prt_shade_bounce), or
//               the corners' indirect terms interpolated with the direct ones
//               SUN_SHADOWS > 0 adds each sharp sun's direct term (sun.glsl)
// and with WRITE_AUX 1 (a depth, normal or primId AOV was asked for):
//   1 o_normal  xyz = shading normal on the viewer's side
//   2 o_prim    render-prim index of the mesh (prtusd/render/sceneindex.py)

#include "common.glsl"
#include "material.glsl"
#include "prt.glsl"
#include "sun.glsl"

in vec3 v_position;
in vec3 v_normal;
centroid in vec2 v_transfer_uv;
in vec2 v_st;
#if SHADING_VERTEX
in vec3 v_diffuse;
in vec3 v_glossy;
in vec3 v_glossy_b;
#else
#include "transfer.glsl"
#if BOUNCES
#include "interreflection.glsl"
#endif
#endif

uniform int u_prim_id;
uniform int u_double_sided;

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
    vec3 albedo = material_albedo(v_st);
    vec3 v = view_vector(v_position);
#if SHADING_VERTEX
    PrtTerms terms = PrtTerms(v_diffuse, v_glossy, v_glossy_b);   // interpolated corner terms
#else
    vec4 t[SH_VEC4];
    transfer_at(v_transfer_uv, n, t);
#if BOUNCES
    vec4 t1[T1_LAYERS];
    interreflection_at(v_transfer_uv, t1);
    PrtTerms terms = prt_shade_bounce(t, t1, n, v, material_roughness(v_st));
#else
    PrtTerms terms = prt_shade(t, n, v, material_roughness(v_st));
#endif
#endif
#if SUN_SHADOWS > 0
    sun_add(terms, v_position, n, v, material_roughness(v_st));   // the sharp suns' direct term (sun.glsl)
#endif
    vec3 lo = max(prt_combine(terms, albedo, n, v), vec3(0.0));   // SH ringing (a sun's cap) never goes negative
    o_color = vec4(lo, 1.0);
#if WRITE_AUX
    o_normal = vec4(n, 0.0);
    o_prim = u_prim_id;
#endif
}
