// Real orthonormal spherical harmonics, the convention of prtusd/shmath/sh.py.
//
// Index i = l(l+1) + m, l = 0 .. SH_BANDS-1, SH_K = SH_BANDS^2 coefficients.
// Polar axis world +Z; NO Condon-Shortley phase:
//   y_{1,-1} = +c*y, y_{1,0} = +c*z, y_{1,1} = +c*x, c = sqrt(3/(4*pi)).
//   m > 0: y_lm = sqrt(2) * Pbar_l^m(z) * Re((x + i y)^m)
//   m < 0: y_lm = sqrt(2) * Pbar_l^|m|(z) * Im((x + i y)^|m|)
//   m = 0: y_l0 = Pbar_l^0(z)
// where Pbar_l^m is the associated Legendre function divided by sin^m(theta)
// and fully normalized (integral of y^2 over the sphere is 1), computed by the
// standard normalized recurrence (e.g. Holmes & Featherstone, J. Geodesy 76,
// 2002, with sin^m factored out so the evaluation is polynomial in x, y, z):
//   Pbar_0^0       = 1/sqrt(4 pi)
//   Pbar_m^m       = sqrt((2m+1)/(2m)) * Pbar_{m-1}^{m-1}
//   Pbar_{m+1}^m   = sqrt(2m+3) * z * Pbar_m^m
//   Pbar_l^m       = a_lm * (z * Pbar_{l-1}^m - Pbar_{l-2}^m / a_{l-1,m}),
//                    a_lm = sqrt((4l^2 - 1) / (l^2 - m^2)).
// The loops have constant trip counts (SH_BANDS is a #define) and the orders
// m are spelled out, so compilers unroll everything and fold the square
// roots of constants.
//
// The one place SH is evaluated in GLSL: tests/test_render_sh.py renders
// sh_eval into a float32 target and compares it with prtusd.shmath.sh.eval_basis.

#ifndef SH_BANDS
#error "SH_BANDS must be defined by the loader"
#endif
#if SH_BANDS < 1 || SH_BANDS > 8
#error "SH_BANDS must be between 1 and 8"
#endif
#define SH_K (SH_BANDS * SH_BANDS)
#define SH_VEC4 ((SH_K + 3) / 4)

// The band l of coefficient index i.
int sh_band(int i) {
    return int(floor(sqrt(float(i) + 0.5)));
}

void sh_store(inout float y[SH_K], int l, int m, float p, float c, float s) {
    int centre = l * (l + 1);
    if (m == 0) {
        y[centre] = p;
    } else {
        y[centre + m] = 1.4142135623730951 * p * c;
        y[centre - m] = 1.4142135623730951 * p * s;
    }
}

// Column m of the recurrence: l = m .. SH_BANDS-1 for one order m, from
// pmm = Pbar_m^m and (c, s) = Re/Im((x + i y)^m).
void sh_column(int m, float pmm, float c, float s, float z, inout float y[SH_K]) {
    sh_store(y, m, m, pmm, c, s);
    if (m + 1 < SH_BANDS) {
        float p_prev = pmm;
        float p_cur = sqrt(float(2 * m + 3)) * z * pmm;
        sh_store(y, m + 1, m, p_cur, c, s);
        float a_prev = sqrt(float(2 * m + 3));   // a_{m+1,m}
        for (int l = m + 2; l < SH_BANDS; ++l) {
            float a = sqrt(float(4 * l * l - 1) / float(l * l - m * m));
            float p_next = a * (z * p_cur - p_prev / a_prev);
            sh_store(y, l, m, p_next, c, s);
            p_prev = p_cur;
            p_cur = p_next;
            a_prev = a;
        }
    }
}

// Next order: Pbar_m^m from Pbar_{m-1}^{m-1}, (x + i y)^m from (x + i y)^{m-1}.
void sh_next_order(int m, vec3 d, inout float pmm, inout float c, inout float s) {
    pmm *= sqrt(float(2 * m + 1) / float(2 * m));
    float c_next = d.x * c - d.y * s;
    s = d.x * s + d.y * c;
    c = c_next;
}

// y[i] = y_i(d) for a unit direction d (world space, +Z polar).
// The orders m are spelled out (SH_BANDS <= 8) rather than looped over: each
// sh_column call then has constant loop bounds, so the compiler unrolls it
// and every y index is a constant. A loop over m leaves the inner loop's
// start variable and the indices dynamic, which llvmpipe runs about ten
// times slower (benchmarks/glossy.py).
void sh_eval(vec3 d, out float y[SH_K]) {
    float pmm = 0.28209479177387814;   // 1/sqrt(4 pi)
    float c = 1.0;                      // Re((x + i y)^m)
    float s = 0.0;                      // Im((x + i y)^m)
    sh_column(0, pmm, c, s, d.z, y);
#if SH_BANDS > 1
    sh_next_order(1, d, pmm, c, s);
    sh_column(1, pmm, c, s, d.z, y);
#endif
#if SH_BANDS > 2
    sh_next_order(2, d, pmm, c, s);
    sh_column(2, pmm, c, s, d.z, y);
#endif
#if SH_BANDS > 3
    sh_next_order(3, d, pmm, c, s);
    sh_column(3, pmm, c, s, d.z, y);
#endif
#if SH_BANDS > 4
    sh_next_order(4, d, pmm, c, s);
    sh_column(4, pmm, c, s, d.z, y);
#endif
#if SH_BANDS > 5
    sh_next_order(5, d, pmm, c, s);
    sh_column(5, pmm, c, s, d.z, y);
#endif
#if SH_BANDS > 6
    sh_next_order(6, d, pmm, c, s);
    sh_column(6, pmm, c, s, d.z, y);
#endif
#if SH_BANDS > 7
    sh_next_order(7, d, pmm, c, s);
    sh_column(7, pmm, c, s, d.z, y);
#endif
}

// Coefficients packed four to a vec4 (coefficient i in p[i / 4][i % 4]),
// zero past SH_K: the layout of transfer vectors (transfer.glsl).
void sh_pack(float y[SH_K], out vec4 p[SH_VEC4]) {
    for (int j = 0; j < SH_VEC4; ++j) {
        vec4 q = vec4(0.0);
        for (int c = 0; c < 4; ++c) {
            if (4 * j + c < SH_K) q[c] = y[4 * j + c];
        }
        p[j] = q;
    }
}
