"""The one digest: SHA-256 of parts in order (what :mod:`prtusd.store.provenance` documents).

Each part is followed by a NUL byte: an array by its dtype, shape and bytes,
a mapping by its items in key order, anything else by its ``repr`` (so pass
large arrays as parts of their own, never inside a tuple: numpy's repr
elides). :mod:`prtusd.store.provenance` re-exports :func:`digest`;
:mod:`prtusd.store.lighthash` uses it below provenance.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import numpy as np


def digest(*parts) -> str:
    """Hex SHA-256 of ``parts`` (module docs: arrays by dtype, shape and bytes; mappings by sorted key)."""
    h = hashlib.sha256()
    _update(h, parts)
    return h.hexdigest()


def _update(h, parts) -> None:
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str(p.dtype).encode())
            h.update(str(p.shape).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        elif isinstance(p, Mapping):
            h.update(b"{")
            for key in sorted(p, key=str):
                _update(h, (str(key), p[key]))
            h.update(b"}")
        else:
            h.update(repr(p).encode())
        h.update(b"\0")
