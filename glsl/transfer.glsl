// Transfer vectors T (docs/conventions.md: SH of V(w) max(0, n.w), no albedo, no 1/pi),
// packed four coefficients to a vec4: T_i = t[i / 4][i % 4], zero past SH_K.
//
// Per fragment: a texture array of SH_VEC4 RGBA layers, layer j holding
// coefficients 4j .. 4j+3, fetched bilinearly at the transfer UV (USD st
// convention; the delegate uploads rows bottom-up, so v = 0 is the image's
// bottom row and nothing is flipped here). Coefficients past the texture's
// own count are zero-padded layers.
//
// Unbaked meshes (u_has_transfer == 0) fall back to the unshadowed transfer
// of their normal, in the prim's frame like the light (common.glsl, to_prim):
// T_i = u_cosine_zonal[l] * y_i(R^T n), with
// u_cosine_zonal[l] = sqrt(4 pi / (2l+1)) * z_l of the clamped cosine.

layout(binding = UNIT_TRANSFER) uniform sampler2DArray u_transfer;
layout(binding = UNIT_TRANSFER_BACK) uniform sampler2DArray u_transfer_back;
uniform int u_has_transfer;
uniform int u_has_transfer_back;   // a doubleSided open mesh's back-face T0 (prt:transfer:backFile)
uniform float u_cosine_zonal[SH_BANDS];

void transfer_unshadowed(vec3 n, out vec4 t[SH_VEC4]) {
    float y[SH_K];
    sh_eval(to_prim(n), y);
    for (int i = 0; i < SH_K; ++i) {
        y[i] *= u_cosine_zonal[sh_band(i)];
    }
    sh_pack(y, t);
}

void transfer_fetch(vec2 uv, out vec4 t[SH_VEC4]) {
    for (int j = 0; j < SH_VEC4; ++j) {
        t[j] = texture(u_transfer, vec3(uv, float(j)));
    }
}

void transfer_at(vec2 uv, vec3 n, out vec4 t[SH_VEC4]) {
    if (u_has_transfer != 0) {
        transfer_fetch(uv, t);
    } else {
        transfer_unshadowed(n, t);
    }
}

// A fragment's transfer on its side: back faces (front false) of a mesh with a back-face T0 read
// that one; others read T0 (or the unshadowed cosine of n, the side's normal).
void transfer_at_side(vec2 uv, vec3 n, bool front, out vec4 t[SH_VEC4]) {
    if (u_has_transfer != 0 && u_has_transfer_back != 0 && !front) {
        for (int j = 0; j < SH_VEC4; ++j) {
            t[j] = texture(u_transfer_back, vec3(uv, float(j)));
        }
    } else {
        transfer_at(uv, n, t);
    }
}
