"""The ``moderngl`` target: raw GLSL 330 on a core-profile OpenGL context (moderngl, EGL).

One standalone EGL context per adapter, kept for the whole run. Each case is drawn from
the resolved scene (:func:`renderconf.model.scene.resolve`) with the GL state set exactly as the
case says — cull face and front face, depth function and mask, stencil function,
operations and masks, blend equations and factors (separate alpha), colour mask, viewport,
``glDepthRange``, point size, line width — into a framebuffer without multisampling, and read
back with ``glReadPixels`` (colour, depth as float, stencil).

Shading is the target's own GLSL (``adapters/glsl/``): every model of DESIGN §2.4 per vertex
(vertex shader) or per fragment (fragment shader), lights as uniform arrays, the HDR divisor
of ``max-normalize`` computed on the CPU (a constant of the scene, not shading). With
``shaders=[vert, frag]`` a student's own pair replaces it (docs/shaders.md).

Storage, chosen per case so that the result is exact (docs/targets/moderngl.md):

- ``float32`` output: an RGBA32F colour buffer. For ``linear`` encoding values are written as
  they are. For ``srgb``/``gamma`` the buffer holds linear light while draws blend in linear
  light and encoded values while they blend in encoded space; a full-screen pass re-encodes
  it between the two (there is no float sRGB format) and at the end;
- ``unorm8`` output: RGBA8, or SRGB8_ALPHA8 with ``GL_FRAMEBUFFER_SRGB`` for ``srgb`` (GL
  encodes, and blends in linear light; disabled for draws that blend in encoded space).
  ``gamma`` with blending in linear light has no exact GL form: not supported.

Depth and stencil: DEPTH32F_STENCIL8, or what the case's depth_format asks for
(DEPTH_STORAGE). moderngl lacks stencil state, separate blend factors and glDepthRange,
so those (and the framebuffer) go through PyOpenGL on the same, current context.
"""

from __future__ import annotations

import importlib.resources
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.scene import Draw, Scene, resolve

Array = np.ndarray
MAX_LIGHTS = 8

# GL enum names for the case vocabulary (shared with the fixed-function target).
COMPARE = {"never": "GL_NEVER", "less": "GL_LESS", "equal": "GL_EQUAL",
           "lequal": "GL_LEQUAL", "greater": "GL_GREATER", "notequal": "GL_NOTEQUAL",
           "gequal": "GL_GEQUAL", "always": "GL_ALWAYS"}
STENCIL_OPS = {"keep": "GL_KEEP", "zero": "GL_ZERO", "replace": "GL_REPLACE",
               "incr": "GL_INCR", "decr": "GL_DECR", "invert": "GL_INVERT",
               "incr_wrap": "GL_INCR_WRAP", "decr_wrap": "GL_DECR_WRAP"}
BLEND_EQUATIONS = {"add": "GL_FUNC_ADD", "subtract": "GL_FUNC_SUBTRACT",
                   "reverse_subtract": "GL_FUNC_REVERSE_SUBTRACT", "min": "GL_MIN",
                   "max": "GL_MAX"}
BLEND_FACTORS = {name: "GL_" + name.upper() for name in (
    "zero", "one", "src_color", "one_minus_src_color", "dst_color", "one_minus_dst_color",
    "src_alpha", "one_minus_src_alpha", "dst_alpha", "one_minus_dst_alpha",
    "constant_color", "one_minus_constant_color", "constant_alpha",
    "one_minus_constant_alpha", "src_alpha_saturate")}
CULL = {"back": "GL_BACK", "front": "GL_FRONT", "front_and_back": "GL_FRONT_AND_BACK"}
MODELS = {"phong": 1, "blinn-phong": 2, "gl-fixed-function": 3, "lambert": 4}
COLOR_MATERIAL = {"none": 0, "ambient": 1, "diffuse": 2, "specular": 3, "emission": 4,
                  "ambient_and_diffuse": 5}
HDR = {"clamp": 0, "max-normalize": 1, "none": 2}
ENCODINGS = {"linear": 0, "srgb": 1, "gamma": 2}


class ShaderError(RuntimeError):
    """A shader that does not compile or link; the message holds the driver's log."""


def glsl_source(name: str) -> str:
    """The text of ``adapters/glsl/<name>`` (package data)."""
    return (importlib.resources.files("renderconf.adapters") / "glsl" / name).read_text()


def gl_module() -> Any:
    """PyOpenGL's ``GL`` for the current context (EGL platform unless one is set; its
    per-call error checking off — :meth:`ModernGLAdapter.render` checks ``glGetError``)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import OpenGL

    OpenGL.ERROR_CHECKING = False
    from OpenGL import GL

    return GL


#: The depth and stencil renderbuffer for a case's ``depth_format``: GL's sized formats
#: (GL 4.6 §9.4, Table 8.13), so that the target's depth test compares what the reference
#: stores. GL's packed formats have no 16-bit depth.
DEPTH_STORAGE = {"float32": "GL_DEPTH32F_STENCIL8", "unorm24": "GL_DEPTH24_STENCIL8"}


def depth_storage(gl: Any, case: Case) -> tuple[str, int, int]:
    """(the case's depth format, GL's internal format, the attachment point) for its depth
    and stencil renderbuffer; NotSupported for a format the targets do not offer."""
    from renderconf.adapters import NotSupported

    fmt = case.output.depth_format
    if fmt not in DEPTH_STORAGE:
        raise NotSupported(f"depth_format = {fmt!r}: the GL targets' depth and stencil "
                           "buffers are float32 or 24-bit")
    return fmt, getattr(gl, DEPTH_STORAGE[fmt]), gl.GL_DEPTH_STENCIL_ATTACHMENT


def hdr_divisor(scene: Scene) -> float:
    """The scene's largest reachable value (HDR ``max-normalize``), over all its draws,
    as :func:`renderconf.reference_impl.shade.hdr_max` defines it."""
    from renderconf.reference_impl.shade import hdr_max

    return max(hdr_max(d.material, scene.lights, scene.shading, d.colors)
               for d in scene.draws)


def encode_clear(rgba: Sequence[float], encoding: str, gamma: float) -> tuple[float, ...]:
    """A clear colour in the output encoding (IEC 61966-2-1 sRGB, or ``v^(1/γ)``), alpha
    untouched — for buffers that hold encoded values."""
    def enc(v: float) -> float:
        a = abs(v)
        if encoding == "srgb":
            e = 12.92 * a if a <= 0.0031308 else 1.055 * a ** (1.0 / 2.4) - 0.055
        elif encoding == "gamma":
            e = a ** (1.0 / gamma)
        else:
            e = a
        return float(np.sign(v) * e)
    r, g, b, a = rgba
    return (enc(r), enc(g), enc(b), float(a))


def light_uniforms(scene: Scene) -> dict[str, Any]:
    """The light arrays of the shader interface (docs/shaders.md), padded to 8."""
    lights = scene.lights
    if len(lights) > MAX_LIGHTS:
        raise ValueError(f"{len(lights)} lights; the shader interface has {MAX_LIGHTS}")
    z3 = (0.0, 0.0, 0.0)
    u: dict[str, list[Any]] = {k: [] for k in (
        "u_light_type", "u_light_dir", "u_light_position", "u_ambient_l", "u_diffuse_l",
        "u_specular_l", "u_attenuation", "u_spot_dir", "u_spot_model", "u_spot_cos_cutoff",
        "u_spot_exponent", "u_spot_cutoff_deg", "u_spot_beam_deg")}
    for i in range(MAX_LIGHTS):
        if i >= len(lights):
            for k, v in u.items():
                v.append(0 if k in ("u_light_type", "u_spot_model") else
                         0.0 if k.startswith("u_spot_") and k != "u_spot_dir" else z3)
            continue
        li = lights[i]
        direction = (np.asarray(li.direction, dtype=np.float64) if li.direction is not None
                     else np.array([0.0, 0.0, -1.0]))
        unit = direction / np.linalg.norm(direction)
        u["u_light_type"].append({"directional": 0, "point": 1, "spot": 2}[li.type])
        u["u_light_dir"].append(tuple(-unit))
        u["u_light_position"].append(tuple(li.position) if li.position is not None else z3)
        u["u_ambient_l"].append(tuple(li.ambient))
        u["u_diffuse_l"].append(tuple(li.diffuse))
        u["u_specular_l"].append(tuple(li.specular))
        u["u_attenuation"].append(tuple(li.attenuation))
        u["u_spot_dir"].append(tuple(unit))
        u["u_spot_model"].append(0 if li.spot_model == "gl" else 1)
        u["u_spot_cos_cutoff"].append(float(np.cos(np.radians(li.spot_cutoff_deg))))
        u["u_spot_exponent"].append(float(li.spot_exponent))
        u["u_spot_cutoff_deg"].append(float(li.spot_cutoff_deg))
        u["u_spot_beam_deg"].append(float(li.spot_beam_width_deg or 0.0))
    return {"u_light_count": len(lights), **u}


def scene_uniforms(scene: Scene, draw: Draw, hdr_max: float) -> dict[str, Any]:
    """Every uniform of the shader interface for one draw (docs/shaders.md)."""
    sh = scene.shading
    m = draw.material
    mvp = scene.projection @ scene.view @ draw.model
    out = scene.case.output
    return {
        "u_model": draw.model, "u_view": scene.view, "u_projection": scene.projection,
        "u_mvp": mvp, "u_normal_matrix": np.eye(3) if draw.normals is None else
        np.linalg.inv(draw.model[:3, :3]).T,
        "u_eye": tuple(scene.eye), "u_viewer_direction": tuple(scene.viewer_direction),
        "u_viewer_local": int(sh.viewer == "local"),
        "u_ambient_m": tuple(m.ambient), "u_diffuse_m": tuple(m.diffuse),
        "u_specular_m": tuple(m.specular), "u_emission_m": tuple(m.emission),
        "u_shininess": float(m.shininess),
        "u_color_material": COLOR_MATERIAL[sh.color_material],
        "u_scene_ambient": tuple(sh.scene_ambient[:3]),
        "u_hdr_mode": HDR[sh.hdr], "u_hdr_max": float(hdr_max),
        "u_encoding": ENCODINGS[out.encoding], "u_gamma": float(out.gamma),
        "u_point_size": float(draw.state.point_size),
        **light_uniforms(scene),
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


@dataclass(frozen=True)
class _ProgramKey:
    model: int  # 0 unlit
    lit_vertex: bool
    lit_fragment: bool
    interpolation: str
    encode_out: bool


class ModernGLAdapter:
    """moderngl + EGL, core profile, GLSL 330 (see the module docstring)."""

    name = "moderngl"

    def __init__(self, shaders: Sequence[str | os.PathLike[str]] | None = None,
                 models: Sequence[str] = ("phong",)) -> None:
        if shaders is not None and len(shaders) != 2:
            raise ValueError(f"shaders: expected [vertex, fragment], got {list(shaders)!r}")
        self.shaders = None if shaders is None else [Path(s) for s in shaders]
        self.student_models = tuple(models)
        self._ctx: Any = None
        self._gl: Any = None
        self._error: str | None = None
        self._programs: dict[Any, Any] = {}
        self._targets: dict[tuple[int, int, str, str], dict[str, int]] = {}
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
            self._gl = gl_module()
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
        features = set(FEATURES) - {"wide-lines"}
        reasons = {"wide-lines": "a core-profile context: lines wider than 1 are deprecated "
                                 "and not checked against the reference's wide-line model"}
        if self.shaders is not None:
            others = set(MODELS) - set(self.student_models)
            features -= others | {"unlit"}
            for m in others:
                reasons[m] = (f"the student's shaders are graded as "
                              f"{'/'.join(self.student_models)}")
            reasons["unlit"] = "the student's shaders are graded on lighting"
        return Capabilities(features=frozenset(features), subpixel_bits=self._subpixel_bits,
                            tie_rule="left-bottom", output="float32", reasons=reasons)

    def close(self) -> None:
        if self._ctx is not None:
            gl = self._gl
            for t in self._targets.values():
                gl.glDeleteFramebuffers(2, [t["fbo0"], t["fbo1"]])
                gl.glDeleteTextures(2, [t["tex0"], t["tex1"]])
                gl.glDeleteRenderbuffers(1, [t["ds"]])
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
        color_q = key.interpolation
        attr_q = "noperspective" if key.interpolation == "noperspective" else "smooth"
        head = ["#version 330 core", f"#define COLOR_Q {color_q}", f"#define ATTR_Q {attr_q}",
                f"#define LIT_VERTEX {int(key.lit_vertex)}",
                f"#define LIT_FRAGMENT {int(key.lit_fragment)}",
                f"#define ENCODE_OUT {int(key.encode_out)}"]
        if key.model:
            head.append(f"#define MODEL {key.model}")
        common = "\n".join(head) + "\n" + glsl_source("lighting.glsl") + "\n"
        return self._compile(key, common + glsl_source("builtin.vert"),
                             common + glsl_source("builtin.frag"))

    def _student(self) -> Any:
        assert self.shaders is not None
        vert, frag = (p.read_text() for p in self.shaders)
        return self._compile(("student", *self.shaders), vert, frag)

    def _converter(self, to_encoded: bool) -> Any:
        head = f"#version 330 core\n#define DIRECTION {int(to_encoded)}\n"
        return self._compile(("convert", to_encoded),
                             "#version 330 core\n" + glsl_source("convert.vert"),
                             head + glsl_source("lighting.glsl") + glsl_source("convert.frag"))

    # --- framebuffers -------------------------------------------------------------------

    def _target(self, width: int, height: int, storage: str, case: Case) -> dict[str, int]:
        """Two colour textures (ping-pong for re-encoding) sharing one depth (and stencil)
        renderbuffer of the case's depth format (:func:`depth_storage`), each in a
        framebuffer of its own; cached per size, storage and depth format."""
        gl = self._gl
        depth_format, depth_internal, attachment = depth_storage(gl, case)
        key = (width, height, storage, depth_format)
        if key in self._targets:
            return self._targets[key]
        fmt = {"float": (gl.GL_RGBA32F, gl.GL_FLOAT), "unorm8": (gl.GL_RGBA8,
               gl.GL_UNSIGNED_BYTE), "srgb8": (gl.GL_SRGB8_ALPHA8, gl.GL_UNSIGNED_BYTE)}[storage]
        ds = int(gl.glGenRenderbuffers(1))
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, ds)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, depth_internal, width, height)
        t: dict[str, int] = {"ds": ds}
        for i in (0, 1):
            tex = int(gl.glGenTextures(1))
            gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
            gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, fmt[0], width, height, 0, gl.GL_RGBA, fmt[1],
                            None)
            for p in (gl.GL_TEXTURE_MIN_FILTER, gl.GL_TEXTURE_MAG_FILTER):
                gl.glTexParameteri(gl.GL_TEXTURE_2D, p, gl.GL_NEAREST)
            fbo = int(gl.glGenFramebuffers(1))
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
            gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0,
                                      gl.GL_TEXTURE_2D, tex, 0)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, attachment, gl.GL_RENDERBUFFER, ds)
            status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
            if status != gl.GL_FRAMEBUFFER_COMPLETE:
                raise RuntimeError(f"framebuffer incomplete ({storage}, status {status:#x})")
            t[f"tex{i}"], t[f"fbo{i}"] = tex, fbo
        self._targets[key] = t
        return t

    # --- rendering ----------------------------------------------------------------------

    def _plan(self, case: Case, scene: Scene) -> tuple[str, list[str]]:
        """The colour storage and, per draw, the space its fragments are written in
        (``linear`` or ``encoded``); NotSupported for what GL cannot do exactly."""
        from renderconf.adapters import NotSupported

        out = case.output
        enc = out.encoding
        storage = ("float" if out.format == "float32"
                   else "srgb8" if enc == "srgb" else "unorm8")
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
            if space == "encoded" and self.shaders is not None and enc != "linear":
                raise NotSupported("blending in encoded space needs the fragment shader to "
                                   "encode its output; a student's shader writes linear light")
            spaces.append(space)
            current = space
        return storage, spaces

    def render(self, case: Case) -> Frame:
        from renderconf.adapters import NotSupported

        t0 = time.perf_counter()
        ctx = self._context()
        gl = self._gl
        scene = resolve(case)
        out = case.output
        if len(scene.lights) > MAX_LIGHTS:
            raise NotSupported(f"{len(scene.lights)} lights; the shaders have {MAX_LIGHTS}")
        sh = scene.shading
        storage, spaces = self._plan(case, scene)
        W, H = out.width, out.height
        t = self._target(W, H, storage, case)
        gl.glGetError()  # start clean
        current = 0
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, t["fbo0"])
        self._reset_state()
        gl.glViewport(0, 0, W, H)
        # Clear: float storage holds linear light until a draw needs encoded values; 8-bit
        # storage holds what the output stores (sRGB: GL encodes the clear colour).
        clear = tuple(out.clear_color)
        float_encoded = storage == "float" and out.encoding != "linear"
        space = "linear"
        if storage == "unorm8" and out.encoding == "gamma":
            clear = encode_clear(clear, "gamma", out.gamma)
            space = "encoded"
        if storage == "srgb8":
            gl.glEnable(gl.GL_FRAMEBUFFER_SRGB)
        gl.glClearColor(*clear)
        gl.glClearDepth(out.clear_depth)
        gl.glClearStencil(out.clear_stencil)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT | gl.GL_STENCIL_BUFFER_BIT)
        hdr_max = hdr_divisor(scene) if sh.hdr == "max-normalize" else 1.0
        for draw, want in zip(scene.draws, spaces, strict=True):
            if float_encoded and want != space:
                current = self._convert(t, current, W, H, want == "encoded", out)
                space = want
            if storage == "srgb8":
                (gl.glEnable if want == "linear" else gl.glDisable)(gl.GL_FRAMEBUFFER_SRGB)
            self._draw(scene, draw, hdr_max, encode_out=want == "encoded")
        if float_encoded and space == "linear":
            current = self._convert(t, current, W, H, True, out)
        gl.glDisable(gl.GL_FRAMEBUFFER_SRGB)
        color, depth, stencil = self._read(t, current, W, H, storage)
        err = gl.glGetError()
        if err != gl.GL_NO_ERROR:
            raise RuntimeError(f"OpenGL error {err:#x} while drawing {case.id}")
        return Frame(color=color, encoding=out.encoding, depth=depth, stencil=stencil,
                     meta={"renderer": str(ctx.info["GL_RENDERER"]),
                           "storage": storage, "seconds": time.perf_counter() - t0})

    def _reset_state(self) -> None:
        gl = self._gl
        for cap in (gl.GL_DEPTH_TEST, gl.GL_STENCIL_TEST, gl.GL_BLEND, gl.GL_CULL_FACE,
                    gl.GL_SCISSOR_TEST, gl.GL_FRAMEBUFFER_SRGB, gl.GL_DEPTH_CLAMP,
                    gl.GL_POLYGON_OFFSET_FILL, gl.GL_MULTISAMPLE):
            gl.glDisable(cap)
        gl.glColorMask(True, True, True, True)
        gl.glDepthMask(True)
        gl.glStencilMask(0xFF)
        gl.glDepthRange(0.0, 1.0)
        gl.glProvokingVertex(gl.GL_LAST_VERTEX_CONVENTION)

    def _convert(self, t: dict[str, int], current: int, W: int, H: int, to_encoded: bool,
                 out: Any) -> int:
        """Re-encode the colour buffer into the other texture; returns the new current one."""
        gl = self._gl
        prog = self._converter(to_encoded)
        set_uniforms(prog, {"u_encoding": ENCODINGS[out.encoding], "u_gamma": float(out.gamma),
                            "u_source": 0})
        other = 1 - current
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, t[f"fbo{other}"])
        for cap in (gl.GL_DEPTH_TEST, gl.GL_STENCIL_TEST, gl.GL_BLEND, gl.GL_CULL_FACE):
            gl.glDisable(cap)
        gl.glColorMask(True, True, True, True)
        gl.glViewport(0, 0, W, H)
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindTexture(gl.GL_TEXTURE_2D, t[f"tex{current}"])
        vao = self._ctx.vertex_array(prog, [])
        vao.render(mode=self._ctx.TRIANGLES, vertices=3)
        vao.release()
        gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
        return other

    def _draw(self, scene: Scene, draw: Draw, hdr_max: float, encode_out: bool) -> None:
        import moderngl

        ctx = self._ctx
        sh = scene.shading
        lit = sh.model != "unlit"
        tri = draw.primitive == "triangles"
        if self.shaders is not None:
            prog = self._student()
        else:
            key = _ProgramKey(MODELS.get(sh.model, 0),
                              lit and sh.frequency == "per-vertex" and tri,
                              lit and (sh.frequency == "per-fragment" or not tri),
                              sh.interpolation, encode_out)
            prog = self._builtin(key)
        if len(draw.indices) == 0:
            return
        set_uniforms(prog, scene_uniforms(scene, draw, hdr_max))
        n = len(draw.positions)
        normals = draw.normals if draw.normals is not None else np.zeros((n, 3))
        attributes = {"in_position": (draw.positions, "4f"), "in_normal": (normals, "3f"),
                      "in_color": (draw.colors, "4f")}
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
        gl = self._gl
        st = draw.state
        W, H = scene.width, scene.height
        E = lambda name: getattr(gl, name)  # noqa: E731 - GL enum by name
        gl.glViewport(*(st.viewport or (0, 0, W, H)))
        gl.glDepthRange(*st.depth_range)
        if st.cull != "none":
            gl.glEnable(gl.GL_CULL_FACE)
            gl.glCullFace(E(CULL[st.cull]))
        else:
            gl.glDisable(gl.GL_CULL_FACE)
        gl.glFrontFace(gl.GL_CW if st.front_face == "cw" else gl.GL_CCW)
        if st.depth.test:
            gl.glEnable(gl.GL_DEPTH_TEST)
            gl.glDepthFunc(E(COMPARE[st.depth.func]))
            gl.glDepthMask(bool(st.depth.write))
        else:
            gl.glDisable(gl.GL_DEPTH_TEST)
        s = st.stencil
        if s.test:
            gl.glEnable(gl.GL_STENCIL_TEST)
            gl.glStencilFunc(E(COMPARE[s.func]), s.ref, s.read_mask)
            gl.glStencilOp(E(STENCIL_OPS[s.fail]), E(STENCIL_OPS[s.depth_fail]),
                           E(STENCIL_OPS[s.pass_]))
            gl.glStencilMask(s.write_mask)
        else:
            gl.glDisable(gl.GL_STENCIL_TEST)
        b = st.blend
        if b.enabled:
            gl.glEnable(gl.GL_BLEND)
            gl.glBlendEquationSeparate(E(BLEND_EQUATIONS[b.equation]),
                                       E(BLEND_EQUATIONS[b.equation_alpha or b.equation]))
            gl.glBlendFuncSeparate(E(BLEND_FACTORS[b.src]), E(BLEND_FACTORS[b.dst]),
                                   E(BLEND_FACTORS[b.src_alpha or b.src]),
                                   E(BLEND_FACTORS[b.dst_alpha or b.dst]))
            gl.glBlendColor(*b.constant)
        else:
            gl.glDisable(gl.GL_BLEND)
        gl.glColorMask(*(bool(c) for c in st.color_mask))
        gl.glLineWidth(float(st.line_width))
        if self.shaders is None:
            gl.glEnable(gl.GL_PROGRAM_POINT_SIZE)
        else:
            gl.glDisable(gl.GL_PROGRAM_POINT_SIZE)
            gl.glPointSize(float(st.point_size))

    def _read(self, t: dict[str, int], current: int, W: int, H: int, storage: str
              ) -> tuple[Array, Array, Array]:
        gl = self._gl
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, t[f"fbo{current}"])
        gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        if storage == "float":
            color = np.empty((H, W, 4), dtype=np.float32)
            gl.glReadPixels(0, 0, W, H, gl.GL_RGBA, gl.GL_FLOAT, color)
        else:
            raw = np.empty((H, W, 4), dtype=np.uint8)
            gl.glReadPixels(0, 0, W, H, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, raw)
            color = raw.astype(np.float32) / np.float32(255.0)
        depth = np.empty((H, W), dtype=np.float32)
        gl.glReadPixels(0, 0, W, H, gl.GL_DEPTH_COMPONENT, gl.GL_FLOAT, depth)
        stencil = np.empty((H, W), dtype=np.uint8)
        gl.glReadPixels(0, 0, W, H, gl.GL_STENCIL_INDEX, gl.GL_UNSIGNED_BYTE, stencil)
        # glReadPixels rows are bottom-up; a Frame's row 0 is the top
        return color[::-1].copy(), depth[::-1].copy(), stencil[::-1].copy()
