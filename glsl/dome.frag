#version 430 core
// The dome behind the geometry, and with a blit the colour AOV's resolve.
//
// One full-screen triangle at the far plane (fullscreen.vert with FULLSCREEN_FAR 1), drawn after
// the shading pass with depth test LEQUAL: shaded once per pixel and written to exactly the
// samples no geometry covered (depth still the clear value 1). It writes the dome in the
// direction through the pixel centre (black when u_background is 0) with alpha 0; geometry
// samples hold alpha 1 (shade.frag). GL's box-filter blit of the samples then gives the colour:
//   rgb = mean of the samples' radiance, the dome standing for the background samples
//   a   = the share of samples that hit geometry
// (resolve.frag resolves the other AOVs).

#include "common.glsl"

in vec2 v_ndc;

layout(binding = UNIT_ENV) uniform sampler2D u_env;
uniform int u_background;        // 1: the dome, 0: black
uniform vec3 u_env_scale;        // the light's intensity * 2^exposure * color
uniform mat3 u_world_to_light;
uniform mat4 u_inv_view_proj;    // clip -> world

// The dome in a world direction: the latlong (latlong_st, common.glsl)
// filtered LINEAR, repeat in u, clamp to edge in t
// (prtusd.shmath.latlong.latlong_bilinear).
vec3 dome_radiance(vec3 dir_world) {
    vec3 d = normalize(u_world_to_light * dir_world);
    return texture(u_env, latlong_st(d)).rgb * u_env_scale;
}

vec3 background_radiance() {
    if (u_background == 0) {
        return vec3(0.0);
    }
    vec4 a = u_inv_view_proj * vec4(v_ndc, -1.0, 1.0);
    vec4 b = u_inv_view_proj * vec4(v_ndc, 1.0, 1.0);
    return dome_radiance(b.xyz / b.w - a.xyz / a.w);
}

layout(location = 0) out vec4 o_color;

void main() {
    o_color = vec4(background_radiance(), 0.0);
}
