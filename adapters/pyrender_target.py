"""pyrender on Mesa (llvmpipe) through EGL, OSMesa as the fallback: two targets.

``pyrender`` — real pyrender rendering (``pyrender.Scene``, a ``Mesh`` of ``Primitive``s, a
camera, ``OffscreenRenderer``) with the course's shading (unlit, Phong, Blinn-Phong, GL
fixed function, Lambert; per vertex or per fragment; directional, point and spot lights with
attenuation and spot parameters) as GLSL given to pyrender's renderer through its program
cache. The main framebuffer set-up is replaced by a single-sample one (MSAA off) with an
RGBA32F colour buffer (an RGBA8 one for ``unorm8`` cases) read back with ``glReadPixels``;
depth is read back as window-space depth, exactly what the depth buffer holds, for any
projection (pyrender's own conversion assumes a perspective camera).

``pyrender-pbr`` — pyrender's own metallic-roughness shading, with the case's material and
lights converted as a pyrender user would; its model differs from the reference's, so its
frames say so (``meta["model"] = "pyrender-pbr"``) and its verdicts are informative.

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
from typing import Any

import numpy as np

from renderconf import __version__
from renderconf.adapters import NotSupported
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case, Light
from renderconf.model.frame import Frame
from renderconf.model.scene import Draw, Scene, resolve

Array = np.ndarray

MAX_LIGHTS = 8
#: gl_FragDepth step between consecutive primitives when the depth test is off (a 24-bit
#: depth buffer keeps every step distinct; 2^22 − 1 primitives at most).
ORDER_STEP_LOG2 = 22
MAX_ORDERED_PRIMITIVES = 2**ORDER_STEP_LOG2 - 1
MODELS = {"unlit": 0, "phong": 1, "blinn-phong": 2, "gl-fixed-function": 3, "lambert": 4}
HDR_MODES = {"clamp": 0, "max-normalize": 1, "none": 2}
ENCODINGS = {"linear": 0, "srgb": 1, "gamma": 2}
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
    "phong", "blinn-phong", "gl-fixed-function", "lambert",
})
COURSE_FEATURES = _COMMON | {
    "clip-space-input", "alpha-blend", "blend-encoded-space", "flat-interpolation",
    "noperspective-interpolation", "per-vertex-lighting", "hdr-max-normalize",
    "color-material",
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
# The course's shading in GLSL (pyrender's attribute layout)
# --------------------------------------------------------------------------------------

VERTEX_SHADER = """
layout(location = 0) in vec3 position;
layout(location = NORMAL_LOC) in vec3 normal;
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;  // (w, draw-order base)
layout(location = TEXCOORD_1_LOC) in vec2 texcoord_1;  // (point size, light per fragment)
layout(location = COLOR_0_LOC) in vec4 color_0;
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 M;  // the node's pose (identity here); inst_m is the draw's model matrix
uniform mat4 V;
uniform mat4 P;

COLOR_INTERP out vec4 v_color;
GEOM_INTERP out vec3 v_world;
GEOM_INTERP out vec3 v_normal;
flat out float v_order;
flat out float v_per_fragment;

void main() {
    mat4 model = M * inst_m;
    vec4 world_h = model * vec4(position, texcoord_0.x);
    float w = world_h.w != 0.0 ? world_h.w : 1.0;
    v_world = world_h.xyz / w;
    v_normal = transpose(inverse(mat3(model))) * normal;  // the normal matrix (M^-1)^T
    gl_Position = P * (V * world_h);
    gl_PointSize = texcoord_1.x;
    v_order = texcoord_0.y;
    v_per_fragment = texcoord_1.y;
    vec4 c = color_0;
#if MODEL != 0 && PER_VERTEX
    if (texcoord_1.y < 0.5) c = hdr(shade(v_world, v_normal, color_0));  // Gouraud
#endif
    v_color = c;
}
"""

FRAGMENT_SHADER = """
COLOR_INTERP in vec4 v_color;
GEOM_INTERP in vec3 v_world;
GEOM_INTERP in vec3 v_normal;
flat in float v_order;
flat in float v_per_fragment;

out vec4 frag_color;

void main() {
    vec4 c = v_color;
#if MODEL == 0
    c = hdr(c);
#elif PER_VERTEX
    if (v_per_fragment > 0.5) c = hdr(shade(v_world, v_normal, v_color));
#else
    c = hdr(shade(v_world, v_normal, v_color));
#endif
    frag_color = encode(c);
#if DEPTH_ORDER
    // the depth test is off in the case: every fragment must pass pyrender's GL_LESS
    gl_FragDepth = 1.0 - (v_order + float(gl_PrimitiveID) + 1.0) * exp2(-float(ORDER_STEP_LOG2));
#endif
}
"""

#: shade.py's equations, one to one (world space; 0^0 = 1; a zero vector normalises to 0).
LIGHTING = """
const float PI = 3.14159265358979323846;
struct CourseLight {
    int type;            // 0 directional, 1 point, 2 spot
    vec3 direction;      // unit, where the light travels
    vec3 position;
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    vec3 attenuation;    // k_c, k_l, k_q
    int spot_mitsuba;
    float cos_cutoff;
    float cutoff_deg;
    float exponent;
    float beam_width_deg;
};
uniform CourseLight u_lights[MAX_LIGHTS];
uniform int u_n_lights;
uniform vec4 u_ambient;
uniform vec4 u_diffuse;
uniform vec4 u_specular;
uniform vec4 u_emission;
uniform float u_shininess;
uniform ivec4 u_color_material;  // ambient, diffuse, specular, emission follow the colour
uniform vec3 u_scene_ambient;
uniform vec3 u_eye;
uniform vec3 u_viewer_direction;
uniform int u_local_viewer;
uniform float u_hdr_max;
uniform float u_gamma;

vec3 safe_normalize(vec3 v) {
    float len = length(v);
    return len > 0.0 ? v / len : vec3(0.0);
}

float spow(float x, float s) {  // max(x, 0)^s with 0^0 = 1
    if (s == 0.0) return 1.0;
    return x > 0.0 ? pow(x, s) : 0.0;
}

vec4 shade(vec3 p, vec3 normal_in, vec4 col) {
    vec3 n = safe_normalize(normal_in);
    vec3 v = u_local_viewer != 0 ? safe_normalize(u_eye - p) : u_viewer_direction;
    vec4 A = u_color_material.x != 0 ? col : u_ambient;
    vec4 D = u_color_material.y != 0 ? col : u_diffuse;
    vec4 S = u_color_material.z != 0 ? col : u_specular;
    vec4 E = u_color_material.w != 0 ? col : u_emission;
#if MODEL == 4
    vec3 rgb = u_scene_ambient * D.rgb;
#elif MODEL == 3
    vec3 rgb = E.rgb + u_scene_ambient * A.rgb;
#else
    vec3 rgb = u_scene_ambient * A.rgb;
#endif
    for (int i = 0; i < u_n_lights; ++i) {
        vec3 l;
        float att = 1.0;
        if (u_lights[i].type == 0) {
            l = -u_lights[i].direction;
        } else {
            vec3 to_light = u_lights[i].position - p;
            float d = length(to_light);
            l = safe_normalize(to_light);
            vec3 k = u_lights[i].attenuation;
            att = 1.0 / (k.x + k.y * d + k.z * d * d);
        }
        float spot = 1.0;
        if (u_lights[i].type == 2) {
            float c = dot(-l, u_lights[i].direction);
            if (u_lights[i].spot_mitsuba != 0) {
                float theta = degrees(acos(clamp(c, -1.0, 1.0)));
                spot = clamp((u_lights[i].cutoff_deg - theta)
                             / (u_lights[i].cutoff_deg - u_lights[i].beam_width_deg), 0.0, 1.0);
            } else {
                spot = c >= u_lights[i].cos_cutoff ? spow(c, u_lights[i].exponent) : 0.0;
            }
        }
        float f = att * spot;
        float nl = dot(n, l);
        float diffuse = max(nl, 0.0);
#if MODEL == 1
        vec3 r = 2.0 * nl * n - l;
        float spec = spow(dot(r, v), u_shininess);
        rgb += u_lights[i].ambient * A.rgb + f * (u_lights[i].diffuse * D.rgb * diffuse
                                                  + u_lights[i].specular * S.rgb * spec);
#elif MODEL == 2
        float spec = spow(dot(n, safe_normalize(l + v)), u_shininess);
        rgb += u_lights[i].ambient * A.rgb + f * (u_lights[i].diffuse * D.rgb * diffuse
                                                  + u_lights[i].specular * S.rgb * spec);
#elif MODEL == 3
        float spec = nl > 0.0 ? spow(dot(n, safe_normalize(l + v)), u_shininess) : 0.0;
        rgb += f * (u_lights[i].ambient * A.rgb + u_lights[i].diffuse * D.rgb * diffuse
                    + u_lights[i].specular * S.rgb * spec);
#elif MODEL == 4
        rgb += D.rgb / PI * u_lights[i].diffuse * f * diffuse;
#endif
    }
    return vec4(rgb, D.a);
}

vec4 hdr(vec4 c) {
#if HDR == 0
    return clamp(c, 0.0, 1.0);
#elif HDR == 1
    if (u_hdr_max > 0.0) c.rgb = c.rgb / u_hdr_max;
    return clamp(c, 0.0, 1.0);
#else
    return c;
#endif
}

float srgb_encode(float v) {  // IEC 61966-2-1, mirrored for negative values
    float a = abs(v);
    float e = a <= 0.0031308 ? 12.92 * a : 1.055 * pow(a, 1.0 / 2.4) - 0.055;
    return sign(v) * e;
}

vec4 encode(vec4 c) {
#if ENCODING == 1
    return vec4(srgb_encode(c.r), srgb_encode(c.g), srgb_encode(c.b), c.a);
#elif ENCODING == 2
    return vec4(sign(c.rgb) * pow(abs(c.rgb), vec3(1.0 / u_gamma)), c.a);
#else
    return c;
#endif
}
"""

#: attribute locations as pyrender numbers them for a primitive with normals, both texture
#: coordinates and colours (every primitive here has all four)
LOCATIONS = {"NORMAL_LOC": 1, "TEXCOORD_0_LOC": 2, "TEXCOORD_1_LOC": 3, "COLOR_0_LOC": 4,
             "INST_M_LOC": 5}


@dataclass(frozen=True)
class Variant:
    """What a case's program is compiled for."""

    model: str
    per_vertex: bool
    interpolation: str
    hdr: str
    encoding: str
    depth_order: bool

    def source(self, stage: str) -> str:
        geom = "noperspective" if self.interpolation == "noperspective" else "smooth"
        defines = {"MODEL": MODELS[self.model], "PER_VERTEX": int(self.per_vertex),
                   "HDR": HDR_MODES[self.hdr], "ENCODING": ENCODINGS[self.encoding],
                   "DEPTH_ORDER": int(self.depth_order), "MAX_LIGHTS": MAX_LIGHTS,
                   "ORDER_STEP_LOG2": ORDER_STEP_LOG2, **LOCATIONS}
        head = "#version 330 core\n" + "".join(f"#define {k} {v}\n" for k, v in
                                               defines.items())
        head += f"#define COLOR_INTERP {self.interpolation}\n#define GEOM_INTERP {geom}\n"
        body = VERTEX_SHADER if stage == "vertex" else FRAGMENT_SHADER
        return head + LIGHTING + body


# --------------------------------------------------------------------------------------
# CPU-side helpers (closed forms)
# --------------------------------------------------------------------------------------

def _encode(rgba: Array, encoding: str, gamma: float) -> Array:
    """Linear → the output encoding on R, G, B (sRGB piecewise or a power law), mirrored
    for negative values; alpha unchanged."""
    out = np.array(rgba, dtype=np.float64)
    v = out[..., :3]
    a = np.abs(v)
    if encoding == "srgb":
        e = np.where(a <= 0.0031308, 12.92 * a, 1.055 * a ** (1 / 2.4) - 0.055)
        out[..., :3] = np.sign(v) * e
    elif encoding == "gamma":
        out[..., :3] = np.sign(v) * a ** (1.0 / gamma)
    return out


def hdr_max(scene: Scene) -> float:
    """The divisor of ``hdr = "max-normalize"``: the largest RGB channel the model's
    equation reaches with every cosine, highlight, spot factor and attenuation at 1,
    over all draws (colour-tracked material colours at their largest vertex colour)."""
    sh = scene.shading
    best = 0.0
    tracks = {"ambient": ("ambient",), "diffuse": ("diffuse",), "specular": ("specular",),
              "emission": ("emission",), "ambient_and_diffuse": ("ambient", "diffuse"),
              "none": ()}[sh.color_material]
    for d in scene.draws:
        brightest = np.asarray(d.colors, dtype=np.float64)[:, :3].max(axis=0)
        if sh.model == "unlit":
            best = max(best, float(brightest.max()))
            continue
        m = {k: (brightest if k in tracks else np.asarray(getattr(d.material, k))[:3])
             for k in ("ambient", "diffuse", "specular", "emission")}
        a_cs = np.asarray(sh.scene_ambient)[:3]
        if sh.model == "lambert":
            total = a_cs * m["diffuse"] + m["diffuse"] / np.pi * sum(
                (np.asarray(li.diffuse) for li in scene.lights), np.zeros(3))
        else:
            total = a_cs * m["ambient"] + sum(
                (np.asarray(li.ambient) * m["ambient"] + np.asarray(li.diffuse) * m["diffuse"]
                 + np.asarray(li.specular) * m["specular"] for li in scene.lights), np.zeros(3))
            if sh.model == "gl-fixed-function":
                total = total + m["emission"]
        best = max(best, float(np.max(total)))
    return best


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


def _blend_mode(draw: Draw, encoding: str, pbr: bool) -> str:
    """pyrender's alphaMode for the draw, or NotSupported with the reason."""
    b = draw.state.blend
    if not b.enabled:
        return "OPAQUE"
    factors = (b.src, b.dst, b.src_alpha or b.src, b.dst_alpha or b.dst)
    if factors != PYRENDER_BLEND * 2 or {b.equation, b.equation_alpha or b.equation} != {"add"}:
        raise NotSupported(
            f"draw {draw.index}: blending ({b.src}, {b.dst}; alpha {factors[2]}, {factors[3]};"
            f" {b.equation}) is not what pyrender can do: {_BLEND_WHY}")
    if encoding != "linear" and (b.space == "linear" or pbr):
        raise NotSupported(f"draw {draw.index}: blending in linear light with a "
                           f"{encoding} output needs an sRGB framebuffer; pyrender has none")
    return "BLEND"


def _check_state(scene: Scene, pbr: bool) -> bool:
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
        _blend_mode(d, case.output.encoding, pbr)
    if len(scene.lights) > MAX_LIGHTS and scene.shading.model != "unlit":
        raise NotSupported(f"{len(scene.lights)} lights: this target's shader has "
                           f"{MAX_LIGHTS} at most")
    if not depth_on and sum(len(d.indices) for d in scene.draws) > MAX_ORDERED_PRIMITIVES:
        raise NotSupported("too many primitives to order with gl_FragDepth (the depth test "
                           "is off, pyrender's is on)")
    if scene.shading.model != "unlit":
        mats = {d.material for d in scene.draws}
        if len(mats) > 1:
            raise NotSupported("lit draws with different materials: pyrender binds only its "
                               "own material factors per primitive")
    return depth_on


# --------------------------------------------------------------------------------------
# The adapter
# --------------------------------------------------------------------------------------

class _GL:
    """The process's pyrender objects: one OffscreenRenderer (one GL context), its
    renderer with the framebuffer set-up replaced, and the program cache."""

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
        self.fbos: dict[tuple[int, int, int], tuple[int, int, int]] = {}
        self.target: tuple[int, int, int] | None = None
        self.target_internal = 0
        self.float_ok = self._probe_float()
        _install_framebuffer(self)

    def _string(self, name: int) -> str:
        raw = self.GL.glGetString(name)
        return raw.decode() if isinstance(raw, bytes) else str(raw)

    def framebuffer(self, width: int, height: int, internal: int) -> tuple[int, int, int]:
        """A single-sample framebuffer (colour ``internal``, DEPTH_COMPONENT24), cached."""
        GL = self.GL
        key = (width, height, internal)
        if key not in self.fbos:
            color, depth = GL.glGenRenderbuffers(2)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, color)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, internal, width, height)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, depth)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, width, height)
            fbo = GL.glGenFramebuffers(1)
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0,
                                         GL.GL_RENDERBUFFER, color)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT,
                                         GL.GL_RENDERBUFFER, depth)
            status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
            if status != GL.GL_FRAMEBUFFER_COMPLETE:
                GL.glDeleteFramebuffers(1, [fbo])
                GL.glDeleteRenderbuffers(2, [color, depth])
                raise RuntimeError(f"framebuffer {width}×{height} format {internal:#x} "
                                   f"incomplete: {status:#x}")
            self.fbos[key] = (int(fbo), int(color), int(depth))
        return self.fbos[key]

    def _probe_float(self) -> bool:
        try:
            self.framebuffer(4, 4, self.GL.GL_RGBA32F)
        except Exception:
            return False
        return True

    def read(self, width: int, height: int) -> tuple[Array, Array]:
        """Colour (RGBA float32) and window-space depth of the current framebuffer, row 0
        at the top. An RGBA8 buffer is read as its bytes and divided by 255 here (the
        frame's contract, correctly rounded): GL's own byte → float conversion on llvmpipe
        is ``k·float32(1/255)``, one float32 ulp above ``k/255`` for some k."""
        GL = self.GL
        assert self.target is not None
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self.target[0])
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        depth = np.empty((height, width), dtype=np.float32)
        if self.target_internal == GL.GL_RGBA8:
            raw = np.empty((height, width, 4), dtype=np.uint8)
            GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, raw)
            color = (raw / 255.0).astype(np.float32)
        else:
            color = np.empty((height, width, 4), dtype=np.float32)
            GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_FLOAT, color)
        GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, depth)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, 0)
        return color[::-1].copy(), depth[::-1].copy()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.offscreen._platform.make_current()
            for fbo, color, depth in self.fbos.values():
                self.GL.glDeleteFramebuffers(1, [fbo])
                self.GL.glDeleteRenderbuffers(2, [color, depth])
            self.fbos.clear()
            self.renderer._program_cache = self.default_cache
            self.course_cache.clear()
            self.offscreen.delete()


def _install_framebuffer(gl: _GL) -> None:
    """Replace the renderer's main framebuffer set-up (4× MSAA RGBA8 + a blit, 8-bit
    readback) by the current single-sample target and our own float readback."""
    r = gl.renderer

    def configure() -> None:
        assert gl.target is not None
        r._main_fb = r._main_fb_ms = gl.target[0]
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


class PyrenderAdapter:
    """The ``pyrender`` target: pyrender with the course's shading as its shaders."""

    name = "pyrender"
    pbr = False

    def __init__(self) -> None:
        self._gl: _GL | None = None
        self._error: str | None = None
        self._caps: Capabilities | None = None

    # -- set-up -------------------------------------------------------------------------
    def _ensure(self) -> _GL:
        if self._gl is None:
            if self._error is not None:
                raise RuntimeError(self._error)
            try:
                self._gl = _GL()
            except Exception as exc:
                plat = os.environ.get("PYOPENGL_PLATFORM", "?")
                self._error = (f"pyrender could not render here (PYOPENGL_PLATFORM={plat}): "
                               f"{type(exc).__name__}: {exc}")
                hint = "osmesa" if plat == "egl" else "egl"
                self._error += f"; try PYOPENGL_PLATFORM={hint}"
                raise RuntimeError(self._error) from None
        return self._gl

    @property
    def capabilities(self) -> Capabilities:  # type: ignore[override]
        if self._caps is None:
            float_ok = True
            with contextlib.suppress(Exception):
                float_ok = self._ensure().float_ok
            features = set(PBR_FEATURES if self.pbr else COURSE_FEATURES)
            if float_ok:
                features.add("float-output")
            reasons = dict(PBR_NOT_SUPPORTED if self.pbr else NOT_SUPPORTED)
            if float_ok:
                reasons.pop("float-output")
            self._caps = Capabilities(features=frozenset(features), subpixel_bits=8,
                                      tie_rule="left-bottom",
                                      output="float32" if float_ok else "unorm8",
                                      reasons=reasons,
                                      judged_as="perceptual" if self.pbr else None,
                                      informative=self.pbr)
        return self._caps

    def available(self) -> tuple[bool, str]:
        try:
            import_pyrender()
        except Exception as exc:
            return False, (f"pyrender does not import: {type(exc).__name__}: {exc} "
                           "(pip install 'renderconf[pyrender]' then PyOpenGL==3.1.10)")
        try:
            gl = self._ensure()
        except RuntimeError as exc:
            return False, str(exc)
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
            "renderer": f"pyrender ({'metallic-roughness' if self.pbr else 'course GLSL'})",
            "model": "pyrender-pbr" if self.pbr else "course",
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
        depth_on = _check_state(scene, self.pbr)
        if self.pbr:
            pr_scene, flags = self._pbr_scene(gl, scene)
        else:
            pr_scene, flags = self._course_scene(gl, scene, depth_on)
        out = case.output
        unorm8 = out.format == "unorm8" or not gl.float_ok
        internal = gl.GL.GL_RGBA8 if unorm8 else gl.GL.GL_RGBA32F
        gl.offscreen._platform.make_current()
        gl.target = gl.framebuffer(out.width, out.height, internal)
        gl.target_internal = internal
        gl.offscreen.viewport_width, gl.offscreen.viewport_height = out.width, out.height
        # pyrender clears with glClear but never sets the clear depth: set it here
        gl.GL.glClearDepth(out.clear_depth)
        t1 = time.perf_counter()
        try:
            if gl.offscreen._platform.supports_framebuffers():
                color, depth = gl.offscreen.render(pr_scene, flags=flags)
            else:  # OSMesa: pyrender would read its default framebuffer, 8-bit; ours it is
                r = gl.renderer
                r.viewport_width, r.viewport_height = out.width, out.height
                color, depth = r.render(pr_scene,
                                        flags | int(gl.pyrender.RenderFlags.OFFSCREEN))
        finally:
            gl.offscreen._platform.make_current()
            gl.GL.glClearDepth(1.0)
        t2 = time.perf_counter()
        err = gl.GL.glGetError()
        if err != gl.GL.GL_NO_ERROR:
            raise RuntimeError(f"OpenGL error {err:#x} after pyrender's render")
        if self.pbr:
            color = self._pbr_output(color, out.encoding, out.gamma, unorm8)
        meta = {
            "renderer": gl.strings["GL_RENDERER"], "GL_VENDOR": gl.strings["GL_VENDOR"],
            "GL_VERSION": gl.strings["GL_VERSION"], "platform": gl.platform,
            "model": "pyrender-pbr" if self.pbr else "course",
            "readback": "RGBA8" if unorm8 else "RGBA32F",
            "seconds_setup": t1 - t0, "seconds_draw": t2 - t1,
            "seconds": time.perf_counter() - t0,
        }
        if self.pbr:
            meta["note"] = ("pyrender's own metallic-roughness shading (GGX, Schlick, "
                            "pow(1/2.2)); its model differs from the reference's: judge "
                            "it perceptually, its verdicts are informative")
        keep_depth = depth_on or "depth" in case.case.checks
        return Frame(color=np.ascontiguousarray(color, dtype=np.float32),
                     encoding=out.encoding, depth=depth if keep_depth else None, meta=meta)

    def _course_scene(self, gl: _GL, scene: Scene, depth_on: bool) -> tuple[Any, int]:
        pyrender = gl.pyrender
        case = scene.case
        sh = scene.shading
        variant = Variant(model=sh.model, per_vertex=sh.frequency == "per-vertex",
                          interpolation=sh.interpolation, hdr=sh.hdr,
                          encoding=case.output.encoding, depth_order=not depth_on)
        gl.offscreen._platform.make_current()
        cache = gl.course_cache
        gl.renderer._program_cache = cache
        cache.current = variant
        prog = cache.program(variant)
        self._set_uniforms(prog, scene)
        primitives = []
        base = 0
        for d in scene.draws:
            n = len(d.positions)
            normals = d.normals if d.normals is not None else np.zeros((n, 3))
            per_fragment = 1.0 if d.primitive != "triangles" else 0.0
            tex0 = np.stack([d.positions[:, 3], np.full(n, float(base))], axis=1)
            tex1 = np.stack([np.full(n, d.state.point_size), np.full(n, per_fragment)], axis=1)
            primitives.append(self._primitive(pyrender, d, normals, tex0, tex1, d.colors,
                                              self._course_material(pyrender, d, case)))
            base += len(d.indices)
        return self._assemble(pyrender, scene, primitives), int(pyrender.RenderFlags.FLAT)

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
    def _course_material(pyrender: Any, d: Draw, case: Case) -> Any:
        mode = _blend_mode(d, case.output.encoding, False)
        return pyrender.MetallicRoughnessMaterial(alphaMode=mode,
                                                  doubleSided=d.state.cull == "none")

    @staticmethod
    def _assemble(pyrender: Any, scene: Scene, primitives: list[Any],
                  ambient: Array | None = None) -> Any:
        out = scene.case.output
        bg = _encode(np.asarray(out.clear_color, dtype=np.float64), out.encoding, out.gamma)
        kw: dict[str, Any] = {"bg_color": bg}
        if ambient is not None:
            kw["ambient_light"] = ambient
        pr_scene = pyrender.Scene(**kw)
        pr_scene.add(pyrender.Mesh(primitives=primitives))
        camera = _MatrixCamera.make(pyrender, scene.projection)
        pr_scene.add(camera, pose=np.linalg.inv(scene.view))
        return pr_scene

    @staticmethod
    def _set_uniforms(prog: Any, scene: Scene) -> None:
        sh = scene.shading
        prog._bind()
        try:
            def put(name: str, value: Any) -> None:
                if isinstance(value, bool):
                    value = int(value)
                if isinstance(value, (list, tuple)):
                    value = np.asarray(value, dtype=np.float64)
                prog.set_uniform(name, value)

            put("u_scene_ambient", np.asarray(sh.scene_ambient[:3], dtype=np.float64))
            put("u_eye", np.asarray(scene.eye, dtype=np.float64))
            put("u_viewer_direction", np.asarray(scene.viewer_direction, dtype=np.float64))
            put("u_local_viewer", sh.viewer == "local")
            put("u_hdr_max", float(hdr_max(scene)))
            put("u_gamma", float(scene.case.output.gamma))
            tracks = {"none": (0, 0, 0, 0), "ambient": (1, 0, 0, 0), "diffuse": (0, 1, 0, 0),
                      "specular": (0, 0, 1, 0), "emission": (0, 0, 0, 1),
                      "ambient_and_diffuse": (1, 1, 0, 0)}[sh.color_material]
            put("u_color_material", np.asarray(tracks, dtype=np.int32))
            if scene.draws:
                m = scene.draws[0].material
                for key in ("ambient", "diffuse", "specular", "emission"):
                    put(f"u_{key}", np.asarray(getattr(m, key), dtype=np.float64))
                put("u_shininess", float(m.shininess))
            put("u_n_lights", len(scene.lights))
            for i, light in enumerate(scene.lights):
                for key, value in _light_uniforms(light).items():
                    put(f"u_lights[{i}].{key}", value)
        finally:
            prog._unbind()

    # -- pyrender's own shading ---------------------------------------------------------
    def _pbr_scene(self, gl: _GL, scene: Scene) -> tuple[Any, int]:
        pyrender = gl.pyrender
        case = scene.case
        sh = scene.shading
        if any(np.any(d.positions[:, 3] != 1.0) for d in scene.draws):
            raise NotSupported("w ≠ 1: pyrender's own vertex shader has vec3 positions")
        gl.renderer._program_cache = gl.default_cache
        primitives = []
        for d in scene.draws:
            n = len(d.positions)
            normals = d.normals if d.normals is not None else np.zeros((n, 3))
            m = d.material
            # a pyrender user's conversion: diffuse → base colour, Phong exponent → GGX
            # roughness sqrt(2/(s+2)), no metal, emission → emissive factor
            roughness = float(np.sqrt(2.0 / (m.shininess + 2.0)))
            mat = pyrender.MetallicRoughnessMaterial(
                baseColorFactor=np.asarray(m.diffuse, dtype=np.float64), metallicFactor=0.0,
                roughnessFactor=roughness,
                emissiveFactor=(np.asarray(m.emission[:3], dtype=np.float64)
                                if sh.model == "gl-fixed-function" else np.zeros(3)),
                alphaMode=_blend_mode(d, case.output.encoding, True),
                doubleSided=d.state.cull == "none")
            colors = d.colors if sh.color_material in ("diffuse", "ambient_and_diffuse") \
                else None
            primitives.append(self._primitive(pyrender, d, normals, None, None, colors, mat))
        ambient = np.asarray(sh.scene_ambient[:3], dtype=np.float64) + sum(
            (np.asarray(li.ambient, dtype=np.float64) for li in scene.lights), np.zeros(3))
        pr_scene = self._assemble(pyrender, scene, primitives, ambient=ambient)
        for light in scene.lights:
            node_light, pose = _pbr_light(pyrender, light, physical=sh.model == "lambert")
            pr_scene.add(node_light, pose=pose)
        return pr_scene, int(pyrender.RenderFlags.NONE)

    @staticmethod
    def _pbr_output(color: Array, encoding: str, gamma: float, unorm8: bool) -> Array:
        """pyrender's shader ends in ``pow(c, 1/2.2)``: decode that, encode as the case
        says (quantised again to 8 bits for unorm8)."""
        rgba = color.astype(np.float64)
        rgba[..., :3] = np.clip(rgba[..., :3], 0.0, 1.0) ** 2.2
        enc = _encode(rgba, encoding, gamma)
        if unorm8:
            enc = np.floor(255.0 * np.clip(enc, 0.0, 1.0) + 0.5) / 255.0
        return enc.astype(np.float32)


class PyrenderPBRAdapter(PyrenderAdapter):
    """The ``pyrender-pbr`` target: pyrender's own metallic-roughness shading."""

    name = "pyrender-pbr"
    pbr = True


def _light_uniforms(light: Light) -> dict[str, Any]:
    kind = {"directional": 0, "point": 1, "spot": 2}[light.type]
    direction = np.zeros(3)
    if light.direction is not None:
        d = np.asarray(light.direction, dtype=np.float64)
        norm = np.linalg.norm(d)
        direction = d / norm if norm > 0 else d
    return {
        "type": kind, "direction": direction,
        "position": np.asarray(light.position if light.position is not None else (0, 0, 0),
                               dtype=np.float64),
        "ambient": np.asarray(light.ambient, dtype=np.float64),
        "diffuse": np.asarray(light.diffuse, dtype=np.float64),
        "specular": np.asarray(light.specular, dtype=np.float64),
        "attenuation": np.asarray(light.attenuation, dtype=np.float64),
        "spot_mitsuba": int(light.spot_model == "mitsuba"),
        "cos_cutoff": float(np.cos(np.radians(light.spot_cutoff_deg))),
        "cutoff_deg": float(light.spot_cutoff_deg),
        "exponent": float(light.spot_exponent),
        "beam_width_deg": float(light.spot_beam_width_deg or 0.0),
    }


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
