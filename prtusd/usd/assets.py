"""Reading assets through USD's asset resolver (Ar): the one door to a texture's or layer's bytes.

Every file a stage names (dome and material textures, transfer textures,
layers) is read here, by its **resolved path**, so an asset inside a
``.usdz`` package (``/a/pkg.usdz[tex.exr]``) or behind a custom resolver
reads like a file on disk.

- :func:`resolve` turns an ``Sdf.AssetPath`` (or an asset path string and
  the layer it is anchored to) into a resolved path string, ``""`` when the
  resolver finds nothing.
- :func:`exists`, :func:`size`, :func:`signature` (a cache key: path, size,
  modification time) and :func:`read_bytes` answer through
  ``ArResolver.OpenAsset`` (``ArAsset.GetSize``/``GetBuffer``; on usd-core
  24.x, whose Python lacks it, :func:`prtusd.usd.compat.open_asset` reads
  packages with zipfile).
- :func:`local_file` gives a path OpenImageIO can open: a resolved path that
  is a plain file on disk is returned as it is (no copy); any other (inside
  a package, a custom resolver's) is written once to a file named by the
  SHA-256 of its bytes in a folder of this process's own
  (``tempfile.mkdtemp``: private to the user, never shared, removed when the
  process exits, so copies neither pile up nor can be planted by someone
  else), and that file's path is returned. OpenImageIO's Python
  bindings take no in-memory reader; a content-named copy is decoded the
  same way as the original, so the pixels are identical.

A digest of an asset's bytes (:func:`prtusd.store.provenance.file_digest`)
reads them here too, so it is the same inside or outside a package.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import posixpath
import shutil
import tempfile
from pathlib import Path

from pxr import Ar, Sdf, Tf

from prtusd.core.errors import PrtError
from prtusd.usd.compat import open_asset


def resolve(asset, anchor=None) -> str:
    """The resolved path of an asset, ``""`` when it does not resolve.

    Parameters
    ----------
    asset : Sdf.AssetPath or str or path-like
        An attribute's value (its ``resolvedPath`` is used when USD filled
        it), or an asset path.
    anchor : Sdf.Layer or str, optional
        The layer (or the resolved path of the layer) a relative asset path
        is anchored to; without one a relative path is the resolver's own
        (the default resolver: the working directory, then its search path).
    """
    if isinstance(asset, Sdf.AssetPath):
        if asset.resolvedPath:
            return asset.resolvedPath
        path = asset.path
    else:
        path = os.fspath(asset) if asset is not None else ""
    if not path:
        return ""
    resolver = Ar.GetResolver()
    if isinstance(anchor, Sdf.Layer):
        path = anchor.ComputeAbsolutePath(path)
    elif anchor:
        anchor = os.fspath(anchor)
        if Ar.IsPackageRelativePath(anchor) and not os.path.isabs(path) and "://" not in path:
            # inside a package, relative to the anchoring layer's folder there (as Sdf anchors)
            outer, inner = Ar.SplitPackageRelativePathInner(anchor)
            inner = posixpath.normpath(posixpath.join(posixpath.dirname(inner), path))
            path = Ar.JoinPackageRelativePath(outer, inner)
        else:
            path = resolver.CreateIdentifier(path, Ar.ResolvedPath(anchor))
    return str(resolver.Resolve(path))


def is_package_path(resolved: str) -> bool:
    """True for a path inside a package, ``/a/pkg.usdz[inner]``."""
    return bool(resolved) and Ar.IsPackageRelativePath(resolved)


def outer_file(resolved: str) -> str:
    """The file holding ``resolved``: its outermost package (``/a/p.usdz[x.exr]`` → ``/a/p.usdz``), else itself."""
    return Ar.SplitPackageRelativePathOuter(resolved)[0] if is_package_path(resolved) else resolved


def is_plain_file(resolved: str) -> bool:
    """True when ``resolved`` is a plain file on disk (the fast path: read directly)."""
    return bool(resolved) and not Ar.IsPackageRelativePath(resolved) and os.path.isfile(resolved)


def _open(resolved: str):
    if not resolved:
        return None
    try:
        return open_asset(resolved)            # ArResolver.OpenAsset (prtusd.usd.compat: usd-core 24.x)
    except Tf.ErrorException:                  # a resolver that raises means "cannot be read"
        return None


def exists(resolved: str) -> bool:
    """True when the resolver can open ``resolved``."""
    return is_plain_file(resolved) or _open(resolved) is not None


def size(resolved: str) -> int | None:
    """Bytes of the asset, None when it cannot be opened."""
    if is_plain_file(resolved):
        return os.path.getsize(resolved)
    asset = _open(resolved)
    return None if asset is None else int(asset.GetSize())


def signature(resolved: str) -> tuple | None:
    """``(resolved, size, modification time)``: a cache key that changes when the bytes may have; None when missing.

    A plain file's time is its ``st_mtime_ns``; an asset inside a package
    has its package's (what ``ArResolver.GetModificationTimestamp`` gives).
    """
    if is_plain_file(resolved):
        st = os.stat(resolved)
        return resolved, int(st.st_size), int(st.st_mtime_ns)
    asset = _open(resolved)
    if asset is None:
        return None
    stamp = Ar.GetResolver().GetModificationTimestamp(resolved, Ar.ResolvedPath(resolved))
    return resolved, int(asset.GetSize()), stamp.GetTime() if stamp.IsValid() else None


def read_bytes(resolved: str) -> bytes:
    """The asset's bytes; PrtError when it cannot be opened."""
    if is_plain_file(resolved):
        return Path(resolved).read_bytes()
    asset = _open(resolved)
    if asset is None:
        raise PrtError(f"asset {resolved or '(none)'} cannot be read")
    return bytes(asset.GetBuffer())


def sha256(resolved: str) -> str:
    """Hex SHA-256 of the asset's bytes (a plain file streamed); PrtError when it cannot be opened."""
    if not is_plain_file(resolved):
        return hashlib.sha256(read_bytes(resolved)).hexdigest()
    h = hashlib.sha256()
    with open(resolved, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def extension(resolved: str) -> str:
    """The asset's extension with its dot, lower case (``.exr``), ``""`` when none."""
    ext = Ar.GetResolver().GetExtension(resolved) if resolved else ""
    return f".{ext.lower()}" if ext else ""


_FOLDER: list[Path] = []


def cache_folder() -> Path:
    """This process's folder of :func:`local_file`'s copies (made on first use, removed at exit)."""
    if not _FOLDER:
        _FOLDER.append(Path(tempfile.mkdtemp(prefix="prtusd-assets-")))
        atexit.register(shutil.rmtree, _FOLDER[0], ignore_errors=True)
    return _FOLDER[0]


def local_file(resolved: str) -> str:
    """A path on disk holding the asset's bytes (module docs); PrtError when it cannot be read."""
    if is_plain_file(resolved):
        return os.path.abspath(resolved)
    key = signature(resolved)
    if key is None:
        raise PrtError(f"asset {resolved or '(none)'} cannot be read")
    cached = _LOCAL.get(key) if key[2] is not None else None   # no timestamp: never trust the path
    if cached is None or not os.path.isfile(cached):
        cached = _LOCAL[key] = _write_cached(read_bytes(resolved), extension(resolved))
    return cached


#: signature → cache file already written by this process (saves re-reading the bytes).
_LOCAL: dict[tuple, str] = {}


def _write_cached(data: bytes, ext: str) -> str:
    folder = cache_folder()
    try:
        target = folder / f"{hashlib.sha256(data).hexdigest()}{ext}"
        if target.is_file() and target.stat().st_size == len(data):
            return str(target)
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=ext, dir=folder)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as exc:
        raise PrtError(f"cannot write the asset cache {folder}: {exc.strerror}") from None
    return str(target)


def shown(resolved: str) -> str:
    """``resolved`` for messages: a package path as it is, a plain path made absolute."""
    if not resolved or is_package_path(resolved) or "://" in resolved:
        return resolved
    return os.path.abspath(resolved)
