#version 430 core
// Shading pass (depth test EQUAL against the pre-pass): colour and the AOVs.
//
// Outputs, all world space / linear:
//   0 o_color   rgb = Lo, a = 1 (coverage; the resolve turns it into alpha)
//               Lo = max(0, prt_combine(terms, albedo, n, v)) (prt.glsl), the terms
//               from this fragment's transfer, or interpolated from the
//               corners' (SHADING_VERTEX 1); Fresnel always per fragment;
//               BOUNCES 1 adds this fragment's T1 (prt_shade_bounce), or
//               the corners' indirect terms interpolated with the direct ones;
//               TPFL_TEXTURE > 0: both terms from the u texture (tpfl_texture.glsl)
//               SUN_SHADOWS > 0 adds each sharp sun's direct term (sun.glsl)
//               opacityMode "transparent" on a translucent fragment (coverage.glsl: k of n
//               samples): the specular part (prt_combine less its diffuse-only value, the suns'
//               glossy share included) weighed n/k; diffuse and emission as they are
// and with WRITE_AUX 1 (a depth, normal or primId AOV was asked for):
// Material inputs per fragment (material.glsl, inputs.glsl): a cut fragment (opacityThreshold)
// was never written by the depth pass (depth_cut.frag), so depth EQUAL skips it here; albedo from the texture or the primvar colour; metallic
// and roughness from their textures; emissiveColor added to Lo; a normal map bends the shading
// normal (tangent frame from the st and position derivatives, as Storm) for the glossy
// direction, Fresnel and the suns, while the transfer is read about the interpolated normal.
//   1 o_normal  xyz = shading normal on the viewer's side
//   2 o_prim    render-prim index of the mesh (prtusd/render/sceneindex.py)

#include "common.glsl"
#include "material.glsl"
#include "prt.glsl"
#include "sun.glsl"
#include "coverage.glsl"

in vec3 v_position;
in vec3 v_normal;
centroid in vec2 v_transfer_uv;
in vec2 v_st;
in vec3 v_color;
#if SHADING_VERTEX
in vec3 v_diffuse;
in vec3 v_glossy;
in vec3 v_glossy_b;
#elif TPFL_TEXTURE
#include "tpfl_texture.glsl"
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

// The normal through a tangent-space normal map: T = dp/ds, B = dp/dt from the derivatives,
// T made orthogonal to n, n' = normalize(x T + y B + z n) (prtusd/reference/integrator.py normal_mapped).
vec3 normal_mapped(vec3 n, vec3 pos, vec2 st) {
    if (u_input_has[INPUT_NORMAL] == 0) return n;
    vec3 dp1 = dFdx(pos), dp2 = dFdy(pos);
    vec2 d1 = dFdx(st), d2 = dFdy(st);
    float det = d1.x * d2.y - d2.x * d1.y;
    if (abs(det) < 1e-20) return n;
    vec3 t = (dp1 * d2.y - dp2 * d1.y) / det;
    vec3 b = (dp2 * d1.x - dp1 * d2.x) / det;
    t = t - dot(t, n) * n;
    if (dot(t, t) <= 0.0) return n;
    t = normalize(t);
    vec3 bo = cross(n, t);
    bo = dot(bo, b) < 0.0 ? -bo : bo;
    vec3 tn = material_input_vec3(INPUT_NORMAL, st, vec3(0.0, 0.0, 1.0));
    vec3 m = tn.x * t + tn.y * bo + tn.z * n;
    return dot(m, m) > 0.0 ? normalize(m) : n;
}

void main() {
    vec3 n_geom = normalize(v_normal);
    if (u_double_sided != 0 && !gl_FrontFacing) {
        n_geom = -n_geom;
    }
    material_begin(v_st);
    vec3 n = normal_mapped(n_geom, v_position, v_st);
    vec3 albedo = u_has_color_primvar != 0 ? v_color : material_albedo(v_st);
    vec3 v = view_vector(v_position);
#if SHADING_VERTEX
    PrtTerms terms = PrtTerms(v_diffuse, v_glossy, v_glossy_b);   // interpolated corner terms
#elif TPFL_TEXTURE
    PrtTerms terms = tpfl_texture_terms(v_transfer_uv, n, v, material_roughness(v_st));   // T, T1 and the light in u (tpfl_texture.glsl)
#else
    vec4 t[SH_VEC4];
    transfer_at_side(v_transfer_uv, n_geom, u_double_sided == 0 || gl_FrontFacing, t);
#if BOUNCES
    vec4 t1[T1_LAYERS];
    interreflection_at(v_transfer_uv, t1);
    PrtTerms terms = prt_shade_bounce(t, t1, n, v, material_roughness(v_st));
    terms.diffuse += (SQRT_4PI / PI) * emission_bounce_at(v_transfer_uv);   // emitters' light (no scale)
#else
    PrtTerms terms = prt_shade(t, n, v, material_roughness(v_st));
#endif
#endif
#if SUN_SHADOWS > 0
    sun_add(terms, v_position, n, v, material_roughness(v_st));   // the sharp suns' direct term (sun.glsl)
#endif
    vec3 lo = max(prt_combine(terms, albedo, n, v), vec3(0.0));   // SH ringing (a sun's cap) never goes negative
    int cover = u_opacity_transparent != 0 ? material_coverage(v_st) : -1;
    if (cover != -1) {
        // opacityMode "transparent" on a translucent fragment: of its k covered samples of n each
        // shades diffuse + specular * n/k, so the pixel is k/n diffuse + specular (+ (1 - k/n) behind)
        vec3 lo_d = prt_combine(PrtTerms(terms.diffuse, vec3(0.0), vec3(0.0)), albedo, n, v);
        vec3 lo_s = prt_combine(terms, albedo, n, v) - lo_d;
        float share = float(max(gl_NumSamples, 1)) / float(max(bitCount(uint(cover)), 1));
        lo = max(lo_d + lo_s * share, vec3(0.0));
    }
    lo += material_emission(v_st);
    o_color = vec4(lo, 1.0);
#if WRITE_AUX
    o_normal = vec4(n, 0.0);
    o_prim = u_prim_id;
#endif
}
