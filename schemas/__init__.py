"""``prtusd.schemas``: the ``PrtTransferAPI`` plugin folder, installed as a data package.

pyproject.toml maps this top-level folder to ``prtusd.schemas`` (wheel and
editable install alike); :mod:`prtusd.usd.plugin` finds ``plugInfo.json``
and ``generatedSchema.usda`` here through :mod:`importlib.resources` and
``prtusd plugin-path`` prints this folder. ``generate.py`` is the
regeneration script, run from a checkout; the package imports nothing here.
"""
