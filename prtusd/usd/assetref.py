"""Component assets of a set: which asset file a prim's meshes come from, and that asset on its own.

An **asset** is a prim of kind ``component`` with a reference arc into
another file (not a prt layer: one whose documentation is
:data:`prtusd.usd.overlay.OVERLAY_DOC`) (:func:`asset_of`: the file, the arc's target prim and the
prim's variant selections, an :class:`AssetKey`). :func:`asset_layer` makes
the layer that stands for the asset in isolation: a ``def`` at the asset's
own root path referencing the file with those selections. The asset-scope
bake traces that stage, and freshness of an asset-scope record
(:class:`prtusd.store.provenance.StageInputs`) judges against the same
stage, so both read the asset's meshes in the asset's own frame.
"""

from __future__ import annotations

from typing import NamedTuple

from pxr import Kind, Pcp, Sdf, Usd

from prtusd.usd.overlay import OVERLAY_DOC

#: Layer metadata the isolated asset layer copies from the asset file.
ASSET_METADATA = ("upAxis", "metersPerUnit")


class AssetKey(NamedTuple):
    """One asset bake: the asset file (real path), its root prim, the variant selections (sorted pairs)."""

    file: str
    root: str
    selections: tuple[tuple[str, str], ...]


def _reference_arc(prim: Usd.Prim) -> tuple[str, str] | None:
    """(asset file, target prim path) of the first reference arc of ``prim`` into a file, or None."""
    for arc in Usd.PrimCompositionQuery(prim).GetCompositionArcs():
        if arc.GetArcType() != Pcp.ArcTypeReference:
            continue
        layer = arc.GetTargetNode().layerStack.identifier.rootLayer
        if layer is None or layer.anonymous or not layer.realPath or layer.documentation == OVERLAY_DOC:
            continue                    # a prt layer an asset-scope bake prepended is not the asset
        return layer.realPath, str(arc.GetTargetPrimPath())
    return None


def asset_of(prim: Usd.Prim) -> AssetKey | None:
    """``prim``'s :class:`AssetKey` when it is an asset (module docs), else None."""
    if Usd.ModelAPI(prim).GetKind() != Kind.Tokens.component:
        return None
    arc = _reference_arc(prim)
    if arc is None:
        return None
    return AssetKey(arc[0], arc[1], tuple(sorted(prim.GetVariantSets().GetAllVariantSelections().items())))


def enclosing_asset(prim: Usd.Prim) -> tuple[Usd.Prim, AssetKey] | None:
    """The nearest ancestor of ``prim`` (itself included) that is an asset, with its key; None outside one."""
    while prim and not prim.IsPseudoRoot():
        key = asset_of(prim)
        if key is not None:
            return prim, key
        prim = prim.GetParent()
    return None


def asset_layer(key: AssetKey, path: str | None = None) -> Sdf.Layer:
    """The asset on its own (module docs): written to ``path`` when given, else an anonymous layer."""
    layer = Sdf.Layer.CreateNew(path) if path else Sdf.Layer.CreateAnonymous(".usda")
    root = Sdf.Path(key.root)
    spec = Sdf.CreatePrimInLayer(layer, root)
    spec.specifier = Sdf.SpecifierDef
    spec.referenceList.Prepend(Sdf.Reference(key.file, root))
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
