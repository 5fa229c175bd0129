"""prtusd: Precomputed Radiance Transfer with transfer textures for USD.

Importing the package registers the ``PrtTransferAPI`` schema plugin with
USD's plugin registry. That must happen before the first stage is opened
(afterwards ``ApplyAPI`` fails), so import :mod:`prtusd` before opening
stages; a user sets no environment variables.
"""

__version__ = "0.1.0"

from . import schema as _schema

_schema.register()
