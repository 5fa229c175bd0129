"""prtusd: Precomputed Radiance Transfer with transfer textures for USD.

Importing the package registers the ``PrtTransferAPI`` schema plugin with
USD's plugin registry. That must happen before the first stage is opened
(afterwards ``ApplyAPI`` fails), so import :mod:`prtusd` before opening
stages; a user sets no environment variables.
"""

from __future__ import annotations

from prtusd.core.version import __version__
from prtusd.usd import schema as _schema

__all__ = ["__version__"]

_schema.register()
