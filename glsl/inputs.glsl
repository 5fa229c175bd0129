// Textured UsdPreviewSurface inputs besides diffuseColor (prtusd/usd/material.py), one UsdUVTexture
// per input k (INPUT_ROUGHNESS 0, INPUT_METALLIC 1, INPUT_OPACITY 2, INPUT_EMISSION 3, INPUT_NORMAL 4),
// sampled at the material's st primvar through the texture's UsdTransform2d:
//   st' = (dot(u_input_st_s[k], (st, 1)), dot(u_input_st_t[k], (st, 1)))
//   value = texture(u_input_texture[k], st') * u_input_scale[k] + u_input_bias[k]
// u_input_channel[k]: 0 rgb (a float input reads r), 1..4 one of r, g, b, a. Without a texture
// (u_input_has[k] == 0) an input is its constant uniform. Also the cutout (opacityThreshold > 0):
// a fragment whose opacity is below u_opacity_threshold is discarded in every pass (depth.frag,
// the sun's shadow maps, shade.frag). Included by material.glsl and depth.frag; include-once.

#define INPUT_ROUGHNESS 0
#define INPUT_METALLIC 1
#define INPUT_OPACITY 2
#define INPUT_EMISSION 3
#define INPUT_NORMAL 4
#define INPUT_COUNT 5

uniform int u_input_has[INPUT_COUNT];
uniform int u_input_channel[INPUT_COUNT];
uniform vec4 u_input_scale[INPUT_COUNT];
uniform vec4 u_input_bias[INPUT_COUNT];
uniform vec3 u_input_st_s[INPUT_COUNT];
uniform vec3 u_input_st_t[INPUT_COUNT];
layout(binding = UNIT_INPUTS) uniform sampler2D u_input_texture[INPUT_COUNT];

uniform float u_opacity;
uniform float u_opacity_threshold;
uniform int u_opacity_transparent;   // opacityMode "transparent" (1, the fallback) or "presence" (0)

vec4 material_input(int k, vec2 st) {
    vec3 h = vec3(st, 1.0);
    return texture(u_input_texture[k], vec2(dot(u_input_st_s[k], h), dot(u_input_st_t[k], h)))
        * u_input_scale[k] + u_input_bias[k];
}

float material_input_float(int k, vec2 st, float constant) {
    if (u_input_has[k] == 0) return constant;
    vec4 t = material_input(k, st);
    int c = u_input_channel[k];
    return c == 0 ? t.r : t[c - 1];
}

vec3 material_input_vec3(int k, vec2 st, vec3 constant) {
    if (u_input_has[k] == 0) return constant;
    vec4 t = material_input(k, st);
    int c = u_input_channel[k];
    return c == 0 ? t.rgb : vec3(t[c - 1]);
}

float material_opacity(vec2 st) {
    return material_input_float(INPUT_OPACITY, st, u_opacity);
}

// Masked (opacityThreshold > 0) and below the threshold: the fragment is cut away.
bool material_cut(vec2 st) {
    return u_opacity_threshold > 0.0 && material_opacity(st) < u_opacity_threshold;
}
