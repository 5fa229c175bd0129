// The sharp path: each sharp sun's direct term by shadow map (prtusd/render/shadow.py).
//
// Included by shade.frag when SUN_SHADOWS > 0 (the number of sharp suns; the
// SH light of the T0 term then holds every other light). For sun s, with l its
// unit direction toward the source, E its RGB illuminance at normal incidence
// (the glossy terms take E with the light's specular multiplier in place of its
// diffuse one, u_sun_glossy) and V its shadow-map visibility at the fragment, sun_add adds
//   diffuse += E V max(0, n.l) / pi
//   glossy  += E V max(0, n.l) max(0, rho(l))       (TP/TPFL, LOBE_GGX 0)
// rho(l) = sum_l u_lobe_zonal[l] (2l+1)/(4 pi) P_l(r.l): the material's lobe
// about r = reflect(-v, n) as the SH shading sees it (material.glsl; the
// addition theorem of sum_m y_lm(r) y_lm(l), so frame-free). LOBE_GGX 1:
//   glossy += E V max(0, n.l) a(l),  glossy_b += E V max(0, n.l) b(l)
// with the exact GGX slice f_s = F0 a + b at l (prt.glsl, prt_ggx_slice; no
// band limit on a sharp light); a clearcoat adds E V max(0, n.l) c (F0_c a_c(l) + b_c(l))
// to glossy_b, the slice at its roughness. prt_combine weighs the terms as it weighs the PRT ones.
// Visibility (sun_visibility): PCF over the pixel's footprint (MSAA shades
// once per pixel, so a shadow edge inside a surface is antialiased here or
// not at all) widened by the disk's penumbra from a blocker search (PCSS).

#ifndef SUN_SHADOWS
#define SUN_SHADOWS 0
#endif

#if SUN_SHADOWS > 0
uniform vec3 u_sun_direction[SUN_SHADOWS];     // unit, world, toward the source
uniform vec3 u_sun_illuminance[SUN_SHADOWS];   // RGB, at normal incidence
uniform vec3 u_sun_glossy[SUN_SHADOWS];        // the same with the specular multiplier (the glossy terms' E)
uniform mat4 u_sun_lookup[SUN_SHADOWS];        // world -> (u, v, depth) of the map, [0, 1]
uniform float u_sun_texel[SUN_SHADOWS];        // world size of one texel
uniform float u_sun_depth_range[SUN_SHADOWS];  // world length of depth 0..1
uniform float u_sun_tan[SUN_SHADOWS];          // tan of the disk's half-angle (0: a delta light)
uniform float u_sun_casts[SUN_SHADOWS];        // 1, or 0 for inputs:shadow:enable = false (no occlusion)
layout(binding = UNIT_SUN_SHADOW) uniform sampler2DShadow u_sun_shadow[SUN_SHADOWS];
layout(binding = UNIT_SUN_DEPTH) uniform sampler2D u_sun_depth[SUN_SHADOWS];   // the same maps, no compare

// The receiver plane's depth gradient in the map, d depth / d (u, v): the plane through the fragment
// with normal n, seen along the sun (n.l clamped at 0.1, as the bias's tan).
vec2 sun_receiver_slope(int s, vec3 n, float cos_nl, float uv_world) {
    mat4 m = u_sun_lookup[s];
    vec3 a = normalize(vec3(m[0][0], m[1][0], m[2][0]));
    vec3 b = normalize(vec3(m[0][1], m[1][1], m[2][1]));
    return vec2(dot(n, a), dot(n, b)) * uv_world / (max(cos_nl, 0.1) * u_sun_depth_range[s]);
}

// Visibility of sun s at p (n its normal, dp_dx and dp_dy the world derivatives of p):
// 1. the kernel: the pixel's footprint on the surface, mapped into the shadow map (each axis
//    at least 2 texels); for a disk (u_sun_tan > 0) each axis L widened to sqrt(L^2 + 3/4 w^2)
//    by the penumbra w = 2 tan(alpha) (d_receiver - d_blocker), d_blocker the mean depth of the
//    blockers a 4x4 search finds within max(d_receiver tan(alpha), 2 texels) of the fragment
//    (d_receiver tan(alpha) bounds the penumbra's half-width);
// 2. n_x * n_y stratified taps over the kernel at most 2 texels apart (2..8 per axis), each a
//    hardware-compared bilinear lookup at its own receiver depth on the kernel (receiver-plane
//    depth: the bias only covers the bilinear footprint and the texel grid).
float sun_visibility(int s, vec3 p, vec3 n, vec3 dp_dx, vec3 dp_dy, float cos_nl) {
    mat3 m = mat3(u_sun_lookup[s]);
    vec3 q = (u_sun_lookup[s] * vec4(p, 1.0)).xyz;
    float size = float(textureSize(u_sun_shadow[s], 0).x);
    float texel = 1.0 / size;
    float uv_world = u_sun_texel[s] * size;                 // world length of one map (u, v) unit
    float tan_t = min(sqrt(max(1.0 - cos_nl * cos_nl, 0.0)) / max(cos_nl, 1e-4), 10.0);
    float bias = u_sun_texel[s] * (1.5 * tan_t + 1.0) / u_sun_depth_range[s];
    vec3 ax = m * dp_dx;
    vec3 ay = m * dp_dy;
    float lx = length(ax.xy), ly = length(ay.xy);
    ax = lx > 0.0 ? ax * max(1.0, 2.0 * texel / lx) : vec3(2.0 * texel, 0.0, 0.0);
    ay = ly > 0.0 ? ay * max(1.0, 2.0 * texel / ly) : vec3(0.0, 2.0 * texel, 0.0);
    if (u_sun_tan[s] > 0.0) {
        vec2 slope = sun_receiver_slope(s, n, cos_nl, uv_world);
        float r = max(q.z * u_sun_depth_range[s] * u_sun_tan[s] / uv_world, 2.0 * texel);
        float z_sum = 0.0, count = 0.0;
        for (int j = 0; j < 4; ++j) {
            for (int i = 0; i < 4; ++i) {
                vec2 o = ((vec2(i, j) + 0.5) / 4.0 - 0.5) * (2.0 * r);
                float z = textureLod(u_sun_depth[s], q.xy + o, 0.0).r;
                if (z < q.z + dot(slope, o) - bias) {
                    z_sum += z;
                    count += 1.0;
                }
            }
        }
        if (count > 0.0) {
            float w = 2.0 * u_sun_tan[s] * max(q.z - z_sum / count, 0.0) * u_sun_depth_range[s] / uv_world;
            // variance matched: box(L) * disk(w) ~ box(sqrt(L^2 + 3/4 w^2)) (a disk's chord profile
            // has variance w^2/16, a box of width w w^2/12)
            float ex = length(ax.xy), ey = length(ay.xy);
            ax *= sqrt(ex * ex + 0.75 * w * w) / ex;
            ay *= sqrt(ey * ey + 0.75 * w * w) / ey;
        }
    }
    int nx = clamp(int(ceil(length(ax.xy) / (2.0 * texel))), 1, 8);
    int ny = clamp(int(ceil(length(ay.xy) / (2.0 * texel))), 1, 8);
    float sum = 0.0;
    for (int j = 0; j < ny; ++j) {
        for (int i = 0; i < nx; ++i) {
            vec3 t = q + ((float(i) + 0.5) / float(nx) - 0.5) * ax + ((float(j) + 0.5) / float(ny) - 0.5) * ay;
            sum += textureLod(u_sun_shadow[s], vec3(t.xy, t.z - bias), 0.0);
        }
    }
    return sum / float(nx * ny);
}

#if METHOD != METHOD_DIFFUSE && !LOBE_GGX
// rho(l) of the lobe about r (top of this file), by the Legendre recurrence.
float sun_lobe(float x) {
    float p_prev = 1.0, p = x;
    float acc = u_lobe_zonal[0] / (4.0 * PI);
    for (int l = 1; l < SH_BANDS; ++l) {
        acc += u_lobe_zonal[l] * float(2 * l + 1) / (4.0 * PI) * p;
        float p_next = (float(2 * l + 1) * x * p - float(l) * p_prev) / float(l + 1);
        p_prev = p;
        p = p_next;
    }
    return max(acc, 0.0);
}
#endif

void sun_add(inout PrtTerms terms, vec3 p, vec3 n, vec3 v, float roughness) {
    vec3 dp_dx = dFdx(p), dp_dy = dFdy(p);     // in uniform control flow
    for (int s = 0; s < SUN_SHADOWS; ++s) {
        vec3 l = u_sun_direction[s];
        float cos_nl = dot(n, l);
        if (cos_nl <= 0.0) {
            continue;
        }
        float visible = u_sun_casts[s] > 0.5 ? sun_visibility(s, p, n, dp_dx, dp_dy, cos_nl) : 1.0;
        vec3 e = u_sun_illuminance[s] * (cos_nl * visible);
        terms.diffuse += e / PI;
#if METHOD != METHOD_DIFFUSE
        vec3 eg = u_sun_glossy[s] * (cos_nl * visible);
#endif
#if METHOD != METHOD_DIFFUSE && LOBE_GGX
        float ga, gb;
        prt_ggx_slice(n, v, l, roughness, ga, gb);
        terms.glossy += eg * ga;
        terms.glossy_b += eg * gb;
        if (u_clearcoat > 0.0) {                    // the clearcoat's lobe, white (prt.glsl prt_lobe_ggx)
            prt_ggx_slice(n, v, l, u_clearcoat_roughness, ga, gb);
            terms.glossy_b += eg * (u_clearcoat * (u_clearcoat_f0 * ga + gb));
        }
#elif METHOD != METHOD_DIFFUSE
        terms.glossy += eg * sun_lobe(dot(normalize(reflect(-v, n)), l));
#endif
    }
}
#endif
