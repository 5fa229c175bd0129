"""``prtusd bake --scope asset``: each component asset baked once, in isolation, its instances kept.

An **asset** is a prim of kind ``component`` whose meshes come from a
referenced asset file. :func:`bake_assets` groups the set's assets by
(asset file, target prim, variant selections): one group is one asset bake.
Each group is baked by :func:`prtusd.bake.pipeline.bake` on a private
wrapper stage that references the asset file with those selections at the
asset's own root path (``/Crate``): the ray-tracing scene is the asset's
meshes in the asset's own frame (self-occlusion only). Its output is a prt
layer ``OUT.textures/<asset stem>.<variant code>.prt.usda`` (with its own
texture folder and bake record beside it) holding only ``over``s with prt:
data at the asset's prim paths; the wrapper sublayer is removed, so the
layer names no input. Its records carry ``scope: asset`` in
``prt:bake:settings``.

The meshes outside every asset (a floor) are then baked in stage scope into
OUT (``--prim`` on them: they see the whole set), and OUT prepends, on each
referencing prim, a reference to its group's prt layer
(``@./OUT.textures/crate.wood.prt.usda@</Crate>``). A reference prepended in
a stronger layer joins the prim's reference list ahead of the set's own, so
the prt layer's overs are the strongest opinions on the asset's meshes;
instanceable prims are never opened and USD still makes one prototype per
distinct composition. The inputs are never written. Every layer goes
through :func:`prtusd.bake.pipeline.commit` (its last edits, the cleared
sublayer and the prepended references, made before it): the asset layers
first, OUT last, so OUT's rename stays the commit point.

Left out: T1 (``--bounces``: an asset alone has neither the set's light nor
its neighbours), ``--prim``, ``--shard`` and ``--scheduler``; inline
components (no asset file) and prototypes that are not components are baked
in stage scope with the rest. The asset bake reads no DomeLight, so an
automatic band choice sees the default constant dome.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from pxr import Sdf, Usd

from prtusd.bake import pipeline
from prtusd.bake.settings import BakeResult, BakeSettings
from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure
from prtusd.store.record import texture_folder
from prtusd.usd.assetref import AssetKey, asset_layer, asset_of
from prtusd.usd.stage import open_stage, read_scene

@dataclass
class AssetGroup:
    """One asset bake (:class:`prtusd.usd.assetref.AssetKey`) and the set's prims that use it."""

    key: AssetKey
    prims: list[str] = field(default_factory=list)

    @property
    def root(self) -> str:
        return self.key.root

    @property
    def layer_name(self) -> str:
        """``<asset stem>.<variant code>.prt.usda`` (``default`` without variant sets)."""
        code = "-".join(v for _, v in self.key.selections) or "default"
        return f"{Path(self.key.file).stem}.{re.sub(r'[^A-Za-z0-9_-]', '_', code)}.prt.usda"


def find_assets(stage: Usd.Stage) -> list[AssetGroup]:
    """The asset groups of ``stage`` in stage order (module docs); inline components are not assets."""
    groups: dict[AssetKey, AssetGroup] = {}
    for prim in stage.Traverse():
        key = asset_of(prim)
        if key is not None:
            groups.setdefault(key, AssetGroup(key)).prims.append(str(prim.GetPath()))
    return list(groups.values())


class _AssetReport(Reporter):
    """Forwards to ``report``; an asset bake's warnings name the asset, not the private wrapper stage, and
    its missing DomeLight is not one (T0 reads no light)."""

    def __init__(self, report: Reporter, wrapper: Path, group: AssetGroup) -> None:
        self.report, self.wrapper = report, str(wrapper)
        self.name = f"asset {group.key.file}<{group.root}> {dict(group.key.selections)}"
        self.begin, self.advance, self.end, self.plan = report.begin, report.advance, report.end, report.plan

    def text(self, message: str) -> str | None:
        return None if "has no DomeLight" in message else message.replace(f"stage {self.wrapper}", self.name)

    def warn(self, message: str) -> None:
        if self.text(message) is not None:
            self.report.warn(self.text(message))


def _merge(total: BakeResult, part: BakeResult, report: _AssetReport) -> None:
    total.meshes.extend(part.meshes)
    total.warnings.extend(t for t in map(report.text, part.warnings) if t is not None)
    total.rebaked.extend(part.rebaked)
    total.kept.extend(part.kept)
    total.decisions.update(part.decisions)
    total.removed.extend(part.removed)
    total.seconds += part.seconds


def bake_assets(stage_path: str, output: str, settings: BakeSettings, report: Reporter | None = None, *,
                force: bool = False) -> tuple[BakeResult, list[AssetGroup]]:
    """``prtusd bake --scope asset`` (module docs): the asset layers, then OUT; (the set's result, groups)."""
    report = ensure(report)
    if settings.bounces:
        raise PrtError("--scope asset bakes T0 only: an asset baked in isolation has no set light or "
                       "neighbours for T1; drop --bounces")
    out = Path(os.path.abspath(output))
    stage = open_stage(stage_path)
    groups = find_assets(stage)
    roots = [p for g in groups for p in g.prims]
    outside = [m.path for m in read_scene(stage).meshes
               if not any(m.path == r or m.path.startswith(r + "/") for r in roots)]
    folder = texture_folder(out)
    folder.mkdir(parents=True, exist_ok=True)
    asset_settings = replace(settings, scope="asset")
    results = []
    with tempfile.TemporaryDirectory(prefix="prtusd-asset-") as scratch:
        for group in groups:
            wrapper = Path(scratch) / group.layer_name.replace(".prt.usda", ".usda")
            asset_layer(group.key, str(wrapper))
            sub = _AssetReport(report, wrapper, group)
            results.append((pipeline.bake(str(wrapper), str(folder / group.layer_name), asset_settings,
                                          report=sub, force=force, finish=_no_sublayer), sub))

    def prepend(lay: Sdf.Layer) -> None:
        for group in groups:
            asset = f"./{folder.name}/{group.layer_name}"
            for prim in group.prims:
                spec = Sdf.CreatePrimInLayer(lay, Sdf.Path(prim))
                items = list(spec.referenceList.prependedItems)
                ref = Sdf.Reference(asset, Sdf.Path(group.root))
                if ref not in items:
                    spec.referenceList.prependedItems = [ref] + items
    result = pipeline.bake(stage_path, str(out), settings, report=report, force=force, prims=outside,
                           finish=prepend)
    for part, sub in results:
        _merge(result, part, sub)
    return result, groups


def _no_sublayer(layer: Sdf.Layer) -> None:
    """An asset's prt layer names no input: the wrapper stage it was baked over is not kept."""
    layer.subLayerPaths.clear()
