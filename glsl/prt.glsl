// Outgoing radiance from transfer, light and material: the METHOD switch.
//
// The shading expression of docs/conventions.md, split so the same code runs per fragment
// or per vertex:
//   prt_shade(t, n, v, roughness) -> the terms that depend on transfer,
//     diffuse  = (1/pi) sum_i L_i T_i
//     glossy   = sum_ijk C_ijk L_i T_j rho_k     (0 for METHOD_DIFFUSE)
//     glossy_b = sum_ijk C_ijk L_i T_j rho_B,k   (LOBE_GGX 1; else 0)
//   prt_combine(terms, albedo, n, v) -> Lo, per fragment:
//     METHOD_DIFFUSE:  albedo * diffuse          (every material Lambertian)
//     METHOD_TP/TPFL:  (1-m)(1-F) albedo * diffuse + F * glossy           (LOBE_GGX 0)
//                      (1-m)(1-F) albedo * diffuse + F0 * glossy + glossy_b  (LOBE_GGX 1)
//                      F0 = material_f0(albedo), F = Schlick(F0, n.v) (material.glsl)
// LOBE_GGX 0: rho is the cos^n lobe about the reflection direction r = reflect(-v, n):
// rho_lm = u_lobe_zonal[l] * y_lm(R^T r) (the zonal rotation of docs/conventions.md).
// LOBE_GGX 1: UsdPreviewSurface's GGX split in F0 (prtusd/shmath/ggx_table.py),
// rho = rho_A (the F0 part, Fresnel's 1 - w at h.v inside) and rho_B (w), each
// the lobe's whole B-band projection (every m) as zonal harmonics about the
// nested axes d_j in the n-r plane (angle LOBE_AXIS_ANGLES[j] from n toward r):
// rho_A,lm = sum_{j <= l} w_A[l, j] * y_lm(R^T d_j), the weights interpolated
// bilinearly from u_lobe_table at (roughness, n.v) (prtusd/render/glossy.py's
// layout), n.v at least GGX_COS_VIEW_MIN as in the reference. Either lobe is evaluated in
// the drawn prim's frame like T and L (common.glsl, to_prim; R = I for a
// world-frame record). Fresnel's n.v is frame-free.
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
// One bounce (BOUNCES 1): prt_shade_bounce(t, t1, n, v, roughness) adds T1 (the packed
// layout of interreflection.glsl, per unit light scale s = light_scale.rgb)
// to the same two terms, so prt_combine weighs it as docs/conventions.md says:
//   diffuse += s * sqrt(4 pi)/pi * T1_00
//     -> (1-m)(1-F) albedo/pi sqrt(4 pi) T1_00 s   (TP/TPFL)
//     -> albedo/pi sqrt(4 pi) T1_00 s              (METHOD_DIFFUSE)
//   glossy  += s * sum_i T1_i rho_i                 (TP/TPFL; 0 for DIFFUSE)
//     -> F sum_i T1_i rho_i s   (LOBE_GGX 1: F0 sum_i T1_i rho_A,i s + sum_i T1_i rho_B,i s)
// T1 already holds the cosine at p (no second convolution): sqrt(4 pi) T1_00
// is the indirect irradiance, and rho is the lobe of the direct term about
// the same reflection direction (computed once).

#include "material.glsl"

struct PrtTerms {
    vec3 diffuse;   // (1/pi) sum_i L_i T_i, RGB
    vec3 glossy;    // sum_ijk C_ijk L_i T_j rho_k, RGB (before Fresnel; LOBE_GGX 1: rho_A, before F0)
    vec3 glossy_b;  // LOBE_GGX 1: sum_ijk C_ijk L_i T_j rho_B,k, RGB; 0 otherwise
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

#if LOBE_GGX
layout(binding = UNIT_LOBE_TABLE) uniform sampler2DArray u_lobe_table;
uniform float u_lobe_sqrt_cos_min;             // sqrt of the table's first n.v node
const float GGX_COS_VIEW_MIN = 0.01;           // prtusd.shmath.ggx.COS_VIEW_MIN
const float GGX_ALPHA_MIN = 1.0e-3;            // prtusd.shmath.ggx.ALPHA_MIN
#define LOBE_W (SH_BANDS * (SH_BANDS + 1) / 2)  // weights per lobe: sum_{l<B} (l + 1)
#define LOBE_LAYERS ((2 * LOBE_W + 3) / 4)       // RGBA layers of w_A then w_B
// ggx_table.AXIS_ANGLES: pi * (van der Corput base 2 of j)
const float LOBE_AXIS_ANGLES[8] = float[8](0.0, 0.5 * PI, 0.25 * PI, 0.75 * PI, 0.125 * PI, 0.625 * PI,
                                           0.375 * PI, 0.875 * PI);

// w_A, w_B at (roughness, n.v): the bilinear arithmetic of ggx_table.lookup_axes
// (n.v in sqrt, both clipped to the table) on the table's texels.
void prt_lobe_table(float roughness, float cos_nv, out float wa[LOBE_W], out float wb[LOBE_W]) {
    ivec3 size = textureSize(u_lobe_table, 0);     // (n.v nodes, roughness nodes, layers)
    float x = (sqrt(clamp(cos_nv, GGX_COS_VIEW_MIN, 1.0)) - u_lobe_sqrt_cos_min)
              / (1.0 - u_lobe_sqrt_cos_min) * float(size.x - 1);
    float y = clamp(roughness, 0.0, 1.0) * float(size.y - 1);
    x = clamp(x, 0.0, float(size.x - 1));
    int i = min(int(x), size.x - 2), j = min(int(y), size.y - 2);
    float fx = x - float(i), fy = y - float(j);
    float vals[4 * LOBE_LAYERS];
    for (int q = 0; q < LOBE_LAYERS; ++q) {
        vec4 c = mix(mix(texelFetch(u_lobe_table, ivec3(i, j, q), 0),
                         texelFetch(u_lobe_table, ivec3(i + 1, j, q), 0), fx),
                     mix(texelFetch(u_lobe_table, ivec3(i, j + 1, q), 0),
                         texelFetch(u_lobe_table, ivec3(i + 1, j + 1, q), 0), fx), fy);
        for (int e = 0; e < 4; ++e) {
            vals[4 * q + e] = c[e];
        }
    }
    for (int i = 0; i < LOBE_W; ++i) {
        wa[i] = vals[i];
        wb[i] = vals[LOBE_W + i];
    }
}

// The unit tangent of r = reflect(-v, n) (ggx_table.reflection_tangent); any
// tangent where v ~ n (the weights of the axes off n vanish there).
vec3 prt_reflection_tangent(vec3 n, vec3 v) {
    vec3 tv = dot(n, v) * n - v;
    float len = length(tv);
    if (len > 1.0e-6) {
        return tv / len;
    }
    return normalize(cross(n, abs(n.x) < 0.9 ? vec3(1.0, 0.0, 0.0) : vec3(0.0, 1.0, 0.0)));
}

// rho_A and rho_B of the GGX lobe at this point (top of this file): B basis
// evaluations, axis j feeding bands l >= j. A clearcoat (u_clearcoat > 0) adds
// u_clearcoat * (u_clearcoat_f0 rho_A + rho_B) of the lobe at u_clearcoat_roughness
// to rho_B (white, so not scaled by F0): a second table lookup, the same axes.
void prt_lobe_ggx(vec3 n, vec3 v, float roughness, out float rho_a[SH_K], out float rho_b[SH_K]) {
    float wa[LOBE_W], wb[LOBE_W];
    prt_lobe_table(roughness, dot(n, v), wa, wb);
    if (u_clearcoat > 0.0) {
        float ca[LOBE_W], cb[LOBE_W];
        prt_lobe_table(u_clearcoat_roughness, dot(n, v), ca, cb);
        for (int k = 0; k < LOBE_W; ++k) {
            wb[k] += u_clearcoat * (u_clearcoat_f0 * ca[k] + cb[k]);
        }
    }
    vec3 t = prt_reflection_tangent(n, v);
    for (int i = 0; i < SH_K; ++i) {
        rho_a[i] = 0.0;
        rho_b[i] = 0.0;
    }
    for (int j = 0; j < SH_BANDS; ++j) {
        float y[SH_K];
        sh_eval(to_prim(cos(LOBE_AXIS_ANGLES[j]) * n + sin(LOBE_AXIS_ANGLES[j]) * t), y);
        for (int l = j; l < SH_BANDS; ++l) {
            int k = l * (l + 1) / 2 + j;
            for (int i = l * l; i < (l + 1) * (l + 1); ++i) {
                rho_a[i] += wa[k] * y[i];
                rho_b[i] += wb[k] * y[i];
            }
        }
    }
}

// The exact GGX slice (no cosine) at unit l, split in F0 as f_s = F0 a + b:
// ggx.specular_parts' base (1 - w) and base w, v clamped as ggx.clamp_view does.
void prt_ggx_slice(vec3 n, vec3 v, vec3 l, float roughness, out float a, out float b) {
    float r = clamp(roughness, 0.0, 1.0);
    float alpha = max(r * r, GGX_ALPHA_MIN), a2 = alpha * alpha;
    float mu_o = dot(n, v), mu_i = dot(n, l);
    a = 0.0;
    b = 0.0;
    if (mu_i <= 0.0) {
        return;
    }
    if (mu_o < GGX_COS_VIEW_MIN) {
        vec3 tv = v - mu_o * n;
        float len = length(tv);
        v = GGX_COS_VIEW_MIN * n + sqrt(1.0 - GGX_COS_VIEW_MIN * GGX_COS_VIEW_MIN) * (len > 1.0e-6 ? tv / len : vec3(0.0));
        mu_o = GGX_COS_VIEW_MIN;
    }
    vec3 h = normalize(v + l);
    float c2 = dot(n, h) * dot(n, h);
    float dd = (1.0 - c2) + c2 * a2;
    float g_o = 2.0 / (mu_o + sqrt(a2 + (1.0 - a2) * mu_o * mu_o));
    float g_i = 2.0 / (mu_i + sqrt(a2 + (1.0 - a2) * mu_i * mu_i));
    float base = a2 / (PI * dd * dd) * g_o * g_i / 4.0;
    float x = 1.0 - clamp(dot(h, v), 0.0, 1.0);
    float w = x * x * x * x * x;
    a = base * (1.0 - w);
    b = base * w;
}
#endif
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

#if METHOD == METHOD_TPFL && LOBE_GGX
// ga = T^T M rho_a, gb = T^T M rho_b per channel: w = T^T M_c once (the same
// 3 k ceil(k/4) vec4 operations as prt_glossy), then two short dots.
void prt_glossy_pair(vec4 t[SH_VEC4], float rho_a[SH_K], float rho_b[SH_K], out vec3 ga, out vec3 gb) {
    vec4 ra[SH_VEC4], rb[SH_VEC4];
    sh_pack(rho_a, ra);
    sh_pack(rho_b, rb);
    for (int c = 0; c < 3; ++c) {
        vec4 w[SH_VEC4];
        for (int q = 0; q < SH_VEC4; ++q) {
            w[q] = vec4(0.0);
        }
        for (int j = 0; j < SH_K; ++j) {
            int row = (c * SH_K + j) * SH_VEC4;
            float tj = t[j / 4][j % 4];
            for (int q = 0; q < SH_VEC4; ++q) {
                w[q] += tj * tpfl_m[row + q];
            }
        }
        float sa = 0.0, sb = 0.0;
        for (int q = 0; q < SH_VEC4; ++q) {
            sa += dot(w[q], ra[q]);
            sb += dot(w[q], rb[q]);
        }
        ga[c] = sa;
        gb[c] = sb;
    }
}
#elif METHOD != METHOD_DIFFUSE && LOBE_GGX
void prt_glossy_pair(vec4 t[SH_VEC4], float rho_a[SH_K], float rho_b[SH_K], out vec3 ga, out vec3 gb) {
    ga = prt_glossy(t, rho_a);
    gb = prt_glossy(t, rho_b);
}
#endif

#if METHOD != METHOD_DIFFUSE && METHOD != METHOD_TP && METHOD != METHOD_TPFL
#error "METHOD must be METHOD_DIFFUSE, METHOD_TP or METHOD_TPFL"
#endif

#if METHOD != METHOD_DIFFUSE
// The direct terms, and the lobe they used (LOBE_GGX 1: rho_A in rho, rho_B in rho_b).
PrtTerms prt_direct(vec4 t[SH_VEC4], vec3 n, vec3 v, float roughness, out float rho[SH_K],
                    out float rho_b[SH_K]) {
    PrtTerms terms;
    terms.diffuse = prt_light_dot(t) / PI;
#if LOBE_GGX
    prt_lobe_ggx(n, v, roughness, rho, rho_b);       // in the prim's frame, as T and L
    prt_glossy_pair(t, rho, rho_b, terms.glossy, terms.glossy_b);
#else
    prt_lobe(to_prim(normalize(reflect(-v, n))), rho);   // the lobe in the prim's frame, as T and L
    terms.glossy = prt_glossy(t, rho);
    terms.glossy_b = vec3(0.0);
#endif
    return terms;
}
#endif

// t: packed transfer at the shading point (T_i = t[i / 4][i % 4]);
// n: unit normal on the viewer's side; v: unit vector toward the viewer;
// roughness: material_roughness at the point (read by LOBE_GGX 1).
PrtTerms prt_shade(vec4 t[SH_VEC4], vec3 n, vec3 v, float roughness) {
#if METHOD == METHOD_DIFFUSE
    return PrtTerms(prt_light_dot(t) / PI, vec3(0.0), vec3(0.0));
#else
    float rho[SH_K], rho_b[SH_K];
    return prt_direct(t, n, v, roughness, rho, rho_b);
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
PrtTerms prt_shade_bounce(vec4 t[SH_VEC4], vec4 t1[T1_LAYERS], vec3 n, vec3 v, float roughness) {
    vec3 s = light_scale.rgb;
#if METHOD == METHOD_DIFFUSE
    PrtTerms terms = prt_shade(t, n, v, roughness);
#else
    float rho[SH_K], rho_b[SH_K];
    PrtTerms terms = prt_direct(t, n, v, roughness, rho, rho_b);
    terms.glossy += s * prt_t1_glossy(t1, rho);
#if LOBE_GGX
    terms.glossy_b += s * prt_t1_glossy(t1, rho_b);
#endif
#endif
    terms.diffuse += s * (SQRT_4PI / PI) * prt_t1_dc(t1);
    return terms;
}

// Lo from the terms (see the top of this file); n and v as for prt_shade.
vec3 prt_combine(PrtTerms terms, vec3 albedo, vec3 n, vec3 v) {
#if METHOD == METHOD_DIFFUSE
    return albedo * terms.diffuse;
#elif LOBE_GGX
    vec3 F = material_fresnel(albedo, max(dot(n, v), GGX_COS_VIEW_MIN));   // the reference's clamped n.v
    return (1.0 - u_metallic_effective) * (vec3(1.0) - F) * albedo * terms.diffuse
           + material_f0(albedo) * terms.glossy + terms.glossy_b;
#else
    vec3 F = material_fresnel(albedo, dot(n, v));
    return (1.0 - material_metallic()) * (vec3(1.0) - F) * albedo * terms.diffuse + F * terms.glossy;
#endif
}
