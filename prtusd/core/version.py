"""The package version: what ``prt:bake:version``, the EXR headers and ``--version`` say.

Kept in :mod:`prtusd.core` so every layer can read it without importing the
package root (whose import registers the schema plugin).
"""

from __future__ import annotations

__version__ = "0.1.0"
