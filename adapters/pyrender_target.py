"""pyrender on Mesa (llvmpipe) through EGL, OSMesa as the fallback: two targets.

``pyrender`` — real pyrender rendering (``pyrender.Scene``, a ``Mesh`` of ``Primitive``s, a
camera, ``OffscreenRenderer``) with the course's shading (unlit, Phong, Blinn-Phong, GL
fixed function, Lambert; per vertex or per fragment; directional, point and spot lights with
attenuation and spot parameters) as GLSL given to pyrender's renderer through its program
cache: ``adapters/glsl/lighting.glsl``, the course lighting the ``moderngl`` target compiles
too, filled by the same uniform packer (:func:`renderconf.adapters.gl.lighting_uniforms`),
then ``pyrender.vert``/``pyrender.frag``. The main framebuffer set-up is replaced by a
single-sample one (MSAA off, ``adapters/gl.py``) with an RGBA32F colour buffer (an RGBA8
one for ``unorm8`` cases) read back with ``glReadPixels``;
depth is read back as window-space depth, exactly what the depth buffer holds, for any
projection (pyrender's own conversion assumes a perspective camera).

``pyrender-pbr`` — pyrender's own metallic-roughness shading, with the case's material and
lights converted as a pyrender user would; its model differs from the reference's, so its
frames say so (``meta["model"] = "pyrender-pbr"``) and its verdicts are informative. Its
output encoding and 8-bit quantisation are the shared output stage's
(``adapters/output.py``), declared emulated.

The two are two classes over one base (:class:`_PyrenderTarget`), each with its own
:class:`PyrenderContext` (the GL context, framebuffers and program cache).

How the case's data reaches pyrender (docs/targets/pyrender.md has the whole story):

- every draw is one ``Primitive`` of a single ``Mesh`` (pyrender draws a mesh's primitives
  in list order, meshes in an order of its own), its model matrix the primitive's instance
  pose (pyrender's ``inst_m``);
- the homogeneous ``w`` of each vertex rides in ``texcoord_0.x`` (our vertex shader builds
  ``vec4(position, w)``), a draw-order base in ``texcoord_0.y``, the point size and the
  "light per fragment" flag in ``texcoord_1``;
- the camera is a ``pyrender.Camera`` whose ``get_projection_matrix`` is the case's P;
- pyrender always enables the depth test (``GL_LESS``, writes on). Cases whose draws all
  have the depth test off are drawn with ``gl_FragDepth`` strictly decreasing in draw and
  primitive order, so every fragment passes: exactly "no depth test";
- blending is pyrender's: ``(ONE, ZERO)`` for opaque materials, ``(SRC_ALPHA,
  ONE_MINUS_SRC_ALPHA)`` for colour and alpha alike with ``alphaMode = "BLEND"``; culling
  is pyrender's: none for ``doubleSided`` materials, back faces (CCW front) otherwise.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import platform
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from renderconf import __version__
from renderconf.adapters import NotSupported, output
from renderconf.adapters import gl as glcore
from renderconf.adapters.gl import MAX_LIGHTS, MODELS, glsl_source, lighting_uniforms
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case, Light, Output
from renderconf.model.frame import Frame
from renderconf.model.scene import Draw, Scene, resolve

Array = np.ndarray

#: gl_FragDepth step between consecutive primitives when the depth test is off (a 24-bit
#: depth buffer keeps every step distinct; 2^22 − 1 primitives at most).
ORDER_STEP_LOG2 = 22
MAX_ORDERED_PRIMITIVES = 2**ORDER_STEP_LOG2 - 1
PYRENDER_BLEND = ("src_alpha", "one_minus_src_alpha")

# --------------------------------------------------------------------------------------
# Capabilities
# --------------------------------------------------------------------------------------

_COMMON = frozenset({
    "unlit", "unorm8-output", "alpha-output", "srgb-encoding", "gamma-encoding", "depth-test",
    "depth-readback",
    "cull-face", "lines", "points", "explicit-matrices", "perspective-camera",
    "orthographic-camera", "directional-light", "point-light", "spot-light-gl",
    "spot-light-mitsuba", "attenuation-klq", "multiple-lights", "per-fragment-lighting",
    "phong", "blinn-phong", "gl-fixed-function", "lambert", "xyz-colors",
})
COURSE_FEATURES = _COMMON | {
    "clip-space-input", "alpha-blend", "blend-encoded-space", "flat-interpolation",
    "noperspective-interpolation", "per-vertex-lighting", "hdr-max-normalize",
    "color-material", "two-sided-lighting", "unnormalized-normals",
}
PBR_FEATURES = (_COMMON | {"clip-space-input", "alpha-blend"}) - {"unlit"}

_BLEND_WHY = ("pyrender sets glBlendFunc itself: (ONE, ZERO) for opaque materials, "
              "(SRC_ALPHA, ONE_MINUS_SRC_ALPHA) for colour and alpha with alphaMode BLEND")
NOT_SUPPORTED: dict[str, str] = {
    "additive-blend": _BLEND_WHY,
    "blend-equations": "pyrender never calls glBlendEquation (always add)",
    "depth-functions": "pyrender's forward pass sets glDepthFunc(GL_LESS) for every draw",
    "depth-write-mask": "pyrender's forward pass sets glDepthMask(GL_TRUE) for every draw",
    "stencil": "pyrender's framebuffers have no stencil buffer and it has no stencil state",
    "front-face-cw": "pyrender never calls glFrontFace (CCW front faces only)",
    "wide-lines": "pyrender never calls glLineWidth (and core profiles allow width 1 only)",
    "viewport-offset": "pyrender's forward pass sets glViewport(0, 0, W, H)",
    "depth-range": "pyrender's forward pass sets glDepthRange(0, 1)",
    "color-mask": "pyrender has no colour write mask",
    "float-output": "no RGBA32F framebuffer could be made here: 8-bit readback only",
}
PBR_NOT_SUPPORTED: dict[str, str] = {
    **NOT_SUPPORTED,
    "clip-space-input": "pyrender's own vertex shader has no w (positions are vec3); "
                        "w = 1 only",
    "blend-encoded-space": "pyrender's shader ends in pow(1/2.2); blending is of those values",
    "flat-interpolation": "pyrender's own shaders interpolate smoothly",
    "noperspective-interpolation": "pyrender's own shaders interpolate smoothly",
    "per-vertex-lighting": "pyrender's own shading is per fragment",
    "hdr-max-normalize": "pyrender's own shader clamps; it has no HDR normalisation",
    "color-material": "pyrender multiplies vertex colours into every term; no glColorMaterial",
    "unlit": "the pyrender-pbr profile is pyrender's lit shading; unlit cases run on the "
             "pyrender target",
    "two-sided-lighting": "pyrender's own shader lights every fragment with the "
                          "interpolated normal and one material (no gl_FrontFacing, no back "
                          "material)",
    "unnormalized-normals": "pyrender's own shader always normalizes the normal",
}


# --------------------------------------------------------------------------------------
# Platform: EGL, else OSMesa; chosen before anything imports PyOpenGL
# --------------------------------------------------------------------------------------

def _egl_usable() -> bool:
    """Whether EGL has a device whose display initialises (as pyrender's EGL platform
    needs: ``eglQueryDevicesEXT`` + ``eglGetPlatformDisplayEXT``), probed with ctypes so
    that PyOpenGL is not imported yet."""
    try:
        egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
    except OSError:
        return False
    get = egl.eglGetProcAddress
    get.restype, get.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
    query_ptr, display_ptr = get(b"eglQueryDevicesEXT"), get(b"eglGetPlatformDisplayEXT")
    if not query_ptr or not display_ptr:
        return False
    query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                             ctypes.POINTER(ctypes.c_int))(query_ptr)
    devices, count = (ctypes.c_void_p * 8)(), ctypes.c_int(0)
    if not query(8, devices, ctypes.byref(count)) or count.value < 1:
        return False
    get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p,
                                   ctypes.c_void_p)(display_ptr)
    display = get_display(0x313F, devices[0], None)  # EGL_PLATFORM_DEVICE_EXT
    if not display:
        return False
    egl.eglInitialize.restype = ctypes.c_uint
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int),
                                  ctypes.POINTER(ctypes.c_int)]
    major, minor = ctypes.c_int(0), ctypes.c_int(0)
    return bool(egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)))


def _osmesa_present() -> bool:
    try:
        ctypes.CDLL(ctypes.util.find_library("OSMesa") or "libOSMesa.so.8")
    except OSError:
        return False
    return True


def select_platform() -> str:
    """``PYOPENGL_PLATFORM`` for this process: what the environment says, else ``egl`` when
    EGL works here, else ``osmesa`` when libOSMesa is installed (else ``egl``, which then
    fails with EGL's own message). Must run before PyOpenGL is imported."""
    chosen = os.environ.get("PYOPENGL_PLATFORM")
    if not chosen:
        chosen = "egl" if _egl_usable() or not _osmesa_present() else "osmesa"
        os.environ["PYOPENGL_PLATFORM"] = chosen
    return chosen


def import_pyrender() -> Any:
    """Import pyrender the way this target needs it: the platform chosen first, and
    ``np.infty`` (gone in NumPy 2, still used by pyrender 0.1.45's ``Mesh.bounds``)
    restored as an alias of ``np.inf`` when NumPy lacks it."""
    select_platform()
    if not hasattr(np, "infty"):
        np.infty = np.inf  # type: ignore[attr-defined]
    import pyrender

    return pyrender


# --------------------------------------------------------------------------------------
# The course's shading in GLSL: lighting.glsl (shared with moderngl) and pyrender.vert/.frag
# --------------------------------------------------------------------------------------

#: attribute locations as pyrender numbers them for a primitive with normals, both texture
#: coordinates and colours (every primitive here has all four)
LOCATIONS = {"NORMAL_LOC": 1, "TEXCOORD_0_LOC": 2, "TEXCOORD_1_LOC": 3, "COLOR_0_LOC": 4,
             "INST_M_LOC": 5}


@dataclass(frozen=True)
class Variant:
    """What a case's program is compiled for (HDR and encoding are uniforms)."""

    model: str
    per_vertex: bool
    interpolation: str
    depth_order: bool

    def source(self, stage: str) -> str:
        """``#version``, the defines, adapters/glsl/lighting.glsl, then the stage's body."""
        geom = "noperspective" if self.interpolation == "noperspective" else "smooth"
        defines: dict[str, Any] = {"PER_VERTEX": int(self.per_vertex),
                                   "DEPTH_ORDER": int(self.depth_order),
                                   "ORDER_STEP_LOG2": ORDER_STEP_LOG2, **LOCATIONS,
                                   "COLOR_INTERP": self.interpolation, "GEOM_INTERP": geom}
        if self.model in MODELS:
            defines["MODEL"] = MODELS[self.model]
        head = "#version 330 core\n" + "".join(f"#define {k} {v}\n" for k, v in
                                               defines.items())
        body = glsl_source("pyrender.vert" if stage == "vertex" else "pyrender.frag")
        return head + glsl_source("lighting.glsl") + "\n" + body


def set_uniforms(prog: Any, values: dict[str, Any]) -> None:
    """Write uniforms through pyrender's ``ShaderProgram.set_uniform`` (which skips the
    ones the program lacks): arrays element by element (``name[i]``), vectors as float
    arrays, matrices left to pyrender (it sets ``M``, ``V``, ``P`` itself)."""
    def put(name: str, value: Any) -> None:
        if isinstance(value, tuple):
            value = np.asarray(value, dtype=np.float64)
        prog.set_uniform(name, value)

    prog._bind()
    try:
        for name, value in values.items():
            if isinstance(value, list):
                for i, item in enumerate(value):
                    put(f"{name}[{i}]", item)
            elif not isinstance(value, np.ndarray):
                put(name, value)
    finally:
        prog._unbind()


# --------------------------------------------------------------------------------------
# CPU-side helpers (closed forms)
# --------------------------------------------------------------------------------------

def window_to_eye_distance(depth: Array, projection: Array,
                           depth_range: tuple[float, float] = (0.0, 1.0)) -> Array:
    """Window-space depth → distance in front of the camera (``−z_eye``), for any
    projection whose third and fourth rows are ``(0, 0, a, b)`` and ``(0, 0, c, d)``
    (perspective: ``c = −1, d = 0``; orthographic: ``c = 0, d = 1``).

    ``z_ndc = 2(z_win − n)/(f − n) − 1`` and ``z_ndc = (a·z_e + b)/(c·z_e + d)`` give
    ``z_e = (b − d·z_ndc)/(c·z_ndc − a)``. pyrender's own conversion is the perspective
    case only (``2·n·f / (f + n − z_ndc·(f − n))``), which is wrong for orthographic cameras.
    """
    n, f = depth_range
    z_ndc = 2.0 * (np.asarray(depth, dtype=np.float64) - n) / (f - n) - 1.0
    a, b = projection[2, 2], projection[2, 3]
    c, d = projection[3, 2], projection[3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return -((b - d * z_ndc) / (c * z_ndc - a))


def _near_far(projection: Array) -> tuple[float, float]:
    """(znear, zfar) for pyrender's camera object (used by nothing we read back)."""
    a, b, c = projection[2, 2], projection[2, 3], projection[3, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        if c != 0 and abs(a) != 1:  # perspective
            n, f = b / (a - 1), b / (a + 1)
        elif a != 0:  # orthographic
            n, f = (b + 1) / a, (b - 1) / a
        else:
            return 0.05, 100.0
    if np.isfinite(n) and np.isfinite(f) and 0 < n < f:
        return float(n), float(f)
    return 0.05, 100.0


def _blend_mode(draw: Draw, encoding: str, encodes_in_shader: bool) -> str:
    """pyrender's alphaMode for the draw, or NotSupported with the reason. Blending in
    encoded space works only where the target's shader writes encoded values
    (``encodes_in_shader``); in linear light with an encoded output it would need an sRGB
    framebuffer."""
    b = draw.state.blend
    if not b.enabled:
        return "OPAQUE"
    factors = (b.src, b.dst, b.src_alpha or b.src, b.dst_alpha or b.dst)
    if factors != PYRENDER_BLEND * 2 or {b.equation, b.equation_alpha or b.equation} != {"add"}:
        raise NotSupported(
            f"draw {draw.index}: blending ({b.src}, {b.dst}; alpha {factors[2]}, {factors[3]};"
            f" {b.equation}) is not what pyrender can do: {_BLEND_WHY}")
    if encoding != "linear" and (b.space == "linear" or not encodes_in_shader):
        raise NotSupported(f"draw {draw.index}: blending in linear light with a "
                           f"{encoding} output needs an sRGB framebuffer; pyrender has none")
    return "BLEND"


def _check_state(scene: Scene, encodes_in_shader: bool) -> bool:
    """Refuse what pyrender cannot express beyond the capability names; return whether
    the depth test is on (it must be the same for every draw)."""
    case = scene.case
    tests = {d.state.depth.test for d in scene.draws}
    if len(tests) > 1:
        raise NotSupported("the draws differ in depth test: pyrender applies one depth state "
                           "(test on, less, writes on) to every draw")
    depth_on = tests.pop()
    if "depth" in case.case.checks and not depth_on:
        raise NotSupported("a depth check without the depth test: pyrender always tests and "
                           "writes depth")
    for d in scene.draws:
        if d.state.cull not in ("none", "back"):
            raise NotSupported(f"draw {d.index}: cull {d.state.cull!r}: pyrender culls back "
                               "faces of single-sided materials, or nothing")
        _blend_mode(d, case.output.encoding, encodes_in_shader)
    if len(scene.lights) > MAX_LIGHTS and scene.shading.model != "unlit":
        raise NotSupported(f"{len(scene.lights)} lights: this target's shader has "
                           f"{MAX_LIGHTS} at most")
    if not depth_on and sum(len(d.indices) for d in scene.draws) > MAX_ORDERED_PRIMITIVES:
        raise NotSupported("too many primitives to order with gl_FragDepth (the depth test "
                           "is off, pyrender's is on)")
    if scene.shading.model != "unlit":
        mats = {(d.material, d.back) for d in scene.draws}
        if len(mats) > 1:
            raise NotSupported("lit draws with different materials: pyrender binds only its "
                               "own material factors per primitive")
    return depth_on


# --------------------------------------------------------------------------------------
# The context both targets draw on
# --------------------------------------------------------------------------------------

class PyrenderContext:
    """The process's pyrender objects: one OffscreenRenderer (one GL context), its
    renderer with the framebuffer set-up replaced (single-sample framebuffers of
    :func:`renderconf.adapters.gl.make_framebuffers`, read back by
    :func:`renderconf.adapters.gl.read_framebuffer`), and the course's program cache."""

    def __init__(self, width: int = 64, height: int = 64) -> None:
        pyrender = import_pyrender()
        from OpenGL import GL

        self.pyrender = pyrender
        self.GL = GL
        self.platform = os.environ.get("PYOPENGL_PLATFORM", "")
        self.offscreen = pyrender.OffscreenRenderer(width, height)
        self.offscreen._platform.make_current()
        self.strings = {
            "GL_VENDOR": self._string(GL.GL_VENDOR),
            "GL_RENDERER": self._string(GL.GL_RENDERER),
            "GL_VERSION": self._string(GL.GL_VERSION),
        }
        renderer = self.offscreen._renderer
        self.renderer = renderer
        self.default_cache = renderer._program_cache
        self.course_cache = _CourseProgramCache(pyrender)
        self.fbos: dict[tuple[int, int, str], glcore.Framebuffers] = {}
        self.target: glcore.Framebuffers | None = None
        self.target_storage = "float"
        self.float_ok = self._probe_float()
        _install_framebuffer(self)

    def _string(self, name: int) -> str:
        raw = self.GL.glGetString(name)
        return raw.decode() if isinstance(raw, bytes) else str(raw)

    def framebuffer(self, width: int, height: int, storage: str) -> glcore.Framebuffers:
        """A single-sample framebuffer (colour ``storage``, DEPTH_COMPONENT24), cached."""
        GL = self.GL
        key = (width, height, storage)
        if key not in self.fbos:
            self.fbos[key] = glcore.make_framebuffers(GL, width, height, storage,
                                                      GL.GL_DEPTH_COMPONENT24,
                                                      GL.GL_DEPTH_ATTACHMENT)
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        return self.fbos[key]

    def _probe_float(self) -> bool:
        try:
            self.framebuffer(4, 4, "float")
        except Exception:
            return False
        return True

    def read(self, width: int, height: int) -> tuple[Array, Array]:
        """Colour (RGBA float32) and window-space depth of the current target, row 0 at
        the top (an RGBA8 buffer read as its bytes,
        :func:`renderconf.adapters.gl.unorm8_to_float`)."""
        assert self.target is not None
        color, depth, _ = glcore.read_framebuffer(self.GL, self.target.fbos[0], width, height,
                                                  self.target_storage, stencil=False)
        self.GL.glBindFramebuffer(self.GL.GL_READ_FRAMEBUFFER, 0)
        return color, depth

    def bind_target(self, out: Output) -> bool:
        """Make the case's framebuffer the renderer's; returns whether it is 8-bit."""
        unorm8 = out.format == "unorm8" or not self.float_ok
        self.offscreen._platform.make_current()
        self.target_storage = "unorm8" if unorm8 else "float"
        self.target = self.framebuffer(out.width, out.height, self.target_storage)
        self.offscreen.viewport_width, self.offscreen.viewport_height = out.width, out.height
        return unorm8

    def draw(self, pr_scene: Any, flags: int, out: Output) -> tuple[Array, Array]:
        """pyrender's render of ``pr_scene`` into the bound target: colour and depth."""
        GL = self.GL
        # pyrender clears with glClear but never sets the clear depth: set it here
        GL.glClearDepth(out.clear_depth)
        try:
            if self.offscreen._platform.supports_framebuffers():
                color, depth = self.offscreen.render(pr_scene, flags=flags)
            else:  # OSMesa: pyrender would read its default framebuffer, 8-bit; ours it is
                r = self.renderer
                r.viewport_width, r.viewport_height = out.width, out.height
                color, depth = r.render(pr_scene,
                                        flags | int(self.pyrender.RenderFlags.OFFSCREEN))
        finally:
            self.offscreen._platform.make_current()
            GL.glClearDepth(1.0)
        err = GL.glGetError()
        if err != GL.GL_NO_ERROR:
            raise RuntimeError(f"OpenGL error {err:#x} after pyrender's render")
        return color, depth

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.offscreen._platform.make_current()
            for t in self.fbos.values():
                t.delete(self.GL)
            self.fbos.clear()
            self.renderer._program_cache = self.default_cache
            self.course_cache.clear()
            self.offscreen.delete()


def _install_framebuffer(gl: PyrenderContext) -> None:
    """Replace the renderer's main framebuffer set-up (4× MSAA RGBA8 + a blit, 8-bit
    readback) by the current single-sample target and our own float readback."""
    r = gl.renderer

    def configure() -> None:
        assert gl.target is not None
        r._main_fb = r._main_fb_ms = gl.target.fbos[0]
        r._main_fb_dims = (r.viewport_width, r.viewport_height)

    def delete() -> None:  # the framebuffers are ours (gl.fbos), released in close()
        r._main_fb = r._main_fb_ms = None
        r._main_fb_dims = (None, None)

    def read(scene: Any, flags: int) -> tuple[Array, Array]:
        return gl.read(r.viewport_width, r.viewport_height)

    r._configure_main_framebuffer = configure
    r._delete_main_framebuffer = delete
    r._read_main_framebuffer = read


class _CourseProgramCache:
    """Stands in for pyrender's ``ShaderProgramCache``: whatever program pyrender asks for
    in the forward pass, it gets the course's program compiled for the current case."""

    def __init__(self, pyrender: Any) -> None:
        base = pyrender.shader_program.ShaderProgram

        class CourseProgram(base):  # type: ignore[misc, valid-type]
            def __init__(self, variant: Variant) -> None:
                super().__init__(vertex_shader="vertex", fragment_shader="fragment")
                self.variant = variant

            def _load(self, shader_filename: str) -> str:
                return self.variant.source(shader_filename)

        self._cls = CourseProgram
        self._programs: dict[Variant, Any] = {}
        self.current: Variant | None = None

    def program(self, variant: Variant) -> Any:
        prog = self._programs.get(variant)
        if prog is None:
            prog = self._programs[variant] = self._cls(variant)
        if not prog._in_context():
            prog._add_to_context()
        return prog

    def get_program(self, vertex_shader: str, fragment_shader: str,
                    geometry_shader: str | None = None,
                    defines: dict[str, Any] | None = None) -> Any:
        assert self.current is not None
        return self.program(self.current)

    def clear(self) -> None:
        for prog in self._programs.values():
            prog.delete()
        self._programs.clear()


class _MatrixCamera:
    """Factory for a ``pyrender.Camera`` whose projection is exactly the case's P."""

    _cls: Any = None

    @classmethod
    def make(cls, pyrender: Any, projection: Array) -> Any:
        if cls._cls is None:
            class MatrixCamera(pyrender.camera.Camera):  # type: ignore[misc, name-defined]
                def __init__(self, projection: Array, znear: float, zfar: float) -> None:
                    super().__init__(znear=znear, zfar=zfar, name="renderconf")
                    self.projection = np.array(projection, dtype=np.float64)

                def get_projection_matrix(self, width: int | None = None,
                                          height: int | None = None) -> Array:
                    return self.projection

            cls._cls = MatrixCamera
        n, f = _near_far(projection)
        return cls._cls(projection, n, f)


class _PyrenderTarget:
    """What both pyrender targets share: the context (:class:`PyrenderContext`), created
    on first use, the capability declaration from the class's tables, the render loop
    (framebuffer, pyrender's render, readback) and the metadata. A subclass builds the
    pyrender scene (:meth:`_scene`) and may finish the colours (:meth:`_finish`)."""

    name = ""
    #: a short description for ``info``, and the model its frames are said to show
    renderer_name = ""
    model = ""
    features: frozenset[str] = frozenset()
    not_supported: ClassVar[dict[str, str]] = {}
    #: whether the target's shader writes the output encoding itself (the course's does;
    #: blending in encoded space needs it)
    encodes_in_shader = True
    judged_as: str | None = None
    informative = False
    #: steps of the output stage it runs in Python (:func:`renderconf.adapters.output.emulated`)
    emulated: frozenset[str] = frozenset()
    note: str | None = None

    def __init__(self) -> None:
        self._gl: PyrenderContext | None = None
        self._error: str | None = None
        self._caps: Capabilities | None = None

    # -- set-up -------------------------------------------------------------------------
    def _ensure(self) -> PyrenderContext:
        if self._gl is None:
            if self._error is not None:
                raise RuntimeError(self._error)
            try:
                self._gl = PyrenderContext()
            except Exception as exc:
                plat = os.environ.get("PYOPENGL_PLATFORM", "?")
                self._error = (f"pyrender could not render here (PYOPENGL_PLATFORM={plat}): "
                               f"{type(exc).__name__}: {exc}")
                hint = "osmesa" if plat == "egl" else "egl"
                self._error += f"; try PYOPENGL_PLATFORM={hint}"
                raise RuntimeError(self._error) from None
        return self._gl

    @property
    def capabilities(self) -> Capabilities:
        if self._caps is None:
            float_ok = True
            with contextlib.suppress(Exception):
                float_ok = self._ensure().float_ok
            features = set(self.features)
            reasons = dict(self.not_supported)
            if float_ok:
                features.add("float-output")
                reasons.pop("float-output")
            self._caps = Capabilities(features=frozenset(features),
                                      output="float32" if float_ok else "unorm8",
                                      reasons=reasons, judged_as=self.judged_as,
                                      informative=self.informative, emulated=self.emulated)
        return self._caps

    def available(self) -> tuple[bool, str]:
        try:
            import_pyrender()
        except Exception as exc:
            return False, (f"pyrender does not import: {type(exc).__name__}: {exc} "
                           "(pip install 'renderconf[pyrender]' then PyOpenGL==3.1.10)"
                           + glcore.pyopengl_advice())
        try:
            gl = self._ensure()
        except RuntimeError as exc:
            return False, str(exc) + glcore.pyopengl_advice()
        readback = "RGBA32F" if gl.float_ok else "RGBA8 only"
        return True, (f"pyrender {self._pyrender_version()} on {gl.strings['GL_RENDERER']} "
                      f"through {gl.platform}, {readback} readback")

    def _pyrender_version(self) -> str:
        from importlib.metadata import PackageNotFoundError, version

        for dist in ("pyrender", "pyrender2"):
            with contextlib.suppress(PackageNotFoundError):
                return version(dist)
        return "?"

    def info(self) -> dict[str, str]:
        gl = self._ensure()
        import OpenGL

        return {
            "renderer": f"pyrender ({self.renderer_name})",
            "model": self.model,
            "pyrender": self._pyrender_version(),
            "PyOpenGL": str(OpenGL.__version__),
            "platform": gl.platform,
            "GL_VENDOR": gl.strings["GL_VENDOR"],
            "GL_RENDERER": gl.strings["GL_RENDERER"],
            "GL_VERSION": gl.strings["GL_VERSION"],
            "readback": "RGBA32F" if gl.float_ok else "RGBA8",
            "numpy": np.__version__,
            "python": platform.python_version(),
            "renderconf": __version__,
        }

    def close(self) -> None:
        if self._gl is not None:
            self._gl.close()
            self._gl = None

    # -- rendering ----------------------------------------------------------------------
    def render(self, case: Case) -> Frame:
        t0 = time.perf_counter()
        gl = self._ensure()
        scene = resolve(case)
        depth_on = _check_state(scene, self.encodes_in_shader)
        pr_scene, flags, encoding = self._scene(gl, scene, depth_on)
        out = case.output
        unorm8 = gl.bind_target(out)
        t1 = time.perf_counter()
        color, depth = gl.draw(pr_scene, flags, out)
        t2 = time.perf_counter()
        color, encoding = self._finish(color, out, encoding)
        meta = {
            "renderer": gl.strings["GL_RENDERER"], "GL_VENDOR": gl.strings["GL_VENDOR"],
            "GL_VERSION": gl.strings["GL_VERSION"], "platform": gl.platform,
            "model": self.model, "readback": "RGBA8" if unorm8 else "RGBA32F",
            "seconds_setup": t1 - t0, "seconds_draw": t2 - t1,
            "seconds": time.perf_counter() - t0,
        }
        if self.note is not None:
            meta["note"] = self.note
        keep_depth = depth_on or "depth" in case.case.checks
        return Frame(color=np.ascontiguousarray(color, dtype=np.float32),
                     encoding=encoding, depth=depth if keep_depth else None, meta=meta)

    def _scene(self, gl: PyrenderContext, scene: Scene, depth_on: bool
               ) -> tuple[Any, int, str]:
        """The pyrender scene for the case, its render flags, and the encoding of the
        colours pyrender will write (``gamma-2.2`` for pyrender's own shader's
        ``pow(c, 1/2.2)``, which :meth:`_finish` undoes)."""
        raise NotImplementedError

    def _finish(self, color: Array, out: Output, encoding: str) -> tuple[Array, str]:
        """The frame's colours from pyrender's and the encoding they hold: as read."""
        return color, encoding

    @staticmethod
    def _primitive(pyrender: Any, d: Draw, normals: Array, tex0: Array | None,
                   tex1: Array | None, colors: Array | None, material: Any) -> Any:
        mode = {"triangles": 4, "lines": 1, "points": 0}[d.primitive]
        return pyrender.Primitive(
            positions=np.ascontiguousarray(d.positions[:, :3], dtype=np.float32),
            normals=np.ascontiguousarray(normals, dtype=np.float32),
            texcoord_0=None if tex0 is None else np.ascontiguousarray(tex0, np.float32),
            texcoord_1=None if tex1 is None else np.ascontiguousarray(tex1, np.float32),
            color_0=None if colors is None else np.ascontiguousarray(colors, np.float32),
            indices=np.ascontiguousarray(d.indices, dtype=np.uint32),
            material=material, mode=mode, poses=d.model[None].copy())

    @staticmethod
    def _assemble(pyrender: Any, scene: Scene, primitives: list[Any],
                  ambient: Array | None = None) -> Any:
        """One ``Mesh`` of the primitives, the case's camera, the clear colour in the
        output encoding as the background (pyrender clears with it)."""
        out = scene.case.output
        bg = output.encode(np.asarray(out.clear_color, dtype=np.float64), out.encoding,
                           out.gamma)
        kw: dict[str, Any] = {"bg_color": bg}
        if ambient is not None:
            kw["ambient_light"] = ambient
        pr_scene = pyrender.Scene(**kw)
        pr_scene.add(pyrender.Mesh(primitives=primitives))
        camera = _MatrixCamera.make(pyrender, scene.projection)
        pr_scene.add(camera, pose=np.linalg.inv(scene.view))
        return pr_scene


class PyrenderAdapter(_PyrenderTarget):
    """The ``pyrender`` target: pyrender with the course's shading as its shaders
    (adapters/glsl/lighting.glsl, pyrender.vert, pyrender.frag)."""

    name = "pyrender"
    renderer_name = "course GLSL"
    model = "course"
    features = COURSE_FEATURES
    not_supported = NOT_SUPPORTED

    def _scene(self, gl: PyrenderContext, scene: Scene, depth_on: bool
               ) -> tuple[Any, int, str]:
        pyrender = gl.pyrender
        sh = scene.shading
        variant = Variant(model=sh.model, per_vertex=sh.frequency == "per-vertex",
                          interpolation=sh.interpolation, depth_order=not depth_on)
        gl.offscreen._platform.make_current()
        cache = gl.course_cache
        gl.renderer._program_cache = cache
        cache.current = variant
        prog = cache.program(variant)
        values = lighting_uniforms(scene, scene.draws[0]) if scene.draws else {}
        set_uniforms(prog, values)
        primitives = []
        base = 0
        for d in scene.draws:
            n = len(d.positions)
            normals = d.normals if d.normals is not None else np.zeros((n, 3))
            per_fragment = 1.0 if d.primitive != "triangles" else 0.0
            tex0 = np.stack([d.positions[:, 3], np.full(n, float(base))], axis=1)
            tex1 = np.stack([np.full(n, d.state.point_size), np.full(n, per_fragment)], axis=1)
            material = pyrender.MetallicRoughnessMaterial(
                alphaMode=_blend_mode(d, scene.case.output.encoding, True),
                doubleSided=d.state.cull == "none")
            primitives.append(self._primitive(pyrender, d, normals, tex0, tex1,
                                              glcore.vertex_colors(d), material))
            base += len(d.indices)
        # the fragment shader encodes into the output encoding (u_encoding), and the
        # background is the clear colour encoded so (_assemble)
        encoding = scene.case.output.encoding
        return (self._assemble(pyrender, scene, primitives), int(pyrender.RenderFlags.FLAT),
                encoding)


class PyrenderPBRAdapter(_PyrenderTarget):
    """The ``pyrender-pbr`` target: pyrender's own metallic-roughness shading, its output
    (``pow(c, 1/2.2)``) decoded and put through the output stage (adapters/output.py)."""

    name = "pyrender-pbr"
    renderer_name = "metallic-roughness"
    model = "pyrender-pbr"
    features = PBR_FEATURES
    not_supported = PBR_NOT_SUPPORTED
    encodes_in_shader = False
    judged_as = "perceptual"
    informative = True
    emulated = output.emulated("encode", "quantise")
    note = ("pyrender's own metallic-roughness shading (GGX, Schlick, pow(1/2.2)); its "
            "model differs from the reference's: judge it perceptually, its verdicts are "
            "informative")

    def _scene(self, gl: PyrenderContext, scene: Scene, depth_on: bool
               ) -> tuple[Any, int, str]:
        pyrender = gl.pyrender
        sh = scene.shading
        if any(np.any(d.positions[:, 3] != 1.0) for d in scene.draws):
            raise NotSupported("w ≠ 1: pyrender's own vertex shader has vec3 positions")
        gl.renderer._program_cache = gl.default_cache
        primitives = []
        for d in scene.draws:
            n = len(d.positions)
            normals = d.normals if d.normals is not None else np.zeros((n, 3))
            colors = (glcore.vertex_colors(d)
                      if sh.color_material in ("diffuse", "ambient_and_diffuse") else None)
            primitives.append(self._primitive(pyrender, d, normals, None, None, colors,
                                              self._material(pyrender, scene, d)))
        ambient = np.asarray(sh.scene_ambient[:3], dtype=np.float64) + sum(
            (np.asarray(li.ambient, dtype=np.float64) for li in scene.lights), np.zeros(3))
        pr_scene = self._assemble(pyrender, scene, primitives, ambient=ambient)
        for light in scene.lights:
            node_light, pose = _pbr_light(pyrender, light, physical=sh.model == "lambert")
            pr_scene.add(node_light, pose=pose)
        return pr_scene, int(pyrender.RenderFlags.NONE), "gamma-2.2"

    @staticmethod
    def _material(pyrender: Any, scene: Scene, d: Draw) -> Any:
        """A pyrender user's conversion: diffuse → base colour, Phong exponent → GGX
        roughness ``sqrt(2/(s+2))``, no metal, emission → emissive factor."""
        m = d.material
        roughness = float(np.sqrt(2.0 / (m.shininess + 2.0)))
        return pyrender.MetallicRoughnessMaterial(
            baseColorFactor=np.asarray(m.diffuse, dtype=np.float64), metallicFactor=0.0,
            roughnessFactor=roughness,
            emissiveFactor=(np.asarray(m.emission[:3], dtype=np.float64)
                            if scene.shading.model == "gl-fixed-function" else np.zeros(3)),
            alphaMode=_blend_mode(d, scene.case.output.encoding, False),
            doubleSided=d.state.cull == "none")

    def _finish(self, color: Array, out: Output, encoding: str) -> tuple[Array, str]:
        """pyrender's shader ends in ``pow(c, 1/2.2)``: decode that (``c^2.2`` of the
        clamped value), then encode and quantise as the case says
        (:func:`renderconf.adapters.output.finish`)."""
        rgba = color.astype(np.float64)
        rgba[..., :3] = np.clip(rgba[..., :3], 0.0, 1.0) ** 2.2
        return output.finish(rgba, out)


def _pbr_light(pyrender: Any, light: Light, physical: bool) -> tuple[Any, Array]:
    """A pyrender light for a course light, as a pyrender user would convert it.

    Colour: the diffuse colour's hue; intensity: its peak, times π for the course's models
    (pyrender's diffuse ``c_diff/π · radiance · cos`` then matches ``I_D·D·cos``), as it is
    for ``lambert`` (whose ``E`` already is pyrender's irradiance). Point and spot lights
    fall off as 1/d² in pyrender whatever the attenuation; a GL spot's cut-off is the outer
    cone, its beam width (or 0) the inner one.
    """
    diffuse = np.asarray(light.diffuse, dtype=np.float64)
    peak = float(diffuse.max())
    color = diffuse / peak if peak > 0 else np.ones(3)
    intensity = peak if physical else peak * np.pi
    pose = np.identity(4)
    if light.direction is not None:
        z = -np.asarray(light.direction, dtype=np.float64)
        z /= np.linalg.norm(z)
        helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, np.cross(z, x), z
    if light.position is not None:
        pose[:3, 3] = light.position
    if light.type == "directional":
        return pyrender.DirectionalLight(color=color, intensity=intensity), pose
    if light.type == "point":
        return pyrender.PointLight(color=color, intensity=intensity), pose
    outer = float(np.radians(min(light.spot_cutoff_deg, 89.9)))
    inner = float(np.radians(light.spot_beam_width_deg or 0.0))
    return pyrender.SpotLight(color=color, intensity=intensity, innerConeAngle=min(inner,
                              outer * 0.999), outerConeAngle=outer), pose
