"""Meshes as geometry: lightmap UVs, the UV-space G-buffer, ray tracing and reach.

In the order a bake uses them: :mod:`.uv_atlas` packs lightmap UVs with
xatlas for an R × R texture (one ``st`` per corner), helped by
:mod:`.uv_coherence` (polygons xatlas split between charts made coherent
again), :mod:`.uv_verify` (charts, overlap and chart separation of a
result) and :mod:`.xatlas_client` (every xatlas call, run in the child
process :mod:`.xatlas_worker`, so xatlas's threads can never hang the
bake); :mod:`.gbuffer` rasterizes a mesh in UV space into the surface
point behind every texel and dilates texture values past chart edges;
:mod:`.raytrace` traces rays with Embree over every mesh of a scene, from
origins lifted by the scene-relative ray offset ε; :mod:`.reach` says which
meshes a mesh's transfer rays can reach, the dependency rule of incremental
bakes and of freshness. It reads :class:`prtusd.usd.stage.Scene` and
:class:`prtusd.usd.mesh.Mesh` data and may import :mod:`prtusd.usd`,
:mod:`prtusd.shmath` and :mod:`prtusd.core` only.
"""
