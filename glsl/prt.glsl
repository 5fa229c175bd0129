// Outgoing radiance from transfer, light and material: the METHOD switch.
//
// The shading expression of docs/conventions.md, split so the same code runs per fragment
// or per vertex:
//   prt_shade(t, n, v) -> the two terms that depend on transfer,
//     diffuse = (1/pi) sum_i L_i T_i
//     glossy  = sum_ijk C_ijk L_i T_j rho_k     (0 for METHOD_DIFFUSE)
//   prt_combine(terms, albedo, n, v) -> Lo, per fragment:
//     METHOD_DIFFUSE:  albedo * diffuse          (every material Lambertian)
//     METHOD_TP/TPFL:  (1-m)(1-F) albedo * diffuse + F * glossy,
//                      F = Schlick(mix(F0, albedo, m), n.v) (material.glsl)
// rho is the lobe about the reflection direction r = reflect(-v, n):
// rho_lm = u_lobe_zonal[l] * y_lm(R^T r) (the zonal rotation of docs/conventions.md),
// evaluated in the drawn prim's frame like T and L (common.glsl, to_prim;
// R = I for a world-frame record). Fresnel's n.v is frame-free.
//
// Glossy methods (the buffers at BINDING_METHOD_BLOCK are described in
// prtusd/render/glossy.py):
//   METHOD_TP, TP_DENSE 0: a loop over the unique sorted tripling triples
//     a <= b <= c with weight w = C_abc * (distinct permutations) / 6,
//     summing the six orderings of (L, T, rho) over them; the light is read
//     from LightSH, so it may change every frame at no CPU cost.
//   METHOD_TP, TP_DENSE 1: the dense k^3 loop (the benchmark's baseline).
//   METHOD_TPFL: M_c = sum_i C_ijk L_i,c (computed on the CPU when the light
//     changes), glossy_c = T^T M_c rho: 3 k ceil(k/4) dot products.
// Per-vertex shading (SHADING_VERTEX 1, mesh.vert) calls prt_shade with the
// corner's transfer, normal and view vector and interpolates the terms;
// prt_combine then runs per fragment (albedo may be a texture).
//
// One bounce (BOUNCES 1): prt_shade_bounce(t, t1, n, v) adds T1 (the packed
// layout of interreflection.glsl, per unit light scale s = light_scale.rgb)
// to the same two terms, so prt_combine weighs it as docs/conventions.md says:
//   diffuse += s * sqrt(4 pi)/pi * T1_00
//     -> (1-m)(1-F) albedo/pi sqrt(4 pi) T1_00 s   (TP/TPFL)
//     -> albedo/pi sqrt(4 pi) T1_00 s              (METHOD_DIFFUSE)
//   glossy  += s * sum_i T1_i rho_i                 (TP/TPFL; 0 for DIFFUSE)
//     -> F sum_i T1_i rho_i s
// T1 already holds the cosine at p (no second convolution): sqrt(4 pi) T1_00
// is the indirect irradiance, and rho is the lobe of the direct term about
// the same reflection direction (computed once).

#include "material.glsl"

struct PrtTerms {
    vec3 diffuse;   // (1/pi) sum_i L_i T_i, RGB
    vec3 glossy;    // sum_ijk C_ijk L_i T_j rho_k, RGB (before Fresnel)
};

#if METHOD == METHOD_TP
#if TP_DENSE
layout(std430, binding = BINDING_METHOD_BLOCK) readonly buffer Tripling {
    float tripling_dense[];        // C_ijk at (i * SH_K + j) * SH_K + k
};
#else
struct TriplingEntry {
    int a;
    int b;
    int c;
    float w;                       // C_abc * (distinct permutations of abc) / 6
};
layout(std430, binding = BINDING_METHOD_BLOCK) readonly buffer Tripling {
    TriplingEntry tripling[];      // a <= b <= c, lexicographic
};
#endif
#elif METHOD == METHOD_TPFL
layout(std140, binding = BINDING_METHOD_BLOCK) uniform TpflMatrix {
    vec4 tpfl_m[3 * SH_K * SH_VEC4];   // row j of channel c at (c * SH_K + j) * SH_VEC4
};
#endif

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

#if METHOD != METHOD_DIFFUSE
// rho[i] = u_lobe_zonal[l(i)] * y_i(r) for a unit reflection direction r.
void prt_lobe(vec3 r, out float rho[SH_K]) {
    sh_eval(r, rho);
    for (int i = 0; i < SH_K; ++i) {
        rho[i] *= u_lobe_zonal[sh_band(i)];
    }
}

void prt_unpack(vec4 t[SH_VEC4], out float tf[SH_K]) {
    for (int i = 0; i < SH_K; ++i) {
        tf[i] = t[i / 4][i % 4];
    }
}
#endif

#if METHOD == METHOD_TP && !TP_DENSE
vec3 prt_glossy(vec4 t[SH_VEC4], float rho[SH_K]) {
    float tf[SH_K];
    prt_unpack(t, tf);
    vec3 acc = vec3(0.0);
    int count = tripling.length();
    for (int e = 0; e < count; ++e) {
        TriplingEntry q = tripling[e];
        float ta = tf[q.a], tb = tf[q.b], tc = tf[q.c];
        float ra = rho[q.a], rb = rho[q.b], rc = rho[q.c];
        acc += q.w * (light_sh[q.a].rgb * (tb * rc + tc * rb)
                    + light_sh[q.b].rgb * (ta * rc + tc * ra)
                    + light_sh[q.c].rgb * (ta * rb + tb * ra));
    }
    return acc;
}
#elif METHOD == METHOD_TP && TP_DENSE
vec3 prt_glossy(vec4 t[SH_VEC4], float rho[SH_K]) {
    float tf[SH_K];
    prt_unpack(t, tf);
    vec3 acc = vec3(0.0);
    for (int i = 0; i < SH_K; ++i) {
        float s_i = 0.0;
        for (int j = 0; j < SH_K; ++j) {
            int row = (i * SH_K + j) * SH_K;
            float s_j = 0.0;
            for (int k = 0; k < SH_K; ++k) {
                s_j += tripling_dense[row + k] * rho[k];
            }
            s_i += tf[j] * s_j;
        }
        acc += light_sh[i].rgb * s_i;
    }
    return acc;
}
#elif METHOD == METHOD_TPFL
vec3 prt_glossy(vec4 t[SH_VEC4], float rho[SH_K]) {
    vec4 rp[SH_VEC4];
    sh_pack(rho, rp);
    vec3 acc = vec3(0.0);
    for (int c = 0; c < 3; ++c) {
        float s = 0.0;
        for (int j = 0; j < SH_K; ++j) {
            int row = (c * SH_K + j) * SH_VEC4;
            float d = 0.0;
            for (int q = 0; q < SH_VEC4; ++q) {
                d += dot(tpfl_m[row + q], rp[q]);
            }
            s += t[j / 4][j % 4] * d;
        }
        acc[c] = s;
    }
    return acc;
}
#endif

#if METHOD != METHOD_DIFFUSE && METHOD != METHOD_TP && METHOD != METHOD_TPFL
#error "METHOD must be METHOD_DIFFUSE, METHOD_TP or METHOD_TPFL"
#endif

#if METHOD != METHOD_DIFFUSE
// The direct terms, and the lobe about the reflection direction they used.
PrtTerms prt_direct(vec4 t[SH_VEC4], vec3 n, vec3 v, out float rho[SH_K]) {
    PrtTerms terms;
    terms.diffuse = prt_light_dot(t) / PI;
    prt_lobe(to_prim(normalize(reflect(-v, n))), rho);   // the lobe in the prim's frame, as T and L
    terms.glossy = prt_glossy(t, rho);
    return terms;
}
#endif

// t: packed transfer at the shading point (T_i = t[i / 4][i % 4]);
// n: unit normal on the viewer's side; v: unit vector toward the viewer.
PrtTerms prt_shade(vec4 t[SH_VEC4], vec3 n, vec3 v) {
#if METHOD == METHOD_DIFFUSE
    return PrtTerms(prt_light_dot(t) / PI, vec3(0.0));
#else
    float rho[SH_K];
    return prt_direct(t, n, v, rho);
#endif
}

// T1_00 of the three channels (interreflection.glsl layout).
vec3 prt_t1_dc(vec4 t1[T1_LAYERS]) {
#if METHOD == METHOD_DIFFUSE
    return t1[0].rgb;
#else
    return vec3(t1[0].x, t1[SH_VEC4].x, t1[2 * SH_VEC4].x);
#endif
}

#if METHOD != METHOD_DIFFUSE
// sum_i T1_{i,c} rho_i per channel: SH_VEC4 dot products per channel.
vec3 prt_t1_glossy(vec4 t1[T1_LAYERS], float rho[SH_K]) {
    vec4 rp[SH_VEC4];
    sh_pack(rho, rp);
    vec3 acc = vec3(0.0);
    for (int j = 0; j < SH_VEC4; ++j) {
        acc += vec3(dot(t1[j], rp[j]), dot(t1[SH_VEC4 + j], rp[j]), dot(t1[2 * SH_VEC4 + j], rp[j]));
    }
    return acc;
}
#endif

// prt_shade plus one bounce from t1 (T1 per unit light scale; the top of
// this file); t1 = 0 gives prt_shade's terms exactly.
PrtTerms prt_shade_bounce(vec4 t[SH_VEC4], vec4 t1[T1_LAYERS], vec3 n, vec3 v) {
    vec3 s = light_scale.rgb;
#if METHOD == METHOD_DIFFUSE
    PrtTerms terms = prt_shade(t, n, v);
#else
    float rho[SH_K];
    PrtTerms terms = prt_direct(t, n, v, rho);
    terms.glossy += s * prt_t1_glossy(t1, rho);
#endif
    terms.diffuse += s * (SQRT_4PI / PI) * prt_t1_dc(t1);
    return terms;
}

// Lo from the terms (see the top of this file); n and v as for prt_shade.
vec3 prt_combine(PrtTerms terms, vec3 albedo, vec3 n, vec3 v) {
#if METHOD == METHOD_DIFFUSE
    return albedo * terms.diffuse;
#else
    vec3 F = material_fresnel(albedo, dot(n, v));
    return (1.0 - material_metallic()) * (vec3(1.0) - F) * albedo * terms.diffuse + F * terms.glossy;
#endif
}
