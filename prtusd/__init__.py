"""prtusd: Precomputed Radiance Transfer with transfer textures for USD.

Importing the package registers the ``PrtTransferAPI`` schema plugin with
USD's plugin registry. That must happen before the first stage is opened
(afterwards ``ApplyAPI`` fails), so import :mod:`prtusd` before opening
stages; a user sets no environment variables. Whether it worked is
:func:`prtusd.usd.plugin.registration_error` (None when USD knows the
schema).

Without ``pxr`` (USD's Python modules: usd-core, or a DCC's own) the package
still imports and :data:`PXR_UNUSABLE` says so in one line, which the command
line prints before exiting 2; every module that reads USD fails to import.
A ``pxr`` older than :data:`MIN_USD_VERSION` (the lower bound of usd-core in
pyproject.toml, which ``pip install --no-deps`` into a DCC does not enforce)
is reported the same way. What newer usd-cores add (USD's validators for
``prtusd check``, ``Tf.DiagnosticTrap``) is used where present
(:mod:`prtusd.usd.compat`).
"""

from __future__ import annotations

from prtusd.core.version import __version__

__all__ = ["MIN_USD_VERSION", "PXR_UNUSABLE", "__version__"]

MIN_USD_VERSION = (0, 24, 3)
"""The oldest USD prtusd runs on, as ``pxr.Usd.GetVersion()`` gives it (usd-core 24.3, the oldest wheel for
Python 3.11; Houdini 20.5 ships USD 24.03). ``prtusd check`` runs USD's validators from 26.5 on."""

PXR_UNUSABLE: str | None = None
"""Why ``pxr`` cannot serve prtusd (missing, or older than :data:`MIN_USD_VERSION`), in one line; None when it can."""

try:
    from pxr import Usd as _Usd

    from prtusd.usd import plugin as _plugin
except ImportError as _exc:
    if (_exc.name or "").split(".")[0] != "pxr":
        raise
    PXR_UNUSABLE = ("cannot import pxr (USD's Python modules): install usd-core (pip install usd-core) "
                    f"or run inside a DCC's Python that provides pxr ({_exc})")
else:
    if _Usd.GetVersion() < MIN_USD_VERSION:
        _found, _needed = (".".join(map(str, v[1:])) for v in (_Usd.GetVersion(), MIN_USD_VERSION))
        PXR_UNUSABLE = (f"this pxr is USD {_found} and prtusd needs {_needed} or newer (usd-core>={_needed}; "
                        "a DCC's Python brings its own pxr)")
    _plugin.register()
