// Constants and the uniform blocks every shading program shares.
//
// Defines injected by prtusd/render/shaders.py after #version:
//   METHOD_DIFFUSE, METHOD_TP, METHOD_TPFL, METHOD_TPFL_TEXTURE
//                   the method constants, from the one registry
//                   (prtusd/render/methods.py); every shader gets them
//   BINDING_*, UNIT_*
//                   binding points and texture units (prtusd/render/gpu.py)
//   SH_BANDS        bands B (SH_K = B^2 coefficients)
//   METHOD          METHOD_DIFFUSE | METHOD_TP | METHOD_TPFL
//   SHADING_VERTEX  1: transfer sampled per corner, colour terms per vertex;
//                   0: transfer fetched per fragment
//   TP_DENSE        METHOD_TP only. 0: the unique sparse tripling entries
//                   (the default); 1: the dense k^3 loop (benchmark baseline)
//   BOUNCES         0: direct light only; 1: plus the one-bounce
//                   inter-reflection texture T1 (interreflection.glsl)
// Spaces: positions and normals are world space; the camera block holds the
// world -> clip matrix and what the view vector needs.

#define PI 3.14159265358979323846

#ifndef METHOD
#define METHOD METHOD_DIFFUSE
#endif
// METHOD_TPFL_TEXTURE is TPFL whose terms come from a per-texel u texture where
// one exists (prtusd/render/texspace.py): its programs are METHOD_TPFL, with
// TPFL_TEXTURE = the u texture's bands in the program that reads u (0: per-fragment TPFL).
#if METHOD == METHOD_TPFL_TEXTURE
#undef METHOD
#define METHOD METHOD_TPFL
#endif
#ifndef TPFL_TEXTURE
#define TPFL_TEXTURE 0
#endif
#ifndef SHADING_VERTEX
#define SHADING_VERTEX 0
#endif
#ifndef TP_DENSE
#define TP_DENSE 0
#endif
#ifndef BOUNCES
#define BOUNCES 0
#endif

#include "sh.glsl"

#define SQRT_4PI 3.5449077018110318   // sqrt(4 pi) = 1 / y_00

// RGBA layers of one T1 vector (interreflection.glsl): METHOD_DIFFUSE reads
// T1_00 alone (one layer, rgb); the glossy methods every coefficient of the
// three channels (3 * SH_VEC4 layers, channel-major).
#if METHOD == METHOD_DIFFUSE
#define T1_LAYERS 1
#else
#define T1_LAYERS (3 * SH_VEC4)
#endif

// Binding points and texture units (BINDING_*, UNIT_*) are injected from
// their one definition, prtusd/render/gpu.py, as the METHOD_* constants are.

// The dome projected to SH, already multiplied by the light's scale:
// radiance L(w) ~ sum_i L_i y_i(w), RGB. Two layouts:
//   light_sh[i].rgb        = L_i (w unused): per-coefficient access, the
//                            glossy term's light (TP; TPFL's matrices too)
//   light_packed[c*SH_VEC4 + j][q] = L_{4j+q} of channel c (0 r, 1 g, 2 b),
//                            zero past SH_K: dot products with packed T, the
//                            diffuse term's light.
// The same numbers unless a light's specular multiplier differs from its
// diffuse one (light_sh then carries the specular multipliers).
// and the scale itself (intensity * 2^exposure * color, per channel; w
// unused): T1 is stored per unit light scale and multiplied by it.
// One block per drawn prim (prtusd/render/primlight.py; the delegate binds
// the prim's range before its draw): the light is expressed in the prim's
// own frame R (the frame its transfer is stored in; R = I for a world-frame
// record), and light_to_prim holds the rows of R^T (xyz; w unused), which
// carry world directions (n, r) into that frame (to_prim).
layout(std140, binding = BINDING_LIGHT_BLOCK) uniform LightSH {
    vec4 light_sh[SH_K];
    vec4 light_packed[3 * SH_VEC4];
    vec4 light_scale;
    vec4 light_to_prim[3];
};

// A world direction in the drawn prim's frame: R^T d.
vec3 to_prim(vec3 d) {
    return vec3(dot(light_to_prim[0].xyz, d), dot(light_to_prim[1].xyz, d), dot(light_to_prim[2].xyz, d));
}

uniform mat4 u_view_proj;     // world -> clip
uniform vec3 u_eye;           // camera position, world space (perspective)
uniform vec3 u_view_forward;  // camera -Z in world space (orthographic)
uniform int u_orthographic;   // 1 for orthographic cameras

// Unit vector from a world-space point toward the viewer.
vec3 view_vector(vec3 p) {
    return (u_orthographic != 0) ? -u_view_forward : normalize(u_eye - p);
}

// v / |v|, and 0 where v has no length (normalize() of a zero vector is
// undefined): the twin of prtusd.shmath.vec.unit with its default fallback.
vec3 unit(vec3 v) {
    return length(v) > 0.0 ? normalize(v) : vec3(0.0);
}

// UsdLux latlong, the twin of prtusd.shmath.latlong.latlong_uv: in the light
// frame the image centre looks toward +Z, u = 0.25 toward +X, the top row
// toward +Y. The texture coordinate (u, t) of the unit light-frame direction
// d; images are uploaded bottom-up (prtusd.render.packing.gl_rows), so the
// top row is t = 1 (t = 1 - v). theta_y = acos(d.y) is computed as
// atan(|d.xz|, d.y): GLSL leaves acos's precision open and Mesa's is an
// approximation off by up to 1.6e-4 rad, while atan is accurate to a few ulp
// (tests/test_conventions.py holds both coordinates to float32 rounding).
vec2 latlong_st(vec3 d) {
    float u = 0.5 + atan(-d.x, d.z) / (2.0 * PI);
    float t = 1.0 - atan(length(d.xz), d.y) / PI;
    return vec2(u, t);
}
