#version 430 core
// Test target: prt.glsl at arbitrary shading points, one per texel.
//
// Texel (x, y) of the inputs holds one point: its packed transfer (layer j of
// u_probe_transfer = coefficients 4j .. 4j+3), unit normal, unit view vector
// and albedo; with BOUNCES 1 also its packed T1 (layer j of
// u_probe_interreflection, the layout of interreflection.glsl), shaded with
// prt_shade_bounce, at the material's roughness. Outputs: 0 Lo = prt_combine,
// 1 terms.diffuse, 2 terms.glossy, 3 terms.glossy_b.
// The light block, the method buffer and the material uniforms are the
// shading pass's (prtusd/testing/probe.py sets them as the delegate does);
// tests/test_glossy.py compares the outputs with prtusd.shmath.brdf.shade_reference.

#include "common.glsl"
#include "prt.glsl"

layout(binding = 3) uniform sampler2DArray u_probe_transfer;
layout(binding = 4) uniform sampler2D u_probe_normal;
layout(binding = 5) uniform sampler2D u_probe_view;
layout(binding = 6) uniform sampler2D u_probe_albedo;
#if BOUNCES
layout(binding = UNIT_INTERREFLECTION) uniform sampler2DArray u_probe_interreflection;
#endif

layout(location = 0) out vec4 o_lo;
layout(location = 1) out vec4 o_diffuse;
layout(location = 2) out vec4 o_glossy;
layout(location = 3) out vec4 o_glossy_b;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 t[SH_VEC4];
    for (int j = 0; j < SH_VEC4; ++j) {
        t[j] = texelFetch(u_probe_transfer, ivec3(p, j), 0);
    }
    vec3 n = normalize(texelFetch(u_probe_normal, p, 0).xyz);
    vec3 v = normalize(texelFetch(u_probe_view, p, 0).xyz);
    vec3 albedo = texelFetch(u_probe_albedo, p, 0).rgb;
#if BOUNCES
    vec4 t1[T1_LAYERS];
    for (int j = 0; j < T1_LAYERS; ++j) {
        t1[j] = texelFetch(u_probe_interreflection, ivec3(p, j), 0);
    }
    PrtTerms terms = prt_shade_bounce(t, t1, n, v, material_roughness(vec2(0.0)));
#else
    PrtTerms terms = prt_shade(t, n, v, material_roughness(vec2(0.0)));
#endif
    o_lo = vec4(prt_combine(terms, albedo, n, v), 1.0);
    o_diffuse = vec4(terms.diffuse, 1.0);
    o_glossy = vec4(terms.glossy, 1.0);
    o_glossy_b = vec4(terms.glossy_b, 1.0);
}
