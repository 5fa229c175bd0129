"""The math every layer shares, one home per convention: pure numpy, no USD, no GL.

:mod:`.sh` holds the real SH basis (index ``l(l+1)+m``, +Z polar, no
Condon–Shortley phase: evaluation, quadrature, projection, rotation) and
:mod:`.shrotation` batches of rotations (the light in thousands of prim frames);
:mod:`.zonal` the zonal lobes built on it (clamped cosine, normalized cosⁿ
lobes, windows, roughness → exponent, rotation of a lobe to a direction);
:mod:`.triple` the tripling tensor, the triple product and the TPFL matrix;
:mod:`.latlong` the UsdLux latlong mapping both ways and its SH projection;
:mod:`.lighting` the one dome → SH projection; :mod:`.sampling` the
counter-based RNG, rotated Hammersley sets and cosine directions;
:mod:`.texlookup` the one bilinear filter and the ``st`` mapping;
:mod:`.brdf` UsdPreviewSurface as prtusd shades it and :mod:`.brdf_sampling`
its Monte Carlo evaluation and sampling; :mod:`.color` sRGB and luminance;
:mod:`.vec` unit vectors. It may import only :mod:`prtusd.core` (today it
needs nothing of prtusd outside itself); objects from :mod:`prtusd.usd` (a
dome, a material) are read duck-typed by their attributes.
"""
