// The one-bounce inter-reflection texture T1 (docs/conventions.md, "inter-reflection T1").
//
// T1 at a texel is the SH projection of L_ind(w) max(0, n.w): per colour
// channel c a k-vector T1_{i,c}, stored per unit light scale (the renderer
// multiplies by LightSH's light_scale). The delegate packs it into
// T1_LAYERS RGBA layers (common.glsl), zero-padded:
//   METHOD_DIFFUSE    1 layer:  rgb = T1_00 of R, G, B (a = 0); the diffuse
//                     indirect needs nothing else
//   METHOD_TP / TPFL  3 * SH_VEC4 layers, channel-major: layer
//                     c * SH_VEC4 + j holds T1_{4j .. 4j+3} of channel c,
//                     the layout of light_packed, so sum_i T1_i rho_i is
//                     SH_VEC4 dot products per channel
// Per fragment: a texture array fetched bilinearly at the transfer UV (the
// T0 conventions of transfer.glsl: rows uploaded bottom-up, no mipmaps,
// clamped). Per vertex (mesh.vert): a storage buffer of T1_LAYERS vec4 per
// corner, sampled on the CPU with the same bilinear rule.
//
// Meshes without T1 (u_has_interreflection == 0) get T1 = 0: no indirect
// light, the 0-bounce frame exactly.

layout(binding = UNIT_INTERREFLECTION) uniform sampler2DArray u_interreflection;
uniform int u_has_interreflection;

// T1's emitted term (prt:interreflection:emissionFile): rgb = E_00 of R, G, B, the band-0 coefficient
// of emissive materials' light reaching the texel times its cosine, absolute (no light scale); the
// diffuse adds sqrt(4 pi)/pi E_00 as for T1_00. 0 where the mesh has none.
layout(binding = UNIT_EMISSION_BOUNCE) uniform sampler2DArray u_emission_bounce;
uniform int u_has_emission_bounce;

vec3 emission_bounce_at(vec2 uv) {
    return u_has_emission_bounce != 0 ? texture(u_emission_bounce, vec3(uv, 0.0)).rgb : vec3(0.0);
}

void interreflection_at(vec2 uv, out vec4 t1[T1_LAYERS]) {
    for (int j = 0; j < T1_LAYERS; ++j) {
        t1[j] = (u_has_interreflection != 0) ? texture(u_interreflection, vec3(uv, float(j))) : vec4(0.0);
    }
}
