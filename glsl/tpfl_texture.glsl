// Texture-space TPFL in the fragment (TPFL_TEXTURE > 0: the u texture's bands; tpfl_texture.comp
// writes it, prtusd/render/texspace.py owns it). u is fetched bilinearly at the transfer UV, as T
// is by per-fragment TPFL, and the terms are those of prt_shade / prt_shade_bounce:
//   glossy_c = sum_k u_{c,k} rho_k(r)   (rho = prt_lobe about r = reflect(-v, n), in the prim's frame;
//   LOBE_GGX 1: rho_A and rho_B of prt_lobe_ggx give glossy and glossy_b)
//   diffuse  = the u texture's diffuse layer (the light, T1 and 1/pi already in it)
// so the fragment does O(k) work, like METHOD_DIFFUSE, and never reads T or T1.

#define U_K (TPFL_TEXTURE * TPFL_TEXTURE)
#define U_VEC4 ((U_K + 3) / 4)

layout(binding = UNIT_TPFL_TEXTURE) uniform sampler2DArray u_tpfl_texture;

// Sum_k u_{c,k} p_k per channel over the u texture's bands (p packed like T).
vec3 tpfl_texture_dot(vec2 uv, vec4 rp[SH_VEC4]) {
    vec3 acc = vec3(0.0);
    for (int q = 0; q < U_VEC4; ++q) {
        acc += vec3(dot(texture(u_tpfl_texture, vec3(uv, float(q))), rp[q]),
                    dot(texture(u_tpfl_texture, vec3(uv, float(U_VEC4 + q))), rp[q]),
                    dot(texture(u_tpfl_texture, vec3(uv, float(2 * U_VEC4 + q))), rp[q]));
    }
    return acc;
}

// roughness: material_roughness at the point (LOBE_GGX 1 reads it: glossy from rho_A,
// glossy_b from rho_B, both linear in rho, so the same u serves them).
PrtTerms tpfl_texture_terms(vec2 uv, vec3 n, vec3 v, float roughness) {
    float rho[SH_K];
    vec4 rp[SH_VEC4];
    vec3 glossy_b = vec3(0.0);
#if LOBE_GGX
    float rho_b[SH_K];
    prt_lobe_ggx(n, v, roughness, rho, rho_b);      // in the prim's frame, as u
    vec4 rq[SH_VEC4];
    sh_pack(rho_b, rq);
    glossy_b = tpfl_texture_dot(uv, rq);
#else
    prt_lobe(to_prim(normalize(reflect(-v, n))), rho);
#endif
    sh_pack(rho, rp);
    vec3 glossy = tpfl_texture_dot(uv, rp);
    vec3 diffuse = texture(u_tpfl_texture, vec3(uv, float(3 * U_VEC4))).rgb;
    return PrtTerms(diffuse, glossy, glossy_b);
}
