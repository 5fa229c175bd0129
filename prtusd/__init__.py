"""prtusd: Precomputed Radiance Transfer with transfer textures for USD.

Importing the package registers the ``PrtTransferAPI`` schema plugin with
USD's plugin registry. That must happen before the first stage is opened
(afterwards ``ApplyAPI`` fails), so import :mod:`prtusd` before opening
stages; a user sets no environment variables.
"""

from __future__ import annotations

from prtusd.usd import schema as _schema

__version__ = "0.1.0"

_schema.register()
