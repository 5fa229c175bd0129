"""What differs between the usd-cores prtusd runs on, answered in one place.

prtusd runs on usd-core 24.3 and newer (:data:`prtusd.MIN_USD_VERSION`;
docs/conventions.md, "Supported USD"). Two things it uses arrived later:

- :data:`UsdValidation` (``pxr.UsdValidation``, usd-core 25.2) and, in it,
  validators registered from Python (``ValidationRegistry().RegisterPrimValidator``,
  usd-core 26.5): :data:`PYTHON_VALIDATORS`. Without them ``prtusd check``
  runs prtusd's own rules alone (:mod:`prtusd.tools.check`) and ``prtusd
  package`` checks the zip layout itself (:mod:`prtusd.tools.package`).
- ``Tf.DiagnosticTrap`` (in 26.5, not in 25.8), which keeps USD's warnings and
  errors from stderr: :func:`diagnostic_trap` stands in for it. Before it,
  USD's errors still raise ``Tf.ErrorException`` as they always did; its
  warnings go to stderr as USD prints them.
- The usdz reader moved from ``Usd.ZipFile`` to ``Sdf.ZipFile`` (25.8 has
  both, 26.5 only the second): :data:`ZipFile`.
- ``ArResolver.OpenAsset`` is not in the Python of usd-core 24.x:
  :func:`open_asset` reads a file inside a package (nested ones too) from
  the zip itself there, and a plain file from disk; any other asset (a
  custom resolver's) cannot be read on those usd-cores.
"""

from __future__ import annotations

import contextlib
import io
import os
import zipfile
from collections.abc import Iterator

from pxr import Ar, Sdf, Tf, Usd

try:
    from pxr import UsdValidation
except ImportError:          # usd-core before 25.2
    UsdValidation = None

PYTHON_VALIDATORS: bool = UsdValidation is not None and hasattr(UsdValidation.ValidationRegistry,
                                                               "RegisterPrimValidator")
"""True when this usd-core's Python registers and runs UsdValidation validators (usd-core 26.5+)."""

ZipFile = getattr(Sdf, "ZipFile", None) or Usd.ZipFile
"""USD's usdz (zip) reader: ``ZipFile.Open(path)``, ``GetFileNames()``, ``GetFileInfo(name)``."""


class _NoTrap:
    """What :func:`diagnostic_trap` yields without ``Tf.DiagnosticTrap``: it traps nothing."""

    def GetErrors(self) -> list:  # noqa: N802 - Tf.DiagnosticTrap's spelling
        return []

    def Clear(self) -> None:  # noqa: N802
        pass


@contextlib.contextmanager
def diagnostic_trap() -> Iterator:
    """``with Tf.DiagnosticTrap() as trap`` where this usd-core has it, else a trap that holds nothing."""
    if hasattr(Tf, "DiagnosticTrap"):
        with Tf.DiagnosticTrap() as trap:
            yield trap
    else:
        yield _NoTrap()


class _BytesAsset:
    """What :func:`open_asset` returns without ``ArResolver.OpenAsset``: ``ArAsset``'s two readers."""

    def __init__(self, data: bytes) -> None:
        self._data = data

    def GetSize(self) -> int:  # noqa: N802 - ArAsset's spelling
        return len(self._data)

    def GetBuffer(self) -> bytes:  # noqa: N802
        return self._data


def open_asset(resolved: str):
    """``ArResolver.OpenAsset`` of a resolved path: an object with ``GetSize()`` and ``GetBuffer()``, or None.

    Raises ``Tf.ErrorException`` where the resolver does.
    """
    resolver = Ar.GetResolver()
    if hasattr(resolver, "OpenAsset"):
        return resolver.OpenAsset(Ar.ResolvedPath(resolved))
    try:
        return _BytesAsset(_read_without_ar(resolved))
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def _read_without_ar(resolved: str) -> bytes:
    """The bytes of a plain file or of a file inside a package (``a.usdz[b.usdz[c.exr]]``), read with zipfile."""
    if not Ar.IsPackageRelativePath(resolved):
        if not os.path.isfile(resolved):
            raise FileNotFoundError(resolved)
        with open(resolved, "rb") as f:
            return f.read()
    source, inner = Ar.SplitPackageRelativePathOuter(resolved)      # the package on disk, the path inside
    while True:
        if Ar.IsPackageRelativePath(inner):
            name, inner = Ar.SplitPackageRelativePathOuter(inner)
        else:
            name, inner = inner, ""
        with zipfile.ZipFile(source) as package:
            data = package.read(name)
        if not inner:
            return data
        source = io.BytesIO(data)
