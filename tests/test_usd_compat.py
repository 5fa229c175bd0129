"""The stand-ins of :mod:`prtusd.usd.compat` for older usd-cores, run on the usd-core at hand.

Each stand-in is compared with what this usd-core does itself: the bytes
``ArResolver.OpenAsset`` reads inside (nested) packages, and the usdz layout
rules USD's usdz validators enforce (``prtusd package`` without them).
"""

from __future__ import annotations

import zipfile

import pytest
from pxr import Ar, Tf

from prtusd.core.errors import PrtError
from prtusd.testing.bakes import hand_bake
from prtusd.tools import package
from prtusd.usd import assets, compat


def _stored_zip(path, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as z:
        for name, data in members.items():
            z.writestr(name, data)


@pytest.fixture
def nested(tmp_path):
    """``outer.usdz`` holding a root layer, a file and ``inner.usdz`` (a package inside the package)."""
    inner, outer = tmp_path / "inner.usdz", tmp_path / "outer.usdz"
    _stored_zip(inner, {"inner.usda": b"#usda 1.0\n", "sub/tex.exr": bytes(range(256)) * 3})
    _stored_zip(outer, {"root.usda": b"#usda 1.0\n", "top.bin": b"\x00\x01" * 100, "inner.usdz": inner.read_bytes()})
    return outer


def test_reading_without_open_asset_gives_the_resolvers_bytes(nested, monkeypatch):
    paths = [f"{nested}[top.bin]", f"{nested}[inner.usdz[sub/tex.exr]]", f"{nested}[inner.usdz]"]
    written = [b"\x00\x01" * 100, bytes(range(256)) * 3, nested.with_name("inner.usdz").read_bytes()]
    resolver = Ar.GetResolver()
    if hasattr(resolver, "OpenAsset"):              # this usd-core reads them itself: the same bytes
        assert [bytes(resolver.OpenAsset(Ar.ResolvedPath(p)).GetBuffer()) for p in paths] == written

    class NoOpenAsset:            # the Python of usd-core 24.x: a resolver without OpenAsset (there: as it is)
        def __getattr__(self, name):
            if name == "OpenAsset":
                raise AttributeError(name)
            return getattr(resolver, name)

    monkeypatch.setattr(compat.Ar, "GetResolver", NoOpenAsset)
    assert [assets.read_bytes(p) for p in paths] == written
    assert [assets.size(p) for p in paths] == [200, 768, len(written[2])]
    missing = f"{nested}[inner.usdz[sub/nope.exr]]"
    assert compat.open_asset(missing) is None and not assets.exists(missing)
    assert compat.open_asset(str(nested.with_name("absent.usdz"))) is None
    with pytest.raises(PrtError, match="cannot be read"):
        assets.read_bytes(missing)


def test_layout_rules_without_usd_validators_agree_with_usds(sphere_over_plane, stage_dir, tmp_path, monkeypatch):
    out = stage_dir / "out" / "baked.usda"
    hand_bake(sphere_over_plane(segments=8, rings=4), out)
    made = package.package_stage(out, tmp_path / "usd.usdz")          # checked by USD's validators (26.x)
    assert package._layout_problems(made.package) == []

    bad = tmp_path / "bad.usdz"                       # unaligned, a deflated .txt: USD's validators refuse it
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("s.usda", "#usda 1.0\n", compress_type=zipfile.ZIP_STORED)
        z.writestr("notes.txt", "x" * 200, compress_type=zipfile.ZIP_DEFLATED)
    problems = package._layout_problems(bad)
    assert any("notes.txt is compressed" in p for p in problems) and any("notes.txt has a file type" in p
                                                                         for p in problems)
    assert any("does not start on a 64-byte boundary" in p for p in problems)   # zipfile does not align
    if compat.PYTHON_VALIDATORS and compat.UsdValidation.ValidationRegistry().HasValidator(package.USDZ_VALIDATORS[0]):
        assert package._usdz_problems(bad), "USD's usdz validators accept what the layout rules refuse"
    texture_first = tmp_path / "texture_first.usdz"
    _stored_zip(texture_first, {"tex.exr": b"\x00" * 100, "s.usda": b"#usda 1.0\n"})
    assert any("the first file" in p and "is not a USD layer" in p for p in package._layout_problems(texture_first))

    monkeypatch.setattr(package, "V", None)          # a usd-core without UsdValidation
    alone = package.package_stage(out, tmp_path / "alone.usdz")
    assert [name for name, _ in alone.files] == [name for name, _ in made.files]
    assert package._usdz_problems(bad) == problems


def test_diagnostic_trap_stand_in(monkeypatch):
    with compat.diagnostic_trap() as trap:            # this usd-core's own trap keeps the warning
        Tf.Warn("trapped")
        kept = list(trap.GetWarnings()) if hasattr(trap, "GetWarnings") else ["no Tf.DiagnosticTrap"]
        trap.Clear()
    assert kept
    monkeypatch.delattr(Tf, "DiagnosticTrap", raising=False)
    with compat.diagnostic_trap() as trap:
        assert trap.GetErrors() == []
        trap.Clear()
    with pytest.raises(Tf.ErrorException):             # errors still raise where nothing traps them
        with compat.diagnostic_trap():
            Tf.RaiseRuntimeError("raised")
