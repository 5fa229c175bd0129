// Translucency (inputs.glsl: opacityThreshold 0, opacity below 1) as alpha-to-coverage: of the
// pixel's gl_NumSamples samples, floor(opacity * n + d) are kept, d a hash of the pixel in [0, 1)
// and the kept run rotated by a second hash, so that over pixels the kept fraction is the opacity.
// Written as gl_SampleMask in the depth passes (depth.frag); the shading pass's depth test EQUAL
// then shades those samples only and the surface behind shows in the others. "presence" draws
// the surface's whole shading weighed by coverage; "transparent" (u_opacity_transparent) weighs the
// specular part of the covered samples by n/k (shade.frag), so only the diffuse is. Fragment stage only.

uint coverage_hash(uvec2 p) {
    uint h = p.x * 0x8da6b343u ^ p.y * 0xd8163841u;
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    return h ^ (h >> 16);
}

// The sample mask of a translucent fragment, -1 (all samples) for an opaque one.
int material_coverage(vec2 st) {
    if (u_opacity_threshold > 0.0) return -1;
    float a = clamp(material_opacity(st), 0.0, 1.0);
    if (a >= 1.0) return -1;
    int n = max(gl_NumSamples, 1);
    uint h = coverage_hash(uvec2(gl_FragCoord.xy));
    int k = clamp(int(floor(a * float(n) + float(h & 0xffffu) / 65536.0)), 0, n);
    uint full = n >= 32 ? 0xffffffffu : ((1u << uint(n)) - 1u);
    uint mask = k >= 32 ? 0xffffffffu : ((1u << uint(k)) - 1u);
    uint r = (h >> 16) % uint(n);
    mask = ((mask << r) | (mask >> (uint(n) - r))) & full;
    return int(mask);
}
