"""What goes to disk and how to trust it: textures, frames, the bake record, provenance.

:mod:`.textures` writes and reads the multichannel SH OpenEXRs (named
channels, the ``prt:`` header, half or float) and reads their headers
without pixels; :mod:`.images` writes and reads rendered frames (EXR and
PNG, tone curves, frame numbering); :mod:`.record` is the bake record
``bake.json`` and where a bake's textures live; :mod:`.provenance` holds
every digest (SHA-256), every input hash, the scene fingerprint and the one
freshness rule (:func:`~prtusd.store.provenance.transfer_freshness`,
:func:`~prtusd.store.provenance.interreflection_freshness`,
:class:`~prtusd.store.provenance.StageInputs`) that the bake's plan,
``inspect``, ``check`` and the renderer all call. The renderer and the
tools read what a bake wrote through this layer (and :mod:`prtusd.usd`),
never through :mod:`prtusd.bake`. It may import :mod:`prtusd.geometry`, :mod:`prtusd.usd`,
:mod:`prtusd.shmath` and :mod:`prtusd.core`.
"""
