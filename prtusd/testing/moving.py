"""A stage with one moving prim: when it is within the floor's reach is known frame by frame.

:func:`moving_stage` writes ``/World/Floor`` (a plane facing +Y: its rays
reach only what is above y = 0), static props (a few spheres standing on
it, none moving) and ``/World/Ball`` (a sphere of radius 0.25 with
time-sampled ``xformOp:translate`` over frames 1–24): it slides along x
every frame, under the floor (y = −1) on frames 1–8 and 17–24 and above
it (y = 0.6) on :data:`ABOVE` (9–16). Samples are authored on every
frame, so each frame's place is exact (no interpolation between them).
``static=True`` authors the frame-1 place alone (the static twin, for
timings). ``component=True`` makes the ball an inline component (baked
alone by ``--scope asset``).

:func:`turning_trough` is the T1 case: the V trough of
:mod:`prtusd.testing.troughs` (two inward-facing quads that see each other)
alone under a sky with a sun, its ``rotateY`` time-sampled: 0° on frames
1–2, :data:`TURN_DEG` on frames 3–4. Turning with its reach set keeps its
T0; its orientation to the light changes on frames 3–4.
"""

from __future__ import annotations

import os
from pathlib import Path

from pxr import Gf, Kind, Usd, UsdGeom

from prtusd.testing.meshes import plane, sky_image, uv_sphere, write_latlong_exr
from prtusd.testing.stages import StageBuilder
from prtusd.testing.troughs import trough_sides

FRAMES = range(1, 25)
#: The frames on which the ball is above the floor (within its reach).
ABOVE = range(9, 17)
BALL = "/World/Ball"


def ball_position(frame: int) -> tuple[float, float, float]:
    """Where the ball is at ``frame``."""
    return (-1.2 + 0.1 * frame, 0.6 if frame in ABOVE else -1.0, 0.0)


def moving_stage(path: str | os.PathLike, *, static: bool = False, component: bool = False,
                 props: int = 3, segments: int = 16) -> Path:
    """The stage (module docs)."""
    b = StageBuilder(path)
    b.stage.SetStartTimeCode(FRAMES[0])
    b.stage.SetEndTimeCode(FRAMES[-1])
    b.mesh("Floor", plane(2.0), material=b.material("Floor", diffuse_color=(0.6, 0.6, 0.6)))
    for i in range(props):
        b.mesh(f"Prop_{i}", uv_sphere(0.2, segments=segments, rings=segments // 2),
               translate=(-1.0 + i * 0.7, 0.2, -0.8))
    ball = b.xform("Ball")
    b.mesh("Geom", uv_sphere(0.25, segments=segments, rings=segments // 2), parent=ball)
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath(ball)).AddTranslateOp()
    for frame in FRAMES[:1] if static else FRAMES:
        op.Set(Gf.Vec3d(*ball_position(frame)), Usd.TimeCode(frame))
    if component:
        Usd.ModelAPI(b.stage.GetPrimAtPath(ball)).SetKind(Kind.Tokens.component)
    b.dome(intensity=1.0)
    b.camera(eye=(0.0, 1.5, 3.5), target=(0.0, 0.0, 0.0))
    return b.save()


#: The trough's turn about +Y on frames 3–4 (0 on frames 1–2).
TURN_DEG = 90.0
TROUGH_FRAMES = range(1, 5)


def turning_trough(path: str | os.PathLike) -> Path:
    """The turning trough (module docs): ``/World/Trough/Left`` and ``Right``, a sky with a sun beside it."""
    path = Path(path).absolute()
    sky = write_latlong_exr(path.with_name(f"{path.stem}_sky.exr"), sky_image(32, 64, sun_dir=(0.6, 0.7, 0.3)))
    b = StageBuilder(path)
    b.stage.SetStartTimeCode(TROUGH_FRAMES[0])
    b.stage.SetEndTimeCode(TROUGH_FRAMES[-1])
    trough = b.xform("Trough")
    for name, data in trough_sides():
        b.mesh(name, data, parent=trough)
    op = UsdGeom.Xformable(b.stage.GetPrimAtPath(trough)).AddRotateYOp()
    for frame in TROUGH_FRAMES:
        op.Set(0.0 if frame < 3 else TURN_DEG, Usd.TimeCode(frame))
    b.dome(intensity=1.0, texture=sky)
    b.camera(eye=(0.0, 2.0, 3.0), target=(0.0, 0.0, 0.0))
    return b.save()
