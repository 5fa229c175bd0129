// Outgoing radiance from transfer, light and material: the METHOD switch.
//
// prt_shade returns the two terms of DESIGN.md's shading expression that
// depend on transfer, so the same code runs per fragment or per vertex:
//   Lo = albedo * terms.diffuse + terms.glossy
// METHOD_DIFFUSE: diffuse = (1/pi) sum_i L_i T_i, glossy = 0 (every material
//   as Lambertian).
// METHOD_TP / METHOD_TPFL (issue 4) add the diffuse weight (1-metallic)(1-F)
//   and glossy = F * sum_ijk C_ijk L_i T_j rho_k with rho the lobe about the
//   reflection direction r = reflect(-v, n) (n and v are arguments).

struct PrtTerms {
    vec3 diffuse;   // multiplied by albedo by the caller
    vec3 glossy;    // added as is
};

// sum_i L_i T_i, RGB: three 4-wide dot products per packed vec4.
vec3 prt_light_dot(vec4 t[SH_VEC4]) {
    vec3 acc = vec3(0.0);
    for (int j = 0; j < SH_VEC4; ++j) {
        acc += vec3(dot(light_packed[j], t[j]),
                    dot(light_packed[SH_VEC4 + j], t[j]),
                    dot(light_packed[2 * SH_VEC4 + j], t[j]));
    }
    return acc;
}

// t: packed transfer at the shading point (T_i = t[i / 4][i % 4]);
// n: unit normal on the viewer's side; v: unit vector toward the viewer.
PrtTerms prt_shade(vec4 t[SH_VEC4], vec3 n, vec3 v) {
    PrtTerms terms;
#if METHOD == METHOD_DIFFUSE
    terms.diffuse = prt_light_dot(t) / PI;
    terms.glossy = vec3(0.0);
#else
#error "METHOD tp/tpfl: not implemented yet (issue 4)"
#endif
    return terms;
}
