#version 430 core
// Texture-space TPFL: the u texture of one transfer texture under one light (prtusd/render/texspace.py).
//
// One invocation per texel (x, y) of the transfer texture T (texelFetch: no filtering; the
// fragment filters u bilinearly, and u is linear in T, so the filtered u is M^T of the filtered T):
//   layer c * U_VEC4 + q   (c = 0 r, 1 g, 2 b; q < U_VEC4)
//       u_{c, 4q .. 4q+3} = sum_j T_j M_c[j, 4q .. 4q+3]        (TpflMatrix, prt.glsl)
//                           + s_c T1_{c, 4q .. 4q+3}           (BOUNCES 1)
//   layer 3 * U_VEC4       rgb = (1/pi) sum_i L_i T_i           (the diffuse term)
//                                + s sqrt(4 pi)/pi T1_00        (BOUNCES 1)
// with U_K = TPFL_TEXTURE^2 coefficients of u (the bands where the prim's lobe has weight),
// L and M_c those of the prim's frame (the prim's LightSH and TpflMatrix ranges are bound),
// s = light_scale. The fragment (tpfl_texture.glsl) then forms glossy_c = sum_k u_{c,k} rho_k:
// prt_shade_bounce's terms, summed in another order.

layout(local_size_x = 8, local_size_y = 8) in;

#include "common.glsl"
#include "prt.glsl"
#include "transfer.glsl"
#if BOUNCES
#include "interreflection.glsl"
#endif

#define U_K (TPFL_TEXTURE * TPFL_TEXTURE)
#define U_VEC4 ((U_K + 3) / 4)

layout(binding = IMAGE_TPFL_TEXTURE, U_FORMAT) writeonly uniform image2DArray u_out;

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(p, imageSize(u_out).xy))) {
        return;
    }
    vec4 t[SH_VEC4];
    for (int j = 0; j < SH_VEC4; ++j) {
        t[j] = texelFetch(u_transfer, ivec3(p, j), 0);
    }
    vec3 diffuse = prt_light_dot(t) / PI;
#if BOUNCES
    vec4 t1[T1_LAYERS];
    for (int j = 0; j < T1_LAYERS; ++j) {
        t1[j] = (u_has_interreflection != 0) ? texelFetch(u_interreflection, ivec3(p, j), 0) : vec4(0.0);
    }
    vec3 s = light_scale.rgb;
    diffuse += s * (SQRT_4PI / PI) * prt_t1_dc(t1);
#endif
    for (int c = 0; c < 3; ++c) {
        for (int q = 0; q < U_VEC4; ++q) {
            vec4 acc = vec4(0.0);
            for (int j = 0; j < SH_K; ++j) {
                acc += t[j / 4][j % 4] * tpfl_m[(c * SH_K + j) * SH_VEC4 + q];
            }
#if BOUNCES
            acc += s[c] * t1[c * SH_VEC4 + q];
#endif
            imageStore(u_out, ivec3(p, c * U_VEC4 + q), acc);
        }
    }
    imageStore(u_out, ivec3(p, 3 * U_VEC4), vec4(diffuse, 0.0));
}
