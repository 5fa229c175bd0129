#!/usr/bin/env python3
"""Regenerate the bundled sample stages and their environment, deterministically.

    .venv/bin/python stages/generate.py          # writes into stages/
    .venv/bin/python stages/generate.py --check  # exit 1 if the files differ

Writes ``env/sky.exr`` (a procedural 128×64 half-float latlong sky, see
:func:`prtusd.testing.meshes.sky_image`), ``demo.usda`` (Y-up) and
``demo_zup.usda`` (the same scene rotated to Z-up, dome included), and a set
shaped like production assets: ``assets/crate.usda`` (a ``component`` with a
payload, ``assets/crate_payload.usda``, and a ``look`` variant set) referenced
five times by ``set.usda``, some copies instanceable; ``pbr.usda``, real-content materials
(:mod:`prtusd.testing.pbrstage`: textured PBR, a cutout leaf, an emissive patch, MaterialX, with
``textures/*.png`` and ``looks/ball.mtlx``). The same
code gives the same bytes, so ``--check`` guards the committed files.
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from prtusd.testing import meshes  # noqa: E402
from prtusd.testing import pbrstage
from prtusd.testing import stages as stagegen

#: Sun of the bundled sky: light-frame direction (Y-up), about 40° high.
SUN_DIR = (0.55, 0.65, 0.52)


def generate(out: Path) -> list[Path]:
    """Write every bundled file under ``out``; returns their paths."""
    sky = meshes.write_latlong_exr(
        out / "env" / "sky.exr", meshes.sky_image(64, 128, sun_dir=SUN_DIR))
    return [
        sky,
        stagegen.demo(out / "demo.usda", up_axis="Y", environment=sky),
        stagegen.demo(out / "demo_zup.usda", up_axis="Z", environment=sky),
        stagegen.crate_asset(out / "assets" / "crate.usda"),
        out / "assets" / "crate_payload.usda",
        stagegen.crate_set(out / "set.usda", asset=out / "assets" / "crate.usda", environment=sky),
        *pbrstage.pbr_stage(out / "pbr.usda", environment=sky),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="compare with the files in stages/ instead of writing them")
    args = ap.parse_args(argv)
    if not args.check:
        for p in generate(HERE):
            print(p.relative_to(HERE.parent))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        stale = [p.relative_to(tmp) for p in generate(Path(tmp))
                 if not filecmp.cmp(p, HERE / p.relative_to(tmp), shallow=False)]
    for p in stale:
        print(f"stages/{p} differs from what stages/generate.py writes", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
