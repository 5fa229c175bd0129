"""The headless OpenGL context: EGL through moderngl, errors as one line.

Every GPU object of the renderer lives in one :class:`GLContext`. Creation
failure (no EGL, no GL 4.3 core driver) is a :class:`PrtError` with one line,
so ``prtusd render`` exits 2 with a clear message. The renderer needs GL
4.3 core (shader storage buffers for per-vertex transfer, explicit binding
points); Mesa llvmpipe gives 4.5 and at most 4 samples per pixel.

Programs built from ``glsl/`` (:meth:`GLContext.program`) are cached for
the context's life, keyed by stage files and defines, and shared by every
renderer, delegate and probe in it (llvmpipe spends most of a small frame
compiling: a TP program takes seconds). Sharing is safe because every
uniform a pass reads is written before each draw; the context releases
them.
"""

from __future__ import annotations

import moderngl

from prtusd.core.errors import PrtError
from prtusd.render import shaders

GL_REQUIRE = 430
"""Minimum OpenGL version (moderngl's version code)."""


class GLContext:
    """A standalone EGL context and what the renderer asks of it.

    Attributes
    ----------
    ctx : moderngl.Context
    renderer : str
        ``GL_RENDERER`` (e.g. ``llvmpipe (LLVM 15.0.6, 256 bits)``).
    max_samples : int
        Largest MSAA sample count the context offers.
    """

    def __init__(self, ctx: moderngl.Context | None = None) -> None:
        if ctx is not None:                   # a window's context (prtusd view): GL 4.3 core as well
            if ctx.version_code < GL_REQUIRE:
                raise PrtError(f"the window's OpenGL context is {ctx.version_code}; the renderer needs "
                               f"{GL_REQUIRE // 100}.{GL_REQUIRE // 10 % 10} core")
            self.ctx = ctx
        else:
            try:
                self.ctx = moderngl.create_standalone_context(backend="egl", require=GL_REQUIRE)
            except Exception as exc:  # noqa: BLE001 - moderngl raises bare Exception subclasses
                detail = " ".join(str(exc).split()) or type(exc).__name__
                raise PrtError(f"cannot create a headless OpenGL {GL_REQUIRE // 100}.{GL_REQUIRE // 10 % 10} "
                               f"context through EGL: {detail}") from None
        self.renderer = str(self.ctx.info.get("GL_RENDERER", "unknown"))
        self.version = str(self.ctx.info.get("GL_VERSION", "unknown"))
        self.max_samples = int(self.ctx.max_samples)
        # A framebuffer that is never released, bound before any other is
        # released: moderngl re-binds the framebuffer that was bound when it
        # creates the next one, and a deleted name there is GL_INVALID_OPERATION.
        self._park_rb = self.ctx.renderbuffer((1, 1))
        self._park = self.ctx.framebuffer(color_attachments=[self._park_rb])
        self._programs: dict[tuple, object] = {}

    def program(self, vertex: str, fragment: str, defines: dict | None = None):
        """The program of two ``glsl/`` stage files with ``defines``, compiled once per context.

        Owned by the context (do not release it); see the module docs.
        Raises :class:`prtusd.render.shaders.ShaderError` as
        :func:`prtusd.render.shaders.compile_program`.
        """
        key = (vertex, fragment, tuple(sorted((defines or {}).items())))
        prog = self._programs.get(key)
        if prog is None:
            prog = shaders.compile_program(self.ctx, vertex, fragment, defines)
            self._programs[key] = prog
        return prog

    def compute(self, name: str, defines: dict | None = None):
        """The compute shader of one ``glsl/`` file with ``defines``, compiled once per context (owned by it)."""
        key = (name, tuple(sorted((defines or {}).items())))
        prog = self._programs.get(key)
        if prog is None:
            prog = shaders.compile_compute(self.ctx, name, defines)
            self._programs[key] = prog
        return prog

    def park(self) -> None:
        """Bind the context's own 1x1 framebuffer (call before releasing a bound one)."""
        self._park.use()

    def check(self, where: str) -> None:
        """Raise :class:`PrtError` if GL recorded an error (``where`` names the step)."""
        err = self.ctx.error
        if err != "GL_NO_ERROR":
            raise PrtError(f"OpenGL error {err} during {where} on {self.renderer}")

    def release(self) -> None:
        """Free the context and everything created in it."""
        ctx, self.ctx = getattr(self, "ctx", None), None
        if ctx is not None:
            for prog in self._programs.values():
                prog.release()
            self._programs.clear()
            self._park.release()
            self._park_rb.release()
            ctx.release()

    def __enter__(self) -> "GLContext":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
