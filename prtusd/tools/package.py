"""``prtusd package``: a baked layer, its layers and every texture it uses, as one ``.usdz``.

:func:`package_stage` collects what the baked layer BAKED depends on with
``UsdUtils.ComputeAllDependencies`` (every sublayer, reference and payload,
and every asset-valued attribute: the dome and material textures and the
transfer textures named by ``PrtTransferAPI``'s ``prt:transfer:file`` and
``prt:interreflection:file``) and writes them with
``UsdUtils.CreateNewUsdzPackage``, which keeps the layer structure (BAKED
first, its sublayers as their own files; a ``.usdz`` input sublayered by
the bake goes in as a nested package) and rewrites the asset paths that
point outside BAKED's folder to the names it gives those files in the
package. Files are stored uncompressed and 64-byte aligned.

Conventions
-----------
- **Allowed files.** The usdz format admits the extensions of
  :data:`USDZ_EXTENSIONS` (what this usd-core's
  ``usdUtilsValidators:FileExtensionValidator`` accepts). A dependency with
  another extension (a ``.hdr`` dome, a ``.tif`` texture) is refused before
  anything is written: convert it to ``.exr`` (or ``.png``/``.jpg``) and
  re-bake. A dependency that does not resolve is refused too (the package
  would lack it).
- **Transfer textures** are multichannel OpenEXRs (``sh00`` … channels),
  allowed by file type; they are read only through the ``prt:`` attributes,
  so a generic usdz viewer shows the stage with its own materials and
  ignores them, while ``prtusd render``/``inspect``/``check`` read them
  from inside the package (:mod:`prtusd.usd.assets`).
- **No bake record.** ``bake.json`` is no USD asset (and ``.json`` is not a
  usdz file type): it stays beside the loose bake. Freshness inside a
  package is judged by the input hashes alone; the stale reasons are the
  generic ones, and the record's file sizes are not compared.
- **Checked before it appears.** The package is written to a temporary name
  beside OUT, validated with USD's usdz validators
  (:data:`prtusd.tools.check.USDZ_VALIDATORS`), then renamed
  (:func:`prtusd.core.output.atomic_output`); a failure leaves OUT as it
  was. BAKED and its files are only read. A usd-core without those
  validators (before 25.8) gets the layout rules read from the zip itself
  instead: files stored uncompressed and 64-byte aligned, of allowed types,
  a USD layer first.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from pxr import Sdf, Tf, Usd, UsdUtils

from prtusd.core.errors import PrtError
from prtusd.core.output import atomic_output
from prtusd.core.progress import Reporter, ensure
from prtusd.tools.check import USDZ_VALIDATORS
from prtusd.usd import assets, compat, schema
from prtusd.usd.compat import UsdValidation as V
from prtusd.usd.stage import open_stage

USDZ_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz", ".exr", ".jpg", ".jpeg", ".png", ".m4a", ".mp3", ".wav")
"""File types a usdz package may hold (``usdUtilsValidators:FileExtensionValidator`` of usd-core 26.11)."""


@dataclass
class PackageResult:
    """What :func:`package_stage` wrote: OUT, and each file in it with its size (package order)."""

    package: str
    source: str
    files: list[tuple[str, int]] = field(default_factory=list)
    baked_prims: int = 0

    @property
    def bytes(self) -> int:
        return os.path.getsize(self.package)

    def summary(self) -> dict:
        return {"format": "prtusd.package/1", "package": self.package, "source": self.source,
                "bakedPrims": self.baked_prims, "bytes": self.bytes,
                "files": [{"name": n, "bytes": b} for n, b in self.files]}

    def describe(self) -> str:
        lines = [f"packaged {len(self.files)} files ({self.baked_prims} baked prims) from {self.source} "
                 f"-> {self.package} ({self.bytes} bytes)"]
        lines += [f"  {name} ({size} bytes)" for name, size in self.files]
        return "\n".join(lines)


def _dependencies(source: str) -> tuple[list[str], list[str]]:
    """(resolved layers and assets BAKED uses, unresolved asset paths)."""
    with compat.diagnostic_trap() as trap:
        layers, found, unresolved = UsdUtils.ComputeAllDependencies(Sdf.AssetPath(source))
        trap.Clear()
    files = [layer.realPath or layer.identifier for layer in layers] + [str(a) for a in found]
    return files, [str(u) for u in unresolved]


def _usdz_problems(path: Path) -> list[str]:
    registry = V.ValidationRegistry() if V is not None else None
    if registry is None or not all(registry.HasValidator(n) for n in USDZ_VALIDATORS):
        return _layout_problems(path)
    validators = registry.GetOrLoadValidatorsByName(list(USDZ_VALIDATORS))
    with compat.diagnostic_trap() as trap:
        stage = Usd.Stage.Open(str(path))
        errors = V.ValidationContext(validators).Validate(stage) if stage is not None else []
        trap.Clear()
    if stage is None:
        return [f"{path} cannot be opened"]
    return [" ".join(e.GetMessage().split()) for e in errors
            if e.GetType() == V.ValidationErrorType.Error]


def _layout_problems(path: Path) -> list[str]:
    """The usdz layout rules read from the zip itself, where this usd-core lacks its usdz validators.

    Every file stored uncompressed, unencrypted and 64-byte aligned, of a
    type usdz allows, the first one a USD layer.
    """
    zipped = compat.ZipFile.Open(str(path))
    if zipped is None:
        return [f"{path} cannot be opened"]
    names = list(zipped.GetFileNames())
    problems = [] if names and assets.extension(names[0]) in (".usd", ".usda", ".usdc") else \
        [f"the first file of {path} is not a USD layer"]
    for name in names:
        info = zipped.GetFileInfo(name)
        if info.compressionMethod != 0 or info.encrypted:
            problems.append(f"{name} is compressed or encrypted (usdz stores files as they are)")
        if info.dataOffset % 64:
            problems.append(f"{name} does not start on a 64-byte boundary")
        if assets.extension(name) not in USDZ_EXTENSIONS:
            problems.append(f"{name} has a file type usdz does not allow")
    return problems


def package_stage(baked: str | os.PathLike, out: str | os.PathLike,
                  report: Reporter | None = None) -> PackageResult:
    """Write BAKED and everything it uses into the ``.usdz`` OUT (module docs).

    Raises
    ------
    PrtError
        BAKED is missing, unreadable or already a package; OUT is not a
        ``.usdz`` or is one of BAKED's files; a dependency does not resolve
        or has a file type usdz does not allow; the written package fails
        USD's usdz validators.
    """
    report = ensure(report)
    source = os.path.abspath(os.fspath(baked))
    target = Path(os.path.abspath(os.fspath(out)))
    if target.suffix != ".usdz":
        raise PrtError(f"output {target} must be a .usdz file")
    if target.is_dir():
        raise PrtError(f"output {target} is a folder")
    if assets.extension(source) == ".usdz":
        raise PrtError(f"{source} is already a package; package the layer it was made from")
    stage = open_stage(source)
    baked_prims = sum(1 for prim in stage.Traverse() if schema.has_transfer(prim))
    if not baked_prims:
        report.warn(f"{source} has no baked prim (no PrtTransferAPI transfer record); packaging it anyway.")
    del stage

    files, unresolved = _dependencies(source)
    if unresolved:
        shown = ", ".join(unresolved[:4]) + (" …" if len(unresolved) > 4 else "")
        raise PrtError(f"cannot package {source}: {len(unresolved)} asset(s) do not resolve ({shown})")
    real_target = os.path.realpath(target)
    for file in files:
        if os.path.realpath(assets.outer_file(file)) == real_target:
            raise PrtError(f"output {target} is one of the files {source} uses; choose another name")
        ext = assets.extension(file)
        if ext not in USDZ_EXTENSIONS:
            raise PrtError(f"cannot package {file}: the usdz format does not allow {ext or 'extensionless'} "
                           f"files ({', '.join(USDZ_EXTENSIONS)}); convert it (a .hdr dome to .exr) and re-bake")

    with atomic_output(target) as tmp:
        with compat.diagnostic_trap() as trap:
            try:
                ok = UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(source), str(tmp))
            except Tf.ErrorException as exc:              # e.g. an unwritable folder, a full disk
                ok, raised = False, [str(exc).strip().splitlines()[-1]]
            else:
                raised = []
            messages = raised + [d.commentary for d in trap.GetErrors()]
            trap.Clear()
        if not ok or not tmp.is_file():
            raise PrtError(f"cannot write package {target}" + (f": {messages[0]}" if messages else ""))
        problems = _usdz_problems(tmp)
        if problems:
            raise PrtError(f"package {target} fails USD's usdz validators: {problems[0]}")
        zipped = compat.ZipFile.Open(str(tmp))
        names = [(n, int(zipped.GetFileInfo(n).size)) for n in zipped.GetFileNames()]
        del zipped
    return PackageResult(package=str(target), source=source, files=names, baked_prims=baked_prims)
