"""What moves over time: meshes with time-sampled transforms or points, and what a bake says of them.

A bake is for one time code. :func:`moving_meshes` finds, among a bake's
meshes, those whose transform (their own ``xformOp`` s or an ancestor's)
or points might vary over time (``TransformMightBeTimeVarying``,
``ValueMightBeTimeVarying``), and :func:`motion_warnings` states what that
means (docs/conventions.md, "Animation"): T0 is in each prim's own frame,
so a prim that moves alone stays fresh (asset scope: always, it is judged
in its asset); a frame where it moves relative to what its rays reach, or
where a moving prim comes within another's reach, reads stale, and
``render --frames`` says so per frame; deforming points are stale off the
baked frame. A PointInstancer whose instances move (a time-sampled
attribute of its own, ``positions``, ``protoIndices``, …, or its transform)
is said so too: its prototypes, baked alone, stay fresh; what its instances
reach reads stale where they moved; a prototype mesh with time-sampled
points is stale off the baked frame.
"""

from __future__ import annotations

from pxr import Sdf, Usd, UsdGeom

from prtusd.usd.instancer import instancers, prototype_roots


def _when(time: float | None) -> str:
    return "the default time" if time is None else f"time {time:g}"


def moving_meshes(stage, paths) -> tuple[list[str], list[str]]:
    """(meshes among ``paths`` whose transform may vary over time, meshes whose points may), in order;
    paths that name no prim (PointInstancer instances) are skipped."""
    varying: dict[Sdf.Path, bool] = {}

    def moves(path: Sdf.Path) -> bool:
        if path not in varying:
            prim = stage.GetPrimAtPath(path)
            own = bool(prim) and prim.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(prim).TransformMightBeTimeVarying()
            varying[path] = own or (path.GetParentPath() != Sdf.Path.absoluteRootPath
                                    and moves(path.GetParentPath()))
        return varying[path]

    moving, deforming = [], []
    for path in paths:
        prim = stage.GetPrimAtPath(path)
        if not prim:
            continue
        if moves(prim.GetPath()):
            moving.append(path)
        points = prim.GetAttribute("points")
        if points and points.ValueMightBeTimeVarying():
            deforming.append(path)
    return moving, deforming


def motion_warnings(stage, paths, time: float | None) -> list[str]:
    """What a bake at ``time`` of ``paths`` says of the ones that move or deform (module docs)."""
    moving, deforming = moving_meshes(stage, paths)
    out = []
    if moving:
        more = f" (and {len(moving) - 1} more)" if len(moving) > 1 else ""
        out.append(f"{len(moving)} baked mesh(es) have time-sampled transforms ({moving[0]}{more}); the bake is for "
                   f"{_when(time)}: T0 is in each prim's own frame, so a prim moving alone (or baked --scope asset) "
                   "stays fresh, and the frames where it moves relative to what its rays reach, or where a moving "
                   "prim comes within another's reach, read stale (render --frames says which, per frame).")
    if deforming:
        more = f" (and {len(deforming) - 1} more)" if len(deforming) > 1 else ""
        out.append(f"{len(deforming)} baked mesh(es) have time-sampled points ({deforming[0]}{more}): the bake "
                   f"holds their shape at {_when(time)}; other frames read stale.")
    moved = [str(p.GetPath()) for p in instancers(stage)
             if UsdGeom.Xformable(p).TransformMightBeTimeVarying() or _moves_above(p)
             or any(a.ValueMightBeTimeVarying() for a in p.GetAttributes())]
    if moved:
        more = f" (and {len(moved) - 1} more)" if len(moved) > 1 else ""
        out.append(f"{len(moved)} PointInstancer(s) have time-sampled instances or transforms ({moved[0]}{more}); "
                   f"the bake is for {_when(time)}: the prototypes, baked alone, stay fresh, and the prims their "
                   "instances reach read stale on the frames the instances moved (render --frames says which).")
    shaped = [str(m.GetPath()) for p in instancers(stage) for root in prototype_roots(p) if root
              for m in Usd.PrimRange(root, Usd.PrimIsActive & Usd.PrimIsLoaded)
              if m.IsA(UsdGeom.Mesh) and m.GetAttribute("points").ValueMightBeTimeVarying()]
    if shaped:
        more = f" (and {len(shaped) - 1} more)" if len(shaped) > 1 else ""
        out.append(f"{len(shaped)} PointInstancer prototype mesh(es) have time-sampled points ({shaped[0]}{more}): "
                   f"the bake holds their shape at {_when(time)}; other frames read stale.")
    return out


def _moves_above(prim) -> bool:
    parent = prim.GetParent()
    while parent and not parent.IsPseudoRoot():
        if parent.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(parent).TransformMightBeTimeVarying():
            return True
        parent = parent.GetParent()
    return False
