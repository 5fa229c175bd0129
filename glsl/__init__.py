"""``prtusd.glsl``: the renderer's shader sources, installed as a data package.

pyproject.toml maps this top-level folder to ``prtusd.glsl`` (wheel and
editable install alike); :mod:`prtusd.render.shaders` finds the ``.glsl``,
``.vert``, ``.frag`` and ``.comp`` files here through :mod:`importlib.resources`.
Nothing here is imported code.
"""
