"""Assets baked once, in isolation, their instances kept: ``--scope asset``, and the instances a
stage-scope bake keeps.

An **asset** (:func:`prtusd.usd.assetref.asset_of`) is a prim of kind
``component`` whose meshes come from a referenced asset file, an instance
(its prototype's file and prim), or an inline component (no asset file: the
stage's root layer at the component's path). :func:`bake_assets` groups the
set's assets by (file, target prim, variant selections): one group is one
asset bake. Each group is baked by :func:`prtusd.bake.pipeline.bake` on a
private wrapper stage that references the file's prim with those selections
at the asset's own root path (``/Crate``): the ray-tracing scene is the
asset's meshes in the asset's own frame (self-occlusion only). Its output is
a prt layer ``OUT.textures/<asset stem>.<variant code>.prt.usda`` (with its
own texture folder and bake record beside it) holding only ``over``s with
prt: data at the asset's prim paths; the wrapper sublayer is removed, so the
layer names no input. Its records carry ``scope: asset`` in
``prt:bake:settings``.

The meshes outside every asset (a floor) are then baked in stage scope into
OUT (they see the whole set; OUT holds nothing for the assets' meshes), and
OUT prepends, on each referencing prim, a reference to its group's prt
layer (``@./OUT.textures/crate.wood.prt.usda@</Crate>``). A reference
prepended in a stronger layer joins the prim's reference list ahead of the
set's own, so the prt layer's overs are the strongest opinions on the
asset's meshes; instanceable prims are never opened and USD still makes one
prototype per distinct composition. The inputs are never written. Every
layer goes through :func:`prtusd.bake.pipeline.commit` (its last edits, the
cleared sublayer and the prepended references, made before it): the asset
layers first, OUT last, so OUT's rename stays the commit point; then the
prt layers OUT no longer prepends are removed.

A stage-scope bake (:func:`bake_stage_scope`) does the same for the
instances :func:`kept_instances` keeps (nothing else within reach of their
rays, so their asset's own bake is their stage-scope bake), marks them
``prt:scope = "stage"`` (freshness then watches their reach), and opens the
others with the reason per instance.

Every PointInstancer prototype root (:func:`add_prototypes`) is baked the same way in both scopes, its
prt layer prepended on the prototype root and marked ``prt:scope = "prototype"``; its instances are
occluders of the stage-scope part (flattened, :func:`prtusd.usd.instancer.occluding_scene`).

Left out: T1 in asset scope (``--bounces``: an asset alone has neither the
set's light nor its neighbours; a stage-scope bake with ``--bounces`` opens
every instance); ``--prim`` and ``--shard`` with ``--scope asset``
(``--scheduler`` runs every asset bake and OUT's on the cluster). The asset bake reads no DomeLight, so an automatic band choice
sees the default constant dome.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

from pxr import Sdf, Usd

from prtusd.bake import pipeline
from prtusd.bake.settings import BakeResult, BakeSettings
from prtusd.core.errors import PrtError
from prtusd.core.progress import SILENT, Reporter, ensure
from prtusd.store.framereach import FrameReach
from prtusd.store.provenance import digest, mesh_geometry_hash
from prtusd.store.record import read_record, texture_folder, texture_stem
from prtusd.usd.assetref import (KEPT_IN_STAGE, PROTOTYPE, SCOPE_KEY, AssetKey, asset_layer, asset_of,
                                 prototype_asset)
from prtusd.usd.instancer import instancers, prototype_roots
from prtusd.usd.overlay import OVERLAY_DOC, check_output_path
from prtusd.usd.stage import Scene, open_stage, read_scene

@dataclass
class AssetGroup:
    """One asset bake (:class:`prtusd.usd.assetref.AssetKey`) and the set's prims that use it."""

    key: AssetKey
    prims: list[str] = field(default_factory=list)
    #: those of ``prims`` that are PointInstancer prototype roots (marked ``prt:scope = "prototype"``)
    prototypes: list[str] = field(default_factory=list)
    #: the prt layer's file name (:func:`name_layers`); empty: :func:`base_layer_name`
    name: str = ""

    @property
    def root(self) -> str:
        """The asset's root path in its prt layer (:attr:`prtusd.usd.assetref.AssetKey.own_root`)."""
        return self.key.own_root

    @property
    def layer_name(self) -> str:
        return self.name or base_layer_name(self.key)


def base_layer_name(key: AssetKey) -> str:
    """``<asset stem>.<variant code>.prt.usda`` (the selected variants' names, ``default`` without variant
    sets); the stem names the target prim too (``<stem>-<its path code>``) unless it is the file's
    defaultPrim."""
    code = "-".join(v for _, v in key.selections) or "default"
    stem = Path(key.file).stem
    source = Sdf.Layer.FindOrOpen(key.file)
    if source is None or f"/{source.defaultPrim}" != key.root:
        stem += "-" + texture_stem(key.root)
    return f"{stem}.{re.sub(r'[^A-Za-z0-9_-]', '_', code)}.prt.usda"


def name_layers(groups: list[AssetGroup], base: str) -> list[AssetGroup]:
    """Give every group its prt layer's name: :func:`base_layer_name`, and where two groups would share
    one (case-insensitively: ``chair/model.usda`` and ``table/model.usda``, ``look=a.b`` and ``look=a_b``),
    ``-<8 hex>`` of the file's path relative to ``base`` (the stage's folder: no absolute path), the target
    prim and the selections, on each of them."""
    names = [base_layer_name(g.key) for g in groups]
    counts = Counter(n.casefold() for n in names)
    for group, name in zip(groups, names):
        if counts[name.casefold()] > 1:
            tag = digest("prt-layer", os.path.relpath(group.key.file, base), group.key.root,
                         [list(pair) for pair in group.key.selections])[:8]
            name = name.replace(".prt.usda", f"-{tag}.prt.usda")
        group.name = name
    return groups


class _Alone:
    """Whether a prim's meshes are its asset's: the asset on its own, read once per key, against the
    prim's meshes (paths relative to the asset root, frame-free geometry hashes). An instance or
    component whose composition adds a mesh (an inherit, a second reference) or changes one (an over)
    is not baked as its asset."""

    def __init__(self, time) -> None:
        self.time, self._alone = time, {}

    def meshes(self, key: AssetKey) -> dict[str, str]:
        if key not in self._alone:
            scene = read_scene(Usd.Stage.Open(asset_layer(key)), time=self.time, report=SILENT)
            self._alone[key] = {m.path: mesh_geometry_hash(m) for m in scene.meshes}
        return self._alone[key]

    def differs(self, path: str, own: list, key: AssetKey) -> str | None:
        """None when ``own`` (the meshes under ``path``) are the asset's, else what differs."""
        root, alone = Sdf.Path(path), self.meshes(key)
        got = {str(Sdf.Path(m.path).ReplacePrefix(root, Sdf.Path(key.own_root))): mesh_geometry_hash(m) for m in own}
        extra = sorted(set(got) - set(alone))
        changed = sorted(p for p in set(got) & set(alone) if got[p] != alone[p])
        missing = sorted(set(alone) - set(got))
        for what, paths in (("adds", extra), ("changes", changed), ("drops", missing)):
            if paths:
                return f"its composition {what} a mesh of its asset ({paths[0]}{' …' if len(paths) > 1 else ''})"
        return None


def _meshes_under(scene: Scene, roots) -> dict[str, list]:
    """``{root: the scene's meshes under it}`` for prim paths ``roots`` (each mesh under its outermost root)."""
    roots = set(roots)
    inside: dict[str, list] = {}
    for mesh in scene.meshes if roots else []:
        found, at = None, Sdf.Path(mesh.path).GetParentPath()
        while at != Sdf.Path.absoluteRootPath:
            found = str(at) if str(at) in roots else found
            at = at.GetParentPath()
        if found is not None:
            inside.setdefault(found, []).append(mesh)
    return inside


def find_assets(stage: Usd.Stage, scene: Scene | None = None,
                time=None) -> tuple[list[AssetGroup], dict[str, str]]:
    """The asset groups of ``stage`` in stage order (module docs; the outermost asset wins: nothing inside
    an asset is another one) and ``{asset prim left to stage scope: why}`` (its meshes are not its asset's)."""
    found: dict[str, AssetKey] = {}
    it = iter(Usd.PrimRange.Stage(stage))
    for prim in it:
        key = asset_of(prim)
        if key is not None:
            found[str(prim.GetPath())] = key
            it.PruneChildren()
    scene = scene if scene is not None else read_scene(stage, time=time, report=SILENT)
    inside, alone = _meshes_under(scene, found), _Alone(time)
    groups: dict[AssetKey, AssetGroup] = {}
    rejected: dict[str, str] = {}
    for path, key in found.items():
        why = alone.differs(path, inside.get(path, []), key) if inside.get(path) else None
        if why is not None:
            rejected[path] = why
        elif inside.get(path):
            groups.setdefault(key, AssetGroup(key)).prims.append(path)
    return list(groups.values()), rejected


def add_prototypes(groups: list[AssetGroup], stage: Usd.Stage, report: Reporter) -> list[AssetGroup]:
    """``groups`` with every PointInstancer prototype root of ``stage`` added to its asset's group
    (:func:`prtusd.usd.assetref.prototype_asset`; a new group when no other prim uses that asset): each
    prototype is baked once, alone, in its own frame, whatever ``--scope`` says (the stage-scope part
    traces the instances flattened: :func:`prtusd.usd.instancer.occluding_scene`)."""
    by_key = {g.key: g for g in groups}
    for inst in instancers(stage):
        for root in prototype_roots(inst):
            key = prototype_asset(root) if root else None
            if key is None:
                if root:
                    report.warn(f"prototype {root.GetPath()} of PointInstancer {inst.GetPath()} lies inside an "
                                "instance, where nothing can be authored; its instances render unbaked.")
                continue
            group = by_key.get(key)
            if group is None:
                group = by_key[key] = AssetGroup(key)
                groups.append(group)
            path = str(root.GetPath())
            if path not in group.prims:
                group.prims.append(path)
                group.prototypes.append(path)
    return groups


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
                force: bool = False, scheduler: str | None = None,
                retries: int = 2) -> tuple[BakeResult, list[AssetGroup]]:
    """``prtusd bake --scope asset`` (module docs): the asset layers, then OUT; (the set's result, groups)."""
    report = ensure(report)
    if settings.bounces:
        raise PrtError("--scope asset bakes T0 only: an asset baked in isolation has no set light or "
                       "neighbours for T1; drop --bounces")
    check_output_path(stage_path, Path(os.path.abspath(output)))
    stage = open_stage(stage_path)
    scene = read_scene(stage, time=settings.time, report=SILENT)
    groups, rejected = find_assets(stage, scene, settings.time)
    for path, why in rejected.items():
        report.warn(f"{path} is baked in stage scope, not as its asset: {why}")
    add_prototypes(groups, stage, report)
    name_layers(groups, os.path.dirname(os.path.abspath(stage_path)))
    return _bake_with_assets(stage_path, output, settings, report, groups, scene.meshes,
                             force=force, scheduler=scheduler, retries=retries), groups


def kept_instances(stage: Usd.Stage, scene: Scene, settings: BakeSettings) -> tuple[list[AssetGroup], dict[str, str]]:
    """The instances a stage-scope bake keeps, as asset groups, and ``{instance it opens: why}``.

    An instance is kept when it is an asset (:func:`prtusd.usd.assetref.asset_of`), its meshes are its
    asset's (:class:`_Alone`) and no ray of its meshes can reach a mesh outside it
    (:class:`prtusd.store.framereach.FrameReach`): its relative reach hash is then its prototype's, so the
    asset's own bake is its stage-scope bake. Every instance is opened with ``--bounces`` (T1 depends on
    each copy's orientation to the light).
    """
    instances = {str(prim.GetPath()): prim for prim in stage.Traverse() if prim.IsInstance()}
    reach = FrameReach(scene) if instances else None
    alone = _Alone(settings.time)
    groups: dict[AssetKey, AssetGroup] = {}
    opened: dict[str, str] = {}
    for path, own in _meshes_under(scene, instances).items():
        key = asset_of(instances[path])
        why = None if key is None or settings.bounces else alone.differs(path, own, key)
        if key is None:
            opened[path] = ("stage-scope bake: its prototype comes from no reference into a file, so no "
                            "bake of it alone serves all its instances")
        elif settings.bounces:
            opened[path] = ("stage-scope bake with --bounces: T1 depends on each copy's orientation to the "
                            "light and on its neighbours")
        elif why is not None:
            opened[path] = f"stage-scope bake: {why}, so its asset's own bake is not its bake"
        else:
            seen = sorted({r for m in own for r in reach.reach(m) if not r.startswith(path + "/")})
            if seen:
                more = f" (and {len(seen) - 1} more)" if len(seen) > 1 else ""
                opened[path] = (f"stage-scope bake: {seen[0]}{more} is within reach of its rays, so its "
                                "transfer differs from its prototype's")
            else:
                groups.setdefault(key, AssetGroup(key)).prims.append(path)
    return list(groups.values()), opened


def bake_stage_scope(stage_path: str, output: str, settings: BakeSettings, report: Reporter | None = None, *,
                     force: bool = False, prims: list[str] | None = None, scheduler: str | None = None,
                     retries: int = 2) -> BakeResult:
    """``prtusd bake`` (``--scope stage``; exported as :func:`prtusd.bake.bake_stage`): every mesh sees the
    whole stage; instances nothing else reaches stay instanced (:func:`kept_instances`: baked once per
    asset as ``--scope asset`` does, their prt layer prepended, ``prt:scope = "stage"`` in their customData
    so freshness also watches their reach); every other instance is opened, with the reason per instance
    in the warnings and in ``prtusd inspect``.

    ``prims`` (``--prim``) selects what OUT re-bakes as in :func:`prtusd.bake.pipeline.bake_stage`; a
    prim inside a kept instance is refused (it is baked with its asset), kept assets are baked without
    ``force``, and the meshes of an instance this bake opens that OUT holds nothing for (it was kept
    before) are baked too, so no prim loses its data.
    """
    report, prims = ensure(report), (list(prims) or None) if prims is not None else None
    check_output_path(stage_path, Path(os.path.abspath(output)))     # STAGE readable, OUT not one of its layers
    stage = open_stage(stage_path)
    if not any(prim.IsInstance() for prim in stage.Traverse()) and not instancers(stage):
        # nothing to keep: the plan reads the scene once (and checks --prim), old prt layers still go
        return _bake_with_assets(stage_path, output, settings, report, [], [], force=force, prims=prims,
                                 scheduler=scheduler, retries=retries, opened={}, mark=KEPT_IN_STAGE)
    scene = read_scene(stage, time=settings.time, report=SILENT)
    paths = {m.path for m in scene.meshes}
    unknown = [p for p in prims or [] if p not in paths]
    if unknown:
        raise PrtError(f"--prim {unknown[0]} names no renderable mesh of {stage_path}")
    groups, opened = kept_instances(stage, scene, settings)
    add_prototypes(groups, stage, report)
    kept = [p for g in groups for p in g.prims]
    inside_kept = [p for p in prims or [] if any(p.startswith(r + "/") for r in kept)]
    if inside_kept:
        raise PrtError(f"--prim {inside_kept[0]} is inside an instance the bake keeps (nothing else reaches "
                       "it): it is baked with its asset")
    if prims is not None:
        previous = read_record(Path(os.path.abspath(output)))
        held = set(previous.prims) if previous is not None else set()
        prims += [m.path for root, own in _meshes_under(scene, opened).items() for m in own
                  if m.path not in held and m.path not in prims]
    name_layers(groups, os.path.dirname(os.path.abspath(stage_path)))
    return _bake_with_assets(stage_path, output, settings, report, groups, scene.meshes, force=force, prims=prims,
                             scheduler=scheduler, retries=retries, opened=opened, mark=KEPT_IN_STAGE)


def _bake_with_assets(stage_path: str, output: str, settings: BakeSettings, report: Reporter, groups, meshes, *,
                      force: bool, prims: list[str] | None = None, scheduler: str | None = None,
                      retries: int = 2, opened: dict[str, str] | None = None, mark: str | None = None) -> BakeResult:
    """Each group's asset layer, then OUT over the meshes outside every group, prepending the layers."""
    out = Path(os.path.abspath(output))
    roots = [p for g in groups for p in g.prims]
    inside = [m.path for m in meshes if any(m.path == r or m.path.startswith(r + "/") for r in roots)]
    folder = texture_folder(out)
    asset_settings = replace(settings, scope="asset")
    results = []
    if groups:
        folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="prtusd-asset-") as scratch:
        for group in groups:
            wrapper = Path(scratch) / group.layer_name.replace(".prt.usda", ".usda")
            asset_layer(group.key, str(wrapper))
            sub = _AssetReport(report, wrapper, group)
            results.append((pipeline.bake(str(wrapper), str(folder / group.layer_name), asset_settings,
                                          report=sub, force=force and prims is None, finish=_no_sublayer,
                                          scheduler=scheduler, retries=retries), sub))

    def prepend(lay: Sdf.Layer) -> None:
        for group in groups:
            asset = f"./{folder.name}/{group.layer_name}"
            for prim in group.prims:
                spec = Sdf.CreatePrimInLayer(lay, Sdf.Path(prim))
                items = list(spec.referenceList.prependedItems)
                ref = Sdf.Reference(asset, Sdf.Path(group.root))
                if ref not in items:
                    spec.referenceList.prependedItems = [ref] + items
                value = PROTOTYPE if prim in group.prototypes else mark
                if value is not None:
                    spec.SetInfo("customData", {**dict(spec.GetInfo("customData") or {}), SCOPE_KEY: value})
    selected = None if prims is None and not inside else [p for p in (prims or [m.path for m in meshes])
                                                             if p not in inside]
    result = pipeline.bake(stage_path, str(out), settings, report=report, force=force, prims=selected,
                           exclude=set(inside), scheduler=scheduler, retries=retries, finish=prepend,
                           opened_reasons=opened)
    for part, sub in results:
        _merge(result, part, sub)
    result.kept_instances = [p for g in groups for p in g.prims if p not in g.prototypes] if mark is not None else []
    result.removed.extend(_remove_unused_asset_layers(folder, {g.layer_name for g in groups}))
    return result


def _remove_unused_asset_layers(folder: Path, used: set[str]) -> list[str]:
    """After OUT's commit: the prt layers (and their texture folders) in OUT's folder that OUT no longer
    prepends, e.g. an asset whose instance a re-bake opened, or a look no copy selects any more."""
    removed = []
    for layer in sorted(folder.glob("*.prt.usda")) if folder.is_dir() else []:
        opened = Sdf.Layer.OpenAsAnonymous(str(layer), True) if layer.name not in used else None
        if opened is None or opened.documentation != OVERLAY_DOC:
            continue
        textures = texture_folder(layer)
        shutil.rmtree(textures, ignore_errors=True)
        layer.unlink(missing_ok=True)
        removed += [f"./{folder.name}/{layer.name}", f"./{folder.name}/{textures.name}"]
    return removed


def _no_sublayer(layer: Sdf.Layer) -> None:
    """An asset's prt layer names no input: the wrapper stage it was baked over is not kept."""
    layer.subLayerPaths.clear()
