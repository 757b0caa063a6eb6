"""The ``gl-fixed-function`` target: the course's old-style OpenGL, no shaders at all.

A compatibility-profile context — EGL with ``EGL_OPENGL_API`` (Mesa or NVIDIA), or OSMesa when
``PYOPENGL_PLATFORM=osmesa`` is set — kept for the whole run. Each case is drawn with client
vertex arrays and the calls the course shows: ``glLightfv`` (position, ambient, diffuse,
specular, spot direction, cutoff, exponent, attenuation), ``glMaterialfv``/``glMaterialf``
on ``GL_FRONT`` and ``GL_BACK``, ``glColorMaterial(GL_FRONT_AND_BACK, …)``, ``glShadeModel``,
``glLightModelfv(GL_LIGHT_MODEL_AMBIENT)``, ``glLightModeli(GL_LIGHT_MODEL_LOCAL_VIEWER)``,
``glLightModeli(GL_LIGHT_MODEL_TWO_SIDE)``, ``glFrontFace``/``glCullFace``,
``glDepthFunc``, ``glBlendFunc``, ``glStencilFunc``/``glStencilOp``, ``glViewport``,
``glDepthRange`` — into a framebuffer object (RGBA32F for float output, RGBA8 or
SRGB8_ALPHA8 for 8-bit) read back with ``glReadPixels(GL_FLOAT)``.

Light positions and spot directions are given in world space with the *view* matrix on the
modelview stack (GL transforms them by the modelview at the time of the call, §2.14.1), and
the vertices are drawn with ``V·M`` on it; ``GL_NORMALIZE`` (on unless the case says
``normalize = false``) renormalises the eye-space normals. Lighting then happens in eye
space, which equals the reference's world space — normal lengths included — when the view is
rigid (a non-rigid view of a lit case is not supported). Two-sided lighting: GL computes a
front and a back colour at each vertex (``−n``, the ``GL_BACK`` material) and rasterizes the
one of the polygon's facing (GL 2.1 §2.14.1). CIE XYZ vertex colours are converted to linear
sRGB before upload (:func:`renderconf.adapters.gl.vertex_colors`).

What fixed-function GL cannot express is not supported, with the reason: the course's Phong,
Blinn-Phong and Lambert models, per-fragment lighting (old-style GL lights only the
vertices), screen-linear interpolation, Mitsuba spotlights, shininess or spot exponents
above 128 (GL 2.1 §2.14.2 rejects them), float output in an encoding other than linear and
blending in encoded space (no shader to encode), and max-normalize of unlit colours.
HDR: ``clamp`` is GL's colour clamp (``GL_CLAMP_VERTEX_COLOR`` for lit colours, at the
vertices as the reference does it; ``GL_CLAMP_FRAGMENT_COLOR`` for unlit ones, after
interpolation); ``none`` turns both off; ``max-normalize`` of lit colours divides every
light's colours, the scene ambient and the emission by the scene's maximum (the lighting
equation is linear in them: the "aperture").
"""

from __future__ import annotations

import ctypes
import os
import time
from typing import Any

import numpy as np

from renderconf.adapters import gl as glcore
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import Draw, Scene, resolve

UNSUPPORTED: dict[str, str] = {
    "phong": "fixed-function GL has only its own lighting equation (GL 2.1 §2.14.1)",
    "blinn-phong": "fixed-function GL has only its own lighting equation (GL 2.1 §2.14.1)",
    "lambert": "fixed-function GL has only its own lighting equation (GL 2.1 §2.14.1)",
    "per-fragment-lighting": "old-style GL lights the vertices only (Gouraud)",
    "noperspective-interpolation": "glShadeModel offers only smooth (perspective-correct) "
                                   "and flat",
    "spot-light-mitsuba": "GL spotlights have a cutoff and an exponent, no beam width",
    "gamma-encoding": "no shader to apply a power-law gamma, and GL has no gamma framebuffer",
}

COLOR_MATERIAL = {"ambient": "GL_AMBIENT", "diffuse": "GL_DIFFUSE",
                  "specular": "GL_SPECULAR", "emission": "GL_EMISSION",
                  "ambient_and_diffuse": "GL_AMBIENT_AND_DIFFUSE"}


class _EGLContext:
    """A compatibility-profile OpenGL context on an EGL device display, no surface."""

    def __init__(self) -> None:
        from OpenGL import EGL
        from OpenGL.EGL.EXT.device_enumeration import eglQueryDevicesEXT
        from OpenGL.EGL.EXT.platform_base import eglGetPlatformDisplayEXT
        from OpenGL.EGL.EXT.platform_device import EGL_PLATFORM_DEVICE_EXT

        count = EGL.EGLint()
        devices = (EGL.EGLDeviceEXT * 16)()
        if not eglQueryDevicesEXT(16, devices, ctypes.pointer(count)) or count.value == 0:
            raise RuntimeError("EGL: no devices (eglQueryDevicesEXT)")
        self.EGL = EGL
        errors = []
        for i in range(count.value):
            dpy = eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, devices[i], None)
            major, minor = EGL.EGLint(), EGL.EGLint()
            if not dpy or not EGL.eglInitialize(dpy, ctypes.pointer(major),
                                                ctypes.pointer(minor)):
                errors.append(f"device {i}: eglInitialize failed")
                continue
            attribs = [EGL.EGL_SURFACE_TYPE, EGL.EGL_PBUFFER_BIT, EGL.EGL_RENDERABLE_TYPE,
                       EGL.EGL_OPENGL_BIT, EGL.EGL_NONE]
            config, n = EGL.EGLConfig(), EGL.EGLint()
            EGL.eglChooseConfig(dpy, (EGL.EGLint * len(attribs))(*attribs),
                                ctypes.pointer(config), 1, ctypes.pointer(n))
            if n.value == 0:
                errors.append(f"device {i}: no OpenGL config")
                continue
            EGL.eglBindAPI(EGL.EGL_OPENGL_API)
            # no profile bit and version 2.1: a compatibility context
            ctx_attribs = [EGL.EGL_CONTEXT_MAJOR_VERSION, 2, EGL.EGL_CONTEXT_MINOR_VERSION, 1,
                           EGL.EGL_NONE]
            ctx = EGL.eglCreateContext(dpy, config, EGL.EGL_NO_CONTEXT,
                                       (EGL.EGLint * len(ctx_attribs))(*ctx_attribs))
            if not ctx or not EGL.eglMakeCurrent(dpy, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE,
                                                 ctx):
                errors.append(f"device {i}: no compatibility context")
                continue
            self.display, self.context = dpy, ctx
            return
        raise RuntimeError("EGL: " + "; ".join(errors))

    def release(self) -> None:
        EGL = self.EGL
        EGL.eglMakeCurrent(self.display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE,
                           EGL.EGL_NO_CONTEXT)
        EGL.eglDestroyContext(self.display, self.context)
        EGL.eglTerminate(self.display)


class _OSMesaContext:
    """An OSMesa compatibility context, current on a 1×1 buffer (drawing goes to FBOs)."""

    def __init__(self) -> None:
        from OpenGL import GL, arrays, osmesa

        attribs = arrays.GLintArray.asArray([osmesa.OSMESA_FORMAT, osmesa.OSMESA_RGBA,
                                             osmesa.OSMESA_DEPTH_BITS, 24,
                                             osmesa.OSMESA_STENCIL_BITS, 8,
                                             osmesa.OSMESA_PROFILE,
                                             osmesa.OSMESA_COMPAT_PROFILE, 0])
        self.context = osmesa.OSMesaCreateContextAttribs(attribs, None)
        if not self.context:
            raise RuntimeError("OSMesaCreateContextAttribs failed")
        self._buffer = arrays.GLubyteArray.zeros((1, 1, 4))
        if not osmesa.OSMesaMakeCurrent(self.context, self._buffer, GL.GL_UNSIGNED_BYTE, 1, 1):
            raise RuntimeError("OSMesaMakeCurrent failed")
        self.osmesa = osmesa

    def release(self) -> None:
        self.osmesa.OSMesaDestroyContext(self.context)


class FixedFunctionAdapter:
    """Old-style OpenGL on a compatibility context (see the module docstring)."""

    name = "gl-fixed-function"

    def __init__(self) -> None:
        self.platform = os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        self._context: Any = None
        self._gl: Any = None
        self._error: str | None = None
        self._targets: dict[tuple[int, int, str, str], glcore.Framebuffers] = {}
        self._subpixel_bits = 8
        self._float_fbo = False
        self._light_scale = 1.0

    def _ensure(self) -> Any:
        if self._gl is not None:
            return self._gl
        if self._error is not None:
            raise RuntimeError(self._error)
        try:
            self._context = _OSMesaContext() if self.platform == "osmesa" else _EGLContext()
            import OpenGL

            OpenGL.ERROR_CHECKING = False  # render() checks glGetError once per case
            from OpenGL import GL

            self._gl = GL
            self._subpixel_bits = int(GL.glGetIntegerv(GL.GL_SUBPIXEL_BITS))
            exts = self._extensions()
            self._float_fbo = "GL_ARB_framebuffer_object" in exts and (
                "GL_ARB_color_buffer_float" in exts or "GL_ARB_texture_float" in exts)
        except Exception as exc:
            self._gl = None
            self._error = (f"no compatibility-profile context ({self.platform}): "
                           f"{type(exc).__name__}: {exc}")
            raise RuntimeError(self._error) from None
        return self._gl

    def _extensions(self) -> set[str]:
        gl = self._gl
        n = int(gl.glGetIntegerv(gl.GL_NUM_EXTENSIONS))
        return {gl.glGetStringi(gl.GL_EXTENSIONS, i).decode() for i in range(n)}

    def available(self) -> tuple[bool, str]:
        try:
            gl = self._ensure()
        except (RuntimeError, ImportError) as exc:
            return False, str(exc) + glcore.pyopengl_advice()
        return True, (f"{gl.glGetString(gl.GL_VERSION).decode()} on "
                      f"{gl.glGetString(gl.GL_RENDERER).decode()} ({self.platform})")

    def info(self) -> dict[str, str]:
        import OpenGL

        gl = self._ensure()
        return {
            "GL_VENDOR": gl.glGetString(gl.GL_VENDOR).decode(),
            "GL_RENDERER": gl.glGetString(gl.GL_RENDERER).decode(),
            "GL_VERSION": gl.glGetString(gl.GL_VERSION).decode(),
            "GL_SUBPIXEL_BITS": str(self._subpixel_bits),
            "GL_MAX_LIGHTS": str(int(gl.glGetIntegerv(gl.GL_MAX_LIGHTS))),
            "platform": self.platform,
            "PyOpenGL": str(OpenGL.__version__),
            "readback": "float (RGBA32F FBO)" if self._float_fbo else "8-bit",
        }

    @property
    def capabilities(self) -> Capabilities:
        reasons = dict(UNSUPPORTED)
        missing = set(UNSUPPORTED)
        if self._gl is not None and not self._float_fbo:
            missing.add("float-output")
            reasons["float-output"] = "no RGBA32F framebuffer objects on this context"
        return Capabilities(features=frozenset(set(FEATURES) - missing),
                            precision=Precision(self._subpixel_bits),
                            output="float32" if self._float_fbo else "unorm8",
                            reasons=reasons)

    def close(self) -> None:
        if self._gl is not None:
            for t in self._targets.values():
                t.delete(self._gl)
            self._targets.clear()
            self._context.release()
            self._gl = None

    # --- per case -----------------------------------------------------------------------

    def _check(self, case: Case, scene: Scene) -> None:
        """NotSupported for what the case's content needs beyond fixed-function GL."""
        from renderconf.adapters import NotSupported

        out, sh = case.output, scene.shading
        if out.format == "float32" and out.encoding != "linear":
            raise NotSupported(f"{out.encoding} encoding of float output: no float sRGB "
                               "framebuffer, and no shader to encode")
        if any(d.state.blend.enabled and d.state.blend.space == "encoded"
               and out.encoding != "linear" for d in scene.draws):
            raise NotSupported("blending in encoded space: without a shader nothing encodes "
                               "the source colour")
        lit = sh.model != "unlit"
        if not lit and sh.hdr == "max-normalize":
            raise NotSupported("max-normalize of unlit colours: GL has no colour scale")
        if not lit:
            return
        max_lights = int(self._gl.glGetIntegerv(self._gl.GL_MAX_LIGHTS))
        if len(scene.lights) > max_lights:
            raise NotSupported(f"{len(scene.lights)} lights; GL_MAX_LIGHTS is {max_lights}")
        for d in scene.draws:
            shininess = max(d.material.shininess, d.back.shininess)
            if shininess > 128:
                raise NotSupported(f"shininess {shininess:g} > 128: GL_SHININESS "
                                   "must lie in [0, 128] (GL 2.1 §2.14.2)")
            if d.primitive == "lines":
                raise NotSupported("lit lines: the reference lights lines per fragment, GL's "
                                   "fixed function lights their vertices")
        for li in scene.lights:
            if li.type == "spot" and li.spot_exponent > 128:
                raise NotSupported(f"spot exponent {li.spot_exponent:g} > 128: "
                                   "GL_SPOT_EXPONENT must lie in [0, 128] (GL 2.1 §2.14.2)")
        rot = scene.view[:3, :3]
        if not np.allclose(rot @ rot.T, np.identity(3), atol=1e-9):
            why = ("the normals' lengths (GL_NORMALIZE off) as well as " if not sh.normalize
                   else "")
            raise NotSupported(f"a non-rigid view matrix: GL lights in eye space, the "
                               f"reference in world space, and {why}distances and angles "
                               "differ then")

    def _target(self, width: int, height: int, storage: str, case: Case
                ) -> glcore.Framebuffers:
        """A colour texture and a depth (and stencil) renderbuffer of the case's depth
        format in one framebuffer; cached per size, storage and depth format."""
        gl = self._gl
        depth_format, depth_internal, attachment = glcore.depth_storage(gl, case)
        key = (width, height, storage, depth_format)
        if key not in self._targets:
            self._targets[key] = glcore.make_framebuffers(gl, width, height, storage,
                                                          depth_internal, attachment)
        return self._targets[key]

    def render(self, case: Case) -> Frame:
        t0 = time.perf_counter()
        gl = self._ensure()
        scene = resolve(case)
        self._check(case, scene)
        out, sh = case.output, scene.shading
        storage = glcore.color_storage(case)
        fbo = self._target(out.width, out.height, storage, case).fbos[0]
        gl.glGetError()
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        glcore.reset_state(gl, ("GL_LIGHTING", "GL_COLOR_MATERIAL", "GL_DITHER",
                                "GL_TEXTURE_2D"))
        if storage == "srgb8":
            gl.glEnable(gl.GL_FRAMEBUFFER_SRGB)
        gl.glViewport(0, 0, out.width, out.height)
        glcore.clear(gl, case)
        lit = sh.model != "unlit"
        self._colour_clamp(lit, sh.hdr != "none")
        gl.glShadeModel(gl.GL_FLAT if sh.interpolation == "flat" else gl.GL_SMOOTH)
        gl.glMatrixMode(gl.GL_PROJECTION)
        gl.glLoadMatrixd(np.ascontiguousarray(scene.projection.T))
        gl.glMatrixMode(gl.GL_MODELVIEW)
        gl.glLoadMatrixd(np.ascontiguousarray(scene.view.T))
        if lit:
            self._lights(scene)
        for draw in scene.draws:
            self._draw(scene, draw, lit)
        gl.glFinish()
        color, depth, stencil = glcore.read_framebuffer(gl, fbo, out.width, out.height,
                                                        storage)
        glcore.check_error(gl, case)
        # an sRGB framebuffer stores sRGB; nothing else here encodes (no shader)
        produced = "srgb" if storage == "srgb8" else "linear"
        return Frame(color=color, encoding=produced, depth=depth, stencil=stencil,
                     meta={"renderer": gl.glGetString(gl.GL_RENDERER).decode(),
                           "storage": storage, "seconds": time.perf_counter() - t0})

    def _colour_clamp(self, lit: bool, clamp: bool) -> None:
        """GL's colour clamp for HDR ``clamp``: lit colours at the vertices (as the
        reference does it), unlit ones after interpolation; readback unclamped."""
        gl = self._gl
        gl.glClampColor(gl.GL_CLAMP_VERTEX_COLOR, gl.GL_TRUE if lit and clamp else gl.GL_FALSE)
        gl.glClampColor(gl.GL_CLAMP_FRAGMENT_COLOR, gl.GL_TRUE if clamp else gl.GL_FALSE)
        gl.glClampColor(gl.GL_CLAMP_READ_COLOR, gl.GL_FALSE)

    def _lights(self, scene: Scene) -> None:
        """GL_LIGHTi from the case's lights, with the view matrix on the modelview stack
        (positions and spot directions are transformed by it when given)."""
        gl = self._gl
        sh = scene.shading
        scale = 1.0
        if sh.hdr == "max-normalize":
            top = scene.hdr_max
            scale = 1.0 / top if top > 0 else 1.0
        gl.glEnable(gl.GL_LIGHTING)
        # GL_NORMALIZE renormalises the eye-space normals; off, they keep the length the
        # normal matrix gives them, the world-space length for a rigid view (_check)
        (gl.glEnable if sh.normalize else gl.glDisable)(gl.GL_NORMALIZE)
        gl.glDisable(gl.GL_RESCALE_NORMAL)
        ambient = [c * scale for c in sh.scene_ambient[:3]] + [1.0]
        gl.glLightModelfv(gl.GL_LIGHT_MODEL_AMBIENT, ambient)
        gl.glLightModeli(gl.GL_LIGHT_MODEL_LOCAL_VIEWER,
                         gl.GL_TRUE if sh.viewer == "local" else gl.GL_FALSE)
        gl.glLightModeli(gl.GL_LIGHT_MODEL_TWO_SIDE,
                         gl.GL_TRUE if sh.two_sided else gl.GL_FALSE)
        gl.glLightModeli(gl.GL_LIGHT_MODEL_COLOR_CONTROL, gl.GL_SINGLE_COLOR)
        max_lights = int(gl.glGetIntegerv(gl.GL_MAX_LIGHTS))
        for i in range(max_lights):
            gl.glDisable(gl.GL_LIGHT0 + i)
        for i, li in enumerate(scene.lights):
            L = gl.GL_LIGHT0 + i
            gl.glEnable(L)
            if li.type == "directional":
                assert li.direction is not None
                d = -np.asarray(li.direction, dtype=np.float64)
                gl.glLightfv(L, gl.GL_POSITION, [*(d / np.linalg.norm(d)), 0.0])
            else:
                assert li.position is not None
                gl.glLightfv(L, gl.GL_POSITION, [*li.position, 1.0])
            for pname, rgb in ((gl.GL_AMBIENT, li.ambient), (gl.GL_DIFFUSE, li.diffuse),
                               (gl.GL_SPECULAR, li.specular)):
                gl.glLightfv(L, pname, [c * scale for c in rgb] + [1.0])
            kc, kl, kq = li.attenuation
            gl.glLightf(L, gl.GL_CONSTANT_ATTENUATION, kc)
            gl.glLightf(L, gl.GL_LINEAR_ATTENUATION, kl)
            gl.glLightf(L, gl.GL_QUADRATIC_ATTENUATION, kq)
            if li.type == "spot":
                assert li.direction is not None
                gl.glLightfv(L, gl.GL_SPOT_DIRECTION, list(li.direction))
                gl.glLightf(L, gl.GL_SPOT_CUTOFF, li.spot_cutoff_deg)
                gl.glLightf(L, gl.GL_SPOT_EXPONENT, li.spot_exponent)
            else:
                gl.glLightfv(L, gl.GL_SPOT_DIRECTION, [0.0, 0.0, -1.0])
                gl.glLightf(L, gl.GL_SPOT_CUTOFF, 180.0)
                gl.glLightf(L, gl.GL_SPOT_EXPONENT, 0.0)
        self._light_scale = scale

    def _material(self, scene: Scene, draw: Draw) -> None:
        """The draw's front material on ``GL_FRONT`` and its back material on ``GL_BACK``
        (the same unless the mesh names one; GL uses the back one only under two-sided
        lighting, GL 2.1 §2.14.1); colour tracking of both (``GL_FRONT_AND_BACK``)."""
        gl = self._gl
        sh = scene.shading
        gl.glDisable(gl.GL_COLOR_MATERIAL)
        for face, m in ((gl.GL_FRONT, draw.material), (gl.GL_BACK, draw.back)):
            emission = [c * self._light_scale for c in m.emission[:3]] + [m.emission[3]]
            for pname, rgba in ((gl.GL_AMBIENT, m.ambient), (gl.GL_DIFFUSE, m.diffuse),
                                (gl.GL_SPECULAR, m.specular), (gl.GL_EMISSION, emission)):
                gl.glMaterialfv(face, pname, list(rgba))
            gl.glMaterialf(face, gl.GL_SHININESS, m.shininess)
        face = gl.GL_FRONT_AND_BACK
        if sh.color_material != "none":
            if sh.color_material == "emission" and self._light_scale != 1.0:
                from renderconf.adapters import NotSupported

                raise NotSupported("max-normalize with the emission tracking the vertex "
                                   "colour: GL cannot scale the tracked emission")
            gl.glColorMaterial(face, getattr(gl, COLOR_MATERIAL[sh.color_material]))
            gl.glEnable(gl.GL_COLOR_MATERIAL)

    def _draw(self, scene: Scene, draw: Draw, lit: bool) -> None:
        gl = self._gl
        if len(draw.indices) == 0:
            return
        gl.glMatrixMode(gl.GL_MODELVIEW)
        gl.glLoadMatrixd(np.ascontiguousarray((scene.view @ draw.model).T))
        if lit:
            self._material(scene, draw)
        self._state(scene, draw)
        positions = np.ascontiguousarray(draw.positions, dtype=np.float32)
        colors = np.ascontiguousarray(glcore.vertex_colors(draw), dtype=np.float32)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)
        gl.glBindBuffer(gl.GL_ELEMENT_ARRAY_BUFFER, 0)
        gl.glEnableClientState(gl.GL_VERTEX_ARRAY)
        gl.glVertexPointer(4, gl.GL_FLOAT, 0, positions)
        gl.glEnableClientState(gl.GL_COLOR_ARRAY)
        gl.glColorPointer(4, gl.GL_FLOAT, 0, colors)
        normals = None
        if draw.normals is not None:
            normals = np.ascontiguousarray(draw.normals, dtype=np.float32)
            gl.glEnableClientState(gl.GL_NORMAL_ARRAY)
            gl.glNormalPointer(gl.GL_FLOAT, 0, normals)
        else:
            gl.glDisableClientState(gl.GL_NORMAL_ARRAY)
            gl.glNormal3f(0.0, 0.0, 0.0)
        mode = {"triangles": gl.GL_TRIANGLES, "lines": gl.GL_LINES,
                "points": gl.GL_POINTS}[draw.primitive]
        indices = np.ascontiguousarray(draw.indices, dtype=np.uint32).ravel()
        gl.glDrawElements(mode, len(indices), gl.GL_UNSIGNED_INT, indices)
        gl.glDisableClientState(gl.GL_VERTEX_ARRAY)
        gl.glDisableClientState(gl.GL_COLOR_ARRAY)
        gl.glDisableClientState(gl.GL_NORMAL_ARRAY)
        del positions, colors, normals

    def _state(self, scene: Scene, draw: Draw) -> None:
        """The draw's state (:func:`~renderconf.adapters.gl.apply_state`), its point size,
        no point or line smoothing."""
        gl = self._gl
        glcore.apply_state(gl, draw.state, scene.width, scene.height)
        gl.glPointSize(float(draw.state.point_size))
        gl.glDisable(gl.GL_POINT_SMOOTH)
        gl.glDisable(gl.GL_LINE_SMOOTH)
