"""The window of ``prtusd view`` (glfw): input to :class:`~prtusd.render.viewer.Viewer` commands, frames to the screen.

The renderer draws in the window's own OpenGL 4.3 core context (wrapped as a
:class:`~prtusd.render.context.GLContext`) into its framebuffers, as
``prtusd render`` does; each frame's colour is read back, tone-mapped to
sRGB 8-bit (:func:`prtusd.store.images.display_8bit`, what a PNG of the
frame holds) and drawn as a texture on a full-window quad. Frames are drawn only when
something changed, and once more after the lights stop turning (texture-space
TPFL's switch, :attr:`~prtusd.render.viewer.Viewer.settling`). Input:

- left drag: ``orbit`` (0.3° per pixel); right drag: ``pan``; wheel: ``dolly``;
- ``1``/``2``/``3``/``4``: ``method diffuse|tp|tpfl|tpfl-texture``; ``V``: ``shading`` fragment ↔
  vertex; ``B``: ``bounces`` 0 ↔ 1; ``A``: the view, colour → ``ao`` → ``bands`` →
  ``stale`` → ``charts`` → ``density`` (debug views of the bake); ``C``: ``camera next``; ``←``/``→``:
  ``dome ∓15``; ``R``: ``reset``; ``Esc``/``Q``: quit.

The title shows the method, shading, bounces, the lights' turn and the last
frame time in ms. Needs the ``glfw`` package (``pip install glfw``) and a
display.
"""

from __future__ import annotations

import moderngl
import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter
from prtusd.render.context import GL_REQUIRE, GLContext
from prtusd.render.engine import RenderSettings
from prtusd.render.viewer import Viewer
from prtusd.store.images import display_8bit

try:
    import glfw
except ImportError:                              # pragma: no cover - depends on the environment
    glfw = None

#: Degrees of orbit per pixel of drag, share of the distance panned per pixel, dolly per wheel step.
ORBIT_PER_PIXEL, PAN_PER_PIXEL, DOLLY_PER_STEP = 0.3, 0.002, 0.9
KEYS = {"1": "method diffuse", "2": "method tp", "3": "method tpfl", "4": "method tpfl-texture", "C": "camera next",
        "R": "reset"}
#: The views key A cycles through (colour, then the debug views of the bake).
AOV_CYCLE = ("color", "ao", "bands", "stale", "charts", "density")


def run_window(stage: str, settings: RenderSettings, report: Reporter) -> None:
    """Open the window and run until it is closed (module docs)."""
    if glfw is None:
        raise PrtError("prtusd view needs the glfw package for its window: pip install glfw "
                       "(or use --headless N)")
    if not glfw.init():
        raise PrtError("glfw could not open the display; use --headless N")
    try:
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 4)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.VISIBLE, False)         # shown once the first frame gives its size
        window = glfw.create_window(640, 360, "prtusd view", None, None)
        if not window:
            raise PrtError("glfw could not create a window with OpenGL 4.3 core; use --headless N")
        glfw.make_context_current(window)
        # One context for both: the renderer draws into its own framebuffers in the window's context (a
        # second, EGL context beside the window's GLX one is refused by Mesa: BadAccess on MakeCurrent).
        gl = GLContext(moderngl.create_context(require=GL_REQUIRE))
        with Viewer(stage, settings, report, gl=gl) as viewer:
            _loop(viewer, window, gl.ctx)
        glfw.destroy_window(window)
    finally:
        glfw.terminate()


def _loop(viewer: Viewer, window, ctx) -> None:
    first = viewer.frame()
    h, w = first.color.shape[:2]
    glfw.set_window_size(window, w, h)
    glfw.show_window(window)
    for _ in range(3):                             # Mesa takes the new drawable size at a swap
        glfw.poll_events()
        glfw.swap_buffers(window)
    prog = ctx.program(
        vertex_shader="#version 330\nin vec2 p; out vec2 uv; void main(){ uv = p * 0.5 + 0.5; "
                      "gl_Position = vec4(p, 0.0, 1.0); }",
        fragment_shader="#version 330\nuniform sampler2D img; in vec2 uv; out vec4 c; "
                        "void main(){ c = texture(img, vec2(uv.x, 1.0 - uv.y)); }")
    quad = ctx.vertex_array(prog, [(ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], "f4")), "2f", "p")])
    texture = ctx.texture((1, 1), 4, bytes(4))
    state = {"frame": first, "dirty": False, "drag": None, "last": None}
    pending: list[str] = []

    def on_key(_win, key, _scan, action, mods):
        if action != glfw.PRESS:
            return
        name = glfw.get_key_name(key, 0)
        if key in (glfw.KEY_ESCAPE,) or (name or "").upper() == "Q":
            glfw.set_window_should_close(window, True)
        elif key == glfw.KEY_LEFT:
            pending.append("dome -15")
        elif key == glfw.KEY_RIGHT:
            pending.append("dome 15")
        elif (name or "").upper() == "V":
            pending.append(f"shading {'vertex' if viewer.settings.shading == 'fragment' else 'fragment'}")
        elif (name or "").upper() == "A":
            current = viewer.settings.aov if viewer.settings.aov in AOV_CYCLE else "color"
            pending.append(f"aov {AOV_CYCLE[(AOV_CYCLE.index(current) + 1) % len(AOV_CYCLE)]}")
        elif (name or "").upper() == "B":
            pending.append(f"bounces {1 - viewer.settings.bounces}")
        elif (name or "").upper() in KEYS:
            pending.append(KEYS[(name or "").upper()])

    def on_button(_win, button, action, _mods):
        state["drag"] = button if action == glfw.PRESS else None
        state["last"] = glfw.get_cursor_pos(window)

    def on_move(_win, x, y):
        if state["drag"] is None or state["last"] is None:
            return
        dx, dy = x - state["last"][0], y - state["last"][1]
        state["last"] = (x, y)
        if state["drag"] == glfw.MOUSE_BUTTON_LEFT:
            pending.append(f"orbit {-dx * ORBIT_PER_PIXEL} {dy * ORBIT_PER_PIXEL}")
        else:
            pending.append(f"pan {-dx * PAN_PER_PIXEL} {dy * PAN_PER_PIXEL}")

    def on_scroll(_win, _dx, dy):
        pending.append(f"dolly {DOLLY_PER_STEP ** dy}")

    glfw.set_key_callback(window, on_key)
    glfw.set_mouse_button_callback(window, on_button)
    glfw.set_cursor_pos_callback(window, on_move)
    glfw.set_scroll_callback(window, on_scroll)
    show = True
    while not glfw.window_should_close(window):
        glfw.wait_events_timeout(0.05)
        while pending:
            try:
                viewer.command(pending.pop(0))
                show = True
            except PrtError as exc:
                viewer.report.warn(str(exc))
        if show or viewer.settling:
            try:
                frame = viewer.frame() if state["frame"] is None else state["frame"]
            except PrtError as exc:                   # a view the stage cannot give: say so, keep the last
                viewer.report.warn(str(exc))
                show = False
                continue
            state["frame"] = None
            aov = viewer.settings.aov
            pixels = display_8bit(frame.aovs.get(aov, frame.color), aov)
            if pixels.shape[-1] == 3:
                pixels = np.concatenate([pixels, np.full(pixels.shape[:2] + (1,), 255, np.uint8)], axis=-1)
            texture.release()                        # a new texture per frame: Texture.write left it black here
            texture = ctx.texture((pixels.shape[1], pixels.shape[0]), 4, np.ascontiguousarray(pixels).tobytes())
            ctx.screen.use()
            ctx.viewport = (0, 0) + glfw.get_framebuffer_size(window)
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)   # the renderer's state
            ctx.screen.clear(0.0, 0.0, 0.0, 1.0)
            ctx.clear_samplers(0, 16)                 # the renderer's sampler objects would override ours
            texture.use(0)
            quad.render(moderngl.TRIANGLE_STRIP)
            glfw.swap_buffers(window)
            s = viewer.settings
            glfw.set_window_title(window, f"prtusd view  {s.method} {s.shading} bounces {s.bounces} {s.aov}  "
                                          f"dome {viewer.turn:+g}°  {viewer.frame_ms[-1]:.0f} ms")
            show = False
