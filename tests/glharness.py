"""A tiny raw-moderngl renderer for the cross-checks against Mesa (tests only).

It draws clip-space positions with per-vertex colours exactly as given: no camera, no
shading, no MSAA, into an RGBA32F framebuffer (plus a 24-bit depth buffer when asked),
and reads the image back with row 0 at the *top* (``glReadPixels`` rows are bottom-up), the
convention of :class:`renderconf.model.frame.Frame`.

- :func:`context` — one cached standalone EGL context per process (GL ≥ 3.3 core);
  :class:`GLUnavailable` when it cannot be made (no libEGL, no Mesa driver).
- :func:`render` — draw a list of :class:`GLDraw` in order and read back.
- :func:`render_in_subprocess` — the same in a fresh process with ``GALLIUM_DRIVER`` set
  (the driver is chosen when the first context is created, so a second driver such as
  softpipe needs its own process). Run as ``python glharness.py IN.pkl OUT.pkl``
  (a pickled list of scenes as plain dicts; out: the images and ``GL_RENDERER``).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

Array = np.ndarray

INTERPOLATIONS = ("smooth", "noperspective", "flat")
PRIMITIVES = ("triangles", "lines", "points")


class GLUnavailable(RuntimeError):
    """No OpenGL context could be created here (the reason is the message)."""


@dataclass
class GLDraw:
    """One draw call: clip-space positions (N×4) and colours (N×4), consecutive vertices."""

    positions: Array
    colors: Array
    primitive: str = "triangles"
    interpolation: str = "smooth"
    point_size: float = 1.0
    #: write ``gl_PointSize`` from the vertex shader (``GL_PROGRAM_POINT_SIZE``) instead of
    #: setting ``glPointSize``
    program_point_size: bool = False
    line_width: float = 1.0


@dataclass
class GLScene:
    width: int
    height: int
    draws: list[GLDraw]
    additive: bool = False
    clear: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    depth_test: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


_CTX: Any = None
_CTX_ERROR: str | None = None
_PROGRAMS: dict[str, Any] = {}
_FBOS: dict[tuple[int, int, bool], Any] = {}

_VS = """
#version 330 core
in vec4 in_pos;
in vec4 in_color;
uniform float u_point_size;
{q} out vec4 v_color;
void main() {{
    gl_Position = in_pos;
    gl_PointSize = u_point_size;
    v_color = in_color;
}}
"""

_FS = """
#version 330 core
{q} in vec4 v_color;
out vec4 f_color;
void main() {{
    f_color = v_color;
}}
"""


def context() -> Any:
    """The process's standalone EGL context (created once); :class:`GLUnavailable` if none."""
    global _CTX, _CTX_ERROR
    if _CTX is not None:
        return _CTX
    if _CTX_ERROR is not None:
        raise GLUnavailable(_CTX_ERROR)
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - moderngl is a dev dependency
        _CTX_ERROR = f"moderngl is not installed ({exc})"
        raise GLUnavailable(_CTX_ERROR) from None
    try:
        _CTX = moderngl.create_context(standalone=True, backend="egl", require=330)
    except Exception as exc:
        _CTX_ERROR = f"no EGL OpenGL 3.3 context: {type(exc).__name__}: {exc}"
        raise GLUnavailable(_CTX_ERROR) from None
    return _CTX


def renderer() -> str:
    """``GL_RENDERER`` of the context, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits)``."""
    return str(context().info["GL_RENDERER"])


def _program(interpolation: str) -> Any:
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation {interpolation!r} not in {INTERPOLATIONS}")
    if interpolation not in _PROGRAMS:
        ctx = context()
        _PROGRAMS[interpolation] = ctx.program(vertex_shader=_VS.format(q=interpolation),
                                               fragment_shader=_FS.format(q=interpolation))
    return _PROGRAMS[interpolation]


def line_width_applied(width: float) -> float:
    """Set ``glLineWidth(width)`` and read ``GL_LINE_WIDTH`` back (what the context kept)."""
    ctx = context()
    ctx.line_width = width
    got = float(ctx.line_width)
    ctx.line_width = 1.0
    ctx.error  # noqa: B018 - clears a GL_INVALID_VALUE a core context may raise
    return got


def _framebuffer(width: int, height: int, depth: bool) -> Any:
    """An RGBA32F framebuffer (plus a 24-bit depth renderbuffer when ``depth``), no
    multisampling; cached per size (releasing a bound framebuffer upsets later ones)."""
    key = (width, height, depth)
    if key not in _FBOS:
        ctx = context()
        color = ctx.texture((width, height), 4, dtype="f4", samples=0)
        ds = ctx.depth_renderbuffer((width, height), samples=0) if depth else None
        _FBOS[key] = ctx.framebuffer(color_attachments=[color], depth_attachment=ds)
    return _FBOS[key]


def render(scene: GLScene) -> Array:
    """Draw ``scene`` and return its H×W×4 float32 colour, row 0 at the top."""
    import moderngl

    ctx = context()
    w, h = scene.width, scene.height
    fbo = _framebuffer(w, h, scene.depth_test)
    vbos: list[Any] = []
    try:
        fbo.use()
        ctx.viewport = (0, 0, w, h)
        ctx.scissor = None
        fbo.clear(*scene.clear, depth=1.0)
        flags = 0
        if scene.additive:
            flags |= moderngl.BLEND
            ctx.blend_func = (moderngl.ONE, moderngl.ONE)
            ctx.blend_equation = moderngl.FUNC_ADD
        if scene.depth_test:
            flags |= moderngl.DEPTH_TEST
            ctx.depth_func = "<"
        ctx.provoking_vertex = moderngl.LAST_VERTEX_CONVENTION
        for d in scene.draws:
            if d.primitive not in PRIMITIVES:
                raise ValueError(f"primitive {d.primitive!r} not in {PRIMITIVES}")
            ctx.enable_only(flags | (moderngl.PROGRAM_POINT_SIZE if d.program_point_size
                                     else 0))
            ctx.point_size = d.point_size
            ctx.line_width = d.line_width
            prog = _program(d.interpolation)
            if "u_point_size" in prog:
                prog["u_point_size"].value = d.point_size
            data = np.concatenate([np.asarray(d.positions, dtype="f4").reshape(-1, 4),
                                   np.asarray(d.colors, dtype="f4").reshape(-1, 4)], axis=1)
            if len(data) == 0:
                continue
            vbo = ctx.buffer(np.ascontiguousarray(data, dtype="f4").tobytes())
            vbos.append(vbo)
            vao = ctx.vertex_array(prog, [(vbo, "4f 4f", "in_pos", "in_color")])
            mode = {"triangles": moderngl.TRIANGLES, "lines": moderngl.LINES,
                    "points": moderngl.POINTS}[d.primitive]
            vao.render(mode)
            vao.release()
        ctx.finish()
        raw = fbo.read(components=4, dtype="f4")
        err = ctx.error
        if err != "GL_NO_ERROR":
            raise RuntimeError(f"OpenGL error after drawing: {err}")
        image = np.frombuffer(raw, dtype=np.float32).reshape(h, w, 4)
        return image[::-1].copy()  # bottom-up rows → row 0 at the top
    finally:
        for vbo in vbos:
            vbo.release()
        ctx.line_width = 1.0
        ctx.point_size = 1.0


def render_in_subprocess(scenes: list[GLScene], driver: str, timeout: float = 120.0
                         ) -> tuple[list[Array], str]:
    """Render ``scenes`` in a fresh Python process with ``GALLIUM_DRIVER=driver``.

    Returns the images and that process's ``GL_RENDERER``; :class:`GLUnavailable` when the
    process could not create a context.
    """
    with tempfile.TemporaryDirectory(prefix="glharness-") as tmp:
        src, dst = Path(tmp) / "in.pkl", Path(tmp) / "out.pkl"
        src.write_bytes(pickle.dumps([asdict(s) for s in scenes]))
        env = dict(os.environ, GALLIUM_DRIVER=driver, LIBGL_ALWAYS_SOFTWARE="1")
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), str(src),
                               str(dst)], env=env, capture_output=True, text=True,
                              timeout=timeout, check=False)
        if proc.returncode == 3:
            raise GLUnavailable(proc.stderr.strip().splitlines()[-1])
        if proc.returncode != 0:
            raise RuntimeError(f"GL subprocess ({driver}) failed:\n{proc.stderr}")
        result = pickle.loads(dst.read_bytes())
        return result["images"], result["renderer"]


def _main(argv: list[str]) -> int:
    scenes = [GLScene(**{**s, "draws": [GLDraw(**d) for d in s["draws"]]})
              for s in pickle.loads(Path(argv[0]).read_bytes())]
    try:
        name = renderer()
    except GLUnavailable as exc:
        print(str(exc), file=sys.stderr)
        return 3
    images = [render(s) for s in scenes]
    Path(argv[1]).write_bytes(pickle.dumps({"images": images, "renderer": name}))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
