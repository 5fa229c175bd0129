// The UsdPreviewSurface inputs prtusd shades with (prtusd/scene.py Material).
//
// diffuseColor is a constant or a UsdUVTexture sampled at the material's st
// primvar: albedo = texel * scale + bias, the texel already linear (sRGB
// sources are decoded on upload), `u_albedo_channel` picks rgb (0) or one
// channel r, g, b, a (1..4) broadcast to RGB.

uniform vec3 u_diffuse_color;
uniform int u_has_albedo_texture;
uniform int u_albedo_channel;
uniform vec4 u_albedo_scale;
uniform vec4 u_albedo_bias;
layout(binding = UNIT_ALBEDO) uniform sampler2D u_albedo_texture;

// Read by the glossy methods (issue 4); declared here so every method shares
// one material interface.
uniform float u_roughness;
uniform float u_metallic;
uniform float u_ior;
uniform int u_use_specular_workflow;
uniform vec3 u_specular_color;

vec3 material_albedo(vec2 st) {
    if (u_has_albedo_texture == 0) {
        return u_diffuse_color;
    }
    vec4 t = texture(u_albedo_texture, st) * u_albedo_scale + u_albedo_bias;
    if (u_albedo_channel == 1) return vec3(t.r);
    if (u_albedo_channel == 2) return vec3(t.g);
    if (u_albedo_channel == 3) return vec3(t.b);
    if (u_albedo_channel == 4) return vec3(t.a);
    return t.rgb;
}
