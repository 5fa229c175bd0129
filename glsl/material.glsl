// The UsdPreviewSurface inputs prtusd shades with (prtusd/usd/stage.py Material).
//
// diffuseColor is a constant or a UsdUVTexture sampled at the material's st
// primvar: albedo = texel * scale + bias, the texel already linear (sRGB
// sources are decoded on upload), `u_albedo_channel` picks rgb (0) or one
// channel r, g, b, a (1..4) broadcast to RGB.
//
// The albedo texture's st passes through its UsdTransform2d (u_albedo_st_s/t, as inputs.glsl);
// diffuseColor from a UsdPrimvarReader (u_has_color_primvar) is the corner colour shade.frag
// interpolates. The other textured inputs (roughness, metallic, opacity, emissiveColor, normal)
// are inputs.glsl's; occlusion maps are ignored (PRT bakes visibility, docs/materials.md).
//
// Included by the shading stage, and by the vertex stage of the per-vertex
// glossy variants (the lobe is evaluated there); include-once.

#include "inputs.glsl"

uniform vec3 u_diffuse_color;
uniform int u_has_albedo_texture;
uniform int u_albedo_channel;
uniform vec4 u_albedo_scale;
uniform vec4 u_albedo_bias;
uniform vec3 u_albedo_st_s;
uniform vec3 u_albedo_st_t;
uniform int u_has_color_primvar;
uniform vec3 u_emissive_color;
layout(binding = UNIT_ALBEDO) uniform sampler2D u_albedo_texture;

// The authored inputs, declared so every method shares one material
// interface (the shaders read the derived values below).
uniform float u_roughness;
uniform float u_metallic;
uniform float u_ior;
uniform int u_use_specular_workflow;
uniform vec3 u_specular_color;

// The glossy model, derived on the CPU per material (prtusd/render/glossy.py)
// so the renderer and the reference cannot drift:
//   u_lobe_zonal[l]      LOBE_GGX 0 (the cos^n lobe of prtusd/shmath/brdf.py):
//                        sqrt(4 pi/(2l+1)) * z_l of the lobe (e+2)/(2 pi) cos^e
//                        (window applied): rho_lm = u_lobe_zonal[l] * y_lm(r)
//   u_f0_dielectric      F0 from ior (or specularColor in the specular workflow)
//   u_metallic_effective metallic clipped to [0, 1]; 0 in the specular workflow
// LOBE_GGX 1 (UsdPreviewSurface's GGX, prtusd/shmath/ggx.py) reads the lobe
// from the table u_lobe_table at (material_roughness, n.v) (prt.glsl).
#ifndef LOBE_GGX
#define LOBE_GGX 0
#endif
uniform float u_lobe_zonal[SH_BANDS];
uniform vec3 u_f0_dielectric;
uniform float u_metallic_effective;
// The clearcoat (LOBE_GGX 1; prtusd/shmath/brdf.py clearcoat): weight (0: none), roughness and F0 of a
// second, white GGX lobe added to the base (Storm's previewSurface.glslfx layering).
uniform float u_clearcoat;
uniform float u_clearcoat_roughness;
uniform float u_clearcoat_f0;

// The fragment's metallic (material_begin sets it from a metallic texture; else the uniform).
float material_m = 0.0;

// Per-fragment inputs the shading stage sets once before prt_combine.
void material_begin(vec2 st) {
    material_m = u_use_specular_workflow != 0 ? 0.0
        : clamp(material_input_float(INPUT_METALLIC, st, u_metallic_effective), 0.0, 1.0);
}

// Effective metallic: the texture's (material_begin) or u_metallic_effective.
float material_metallic() {
    return u_input_has[INPUT_METALLIC] != 0 ? material_m : u_metallic_effective;
}

// Textured roughness, else the authored constant.
float material_roughness(vec2 st) {
    return material_input_float(INPUT_ROUGHNESS, st, u_roughness);
}

// emissiveColor (texture or constant), added to the outgoing radiance.
vec3 material_emission(vec2 st) {
    return material_input_vec3(INPUT_EMISSION, st, u_emissive_color);
}

// Schlick's F0 after the metallic mix: mix(u_f0_dielectric, albedo, metallic).
vec3 material_f0(vec3 albedo) {
    return mix(u_f0_dielectric, albedo, material_metallic());
}

// Schlick's Fresnel at cos_nv = n.v (clipped to [0, 1]) with
// F0 = material_f0(albedo): brdf.schlick.
vec3 material_fresnel(vec3 albedo, float cos_nv) {
    vec3 f0 = material_f0(albedo);
    float x = 1.0 - clamp(cos_nv, 0.0, 1.0);
    float x2 = x * x;
    return f0 + (vec3(1.0) - f0) * (x2 * x2 * x);
}

vec3 material_albedo(vec2 st) {
    if (u_has_albedo_texture == 0) {
        return u_diffuse_color;
    }
    vec3 h = vec3(st, 1.0);
    vec4 t = texture(u_albedo_texture, vec2(dot(u_albedo_st_s, h), dot(u_albedo_st_t, h))) * u_albedo_scale
        + u_albedo_bias;
    if (u_albedo_channel == 1) return vec3(t.r);
    if (u_albedo_channel == 2) return vec3(t.g);
    if (u_albedo_channel == 3) return vec3(t.b);
    if (u_albedo_channel == 4) return vec3(t.a);
    return t.rgb;
}
