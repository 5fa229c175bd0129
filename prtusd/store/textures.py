"""OpenEXR transfer textures: writing and reading SH coefficient images, and their headers.

:func:`write_sh_texture` writes a T0 or T1 atomically
(:func:`~prtusd.core.output.atomic_output`), :func:`write_sh_texture_to` to a
name the caller made temporary; :func:`read_sh_texture` reads the pixels back
into an :class:`ShTexture`, by channel name. :func:`read_texture_header`
reads only the EXR header into a :class:`TextureHeader` (size, channel
names, precision, the ``prt:`` attributes, file and texture bytes), cached
per path, modification time and size: what ``inspect``, the ``check`` rules
and freshness read without touching pixels. :func:`texture_bytes` is the
in-memory measure ``width·height·channels·bytes per channel``.

Conventions
-----------
- **Layout.** A transfer texture T0 is ``(H, W, k)`` float32, k = B² SH
  coefficients per texel (index ``i = l(l+1)+m``); an inter-reflection texture
  T1 is ``(H, W, k, 3)`` (RGB per coefficient). Row 0 is the **top** row of
  the image (image row order, v ≈ 1 in USD's ``st``); rows are written and
  read as-is, never flipped here.
- **Channel names.** OpenEXR stores channels sorted by name and OpenImageIO
  reorders them on reading (R, G, B, A first within a layer), so position
  means nothing: every channel is named and read **by name**. T0 uses
  ``sh00 … sh24`` (index zero-padded to the width of k−1: ``sh000 …`` above
  100 coefficients), so sorted name order is coefficient order. T1 uses
  ``sh00.R, sh00.G, sh00.B, sh01.R …``: sorted by layer (``sh00``, ``sh01``
  …) the layers come in coefficient order, and within a layer OpenEXR sorts
  ``B < G < R`` while OpenImageIO hands back ``R, G, B``; by-name reading
  makes both irrelevant.
- **Header.** ``prt:bands`` (int), ``prt:kind`` (``transfer`` |
  ``interreflection``), ``prt:basis`` (:data:`BASIS`), ``prt:version``
  (package version), ``prt:frame`` (``object``: the coefficients are in the
  prim's own frame, what every bake writes; ``world``; absent in files from
  before it existed, read as ``world``); extra ``metadata`` keys are written as ``prt:<key>``.
- **Determinism.** Same inputs → same bytes: no ``DateTime`` (OpenImageIO
  adds the current time unless told otherwise), no software version, fixed
  ZIP compression (lossless) and scanline order.
- **Precision.** ``half`` (16-bit, the default) or ``float`` (32-bit). Values
  beyond the half range (|x| > 65504) would become Inf: :func:`needs_float`
  detects them and the writers raise :class:`HalfOverflow` rather than
  write them; the caller picks ``float`` or fails.
- **Reading** goes through USD's asset resolver (:mod:`prtusd.usd.assets`):
  ``path`` is a resolved path, a file on disk or an asset inside a ``.usdz``
  (``/a/pkg.usdz[out.textures/x.exr]``), decoded from the same bytes.
- **Errors.** Files that are missing, unreadable, or lack the expected
  channels or header raise :class:`~prtusd.core.errors.PrtError` naming the path;
  wrong arrays from code raise ``ValueError``.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import OpenImageIO as oiio

from prtusd.core.errors import PrtError
from prtusd.core.output import atomic_output
from prtusd.core.version import __version__
from prtusd.usd import assets

KINDS = ("transfer", "interreflection")
PRECISIONS = ("half", "float")
BYTES_PER_CHANNEL = {"half": 2, "float": 4}
HALF_MAX = 65504.0
"""Largest finite IEEE half; anything larger in magnitude overflows to Inf."""

BASIS = "real-orthonormal;index=l(l+1)+m;no-condon-shortley;polar=+Z"
"""The SH convention stored in ``prt:basis``: real orthonormal SH, index
``l(l+1)+m``, no Condon–Shortley phase, polar axis +Z of world space."""

COMPRESSION = "zip"
RGB = ("R", "G", "B")

ATTR_BANDS = "prt:bands"
ATTR_KIND = "prt:kind"
ATTR_BASIS = "prt:basis"
ATTR_VERSION = "prt:version"
ATTR_FRAME = "prt:frame"
_RESERVED = (ATTR_BANDS, ATTR_KIND, ATTR_BASIS, ATTR_VERSION, ATTR_FRAME)
FRAMES = ("world", "object")


class HalfOverflow(ValueError):
    """Data holds values that half precision cannot store (|x| > 65504)."""

    def __init__(self, count: int, max_abs: float) -> None:
        super().__init__(
            f"{count} values exceed the half-float range (max |x| = {max_abs:.6g} > {HALF_MAX:g}); "
            "write with precision='float'"
        )
        self.count = count
        self.max_abs = max_abs


@dataclass
class ShTexture:
    """An SH texture read back from disk."""

    data: np.ndarray               # (H, W, k) or (H, W, k, 3) float32, row 0 = top
    bands: int
    kind: str                      # transfer | interreflection
    basis: str
    precision: str                 # half | float (the file's channel type)
    version: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)  # extra prt:* header keys, prefix stripped
    frame: str = "world"           # prt:frame; "world" when absent

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def channels(self) -> int:
        """Channels in the file: k for T0, 3k for T1."""
        return int(np.prod(self.data.shape[2:]))

    @property
    def texture_bytes(self) -> int:
        """In-memory size at the file's precision (:func:`texture_bytes`)."""
        return texture_bytes(self.width, self.height, self.channels, self.precision)


# --------------------------------------------------------------------------
# Names and sizes


def channel_names(bands: int, kind: str = "transfer") -> list[str]:
    """Channel names in coefficient order.

    Parameters
    ----------
    bands : int
        SH bands B ≥ 1; k = B² coefficients.
    kind : {"transfer", "interreflection"}
        ``transfer``: k names ``sh00 …``; ``interreflection``: 3k names
        ``sh00.R, sh00.G, sh00.B, …`` (coefficient-major, then R, G, B).

    Returns
    -------
    list of str
        Index zero-padded to the width of k−1, at least two digits.
    """
    if bands < 1:
        raise ValueError(f"bands must be >= 1, got {bands}")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    k = bands * bands
    width = max(2, len(str(k - 1)))
    base = [f"sh{i:0{width}d}" for i in range(k)]
    if kind == "transfer":
        return base
    return [f"{name}.{c}" for name in base for c in RGB]


def texture_bytes(width: int, height: int, channels: int, precision: str) -> int:
    """In-memory size w·h·channels·bytes-per-channel (the paper's measure)."""
    if precision not in BYTES_PER_CHANNEL:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return int(width) * int(height) * int(channels) * BYTES_PER_CHANNEL[precision]


def file_bytes(path: str | os.PathLike) -> int:
    """Size of the file on disk; PrtError when it does not exist."""
    try:
        return os.path.getsize(path)
    except OSError as exc:
        raise PrtError(f"cannot stat texture {path}: {exc.strerror}") from None


def needs_float(data: np.ndarray) -> bool:
    """True when some finite value of ``data`` lies outside the half range."""
    return bool(np.any(np.abs(np.asarray(data, dtype=np.float32)) > HALF_MAX))


def _check_half(data: np.ndarray) -> None:
    over = np.abs(data) > HALF_MAX
    if np.any(over):
        raise HalfOverflow(int(over.sum()), float(np.abs(data[over]).max()))


# --------------------------------------------------------------------------
# Writing


def _validate(data: np.ndarray, bands: int, kind: str, precision: str) -> np.ndarray:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    data = np.asarray(data, dtype=np.float32)
    k = bands * bands
    expected = (k,) if kind == "transfer" else (k, 3)
    if data.ndim != 2 + len(expected) or data.shape[2:] != expected or 0 in data.shape[:2]:
        raise ValueError(
            f"{kind} data for {bands} bands must be (H, W, {', '.join(map(str, expected))}), "
            f"got {data.shape}"
        )
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{kind} data holds {int(np.sum(~np.isfinite(data)))} NaN/Inf values")
    if precision == "half":
        _check_half(data)
    return data


def write_sh_texture_to(
    path: str | os.PathLike,
    data: np.ndarray,
    *,
    bands: int,
    kind: str = "transfer",
    precision: str = "half",
    metadata: Mapping[str, Any] | None = None,
    channel_order: np.ndarray | None = None,
    frame: str = "world",
) -> None:
    """Write an SH texture straight to ``path`` (not atomic).

    For callers that already write to a temporary name (``OutputSet.temp``);
    :func:`write_sh_texture` is the atomic front door. Parameters as there;
    ``channel_order`` (a permutation of the channels, for tests) hands the
    channels to OpenImageIO in that order instead of coefficient order — the
    file must read back the same, since readers go by name.
    """
    data = _validate(data, bands, kind, precision)
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    height, width = data.shape[:2]
    names = channel_names(bands, kind)
    flat = data.reshape(height, width, len(names))
    if channel_order is not None:
        order = np.asarray(channel_order)
        if sorted(order.tolist()) != list(range(len(names))):
            raise ValueError("channel_order must be a permutation of the channels")
        names = [names[i] for i in order]
        flat = flat[:, :, order]
    spec = oiio.ImageSpec(width, height, len(names), "half" if precision == "half" else "float")
    spec.channelnames = tuple(names)
    spec.attribute("compression", COMPRESSION)
    spec.attribute("openexr:lineOrder", "increasingY")
    # An empty DateTime stops OpenImageIO from stamping the current time.
    spec.attribute("DateTime", "")
    spec.attribute(ATTR_BANDS, int(bands))
    spec.attribute(ATTR_KIND, kind)
    spec.attribute(ATTR_BASIS, BASIS)
    spec.attribute(ATTR_VERSION, __version__)
    spec.attribute(ATTR_FRAME, frame)
    for key, value in sorted((metadata or {}).items()):
        name = f"prt:{key}"
        if name in _RESERVED:
            raise ValueError(f"metadata key {key!r} is reserved")
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ValueError(f"metadata {key!r} must be int, float or str, got {type(value).__name__}")
        spec.attribute(name, value)

    path = os.fspath(path)
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise PrtError(f"cannot write texture {path}: {oiio.geterror()}")
    try:
        if not out.open(path, spec):
            raise PrtError(f"cannot write texture {path}: {out.geterror()}")
        if not out.write_image(np.ascontiguousarray(flat)):
            raise PrtError(f"cannot write texture {path}: {out.geterror()}")
    finally:
        out.close()


def write_sh_texture(
    path: str | os.PathLike,
    data: np.ndarray,
    *,
    bands: int,
    kind: str = "transfer",
    precision: str = "half",
    metadata: Mapping[str, Any] | None = None,
    frame: str = "world",
) -> Path:
    """Write an SH texture atomically (temporary name in the same folder, then rename).

    Parameters
    ----------
    path : path
        Destination ``.exr``.
    data : (H, W, k) or (H, W, k, 3) float32
        Coefficients in image row order (row 0 = top); ``(H, W, k)`` for
        ``kind="transfer"``, ``(H, W, k, 3)`` for ``"interreflection"``.
    bands : int
        SH bands B, k = B².
    kind : {"transfer", "interreflection"}
    precision : {"half", "float"}
        Channel type on disk.
    metadata : mapping of str to int, float or str, optional
        Extra header attributes, written as ``prt:<key>``.
    frame : {"world", "object"}
        ``prt:frame``: the frame the coefficients are in.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    HalfOverflow
        ``precision="half"`` and some |value| > 65504.
    ValueError
        Wrong shape, kind, precision, or NaN/Inf in ``data``.
    PrtError
        The file cannot be written.
    """
    with atomic_output(path) as tmp:
        write_sh_texture_to(tmp, data, bands=bands, kind=kind, precision=precision, metadata=metadata,
                            frame=frame)
    return Path(path)


# --------------------------------------------------------------------------
# Reading


def read_sh_texture(
    path: str | os.PathLike,
    *,
    expect_bands: int | None = None,
    expect_kind: str | None = None,
) -> ShTexture:
    """Read an SH texture, channels by name.

    Parameters
    ----------
    path : path
        An ``.exr`` written by :func:`write_sh_texture`.
    expect_bands, expect_kind : optional
        When given, a file with other bands or kind is a PrtError.

    Returns
    -------
    ShTexture
        ``data`` is (H, W, k) or (H, W, k, 3) float32, coefficient order.

    Raises
    ------
    PrtError
        Missing or unreadable file, no ``prt:bands``/``prt:kind`` header, a
        missing channel, or a mismatch with ``expect_*``.
    """
    path = os.fspath(path)
    if not assets.exists(path):
        raise PrtError(f"texture {path} does not exist")
    inp = oiio.ImageInput.open(assets.local_file(path))
    if inp is None:
        raise PrtError(f"cannot read texture {path}: {oiio.geterror().strip() or 'unknown format'}")
    try:
        spec = inp.spec()
        bands = spec.getattribute(ATTR_BANDS)
        kind = spec.getattribute(ATTR_KIND)
        if not isinstance(bands, int) or bands < 1 or kind not in KINDS:
            raise PrtError(
                f"texture {path} is not a prtusd SH texture (header has no valid "
                f"{ATTR_BANDS}/{ATTR_KIND})"
            )
        if expect_bands is not None and bands != expect_bands:
            raise PrtError(f"texture {path} has {bands} bands, expected {expect_bands}")
        if expect_kind is not None and kind != expect_kind:
            raise PrtError(f"texture {path} is a {kind} texture, expected {expect_kind}")
        names = channel_names(bands, kind)
        index = {name: i for i, name in enumerate(spec.channelnames)}
        missing = [name for name in names if name not in index]
        if missing:
            shown = ", ".join(missing[:4]) + (" …" if len(missing) > 4 else "")
            raise PrtError(
                f"texture {path} lacks {len(missing)} of the {len(names)} channels of a "
                f"{bands}-band {kind} texture ({shown})"
            )
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None:
            raise PrtError(f"cannot read texture {path}: {inp.geterror()}")
        formats = [str(f) for f in spec.channelformats] or [str(spec.format)]
        precision = "half" if all(f == "half" for f in formats) else "float"
        metadata = {
            a.name[len("prt:"):]: a.value
            for a in spec.extra_attribs
            if a.name.startswith("prt:") and a.name not in _RESERVED
        }
        basis = spec.getattribute(ATTR_BASIS) or ""
        version = spec.getattribute(ATTR_VERSION) or ""
        frame = str(spec.getattribute(ATTR_FRAME) or "world")
    finally:
        inp.close()

    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    data = pixels[:, :, [index[name] for name in names]]
    if kind == "interreflection":
        data = data.reshape(spec.height, spec.width, bands * bands, 3)
    return ShTexture(
        data=np.ascontiguousarray(data),
        bands=bands,
        kind=kind,
        basis=basis,
        precision=precision,
        version=version,
        metadata=metadata,
        frame=frame,
    )


# --------------------------------------------------------------------------
# texture headers


@dataclass(frozen=True)
class TextureHeader:
    """What an EXR header says about an SH texture (no pixels read)."""

    path: str                      # absolute resolved path (``pkg.usdz[x.exr]`` inside a package)
    width: int
    height: int
    channel_names: tuple[str, ...]
    precision: str                 # half | float | the OpenImageIO type name if neither
    bands: int | None              # prt:bands, None when absent or not an int
    kind: str | None               # prt:kind
    basis: str | None              # prt:basis
    version: str | None            # prt:version
    file_bytes: int
    texture_bytes: int

    @property
    def channels(self) -> int:
        return len(self.channel_names)


def read_texture_header(path: str | os.PathLike) -> TextureHeader:
    """Read an SH texture's EXR header.

    Cached per (path, modification time, size), so the several check rules
    that look at one texture open it once.

    Raises
    ------
    PrtError
        The file does not exist or OpenImageIO cannot open it.
    """
    path = assets.shown(os.fspath(path))
    key = assets.signature(path)
    if key is None:
        raise PrtError(f"texture {path} does not exist")
    return _read_header_cached(path, key[2], key[1])


@functools.lru_cache(maxsize=256)
def _read_header_cached(path: str, _mtime, size: int) -> TextureHeader:
    inp = oiio.ImageInput.open(assets.local_file(path))
    if inp is None:
        reason = oiio.geterror().strip() or "unknown format"
        raise PrtError(f"texture {path} cannot be read: {reason}")
    try:
        spec = inp.spec()
        formats = [str(f) for f in spec.channelformats] or [str(spec.format)] * spec.nchannels
        names = tuple(str(n) for n in spec.channelnames)
        kinds = set(formats)
        precision = "half" if kinds == {"half"} else "float" if kinds == {"float"} else "/".join(sorted(kinds))
        bands = spec.getattribute(ATTR_BANDS)
        kind = spec.getattribute(ATTR_KIND)
        basis = spec.getattribute(ATTR_BASIS)
        version = spec.getattribute(ATTR_VERSION)
        if precision in BYTES_PER_CHANNEL:
            tex_bytes = texture_bytes(spec.width, spec.height, len(names), precision)
        else:
            tex_bytes = int(spec.width) * int(spec.height) * int(spec.pixel_bytes(True))
    finally:
        inp.close()
    return TextureHeader(
        path=path, width=int(spec.width), height=int(spec.height), channel_names=names,
        precision=precision, bands=bands if isinstance(bands, int) else None,
        kind=str(kind) if kind is not None else None,
        basis=str(basis) if basis is not None else None,
        version=str(version) if version is not None else None,
        file_bytes=int(size), texture_bytes=int(tex_bytes))
