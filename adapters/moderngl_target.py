"""The ``moderngl`` target: raw GLSL 330 on a core-profile OpenGL context (moderngl, EGL).

One standalone EGL context per adapter, kept for the whole run. Each case is drawn from
the resolved scene (:func:`renderconf.model.scene.resolve`) with the GL state set exactly as the
case says — cull face and front face, depth function and mask, stencil function,
operations and masks, blend equations and factors (separate alpha), colour mask, viewport,
``glDepthRange``, point size, line width — into a framebuffer without multisampling, and read
back with ``glReadPixels`` (colour, depth as float, stencil).

Shading is the target's own GLSL (``adapters/glsl/``, the course lighting in
``lighting.glsl``, shared with the ``pyrender`` target): every lighting model of the
reference (``reference_impl/shade.py``) per vertex (vertex shader) or per fragment
(fragment shader), lights as uniform arrays
(:func:`renderconf.adapters.gl.lighting_uniforms`), the HDR divisor of ``max-normalize``
the scene's :attr:`~renderconf.model.scene.Scene.hdr_max` (a constant of the case, not
shading). Two-sided lighting picks the side by ``gl_FrontFacing`` (per vertex: both colours
computed at the vertex, one picked per fragment); ``u_normalize`` switches GL_NORMALIZE;
CIE XYZ vertex colours are converted to linear sRGB before upload
(:func:`renderconf.adapters.gl.vertex_colors`). With ``shaders=[vert, frag]`` a student's own
pair replaces it (docs/shaders.md).

Storage, chosen per case so that the result is exact (docs/targets/moderngl.md):

- ``float32`` output: an RGBA32F colour buffer. For ``linear`` encoding values are written as
  they are. For ``srgb``/``gamma`` the buffer holds linear light while draws blend in linear
  light and encoded values while they blend in encoded space; a full-screen pass re-encodes
  it between the two (there is no float sRGB format) and at the end;
- ``unorm8`` output: RGBA8, or SRGB8_ALPHA8 with ``GL_FRAMEBUFFER_SRGB`` for ``srgb`` (GL
  encodes, and blends in linear light; disabled for draws that blend in encoded space).
  ``gamma`` with blending in linear light has no exact GL form: not supported.

Depth and stencil: DEPTH32F_STENCIL8, or what the case's depth_format asks for
(:data:`renderconf.adapters.gl.DEPTH_STORAGE`). moderngl lacks stencil state, separate
blend factors and glDepthRange, so those (and the framebuffer) go through PyOpenGL on the
same, current context (:mod:`renderconf.adapters.gl`, shared with ``gl-fixed-function``).
The frame's ``encoding`` is what the buffer holds at the end.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.adapters import gl as glcore
from renderconf.adapters.gl import (
    ENCODINGS,
    MAX_LIGHTS,
    MODELS,
    glsl_source,
    lighting_uniforms,
)
from renderconf.adapters.output import encode
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case, Output
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import Draw, Scene, resolve

Array = np.ndarray


class ShaderError(RuntimeError):
    """A shader that does not compile or link; the message holds the driver's log."""


def scene_uniforms(scene: Scene, draw: Draw) -> dict[str, Any]:
    """Every uniform of the shader interface for one draw (docs/shaders.md): the transforms
    (``u_mvp`` the product ``P·V·M`` in double precision, the normal matrix
    ``(M₃ₓ₃⁻¹)ᵀ``), the point size and :func:`~renderconf.adapters.gl.lighting_uniforms`."""
    mvp = scene.projection @ scene.view @ draw.model
    return {
        "u_model": draw.model, "u_view": scene.view, "u_projection": scene.projection,
        "u_mvp": mvp, "u_normal_matrix": np.eye(3) if draw.normals is None else
        np.linalg.inv(draw.model[:3, :3]).T,
        "u_point_size": float(draw.state.point_size),
        **lighting_uniforms(scene, draw),
    }


def set_uniforms(program: Any, values: dict[str, Any]) -> None:
    """Write the uniforms the program has (a compiler drops the ones it does not use)."""
    for name, value in values.items():
        if name not in program:
            continue
        uniform = program[name]
        if isinstance(value, np.ndarray):  # matrices: GLSL is column-major
            uniform.write(np.ascontiguousarray(value.T, dtype="f4").tobytes())
            continue
        length = getattr(uniform, "array_length", 1)
        if isinstance(value, list) and length < len(value):
            value = value[:length]  # an array the compiler shortened
        uniform.value = value


#: the uniform a student's pair must read for a case that needs what it switches
STUDENT_SWITCHES = (("two_sided", True, "u_two_sided"), ("normalize", False, "u_normalize"))


def _check_student(program: Any, shading: Any) -> None:
    """NotSupported when the case needs two-sided lighting or unnormalised normals and the
    student's program does not read the uniform that says so (``u_two_sided``,
    ``u_normalize``; docs/shaders.md): a pair written before them shades every polygon
    one-sided with unit normals, and is graded on the cases that need nothing more."""
    from renderconf.adapters import NotSupported

    for key, needs, uniform in STUDENT_SWITCHES:
        if getattr(shading, key) == needs and uniform not in program:
            raise NotSupported(f"[shading] {key} = {str(needs).lower()}: the student's "
                               f"shaders do not read {uniform} (docs/shaders.md)")


@dataclass(frozen=True)
class _ProgramKey:
    model: int  # 0 unlit
    lit_vertex: bool
    lit_fragment: bool
    interpolation: str
    encode_out: bool


def builtin_sources(key: _ProgramKey) -> tuple[str, str]:
    """The built-in GLSL 330 pair for ``key``: the defines, the course lighting
    (``lighting.glsl``), then ``builtin.vert`` / ``builtin.frag``."""
    color_q = key.interpolation
    attr_q = "noperspective" if key.interpolation == "noperspective" else "smooth"
    head = ["#version 330 core", f"#define COLOR_Q {color_q}", f"#define ATTR_Q {attr_q}",
            f"#define LIT_VERTEX {int(key.lit_vertex)}",
            f"#define LIT_FRAGMENT {int(key.lit_fragment)}",
            f"#define ENCODE_OUT {int(key.encode_out)}"]
    if key.model:
        head.append(f"#define MODEL {key.model}")
    common = "\n".join(head) + "\n" + glsl_source("lighting.glsl") + "\n"
    return common + glsl_source("builtin.vert"), common + glsl_source("builtin.frag")


def converter_sources(to_encoded: bool) -> tuple[str, str]:
    """The GLSL 330 pair of the full-screen re-encoding pass (``DIRECTION`` 1: linear →
    encoded, 0: encoded → linear)."""
    head = f"#version 330 core\n#define DIRECTION {int(to_encoded)}\n"
    return ("#version 330 core\n" + glsl_source("convert.vert"),
            head + glsl_source("lighting.glsl") + glsl_source("convert.frag"))


def program_key(scene: Scene, draw: Draw, encode_out: bool) -> _ProgramKey:
    """The built-in program a draw needs: its lighting model, where it is lit (per vertex
    only for triangles: lines and points are lit per fragment), the interpolation, and
    whether the fragments are written encoded."""
    sh = scene.shading
    lit = sh.model != "unlit"
    tri = draw.primitive == "triangles"
    return _ProgramKey(MODELS.get(sh.model, 0), lit and sh.frequency == "per-vertex" and tri,
                       lit and (sh.frequency == "per-fragment" or not tri),
                       sh.interpolation, encode_out)


def plan(case: Case, scene: Scene, student: bool) -> tuple[str, list[str]]:
    """The colour storage (:func:`~renderconf.adapters.gl.color_storage`) and, per draw,
    the space its fragments are written in (``linear`` or ``encoded``); NotSupported
    for what GL cannot do exactly (``student``: a student's shader writes linear light)."""
    from renderconf.adapters import NotSupported

    out = case.output
    enc = out.encoding
    storage = glcore.color_storage(case)
    spaces = []
    current = "linear"
    for d in scene.draws:
        b = d.state.blend
        space = (b.space if b.enabled and enc != "linear" else current)
        if enc == "linear":
            space = "linear"
        elif out.format == "unorm8" and enc == "gamma":
            if b.enabled and b.space == "linear":
                raise NotSupported("blending in linear light on a gamma-encoded 8-bit "
                                   "buffer: GL has no gamma framebuffer (only sRGB), and "
                                   "blending the stored 8-bit codes is not the same")
            space = "encoded"
        elif out.format == "unorm8" and not b.enabled:
            space = "linear"  # an sRGB framebuffer encodes
        if space == "encoded" and student and enc != "linear":
            raise NotSupported("blending in encoded space needs the fragment shader to "
                               "encode its output; a student's shader writes linear light")
        spaces.append(space)
        current = space
    return storage, spaces


def student_pair(shaders: Sequence[str | os.PathLike[str]] | None) -> list[Path] | None:
    """A student's ``[vertex, fragment]`` pair as paths (None: the built-in shaders);
    ValueError for anything but two."""
    if shaders is not None and len(shaders) != 2:
        raise ValueError(f"shaders: expected [vertex, fragment], got {list(shaders)!r}")
    return None if shaders is None else [Path(s) for s in shaders]


def student_refusals(models: Sequence[str]) -> dict[str, str]:
    """Feature → reason for what a student's pair is not graded on: the lighting models
    other than ``models``, and unlit cases."""
    reasons = {m: f"the student's shaders are graded as {'/'.join(models)}"
               for m in set(MODELS) - set(models)}
    reasons["unlit"] = "the student's shaders are graded on lighting"
    return reasons


class ModernGLAdapter:
    """moderngl + EGL, core profile, GLSL 330 (see the module docstring)."""

    name = "moderngl"

    def __init__(self, shaders: Sequence[str | os.PathLike[str]] | None = None,
                 models: Sequence[str] = ("phong",)) -> None:
        self.shaders = student_pair(shaders)
        self.student_models = tuple(models)
        self._ctx: Any = None
        self._gl: Any = None
        self._error: str | None = None
        self._programs: dict[Any, Any] = {}
        self._targets: dict[tuple[int, int, str, str], glcore.Framebuffers] = {}
        self._subpixel_bits = 8

    # --- context ------------------------------------------------------------------------

    def _context(self) -> Any:
        if self._ctx is not None:
            return self._ctx
        if self._error is not None:
            raise RuntimeError(self._error)
        try:
            import moderngl

            self._ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
            self._gl = glcore.gl_module()
            self._subpixel_bits = int(self._gl.glGetIntegerv(self._gl.GL_SUBPIXEL_BITS))
        except Exception as exc:
            self._error = f"no EGL OpenGL 3.3 context: {type(exc).__name__}: {exc}"
            raise RuntimeError(self._error) from None
        return self._ctx

    def available(self) -> tuple[bool, str]:
        try:
            ctx = self._context()
        except (RuntimeError, ImportError) as exc:
            return False, str(exc)
        if self.shaders is not None:  # a student's pair that does not build is said once
            try:
                self._student()
            except (ShaderError, OSError) as exc:
                return False, str(exc)
        return True, f"moderngl {self._moderngl_version()} on {ctx.info['GL_RENDERER']}"

    @staticmethod
    def _moderngl_version() -> str:
        import moderngl

        return str(moderngl.__version__)

    def info(self) -> dict[str, str]:
        ctx = self._context()
        gl = self._gl
        out = {
            "GL_VENDOR": str(ctx.info["GL_VENDOR"]),
            "GL_RENDERER": str(ctx.info["GL_RENDERER"]),
            "GL_VERSION": str(ctx.info["GL_VERSION"]),
            "GL_SHADING_LANGUAGE_VERSION":
                gl.glGetString(gl.GL_SHADING_LANGUAGE_VERSION).decode(),
            "GL_SUBPIXEL_BITS": str(self._subpixel_bits),
            "moderngl": self._moderngl_version(),
        }
        if self.shaders is not None:
            out["shaders"] = ", ".join(str(s) for s in self.shaders)
        return out

    @property
    def capabilities(self) -> Capabilities:
        reasons = {} if self.shaders is None else student_refusals(self.student_models)
        features = set(FEATURES) - set(reasons)
        return Capabilities(features=frozenset(features),
                            precision=Precision(self._subpixel_bits), output="float32",
                            reasons=reasons)

    def close(self) -> None:
        if self._ctx is not None:
            for t in self._targets.values():
                t.delete(self._gl)
            self._targets.clear()
            self._ctx.release()
            self._ctx = None

    # --- programs -----------------------------------------------------------------------

    def _compile(self, key: Any, vertex: str, fragment: str) -> Any:
        if key in self._programs:
            program = self._programs[key]
            if isinstance(program, ShaderError):
                raise program
            return program
        try:
            program = self._context().program(vertex_shader=vertex, fragment_shader=fragment)
        except Exception as exc:  # moderngl.Error carries the driver's log
            err = ShaderError(f"the shaders do not compile or link:\n{exc}")
            self._programs[key] = err
            raise err from None
        self._programs[key] = program
        return program

    def _builtin(self, key: _ProgramKey) -> Any:
        return self._compile(key, *builtin_sources(key))

    def _student(self) -> Any:
        assert self.shaders is not None
        vert, frag = (p.read_text() for p in self.shaders)
        return self._compile(("student", *self.shaders), vert, frag)

    def _converter(self, to_encoded: bool) -> Any:
        return self._compile(("convert", to_encoded), *converter_sources(to_encoded))

    # --- framebuffers -------------------------------------------------------------------

    def _target(self, width: int, height: int, storage: str, case: Case
                ) -> glcore.Framebuffers:
        """Two colour textures (ping-pong for re-encoding) sharing one depth (and stencil)
        renderbuffer of the case's depth format (:func:`~renderconf.adapters.gl.depth_storage`),
        each in a framebuffer of its own; cached per size, storage and depth format."""
        gl = self._gl
        depth_format, depth_internal, attachment = glcore.depth_storage(gl, case)
        key = (width, height, storage, depth_format)
        if key not in self._targets:
            self._targets[key] = glcore.make_framebuffers(gl, width, height, storage,
                                                          depth_internal, attachment, count=2)
        return self._targets[key]

    # --- rendering ----------------------------------------------------------------------

    def _plan(self, case: Case, scene: Scene) -> tuple[str, list[str]]:
        return plan(case, scene, student=self.shaders is not None)

    def render(self, case: Case) -> Frame:
        from renderconf.adapters import NotSupported

        t0 = time.perf_counter()
        ctx = self._context()
        gl = self._gl
        scene = resolve(case)
        out = case.output
        if len(scene.lights) > MAX_LIGHTS:
            raise NotSupported(f"{len(scene.lights)} lights; the shaders have {MAX_LIGHTS}")
        storage, spaces = self._plan(case, scene)
        t = self._target(out.width, out.height, storage, case)
        gl.glGetError()  # start clean
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, t.fbos[0])
        glcore.reset_state(gl, ("GL_DEPTH_CLAMP", "GL_POLYGON_OFFSET_FILL"))
        gl.glViewport(0, 0, out.width, out.height)
        current, space = self._draw_all(scene, storage, spaces, t)
        gl.glDisable(gl.GL_FRAMEBUFFER_SRGB)
        color, depth, stencil = glcore.read_framebuffer(gl, t.fbos[current], out.width,
                                                        out.height, storage)
        glcore.check_error(gl, case)
        # what the buffer holds: an sRGB framebuffer stores sRGB, the others what was written
        produced = ("srgb" if storage == "srgb8"
                    else out.encoding if space == "encoded" else "linear")
        return Frame(color=color, encoding=produced, depth=depth, stencil=stencil,
                     meta={"renderer": str(ctx.info["GL_RENDERER"]),
                           "storage": storage, "seconds": time.perf_counter() - t0})

    def _draw_all(self, scene: Scene, storage: str, spaces: list[str],
                  t: glcore.Framebuffers) -> tuple[int, str]:
        """Clear and draw; returns the texture that holds the result and the space of its
        values (``linear`` or ``encoded``). Float storage holds linear light until a draw
        needs encoded values (a full-screen pass converts, and at the end); 8-bit storage
        holds what the output stores (sRGB: GL encodes, the clear colour too)."""
        gl = self._gl
        out = scene.case.output
        W, H = out.width, out.height
        clear = tuple(out.clear_color)
        float_encoded = storage == "float" and out.encoding != "linear"
        space = "linear"
        current = 0
        if storage == "unorm8" and out.encoding == "gamma":
            clear = tuple(float(c) for c in encode(clear, "gamma", out.gamma))
            space = "encoded"
        if storage == "srgb8":
            gl.glEnable(gl.GL_FRAMEBUFFER_SRGB)
        glcore.clear(gl, scene.case, clear)
        for draw, want in zip(scene.draws, spaces, strict=True):
            if float_encoded and want != space:
                current = self._convert(t, current, W, H, want == "encoded", out)
                space = want
            if storage == "srgb8":
                (gl.glEnable if want == "linear" else gl.glDisable)(gl.GL_FRAMEBUFFER_SRGB)
            self._draw(scene, draw, encode_out=want == "encoded")
        if float_encoded and space == "linear":
            current = self._convert(t, current, W, H, True, out)
            space = "encoded"
        return current, space

    def _convert(self, t: glcore.Framebuffers, current: int, W: int, H: int,
                 to_encoded: bool, out: Output) -> int:
        """Re-encode the colour buffer into the other texture; returns the new current one."""
        gl = self._gl
        prog = self._converter(to_encoded)
        set_uniforms(prog, {"u_encoding": ENCODINGS[out.encoding], "u_gamma": float(out.gamma),
                            "u_source": 0})
        other = 1 - current
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, t.fbos[other])
        for cap in (gl.GL_DEPTH_TEST, gl.GL_STENCIL_TEST, gl.GL_BLEND, gl.GL_CULL_FACE):
            gl.glDisable(cap)
        gl.glColorMask(True, True, True, True)
        gl.glViewport(0, 0, W, H)
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindTexture(gl.GL_TEXTURE_2D, t.textures[current])
        vao = self._ctx.vertex_array(prog, [])
        vao.render(mode=self._ctx.TRIANGLES, vertices=3)
        vao.release()
        gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
        return other

    def _draw(self, scene: Scene, draw: Draw, encode_out: bool) -> None:
        import moderngl

        ctx = self._ctx
        if self.shaders is not None:
            prog = self._student()
            _check_student(prog, scene.shading)
        else:
            prog = self._builtin(program_key(scene, draw, encode_out))
        if len(draw.indices) == 0:
            return
        set_uniforms(prog, scene_uniforms(scene, draw))
        n = len(draw.positions)
        normals = draw.normals if draw.normals is not None else np.zeros((n, 3))
        attributes = {"in_position": (draw.positions, "4f"), "in_normal": (normals, "3f"),
                      "in_color": (glcore.vertex_colors(draw), "4f")}
        buffers = []
        content = []
        for name, (data, fmt) in attributes.items():
            if name not in prog:
                continue
            buf = ctx.buffer(np.ascontiguousarray(data, dtype="f4").tobytes())
            buffers.append(buf)
            content.append((buf, fmt, name))
        ibo = ctx.buffer(np.ascontiguousarray(draw.indices, dtype="i4").tobytes())
        buffers.append(ibo)
        vao = ctx.vertex_array(prog, content, index_buffer=ibo, index_element_size=4)
        try:
            self._apply_state(scene, draw)
            mode = {"triangles": moderngl.TRIANGLES, "lines": moderngl.LINES,
                    "points": moderngl.POINTS}[draw.primitive]
            vao.render(mode)
        finally:
            vao.release()
            for buf in buffers:
                buf.release()

    def _apply_state(self, scene: Scene, draw: Draw) -> None:
        """The draw's state (:func:`~renderconf.adapters.gl.apply_state`); the built-in
        shaders write ``gl_PointSize``, a student's get ``glPointSize``."""
        gl = self._gl
        glcore.apply_state(gl, draw.state, scene.width, scene.height)
        if self.shaders is None:
            gl.glEnable(gl.GL_PROGRAM_POINT_SIZE)
        else:
            gl.glDisable(gl.GL_PROGRAM_POINT_SIZE)
            gl.glPointSize(float(draw.state.point_size))
