"""What the OpenGL targets share: the case vocabulary as GL enums, the per-draw state,
framebuffer objects and ``glReadPixels``.

Used by ``moderngl`` (core profile), ``gl-fixed-function`` (compatibility profile) and
``pyrender`` (its framebuffer and readback). Every function takes PyOpenGL's ``GL`` module
for the context that is current; none creates a context.

Conventions: a case's names map one to one onto GL's (``"lequal"`` → ``GL_LEQUAL``, GL 4.6
§14.6.3, §17.3); a :class:`~renderconf.model.frame.Frame` has row 0 at the top, GL's
``glReadPixels`` returns rows bottom-up (GL 4.6 §18.2), so every readback is flipped here.
"""

from __future__ import annotations

import importlib.resources
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from renderconf.model.case import Case, Light, Material, State
from renderconf.model.encoding import xyz_to_linear_srgb
from renderconf.model.scene import Draw, Scene

Array = np.ndarray

#: comparison functions of the depth and stencil tests (GL 4.6 §17.3.5, §17.3.6)
COMPARE = {"never": "GL_NEVER", "less": "GL_LESS", "equal": "GL_EQUAL",
           "lequal": "GL_LEQUAL", "greater": "GL_GREATER", "notequal": "GL_NOTEQUAL",
           "gequal": "GL_GEQUAL", "always": "GL_ALWAYS"}
#: stencil operations (GL 4.6 §17.3.5, Table 17.2)
STENCIL_OPS = {"keep": "GL_KEEP", "zero": "GL_ZERO", "replace": "GL_REPLACE",
               "incr": "GL_INCR", "decr": "GL_DECR", "invert": "GL_INVERT",
               "incr_wrap": "GL_INCR_WRAP", "decr_wrap": "GL_DECR_WRAP"}
#: blend equations (GL 4.6 §17.3.6.1, Table 17.1)
BLEND_EQUATIONS = {"add": "GL_FUNC_ADD", "subtract": "GL_FUNC_SUBTRACT",
                   "reverse_subtract": "GL_FUNC_REVERSE_SUBTRACT", "min": "GL_MIN",
                   "max": "GL_MAX"}
#: blend factors (GL 4.6 §17.3.6.2, Table 17.2): the case's name in capitals
BLEND_FACTORS = {name: "GL_" + name.upper() for name in (
    "zero", "one", "src_color", "one_minus_src_color", "dst_color", "one_minus_dst_color",
    "src_alpha", "one_minus_src_alpha", "dst_alpha", "one_minus_dst_alpha",
    "constant_color", "one_minus_constant_color", "constant_alpha",
    "one_minus_constant_alpha", "src_alpha_saturate")}
#: faces culled (GL 4.6 §14.6.1)
CULL = {"back": "GL_BACK", "front": "GL_FRONT", "front_and_back": "GL_FRONT_AND_BACK"}

#: the depth and stencil renderbuffer for a case's ``depth_format``: GL's sized formats
#: (GL 4.6 §9.4, Table 8.13), so that the target's depth test compares what the reference
#: stores. GL's packed formats have no 16-bit depth.
DEPTH_STORAGE = {"float32": "GL_DEPTH32F_STENCIL8", "unorm24": "GL_DEPTH24_STENCIL8"}

#: colour storage → (internal format, pixel type) of its texture
COLOR_STORAGE = {"float": ("GL_RGBA32F", "GL_FLOAT"), "unorm8": ("GL_RGBA8", "GL_UNSIGNED_BYTE"),
                 "srgb8": ("GL_SRGB8_ALPHA8", "GL_UNSIGNED_BYTE")}


def gl_module() -> Any:
    """PyOpenGL's ``GL`` for the current context (EGL platform unless one is set), its
    per-call error checking off: a target checks ``glGetError`` once per case."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import OpenGL

    OpenGL.ERROR_CHECKING = False
    from OpenGL import GL

    return GL


#: the PyOpenGL release the OpenGL targets need: the first with EGL device enumeration and
#: a working OSMesa platform (pyrender 0.1.45 pins 3.1.0, which has neither)
PYOPENGL_NEEDED = (3, 1, 10)


def _release(text: str) -> tuple[int, ...]:
    """``"3.1.10"`` → ``(3, 1, 10)``: the leading numeric fields of a version string."""
    fields: list[int] = []
    for part in text.split("."):
        digits = "".join(c for c in part if c.isdigit()) if part[:1].isdigit() else ""
        if not digits:
            break
        fields.append(int(digits))
    return tuple(fields)


def pyopengl_advice() -> str:
    """``""`` when the installed PyOpenGL is new enough (:data:`PYOPENGL_NEEDED`), else a
    parenthesis for an unavailable target's reason naming the installed version and the
    fix. Reads the installed metadata only: PyOpenGL is not imported (its platform is
    chosen at import)."""
    from importlib.metadata import PackageNotFoundError, version

    needed = ".".join(map(str, PYOPENGL_NEEDED))
    try:
        installed = version("PyOpenGL")
    except PackageNotFoundError:
        return f" (PyOpenGL is not installed: pip install 'PyOpenGL=={needed}')"
    if _release(installed) >= PYOPENGL_NEEDED:
        return ""
    return (f" (PyOpenGL {installed} is installed; these targets need {needed}, the first "
            f"with EGL device enumeration and a working OSMesa; pyrender 0.1.45 pins 3.1.0: "
            f"pip install 'PyOpenGL=={needed}' after it)")


def enum(gl: Any, table: dict[str, str], name: str) -> int:
    """GL's value for a case name through one of the tables above."""
    return int(getattr(gl, table[name]))


def color_storage(case: Case) -> str:
    """The colour buffer a case is drawn into: ``float`` (RGBA32F) for float output, else
    ``srgb8`` (SRGB8_ALPHA8, GL encodes with ``GL_FRAMEBUFFER_SRGB``) for sRGB output, else
    ``unorm8`` (RGBA8)."""
    out = case.output
    if out.format == "float32":
        return "float"
    return "srgb8" if out.encoding == "srgb" else "unorm8"


def depth_storage(gl: Any, case: Case) -> tuple[str, int, int]:
    """(the case's depth format, GL's internal format, the attachment point) for its depth
    and stencil renderbuffer; NotSupported for a format the targets do not offer."""
    from renderconf.adapters import NotSupported

    fmt = case.output.depth_format
    if fmt not in DEPTH_STORAGE:
        raise NotSupported(f"depth_format = {fmt!r}: the GL targets' depth and stencil "
                           "buffers are float32 or 24-bit")
    return fmt, getattr(gl, DEPTH_STORAGE[fmt]), gl.GL_DEPTH_STENCIL_ATTACHMENT


# --- framebuffers ------------------------------------------------------------------------

@dataclass
class Framebuffers:
    """``count`` colour textures, each in a framebuffer of its own, sharing one depth (and
    stencil) renderbuffer: ``fbos[i]`` draws into ``textures[i]``."""

    fbos: list[int] = field(default_factory=list)
    textures: list[int] = field(default_factory=list)
    depth: int = 0

    def delete(self, gl: Any) -> None:
        gl.glDeleteFramebuffers(len(self.fbos), self.fbos)
        gl.glDeleteTextures(len(self.textures), self.textures)
        gl.glDeleteRenderbuffers(1, [self.depth])


def _color_texture(gl: Any, width: int, height: int, storage: str) -> int:
    internal, kind = (getattr(gl, n) for n in COLOR_STORAGE[storage])
    tex = int(gl.glGenTextures(1))
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
    gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, internal, width, height, 0, gl.GL_RGBA, kind, None)
    for p in (gl.GL_TEXTURE_MIN_FILTER, gl.GL_TEXTURE_MAG_FILTER):
        gl.glTexParameteri(gl.GL_TEXTURE_2D, p, gl.GL_NEAREST)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return tex


def make_framebuffers(gl: Any, width: int, height: int, storage: str, depth_internal: int,
                      attachment: int, count: int = 1) -> Framebuffers:
    """:class:`Framebuffers` of colour ``storage`` (:data:`COLOR_STORAGE`) and a depth
    renderbuffer of ``depth_internal`` at ``attachment``, single-sample; RuntimeError (the
    objects released) when GL says one is incomplete (GL 4.6 §9.4.2)."""
    made = Framebuffers(depth=int(gl.glGenRenderbuffers(1)))
    gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, made.depth)
    gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, depth_internal, width, height)
    for _ in range(count):
        tex = _color_texture(gl, width, height, storage)
        fbo = int(gl.glGenFramebuffers(1))
        made.textures.append(tex)
        made.fbos.append(fbo)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0,
                                  gl.GL_TEXTURE_2D, tex, 0)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, attachment, gl.GL_RENDERBUFFER,
                                     made.depth)
        status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
        if status != gl.GL_FRAMEBUFFER_COMPLETE:
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
            made.delete(gl)
            raise RuntimeError(f"framebuffer {width}×{height} ({storage}) incomplete: "
                               f"status {status:#x}")
    return made


def unorm8_to_float(raw: Array) -> Array:
    """8-bit codes → the frame's values ``k/255`` as float32, correctly rounded. (GL's own
    byte → float conversion in ``glReadPixels`` is ``k·float32(1/255)`` on llvmpipe, one
    float32 ulp above ``k/255`` for some k.)"""
    return raw.astype(np.float32) / np.float32(255.0)


def read_framebuffer(gl: Any, fbo: int, width: int, height: int, storage: str,
                     stencil: bool = True) -> tuple[Array, Array, Array | None]:
    """Colour (RGBA float32), window-space depth (float32) and, with ``stencil``, the
    stencil values (uint8) of framebuffer ``fbo``, row 0 at the top. ``storage`` ``float``
    is read as floats; 8-bit storage as its codes (:func:`unorm8_to_float`)."""
    gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, fbo)
    gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
    gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
    if storage == "float":
        color = np.empty((height, width, 4), dtype=np.float32)
        gl.glReadPixels(0, 0, width, height, gl.GL_RGBA, gl.GL_FLOAT, color)
    else:
        raw = np.empty((height, width, 4), dtype=np.uint8)
        gl.glReadPixels(0, 0, width, height, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, raw)
        color = unorm8_to_float(raw)
    depth = np.empty((height, width), dtype=np.float32)
    gl.glReadPixels(0, 0, width, height, gl.GL_DEPTH_COMPONENT, gl.GL_FLOAT, depth)
    stencil_values = None
    if stencil:
        stencil_values = np.empty((height, width), dtype=np.uint8)
        gl.glReadPixels(0, 0, width, height, gl.GL_STENCIL_INDEX, gl.GL_UNSIGNED_BYTE,
                        stencil_values)
        stencil_values = stencil_values[::-1].copy()
    return color[::-1].copy(), depth[::-1].copy(), stencil_values


# --- state -------------------------------------------------------------------------------

def reset_state(gl: Any, disable: tuple[str, ...] = ()) -> None:
    """GL's state before a case's first draw: the tests, blending, culling, scissor, sRGB
    conversion and multisampling off (and the capabilities named in ``disable``), every
    write mask open, ``glDepthRange(0, 1)``, the last vertex provoking (GL 4.6 §13.6)."""
    for cap in ("GL_DEPTH_TEST", "GL_STENCIL_TEST", "GL_BLEND", "GL_CULL_FACE",
                "GL_SCISSOR_TEST", "GL_FRAMEBUFFER_SRGB", "GL_MULTISAMPLE", *disable):
        gl.glDisable(getattr(gl, cap))
    gl.glColorMask(True, True, True, True)
    gl.glDepthMask(True)
    gl.glStencilMask(0xFF)
    gl.glDepthRange(0.0, 1.0)
    gl.glProvokingVertex(gl.GL_LAST_VERTEX_CONVENTION)


def clear(gl: Any, case: Case, color: tuple[float, ...] | None = None) -> None:
    """Clear colour (the case's clear colour unless ``color`` is given), depth and stencil
    buffers of the bound framebuffer to the case's values."""
    out = case.output
    gl.glClearColor(*(tuple(out.clear_color) if color is None else color))
    gl.glClearDepth(out.clear_depth)
    gl.glClearStencil(out.clear_stencil)
    gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT | gl.GL_STENCIL_BUFFER_BIT)


def _toggle(gl: Any, cap: int, on: bool) -> None:
    (gl.glEnable if on else gl.glDisable)(cap)


def apply_state(gl: Any, state: State, width: int, height: int) -> None:
    """A draw's fixed-function state, exactly as the case gives it: viewport (the whole
    ``width × height`` when none), depth range, culling and front face, the depth test
    and mask, the stencil test, operations and write mask, blending (separate alpha
    equation and factors, constant colour), the colour mask and the line width."""
    gl.glViewport(*(state.viewport or (0, 0, width, height)))
    gl.glDepthRange(*state.depth_range)
    _toggle(gl, gl.GL_CULL_FACE, state.cull != "none")
    if state.cull != "none":
        gl.glCullFace(enum(gl, CULL, state.cull))
    gl.glFrontFace(gl.GL_CW if state.front_face == "cw" else gl.GL_CCW)
    d = state.depth
    _toggle(gl, gl.GL_DEPTH_TEST, d.test)
    if d.test:
        gl.glDepthFunc(enum(gl, COMPARE, d.func))
        gl.glDepthMask(bool(d.write))
    s = state.stencil
    _toggle(gl, gl.GL_STENCIL_TEST, s.test)
    if s.test:
        gl.glStencilFunc(enum(gl, COMPARE, s.func), s.ref, s.read_mask)
        gl.glStencilOp(*(enum(gl, STENCIL_OPS, op) for op in (s.fail, s.depth_fail, s.pass_)))
        gl.glStencilMask(s.write_mask)
    b = state.blend
    _toggle(gl, gl.GL_BLEND, b.enabled)
    if b.enabled:
        gl.glBlendEquationSeparate(enum(gl, BLEND_EQUATIONS, b.equation),
                                   enum(gl, BLEND_EQUATIONS, b.equation_alpha or b.equation))
        gl.glBlendFuncSeparate(*(enum(gl, BLEND_FACTORS, f) for f in (
            b.src, b.dst, b.src_alpha or b.src, b.dst_alpha or b.dst)))
        gl.glBlendColor(*b.constant)
    gl.glColorMask(*(bool(c) for c in state.color_mask))
    gl.glLineWidth(float(state.line_width))


def vertex_colors(draw: Draw) -> Array:
    """The draw's vertex colours as linear sRGB RGBA, what every GL target uploads: as
    given, or converted from CIE XYZ (``color_space = "cie-xyz"``, docs/cases.md) on the
    CPU with :func:`~renderconf.model.encoding.xyz_to_linear_srgb` (alpha as is)."""
    if draw.color_space == "cie-xyz":
        return xyz_to_linear_srgb(draw.colors)
    return np.asarray(draw.colors, dtype=np.float64)


def check_error(gl: Any, case: Case) -> None:
    """RuntimeError naming the case when GL recorded an error since the last check."""
    err = gl.glGetError()
    if err != gl.GL_NO_ERROR:
        raise RuntimeError(f"OpenGL error {err:#x} while drawing {case.id}")


# --- the course lighting in GLSL (adapters/glsl/lighting.glsl) ------------------------------

MAX_LIGHTS = 8
#: ``MODEL`` of lighting.glsl for each lit model (unlit: ``MODEL`` undefined)
MODELS = {"phong": 1, "blinn-phong": 2, "gl-fixed-function": 3, "lambert": 4}
#: ``u_color_material``: which material colour follows the vertex colour
COLOR_MATERIAL = {"none": 0, "ambient": 1, "diffuse": 2, "specular": 3, "emission": 4,
                  "ambient_and_diffuse": 5}
#: ``u_hdr_mode`` and ``u_encoding``
HDR = {"clamp": 0, "max-normalize": 1, "none": 2}
ENCODINGS = {"linear": 0, "srgb": 1, "gamma": 2}


def glsl_source(name: str) -> str:
    """The text of ``adapters/glsl/<name>`` (package data)."""
    return (importlib.resources.files("renderconf.adapters") / "glsl" / name).read_text()


def _light_entry(light: Light) -> dict[str, Any]:
    """One light's entries of the light arrays: directions as unit vectors (``u_light_dir``
    towards the light, ``u_spot_dir`` the way it travels)."""
    direction = (np.asarray(light.direction, dtype=np.float64) if light.direction is not None
                 else np.array([0.0, 0.0, -1.0]))
    unit = direction / np.linalg.norm(direction)
    return {
        "u_light_type": {"directional": 0, "point": 1, "spot": 2}[light.type],
        "u_light_dir": tuple(-unit),
        "u_light_position": tuple(light.position) if light.position is not None
        else (0.0, 0.0, 0.0),
        "u_ambient_l": tuple(light.ambient), "u_diffuse_l": tuple(light.diffuse),
        "u_specular_l": tuple(light.specular), "u_attenuation": tuple(light.attenuation),
        "u_spot_dir": tuple(unit), "u_spot_model": 0 if light.spot_model == "gl" else 1,
        "u_spot_cos_cutoff": float(np.cos(np.radians(light.spot_cutoff_deg))),
        "u_spot_exponent": float(light.spot_exponent),
        "u_spot_cutoff_deg": float(light.spot_cutoff_deg),
        "u_spot_beam_deg": float(light.spot_beam_width_deg or 0.0),
    }


_NO_LIGHT: dict[str, Any] = {
    "u_light_type": 0, "u_light_dir": (0.0, 0.0, 0.0), "u_light_position": (0.0, 0.0, 0.0),
    "u_ambient_l": (0.0, 0.0, 0.0), "u_diffuse_l": (0.0, 0.0, 0.0),
    "u_specular_l": (0.0, 0.0, 0.0), "u_attenuation": (0.0, 0.0, 0.0),
    "u_spot_dir": (0.0, 0.0, 0.0), "u_spot_model": 0, "u_spot_cos_cutoff": 0.0,
    "u_spot_exponent": 0.0, "u_spot_cutoff_deg": 0.0, "u_spot_beam_deg": 0.0}


def light_uniforms(lights: Sequence[Light]) -> dict[str, Any]:
    """The light arrays of the shader interface (docs/shaders.md), padded to
    :data:`MAX_LIGHTS` with dark entries; ValueError for more lights."""
    if len(lights) > MAX_LIGHTS:
        raise ValueError(f"{len(lights)} lights; the shader interface has {MAX_LIGHTS}")
    entries = [_light_entry(li) for li in lights]
    entries += [_NO_LIGHT] * (MAX_LIGHTS - len(lights))
    return {"u_light_count": len(lights),
            **{k: [e[k] for e in entries] for k in _NO_LIGHT}}


def material_uniforms(material: Material, prefix: str = "u_", suffix: str = "_m"
                      ) -> dict[str, Any]:
    """A material's uniforms: ``u_ambient_m`` … ``u_shininess`` for the front material
    (the defaults), ``u_back_ambient`` … ``u_back_shininess`` for the back one
    (``prefix="u_back_", suffix=""``)."""
    m = material
    return {f"{prefix}ambient{suffix}": tuple(m.ambient),
            f"{prefix}diffuse{suffix}": tuple(m.diffuse),
            f"{prefix}specular{suffix}": tuple(m.specular),
            f"{prefix}emission{suffix}": tuple(m.emission),
            f"{prefix}shininess": float(m.shininess)}


def lighting_uniforms(scene: Scene, draw: Draw) -> dict[str, Any]:
    """Every uniform lighting.glsl reads for one draw but the transforms: viewer, front
    and back material, two-sided lighting (GL 2.1 §2.14.1 ``GL_LIGHT_MODEL_TWO_SIDE``),
    renormalisation of normals (``GL_NORMALIZE``), colour tracking, scene ambient, lights
    (none when unlit), the HDR mode and divisor
    (:attr:`~renderconf.model.scene.Scene.hdr_max`), the output encoding."""
    sh = scene.shading
    out = scene.case.output
    return {
        "u_eye": tuple(scene.eye), "u_viewer_direction": tuple(scene.viewer_direction),
        "u_viewer_local": int(sh.viewer == "local"),
        **material_uniforms(draw.material),
        **material_uniforms(draw.back, prefix="u_back_", suffix=""),
        "u_two_sided": int(sh.two_sided), "u_normalize": int(sh.normalize),
        "u_color_material": COLOR_MATERIAL[sh.color_material],
        "u_scene_ambient": tuple(sh.scene_ambient[:3]),
        "u_hdr_mode": HDR[sh.hdr],
        "u_hdr_max": float(scene.hdr_max) if sh.hdr == "max-normalize" else 1.0,
        "u_encoding": ENCODINGS[out.encoding], "u_gamma": float(out.gamma),
        **light_uniforms(scene.lights if sh.model != "unlit" else ()),
    }
