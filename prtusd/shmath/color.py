"""Colour conventions: the one home of the sRGB transfer function and of luminance.

Every sRGB decode (material textures, sRGB-tagged domes, colour maps) and
encode (8-bit image output) goes through :func:`srgb_decode` /
:func:`srgb_encode`; the shaders write linear radiance and have no sRGB code
(tests/test_conventions.py checks both).
"""

from __future__ import annotations

import numpy as np

#: Rec. 709 / sRGB luminance weights (linear RGB).
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB transfer function of values in [0, 1] (clipped)."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_decode(encoded: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Inverse of :func:`srgb_encode` (sRGB-encoded [0, 1] → linear).

    ``dtype`` is the precision the transfer function is evaluated in (and
    returned): float64 by default (material textures), float32 for the dome
    reader, which has always decoded in float32 (kept so bakes of sRGB domes
    do not change).
    """
    x = np.asarray(encoded, dtype=dtype)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))
