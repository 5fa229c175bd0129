"""Component assets of a set: which asset file a prim's meshes come from, and that asset on its own.

An **asset** is a prim of kind ``component`` with a reference arc into
another file (not a prt layer: one whose documentation is
:data:`prtusd.usd.overlay.OVERLAY_DOC`) (:func:`asset_of`: the file, the arc's target prim and the
prim's variant selections, an :class:`AssetKey`). :func:`asset_layer` makes
the layer that stands for the asset in isolation: a ``def`` at the asset's
own root path referencing the file with those selections. The asset-scope
bake traces that stage, and freshness of an asset-scope record
(:class:`prtusd.store.provenance.StageInputs`) judges against the same
stage, so both read the asset's meshes in the asset's own frame. A
PointInstancer's prototype root is baked the same way whatever its kind
(:func:`prototype_asset`; marked ``prt:scope = "prototype"`` where its prt
layer is prepended).
"""

from __future__ import annotations

from typing import NamedTuple

from pxr import Kind, Pcp, Sdf, Usd

from prtusd.usd.overlay import OVERLAY_DOC

#: The customData key a bake authors on an instance it prepended a prt layer on, and its values: the
#: instance was kept by a stage-scope bake (nothing else in reach), so freshness also watches its reach.
SCOPE_KEY = "prt:scope"
KEPT_IN_STAGE = "stage"
#: ``prt:scope`` of a PointInstancer's prototype root a bake prepended its prt layer on (baked alone, always).
PROTOTYPE = "prototype"

#: Layer metadata the isolated asset layer copies from the asset file.
ASSET_METADATA = ("upAxis", "metersPerUnit")


class AssetKey(NamedTuple):
    """One asset bake: the asset file (real path), the prim it targets there, the variant selections
    (sorted pairs); ``inline`` for a component with no asset file (``file`` is then the stage's root
    layer, ``root`` the component's own path in it)."""

    file: str
    root: str
    selections: tuple[tuple[str, str], ...]
    inline: bool = False

    @property
    def own_root(self) -> str:
        """The asset's root path on its own (:func:`asset_layer`): ``/<name of the target prim>``."""
        return "/" + Sdf.Path(self.root).name


def _reference_arc(prim: Usd.Prim) -> tuple[str, str] | None:
    """(asset file, target prim path) of the first reference arc ``prim`` itself introduces into a file
    (not one of an ancestor's, such as a set referenced into a shot), or None."""
    for arc in Usd.PrimCompositionQuery(prim).GetCompositionArcs():
        if arc.GetArcType() != Pcp.ArcTypeReference or arc.IsAncestral():
            continue
        layer = arc.GetTargetNode().layerStack.identifier.rootLayer
        if layer is None or layer.anonymous or not layer.realPath or layer.documentation == OVERLAY_DOC:
            continue                    # a prt layer an asset-scope bake prepended is not the asset
        return layer.realPath, str(arc.GetTargetPrimPath())
    return None


def asset_of(prim: Usd.Prim) -> AssetKey | None:
    """``prim``'s :class:`AssetKey` when it is an asset (module docs), else None.

    A component referencing an asset file, an instance (its prototype's
    file and prim), or an **inline** component (no asset file: its own path
    in the stage's root layer, whose layer stack holds all its opinions).
    """
    instance = prim.IsInstance()
    if Usd.ModelAPI(prim).GetKind() != Kind.Tokens.component and not instance:
        return None
    selections = tuple(sorted(prim.GetVariantSets().GetAllVariantSelections().items()))
    arc = _reference_arc(prim)
    if arc is None:
        root = prim.GetStage().GetRootLayer()
        if instance or root.anonymous or not root.realPath:
            return None
        return AssetKey(root.realPath, str(prim.GetPath()), selections, inline=True)
    return AssetKey(arc[0], arc[1], selections)


def prototype_asset(prim: Usd.Prim) -> AssetKey | None:
    """The :class:`AssetKey` a PointInstancer prototype root ``prim`` is baked as, whatever its kind: the file
    and prim of its own reference arc, else inline (its path in the stage's root layer); None for a
    prototype inside an instance (nothing can be authored on it) or on an anonymous stage."""
    if prim.IsInstanceProxy():
        return None
    selections = tuple(sorted(prim.GetVariantSets().GetAllVariantSelections().items()))
    arc = _reference_arc(prim)
    if arc is not None:
        return AssetKey(arc[0], arc[1], selections)
    root = prim.GetStage().GetRootLayer()
    if root.anonymous or not root.realPath:
        return None
    return AssetKey(root.realPath, str(prim.GetPath()), selections, inline=True)


def _prt_reference(prim: Usd.Prim) -> bool:
    """Whether ``prim`` itself references a prt layer (a bake prepended its asset's layer on it)."""
    for arc in Usd.PrimCompositionQuery(prim).GetCompositionArcs():
        if arc.GetArcType() == Pcp.ArcTypeReference and not arc.IsAncestral():
            layer = arc.GetTargetNode().layerStack.identifier.rootLayer
            if layer is not None and layer.documentation == OVERLAY_DOC:
                return True
    return False


def baked_asset(prim: Usd.Prim) -> tuple[Usd.Prim, AssetKey] | None:
    """The asset ``prim`` was baked in: the nearest ancestor (itself included) on which a bake prepended a
    prt layer, with its key; None where there is none (or it is no asset any more)."""
    while prim and not prim.IsPseudoRoot():
        if _prt_reference(prim):
            key = prototype_asset(prim) if prim.GetCustomData().get(SCOPE_KEY) == PROTOTYPE else asset_of(prim)
            return (prim, key) if key is not None else None
        prim = prim.GetParent()
    return None


def asset_layer(key: AssetKey, path: str | None = None) -> Sdf.Layer:
    """The asset on its own (module docs): written to ``path`` when given, else an anonymous layer."""
    layer = Sdf.Layer.CreateNew(path) if path else Sdf.Layer.CreateAnonymous(".usda")
    root = Sdf.Path(key.own_root)
    spec = Sdf.CreatePrimInLayer(layer, root)
    spec.specifier = Sdf.SpecifierDef
    spec.referenceList.Prepend(Sdf.Reference(key.file, Sdf.Path(key.root)))
    for name, value in key.selections:
        spec.variantSelections[name] = value
    layer.defaultPrim = root.name
    source = Sdf.Layer.FindOrOpen(key.file)
    for name in ASSET_METADATA:
        if source is not None and source.pseudoRoot.HasInfo(name):
            layer.pseudoRoot.SetInfo(name, source.pseudoRoot.GetInfo(name))
    if path:
        layer.Save()
    return layer


#: What ``prtusd inspect`` says of an instance a stage-scope bake kept.
KEPT_REASON = ("kept instanced by a stage-scope bake: when it was baked no other mesh was within reach of its "
               "rays, so its asset's own bake was its stage-scope bake (check says if that changed)")


def kept_in_stage(stage: Usd.Stage) -> list[dict[str, str]]:
    """The instances of ``stage`` a stage-scope bake kept (``prt:scope = "stage"``): ``path``, ``reason``."""
    return [{"path": str(prim.GetPath()), "reason": KEPT_REASON} for prim in stage.Traverse()
            if prim.IsInstance() and prim.GetCustomData().get(SCOPE_KEY) == KEPT_IN_STAGE]
