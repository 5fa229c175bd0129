"""Offscreen PRT renderer in Hydra's shape: scene index → render delegate → passes.

- :mod:`.sceneindex` turns a USD stage into render prims (meshes with their
  transfer records, materials, the dome, the camera) and tracks what changed
  (``Usd.Notice.ObjectsChanged``, time-varying prims, data fingerprints);
  staleness is :mod:`prtusd.store.provenance`'s rule.
- :mod:`.delegate` owns the GPU resources (corner vertex buffers, transfer
  texture arrays, the light's SH block, programs) and re-syncs dirty prims,
  with :mod:`.gpu` (binding points and texture units of
  ``glsl/common.glsl``, uniform and block packing), :mod:`.packing` (the
  CPU layouts of T0 and T1: GL row order, coefficient padding, the packed
  T1 layers) and :mod:`.glossy` (the TP/TPFL buffers and the material
  uniforms).
- :mod:`.passes` draws a frame: the sharp suns' shadow maps, depth
  pre-pass, shading with depth test EQUAL, multisample resolve, readback
  into AOVs; :mod:`.shadow` is the sun's sharp path (a DistantLight's
  direct term by shadow map, removed from the T0 term's SH; ``--sun``).
- :mod:`.shaders` loads ``glsl/`` (``#include``, defines, errors by file
  and line); :mod:`.context` is the headless GL context that compiles and
  caches the programs.
- :mod:`.methods` is the one registry of shading methods (the CLI's choices,
  the shaders' ``METHOD`` constants, what bench and the tests compare).
- :mod:`.engine` is the front door used by ``prtusd render``.

Elsewhere: the camera math is :mod:`prtusd.usd.camera`'s, frame output
:mod:`prtusd.store.images`' (this package re-exports its
:func:`~prtusd.store.images.frame_path`, :func:`~prtusd.store.images.read_image`
and :func:`~prtusd.store.images.write_image`), and the GLSL probe the tests
use is :mod:`prtusd.testing.probe`. The renderer reads a bake's results through
:mod:`prtusd.usd` and :mod:`prtusd.store`, never :mod:`prtusd.bake`: it may
import :mod:`prtusd.store` and the layers below it, and nothing from
:mod:`prtusd.bake` or :mod:`prtusd.reference`.

Shading (``glsl/prt.glsl``, switched by ``METHOD``), per fragment or per
vertex (``shading="vertex"``, the classic PRT baseline), L the dome's SH
(RGB, scale applied), T the transfer texture fetched bilinearly at the
transfer UV (meshes without one use the unshadowed transfer of their
normal):

- ``method="diffuse"``: ``Lo = albedo/π · Σ_i L_i T_i`` (every material
  Lambertian);
- ``method="tp"`` / ``"tpfl"``: the whole expression of docs/conventions.md,
  ``(1−m)(1−F)·albedo/π·Σ L_i T_i + F·Σ_ijk C_ijk L_i T_j ρ_k`` with Schlick's
  F at n·v per fragment and ρ the material's lobe about the reflection
  direction (:mod:`prtusd.shmath.brdf`); TP sums the sparse tripling list per
  fragment with the light free to change every frame, TPFL folds the light
  into ``M_c = tpfl_matrix(L)`` (:func:`prtusd.shmath.triple.tpfl_matrix`)
  on the CPU when it changes (:mod:`.glossy` packs both,
  :mod:`prtusd.testing.probe` runs the same GLSL at arbitrary points for
  tests).
- ``bounces=1`` adds one bounce from the inter-reflection texture T1 (stored
  per unit light scale, times the dome's current scale ``s`` per channel;
  ``glsl/interreflection.glsl``): ``diffuse`` adds
  ``albedo/π·√(4π)·T1_00·s``; TP/TPFL add
  ``(1−m)(1−F)·albedo/π·√(4π)·T1_00·s + F·Σ_i T1_i ρ_i·s`` with the same F
  and ρ as the direct term. Meshes without T1 get no indirect light and
  are reported; ``bounces=0`` never reads T1.
"""
