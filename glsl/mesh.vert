#version 430 core
// The one vertex shader of the depth pre-pass and the shading pass.
//
// Vertices are mesh corners (prtusd/usd/stage.py: faceVarying data stays
// addressable), so gl_VertexID is the corner index. gl_Position is declared
// invariant and computed identically in both passes, so the shading pass's
// depth test EQUAL passes exactly where the pre-pass won.
//
// SHADING_VERTEX 1 (the per-vertex PRT baseline): the corner's transfer,
// sampled on the CPU at its transfer UV, comes from a storage buffer and the
// terms of prt_shade (diffuse sum, and for TP/TPFL the triple product with
// the lobe about the corner's reflection direction) are computed here and
// interpolated; shade.frag applies albedo and Fresnel per fragment. The
// normal is the corner's, unflipped (a vertex cannot know which side of a
// double-sided surface is seen). With BOUNCES 1 the corner's T1 comes from
// a second storage buffer (interreflection.glsl's layout, T1_LAYERS vec4 per
// corner; zero for a mesh without T1) and prt_shade_bounce adds the
// indirect light to the same two terms.

#include "common.glsl"

invariant gl_Position;

layout(location = 0) in vec3 a_position;   // world space
layout(location = 1) in vec3 a_normal;     // world space, unit, front side
layout(location = 2) in vec2 a_transfer_uv;
layout(location = 3) in vec2 a_st;
layout(location = 4) in vec3 a_color;      // diffuseColor from a primvar reader, per corner (material.glsl)

out vec3 v_position;
out vec3 v_normal;
centroid out vec2 v_transfer_uv;   // centroid: MSAA never extrapolates past the chart
out vec2 v_st;
out vec3 v_color;

#if SHADING_VERTEX
#include "prt.glsl"
layout(std430, binding = BINDING_CORNER_TRANSFER) readonly buffer CornerTransfer {
    vec4 corner_transfer[];         // SH_VEC4 packed vec4 per corner (transfer.glsl layout)
};
out vec3 v_diffuse;
out vec3 v_glossy;
out vec3 v_glossy_b;
#if BOUNCES
layout(std430, binding = BINDING_CORNER_INTERREFLECTION) readonly buffer CornerInterreflection {
    vec4 corner_interreflection[];  // T1_LAYERS vec4 per corner (interreflection.glsl layout)
};
uniform int u_has_interreflection;
#endif
#endif

void main() {
    gl_Position = u_view_proj * vec4(a_position, 1.0);
    v_position = a_position;
    v_normal = a_normal;
    v_transfer_uv = a_transfer_uv;
    v_st = a_st;
    v_color = a_color;
#if SHADING_VERTEX
    vec4 t[SH_VEC4];
    for (int j = 0; j < SH_VEC4; ++j) {
        t[j] = corner_transfer[gl_VertexID * SH_VEC4 + j];
    }
#if BOUNCES
    vec4 t1[T1_LAYERS];
    for (int j = 0; j < T1_LAYERS; ++j) {
        t1[j] = (u_has_interreflection != 0) ? corner_interreflection[gl_VertexID * T1_LAYERS + j] : vec4(0.0);
    }
    PrtTerms terms = prt_shade_bounce(t, t1, normalize(a_normal), view_vector(a_position), material_roughness(a_st));
#else
    PrtTerms terms = prt_shade(t, normalize(a_normal), view_vector(a_position), material_roughness(a_st));
#endif
    v_diffuse = terms.diffuse;
    v_glossy = terms.glossy;
    v_glossy_b = terms.glossy_b;
#endif
}
