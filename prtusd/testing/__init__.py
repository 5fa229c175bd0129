"""Fixtures for the test suite and the benchmarks: stages, meshes, hand-made bakes, probes.

Stage builders first: :mod:`.meshes` (mesh data in code: plane, box, sphere,
torus; procedural latlong skies and their EXRs), :mod:`.stages` (USD stages
written through the USD API: :class:`~prtusd.testing.stages.StageBuilder`
and sample scenes: a sphere over a plane, the demo) and :mod:`.reachscene` (a scene whose prims
reach some of each other, for incremental bakes and freshness); then
in-memory scenes without USD (:mod:`.scenes`, with the closed forms the
transfer estimator is held to); then baked stages made without the bake
(:mod:`.bakes`: hand bakes to break one input at a time; :mod:`.synthetic`:
overlays whose textures come from closed forms); :mod:`.probe` runs the
shading GLSL at arbitrary points; :mod:`.modules` lists and imports every
module of the package for the import check. It is outside the layers: it
may import any layer, and no layer imports it (the ``forbidden`` contract of
``pyproject.toml``); a fixture several tests share lives here, never in a
test module.
"""
