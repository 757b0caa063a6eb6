"""The ``wgpu`` target: WebGPU (WGSL) through wgpu-py on Vulkan, Mesa's lavapipe by default.

One device per adapter, kept for the whole run; no canvas: each case is drawn into
textures and copied to buffers. The adapter is chosen by name (``llvmpipe``, Vulkan
backend: Mesa's lavapipe), with the Vulkan loader pointed at lavapipe's ICD
(``VK_ICD_FILENAMES``, unless set), so that a machine with a GPU still renders — and
reports — the same driver; ``RENDERCONF_WGPU_ADAPTER`` names another adapter by a part of
its device name (a vendor's Vulkan driver).

Conventions WebGPU does not share with GL, and how the case is mapped exactly
(docs/targets/wgpu.md):

- clip z: WebGPU's clip volume is ``0 ≤ z' ≤ w`` (NDC z in [0, 1]), GL's ``−w ≤ z ≤ w``;
  the case's GL projection is left as it is and followed by ``z' = (z + w)/2``
  (:data:`GL_TO_WEBGPU_Z`), which maps GL's clip volume onto WebGPU's and, with the
  viewport's depth range ``[n, f]``, gives GL's window depth ``n + (f − n)(z/w + 1)/2``
  (GL 4.6 §13.8.1) — the same depth, the same clipping;
- framebuffer y points down: the viewport's origin is its top-left corner
  (``y_wgpu = H − y − h``), texture row 0 is the top row (the frame's own convention, so
  readback needs no flip); NDC y up as in GL, so a counter-clockwise triangle in NDC is
  ``ccw`` in both;
- the provoking vertex of ``flat`` interpolation is the first (WGSL ``@interpolate(flat)``),
  GL's the last: triangles are drawn with their indices rotated, lines with vertices of
  their own carrying the last one's colour (:func:`vertex_streams`): the same pixels;
- no line width, no point size, no gamma framebuffer, no depth range with ``n > f``
  (``setViewport`` requires ``minDepth ≤ maxDepth``), no 24-bit fixed-point depth that the
  API guarantees (``depth24plus`` may be float): such cases are ``not-supported``.

Shading is the target's own WGSL (``adapters/wgsl/``, the course lighting in
``lighting.wgsl``), with the same per-draw values as the GL targets
(:func:`renderconf.adapters.gl.lighting_uniforms`) packed into one uniform buffer. Storage
and encoding as on ``moderngl``: ``rgba32float`` (two textures, re-encoded by a full-screen
pass where a draw blends in encoded space and at the end), ``rgba8unorm``, or
``rgba8unorm-srgb``, its bytes copied to and from an ``rgba8unorm`` texture for draws that
blend in encoded space (GL's ``GL_FRAMEBUFFER_SRGB`` off; wgpu-py 0.32 has no view
formats). Depth and stencil: ``depth32float-stencil8``.
"""

from __future__ import annotations

import importlib.resources
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.adapters.gl import MAX_LIGHTS, MODELS, lighting_uniforms
from renderconf.adapters.gl import vertex_colors as linear_vertex_colors
from renderconf.adapters.moderngl_target import ModernGLAdapter
from renderconf.adapters.output import encode
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case, State
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import Draw, Scene, resolve

Array = np.ndarray

#: GL's clip z onto WebGPU's: ``z' = (z + w)/2`` (x, y, w unchanged). −w ↦ 0, w ↦ w.
GL_TO_WEBGPU_Z = np.array([[1.0, 0.0, 0.0, 0.0],
                           [0.0, 1.0, 0.0, 0.0],
                           [0.0, 0.0, 0.5, 0.5],
                           [0.0, 0.0, 0.0, 1.0]])

#: Mesa's lavapipe ICD manifest (Debian's mesa-vulkan-drivers)
LAVAPIPE_ICD = Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json")
#: the device name the adapter is chosen by (lavapipe reports ``llvmpipe (LLVM …)``)
ADAPTER_NAME = "llvmpipe"
#: subpixel bits of Mesa's rasterizer (lavapipe shares llvmpipe's: Vulkan's
#: ``subPixelPrecisionBits`` = 8); WebGPU exposes no such limit
LAVAPIPE_SUBPIXEL_BITS = 8
#: the coarsest grid Vulkan allows (``subPixelPrecisionBits`` ≥ 4, Vulkan 1.3, "Required
#: Limits"): what another adapter is judged as, its own limit being unknown to WebGPU
VULKAN_MIN_SUBPIXEL_BITS = 4
#: Mesa's Vulkan vendor id (``VK_VENDOR_ID_MESA``), which lavapipe reports
MESA_VENDOR_ID = 0x10005
#: the tie rule Mesa's rasterizer applies to a Vulkan framebuffer, in the suite's y-up
#: window space: its top-left rule with the origin at the top-left (y down), which seen
#: with y up is left edges and top edges in (:meth:`WgpuAdapter.precision`)
LAVAPIPE_TIE_RULE = "left-top"

#: colour storage → the texture format drawn into (sRGB storage also has an ``rgba8unorm``
#: texture for draws in encoded space)
COLOR_FORMATS = {"float": "rgba32float", "unorm8": "rgba8unorm", "srgb8": "rgba8unorm-srgb"}
#: the case's depth_format → WebGPU's format (the only one WebGPU guarantees to be 32-bit
#: float with a stencil aspect, and copyable; feature ``depth32float-stencil8``)
DEPTH_FORMATS = {"float32": "depth32float-stencil8"}
#: the device features the target needs: float32 depth with stencil, blending into
#: rgba32float
FEATURES_NEEDED = ("depth32float-stencil8", "float32-blendable")

#: the case's names → WebGPU's (WebGPU §23.3.6 compare functions, §23.3.14 blend state,
#: §23.3.15 stencil operations)
COMPARE = {"never": "never", "less": "less", "equal": "equal", "lequal": "less-equal",
           "greater": "greater", "notequal": "not-equal", "gequal": "greater-equal",
           "always": "always"}
STENCIL_OPS = {"keep": "keep", "zero": "zero", "replace": "replace", "incr": "increment-clamp",
               "decr": "decrement-clamp", "invert": "invert", "incr_wrap": "increment-wrap",
               "decr_wrap": "decrement-wrap"}
BLEND_EQUATIONS = {"add": "add", "subtract": "subtract", "reverse_subtract": "reverse-subtract",
                   "min": "min", "max": "max"}
#: GL's blend factors as WebGPU's; ``constant_alpha`` is WebGPU's ``constant`` with the
#: blend constant set to (A_c, A_c, A_c, A_c) (:func:`blend_constant`)
BLEND_FACTORS = {
    "zero": "zero", "one": "one", "src_color": "src", "one_minus_src_color": "one-minus-src",
    "dst_color": "dst", "one_minus_dst_color": "one-minus-dst", "src_alpha": "src-alpha",
    "one_minus_src_alpha": "one-minus-src-alpha", "dst_alpha": "dst-alpha",
    "one_minus_dst_alpha": "one-minus-dst-alpha", "constant_color": "constant",
    "one_minus_constant_color": "one-minus-constant", "constant_alpha": "constant",
    "one_minus_constant_alpha": "one-minus-constant", "src_alpha_saturate": "src-alpha-saturated"}
CULL = {"none": "none", "back": "back", "front": "front"}
#: the varyings' WGSL interpolation for a case's interpolation (colour, other attributes)
INTERPOLATION = {"smooth": ("@interpolate(perspective)", "@interpolate(perspective)"),
                 "noperspective": ("@interpolate(linear)", "@interpolate(linear)"),
                 "flat": ("@interpolate(flat)", "@interpolate(perspective)")}
#: bytes per row of a texture-to-buffer copy must be a multiple of this (WebGPU §13.2)
ROW_ALIGNMENT = 256
#: floats in the uniform buffer (lighting.wgsl ``Uniforms``: 1552 bytes)
UNIFORM_FLOATS = 388
#: float offset of the light array, and floats per light (9 vec4)
LIGHTS_AT, LIGHT_FLOATS = 100, 36


def wgsl_source(name: str) -> str:
    """The text of ``adapters/wgsl/<name>`` (package data)."""
    return (importlib.resources.files("renderconf.adapters") / "wgsl" / name).read_text()


def webgpu_mvp(scene: Scene, draw: Draw) -> Array:
    """``Z · P · V · M`` in double precision, Z = :data:`GL_TO_WEBGPU_Z`."""
    return GL_TO_WEBGPU_Z @ scene.projection @ scene.view @ draw.model


def _vec4(values: Any, fill: float = 0.0) -> list[float]:
    v = [float(x) for x in values][:4]
    return v + [fill] * (4 - len(v))


def _pack_light(f: Array, at: int, values: dict[str, Any], i: int) -> None:
    """Light ``i`` of the GL light arrays into the WGSL ``Light`` at float offset ``at``."""
    slots = [
        (values["u_light_type"][i], values["u_spot_model"][i]),
        (values["u_spot_cos_cutoff"][i], values["u_spot_exponent"][i],
         values["u_spot_cutoff_deg"][i], values["u_spot_beam_deg"][i]),
        values["u_light_dir"][i], values["u_light_position"][i], values["u_ambient_l"][i],
        values["u_diffuse_l"][i], values["u_specular_l"][i], values["u_attenuation"][i],
        values["u_spot_dir"][i]]
    for k, slot in enumerate(slots):
        f[at + 4 * k:at + 4 * k + 4] = _vec4(slot)


def pack_uniforms(scene: Scene, draw: Draw) -> bytes:
    """The uniform buffer of one draw, laid out as lighting.wgsl's ``Uniforms`` (matrices
    column-major, a ``mat3x3`` as three vec4 columns, integers as int32)."""
    values = lighting_uniforms(scene, draw)
    f = np.zeros(UNIFORM_FLOATS, dtype=np.float32)
    ints = f.view(np.int32)
    f[0:16] = webgpu_mvp(scene, draw).T.ravel()
    f[16:32] = np.asarray(draw.model, dtype=np.float64).T.ravel()
    normal = (np.eye(3) if draw.normals is None else np.linalg.inv(draw.model[:3, :3]).T)
    for c in range(3):
        f[32 + 4 * c:35 + 4 * c] = normal[:, c]
    vectors = [values["u_eye"], values["u_viewer_direction"],
               *(values[f"u_{k}_m"] for k in ("ambient", "diffuse", "specular", "emission")),
               *(values[f"u_back_{k}"] for k in ("ambient", "diffuse", "specular", "emission")),
               values["u_scene_ambient"],
               (values["u_shininess"], values["u_back_shininess"], values["u_hdr_max"],
                values["u_gamma"])]
    for k, vec in enumerate(vectors):
        f[44 + 4 * k:48 + 4 * k] = _vec4(vec)
    ints[92:96] = (values["u_viewer_local"], values["u_two_sided"], values["u_normalize"],
                   values["u_color_material"])
    ints[96:100] = (values["u_light_count"], values["u_hdr_mode"], values["u_encoding"], 0)
    for i in range(values["u_light_count"]):
        _pack_light(f, LIGHTS_AT + LIGHT_FLOATS * i, values, i)
    return f.tobytes()


def _not_supported(message: str) -> Exception:
    from renderconf.adapters import NotSupported

    return NotSupported(message)


def blend_constant(state: State) -> tuple[float, ...]:
    """The blend constant: the case's, or (A_c, A_c, A_c, A_c) when the draw's factors use
    GL's ``constant_alpha`` (WebGPU's ``constant`` is the whole RGBA constant);
    NotSupported when it uses both and R, G, B differ from A."""
    b = state.blend
    factors = {b.src, b.dst, b.src_alpha or b.src, b.dst_alpha or b.dst}
    alpha = bool(factors & {"constant_alpha", "one_minus_constant_alpha"})
    color = bool(factors & {"constant_color", "one_minus_constant_color"})
    c = tuple(float(x) for x in b.constant)
    if not alpha:
        return c
    if color and c[:3] != (c[3],) * 3:
        raise _not_supported("constant_color and constant_alpha in one draw with R, G, B ≠ A: "
                             "WebGPU has one blend constant for both")
    return (c[3],) * 4


def _blend_component(equation: str, src: str, dst: str) -> dict[str, str]:
    """One blend component; ``min``/``max`` ignore the factors in GL, and WebGPU requires
    them to be ``one`` (WebGPU §23.3.14.1): the same result."""
    if equation in ("min", "max"):
        src = dst = "one"
    return {"operation": BLEND_EQUATIONS[equation], "src_factor": BLEND_FACTORS[src],
            "dst_factor": BLEND_FACTORS[dst]}


def color_target(state: State, fmt: str) -> dict[str, Any]:
    """The pipeline's colour target: format, blend state (separate alpha), write mask."""
    b = state.blend
    mask = sum(bit for bit, on in zip((1, 2, 4, 8), state.color_mask, strict=True) if on)
    target: dict[str, Any] = {"format": fmt, "write_mask": mask}
    if b.enabled:
        target["blend"] = {
            "color": _blend_component(b.equation, b.src, b.dst),
            "alpha": _blend_component(b.equation_alpha or b.equation, b.src_alpha or b.src,
                                      b.dst_alpha or b.dst)}
    return target


def depth_stencil(state: State) -> dict[str, Any]:
    """The pipeline's depth-stencil state: the depth test and mask (no test: ``always``,
    no write), the stencil test and operations on both faces, read and write masks; no
    depth bias (WebGPU §23.3.16)."""
    d, s = state.depth, state.stencil
    face = ({"compare": COMPARE[s.func], "fail_op": STENCIL_OPS[s.fail],
             "depth_fail_op": STENCIL_OPS[s.depth_fail], "pass_op": STENCIL_OPS[s.pass_]}
            if s.test else {"compare": "always", "fail_op": "keep", "depth_fail_op": "keep",
                            "pass_op": "keep"})
    return {"format": DEPTH_FORMATS["float32"],
            "depth_write_enabled": bool(d.test and d.write),
            "depth_compare": COMPARE[d.func] if d.test else "always",
            "stencil_front": face, "stencil_back": face,
            "stencil_read_mask": s.read_mask if s.test else 0xFF,
            "stencil_write_mask": s.write_mask if s.test else 0,
            "depth_bias": 0, "depth_bias_slope_scale": 0.0, "depth_bias_clamp": 0.0}


def primitive_state(draw: Draw) -> dict[str, Any]:
    """Topology, front face and culling (lines and points are never culled, GL 4.6
    §14.6.1); ``front_and_back`` triangles are not drawn at all (:meth:`WgpuAdapter._draw`)."""
    st = draw.state
    topology = {"triangles": "triangle-list", "lines": "line-list",
                "points": "point-list"}[draw.primitive]
    return {"topology": topology, "front_face": st.front_face,
            "cull_mode": CULL[st.cull] if draw.primitive == "triangles" else "none"}


def check_draw(draw: Draw) -> None:
    """NotSupported for a draw WebGPU cannot express exactly: points larger than one pixel,
    lines wider than one, a reversed depth range."""
    st = draw.state
    if draw.primitive == "points" and st.point_size != 1.0:
        raise _not_supported(f"point_size = {st.point_size}: WebGPU points are one pixel")
    if draw.primitive == "lines" and round(st.line_width) > 1:
        raise _not_supported(f"line_width = {st.line_width}: WebGPU lines are one pixel wide")
    n, f = st.depth_range
    if n > f:
        raise _not_supported(f"depth_range = [{n}, {f}]: WebGPU's viewport needs "
                             "minDepth ≤ maxDepth")


def viewport(state: State, width: int, height: int) -> tuple[float, ...]:
    """GL's viewport (x, y from the bottom, w, h) and depth range as WebGPU's
    ``setViewport(x, y from the top, w, h, minDepth, maxDepth)``; NotSupported for one
    outside the render target (WebGPU validates it is inside)."""
    x, y, w, h = state.viewport or (0, 0, width, height)
    if x < 0 or y < 0 or x + w > width or y + h > height:
        raise _not_supported(f"viewport {[x, y, w, h]} extends past the {width}×{height} "
                             "target: WebGPU's viewport must lie inside it")
    n, f = state.depth_range
    return (float(x), float(height - y - h), float(w), float(h), float(n), float(f))


def vertex_streams(draw: Draw, interpolation: str) -> tuple[list[Array], Array]:
    """The vertex buffers (positions, normals, linear RGBA colours) and the uint32 index
    list of a draw. Flat interpolation takes the provoking vertex's value, the first in
    WebGPU and the last in GL: a triangle's indices are rotated, ``(a, b, c) → (c, a, b)``
    (the same winding and pixels; per-vertex lighting then runs at GL's provoking vertex);
    a line ``(a, b)`` gets vertices of its own, both with b's colour (reversing it could
    change its pixels; lines are lit per fragment, so only the colour is flat)."""
    n = len(draw.positions)
    normals = draw.normals if draw.normals is not None else np.zeros((n, 3))
    streams = [np.asarray(draw.positions), np.asarray(normals),
               np.asarray(linear_vertex_colors(draw))]
    idx = np.asarray(draw.indices, dtype=np.int64).reshape(-1)
    if interpolation == "flat" and draw.primitive == "triangles":
        idx = np.roll(idx.reshape(-1, 3), 1, axis=1).reshape(-1)
    elif interpolation == "flat" and draw.primitive == "lines":
        last = np.repeat(idx.reshape(-1, 2)[:, 1], 2)
        streams = [streams[0][idx], streams[1][idx], streams[2][last]]
        idx = np.arange(len(idx))
    return ([np.ascontiguousarray(a, dtype=np.float32) for a in streams],
            np.ascontiguousarray(idx, dtype=np.uint32))


def padded_row(width: int, texel_bytes: int) -> int:
    """Bytes per row of a texture-to-buffer copy: ``width · texel_bytes`` rounded up to
    :data:`ROW_ALIGNMENT`."""
    row = width * texel_bytes
    return (row + ROW_ALIGNMENT - 1) // ROW_ALIGNMENT * ROW_ALIGNMENT


@dataclass
class _Targets:
    """The colour textures (two for float re-encoding) and the depth-stencil texture of one
    size and storage."""

    colors: list[Any] = field(default_factory=list)
    depth: Any = None
    #: r32float and r32uint textures the depth and stencil are read out through
    readout: list[Any] = field(default_factory=list)


@dataclass(frozen=True)
class _ProgramKey:
    model: int
    lit_vertex: bool
    lit_fragment: bool
    interpolation: str
    encode_out: bool


class WgpuAdapter:
    """WebGPU through wgpu-py on Vulkan (see the module docstring)."""

    name = "wgpu"
    shaders = None  # the built-in WGSL only (for the blending plan shared with moderngl)
    _plan = ModernGLAdapter._plan

    def __init__(self) -> None:
        self._device: Any = None
        self._adapter: Any = None
        self._error: str | None = None
        self._modules: dict[Any, Any] = {}
        self._pipelines: dict[Any, Any] = {}
        self._targets: dict[tuple[int, int, str], _Targets] = {}

    # --- device -------------------------------------------------------------------------

    def _open(self) -> Any:
        if self._device is not None:
            return self._device
        if self._error is not None:
            raise RuntimeError(self._error)
        try:
            self._device = self._request_device()
        except ImportError as exc:
            self._error = f"wgpu-py is not installed ({exc}): pip install 'wgpu==0.32.0'"
        except Exception as exc:
            self._error = f"no WebGPU device: {type(exc).__name__}: {exc}"
        if self._error is not None:
            raise RuntimeError(self._error)
        return self._device

    def _request_device(self) -> Any:
        """The Vulkan adapter whose device name holds :data:`ADAPTER_NAME` (or
        ``RENDERCONF_WGPU_ADAPTER``) and a device with :data:`FEATURES_NEEDED`."""
        wanted = os.environ.get("RENDERCONF_WGPU_ADAPTER", ADAPTER_NAME)
        if wanted == ADAPTER_NAME and LAVAPIPE_ICD.exists():
            os.environ.setdefault("VK_ICD_FILENAMES", str(LAVAPIPE_ICD))
        import wgpu

        found = [a for a in wgpu.gpu.enumerate_adapters_sync()
                 if a.info.get("backend_type") == "Vulkan"
                 and wanted.lower() in str(a.info.get("device", "")).lower()]
        if not found:
            hint = (" (Mesa's lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)"
                    if wanted == ADAPTER_NAME else "")
            raise RuntimeError(f"no Vulkan adapter named {wanted!r}{hint}")
        self._adapter = found[0]
        missing = [f for f in FEATURES_NEEDED if f not in self._adapter.features]
        if missing:
            raise RuntimeError(f"{self._adapter.info['device']} lacks {', '.join(missing)}")
        return self._adapter.request_device_sync(required_features=list(FEATURES_NEEDED))

    def available(self) -> tuple[bool, str]:
        try:
            self._open()
        except RuntimeError as exc:
            return False, str(exc)
        info = self._adapter.info
        return True, (f"wgpu {self._wgpu_version()} on {info['device']} "
                      f"({info['backend_type']}, {info['description']})")

    @staticmethod
    def _wgpu_version() -> str:
        import wgpu

        return str(wgpu.__version__)

    def info(self) -> dict[str, str]:
        self._open()
        info = self._adapter.info
        return {"wgpu": self._wgpu_version(), "device": str(info["device"]),
                "driver": str(info["description"]), "vendor": str(info["vendor"]),
                "backend": str(info["backend_type"]), "adapter_type": str(info["adapter_type"]),
                "subpixel_bits": str(self.precision().subpixel_bits),
                "tie_rule": str(self.precision().tie_rule)}

    def on_lavapipe(self) -> bool:
        """Whether the device is Mesa's lavapipe, by its adapter info: the Vulkan backend,
        Mesa's vendor id (:data:`MESA_VENDOR_ID`), a device named ``llvmpipe …`` and a
        driver description ``Mesa …``. False where no device opens."""
        try:
            self._open()
        except RuntimeError:
            return False
        info = self._adapter.info
        return (info.get("backend_type") == "Vulkan" and info.get("vendor_id") == MESA_VENDOR_ID
                and str(info.get("device", "")).startswith(ADAPTER_NAME)
                and str(info.get("description", "")).startswith("Mesa"))

    def precision(self) -> Precision:
        """What the driver guarantees, not what WebGPU does (it fixes neither).

        On lavapipe: 8 subpixel bits (:data:`LAVAPIPE_SUBPIXEL_BITS`) and the tie rule
        ``left-top`` (:data:`LAVAPIPE_TIE_RULE`). Like GL's specification, Vulkan's leaves
        the tie rule to the implementation; Mesa documents and implements its rasterizer's
        top-left rule relative to the framebuffer's origin — bottom-left for GL drawables
        (hence ``left-bottom`` on the GL targets), top-left for FBOs, D3D and Vulkan. A
        Vulkan/WebGPU framebuffer's y points down, so the edges Mesa calls top are, in the
        suite's y-up window space (docs/design.md §4.2, §5.1), the ones of
        largest y: left and top edges own a centre on them. On any other adapter the grid
        is the coarsest Vulkan allows (``subPixelPrecisionBits`` ≥ 4, Vulkan 1.3
        "Required Limits", :data:`VULKAN_MIN_SUBPIXEL_BITS`) and the tie rule unknown."""
        if self.on_lavapipe():
            return Precision(LAVAPIPE_SUBPIXEL_BITS, LAVAPIPE_TIE_RULE)
        return Precision(VULKAN_MIN_SUBPIXEL_BITS, None)

    @property
    def capabilities(self) -> Capabilities:
        reasons = {"wide-lines": "WebGPU has no line width: lines are one pixel wide"}
        return Capabilities(features=frozenset(set(FEATURES) - set(reasons)),
                            precision=self.precision(), output="float32", reasons=reasons)

    def close(self) -> None:
        for t in self._targets.values():
            for tex in [*t.colors, t.depth, *t.readout]:
                tex.destroy()
        self._targets.clear()
        self._pipelines.clear()
        self._modules.clear()
        if self._device is not None:
            self._device.destroy()
            self._device = None

    # --- shaders and pipelines ----------------------------------------------------------

    def _module(self, key: Any, source: str) -> Any:
        if key not in self._modules:
            self._modules[key] = self._device.create_shader_module(code=source)
        return self._modules[key]

    def _builtin(self, key: _ProgramKey) -> Any:
        color_q, attr_q = INTERPOLATION[key.interpolation]
        head = (f"const MODEL: i32 = {key.model};\n"
                f"const LIT_VERTEX: bool = {str(key.lit_vertex).lower()};\n"
                f"const LIT_FRAGMENT: bool = {str(key.lit_fragment).lower()};\n"
                f"const ENCODE_OUT: bool = {str(key.encode_out).lower()};\n")
        body = wgsl_source("builtin.wgsl").replace("COLOR_Q", color_q).replace("ATTR_Q", attr_q)
        return self._module(key, head + wgsl_source("lighting.wgsl") + body)

    def _converter(self, to_encoded: bool) -> Any:
        head = f"const MODEL: i32 = 0;\nconst DIRECTION: bool = {str(to_encoded).lower()};\n"
        return self._module(("convert", to_encoded),
                            head + wgsl_source("lighting.wgsl") + wgsl_source("convert.wgsl")
                            + wgsl_source("fullscreen.wgsl"))

    def _pipeline(self, key: _ProgramKey, draw: Draw, fmt: str) -> Any:
        st = draw.state
        pkey = (key, fmt, draw.primitive, st.model_dump_json(exclude={"viewport",
                                                                      "depth_range"}))
        if pkey in self._pipelines:
            return self._pipelines[pkey]
        module = self._builtin(key)
        buffers = [{"array_stride": stride, "step_mode": "vertex",
                    "attributes": [{"format": form, "offset": 0, "shader_location": loc}]}
                   for loc, (form, stride) in enumerate(
                       (("float32x4", 16), ("float32x3", 12), ("float32x4", 16)))]
        pipeline = self._device.create_render_pipeline(
            layout="auto", vertex={"module": module, "entry_point": "vs_main",
                                   "buffers": buffers},
            primitive=primitive_state(draw), depth_stencil=depth_stencil(st),
            multisample={"count": 1},
            fragment={"module": module, "entry_point": "fs_main",
                      "targets": [color_target(st, fmt)]})
        self._pipelines[pkey] = pipeline
        return pipeline

    def _convert_pipeline(self, to_encoded: bool) -> Any:
        pkey = ("convert", to_encoded)
        if pkey not in self._pipelines:
            module = self._converter(to_encoded)
            self._pipelines[pkey] = self._device.create_render_pipeline(
                layout="auto", vertex={"module": module, "entry_point": "vs_main"},
                primitive={"topology": "triangle-list"},
                fragment={"module": module, "entry_point": "fs_main",
                          "targets": [{"format": COLOR_FORMATS["float"]}]})
        return self._pipelines[pkey]

    # --- textures -----------------------------------------------------------------------

    def _target(self, width: int, height: int, storage: str, case: Case) -> _Targets:
        """Colour textures of ``storage`` and a ``depth32float-stencil8`` texture, cached
        per size and storage; NotSupported for a depth format WebGPU does not guarantee."""
        import wgpu

        fmt = case.output.depth_format
        if fmt not in DEPTH_FORMATS:
            raise _not_supported(f"depth_format = {fmt!r}: WebGPU's depth24plus may be stored "
                                 "as float and is not copyable; its only 16-bit depth "
                                 "(depth16unorm) has no stencil")
        key = (width, height, storage)
        if key not in self._targets:
            usage = (wgpu.TextureUsage.RENDER_ATTACHMENT | wgpu.TextureUsage.COPY_SRC
                     | wgpu.TextureUsage.TEXTURE_BINDING)
            formats = {"float": [COLOR_FORMATS["float"]] * 2, "unorm8": ["rgba8unorm"],
                       "srgb8": ["rgba8unorm-srgb", "rgba8unorm"]}[storage]
            colors = [self._device.create_texture(size=(width, height, 1), format=f,
                                                  usage=usage | wgpu.TextureUsage.COPY_DST)
                      for f in formats]
            depth = self._device.create_texture(
                size=(width, height, 1), format=DEPTH_FORMATS["float32"],
                usage=wgpu.TextureUsage.RENDER_ATTACHMENT | wgpu.TextureUsage.TEXTURE_BINDING)
            readout = [self._device.create_texture(size=(width, height, 1), format=f,
                                                   usage=usage) for f in ("r32float", "r32uint")]
            self._targets[key] = _Targets(colors, depth, readout)
        return self._targets[key]

    # --- rendering ----------------------------------------------------------------------

    def render(self, case: Case) -> Frame:
        t0 = time.perf_counter()
        device = self._open()
        scene = resolve(case)
        out = case.output
        if len(scene.lights) > MAX_LIGHTS:
            raise _not_supported(f"{len(scene.lights)} lights; the shaders have {MAX_LIGHTS}")
        for draw in scene.draws:
            check_draw(draw)
        storage, spaces = self._plan(case, scene)
        t = self._target(out.width, out.height, storage, case)
        encoder = device.create_command_encoder()
        current, space = self._draw_all(encoder, scene, storage, spaces, t)
        color, depth, stencil = self._read(encoder, t, current, storage, out.width,
                                           out.height)
        produced = ("srgb" if storage == "srgb8"
                    else out.encoding if space == "encoded" else "linear")
        return Frame(color=color, encoding=produced, depth=depth, stencil=stencil,
                     meta={"renderer": str(self._adapter.info["device"]),
                           "storage": storage, "seconds": time.perf_counter() - t0})

    @staticmethod
    def _switch_srgb(encoder: Any, t: _Targets, current: int, want: str, W: int, H: int
                     ) -> int:
        """sRGB storage: the texture a draw in space ``want`` is drawn into — the
        ``rgba8unorm-srgb`` one (0) in linear light, the ``rgba8unorm`` one (1) in encoded
        space (GL_FRAMEBUFFER_SRGB off) — with the codes copied over when it changes (a
        copy between formats that differ only in sRGB-ness keeps the bytes, WebGPU
        §13.3.6 copyTextureToTexture)."""
        wanted = 1 if want == "encoded" else 0
        if wanted != current:
            encoder.copy_texture_to_texture({"texture": t.colors[current]},
                                            {"texture": t.colors[wanted]}, (W, H, 1))
        return wanted

    def _pass(self, encoder: Any, color_view: Any, t: _Targets,
              clear: tuple[float, ...] | None, case: Case) -> Any:
        """A render pass on ``color_view`` and the depth-stencil texture: cleared to the
        case's values when ``clear`` (the colour) is given, else loaded."""
        out = case.output
        load = "clear" if clear is not None else "load"
        return encoder.begin_render_pass(
            color_attachments=[{"view": color_view, "load_op": load, "store_op": "store",
                                "clear_value": clear or (0.0, 0.0, 0.0, 0.0)}],
            depth_stencil_attachment={
                "view": t.depth.create_view(), "depth_load_op": load, "depth_store_op": "store",
                "depth_clear_value": float(out.clear_depth), "stencil_load_op": load,
                "stencil_store_op": "store", "stencil_clear_value": int(out.clear_stencil)})

    def _draw_all(self, encoder: Any, scene: Scene, storage: str, spaces: list[str],
                  t: _Targets) -> tuple[int, str]:
        """Clear, then one render pass per draw; returns the texture holding the result and
        the space of its values, as moderngl's (float storage is re-encoded between draws
        in different spaces and at the end)."""
        case = scene.case
        out = case.output
        clear = tuple(float(c) for c in out.clear_color)
        space, current = "linear", 0
        if storage == "unorm8" and out.encoding == "gamma":
            clear = tuple(float(c) for c in encode(clear, "gamma", out.gamma))
            space = "encoded"
        float_encoded = storage == "float" and out.encoding != "linear"
        self._pass(encoder, t.colors[0].create_view(), t, clear, case).end()
        for draw, want in zip(scene.draws, spaces, strict=True):
            if float_encoded and want != space:
                current = self._convert(encoder, scene, t, current, want == "encoded")
                space = want
            if storage == "srgb8":
                current = self._switch_srgb(encoder, t, current, want, out.width, out.height)
            rp = self._pass(encoder, t.colors[current].create_view(), t, None, case)
            self._draw(rp, scene, draw, want == "encoded", t.colors[current].format)
            rp.end()
        if float_encoded and space == "linear":
            current = self._convert(encoder, scene, t, current, True)
            space = "encoded"
        return current, space

    def _convert(self, encoder: Any, scene: Scene, t: _Targets, current: int,
                 to_encoded: bool) -> int:
        """Re-encode the colour texture into the other; returns the new current one."""
        device = self._device
        pipeline = self._convert_pipeline(to_encoded)
        uniforms = device.create_buffer_with_data(
            data=pack_uniforms(scene, scene.draws[0]) if scene.draws else
            bytes(4 * UNIFORM_FLOATS), usage="UNIFORM")
        group = device.create_bind_group(layout=pipeline.get_bind_group_layout(0), entries=[
            {"binding": 0, "resource": {"buffer": uniforms}},
            {"binding": 1, "resource": t.colors[current].create_view()}])
        other = 1 - current
        rp = encoder.begin_render_pass(color_attachments=[{
            "view": t.colors[other].create_view(), "load_op": "clear", "store_op": "store",
            "clear_value": (0.0, 0.0, 0.0, 0.0)}])
        rp.set_pipeline(pipeline)
        rp.set_bind_group(0, group)
        rp.draw(3)
        rp.end()
        return other

    def _draw(self, rp: Any, scene: Scene, draw: Draw, encode_out: bool, fmt: str) -> None:
        sh = scene.shading
        lit = sh.model != "unlit"
        tri = draw.primitive == "triangles"
        key = _ProgramKey(MODELS.get(sh.model, 0), lit and sh.frequency == "per-vertex" and tri,
                          lit and (sh.frequency == "per-fragment" or not tri),
                          sh.interpolation, encode_out)
        if len(draw.indices) == 0 or (tri and draw.state.cull == "front_and_back"):
            return  # GL culls every polygon: no fragment, no depth or stencil update
        pipeline = self._pipeline(key, draw, fmt)
        device = self._device
        uniforms = device.create_buffer_with_data(data=pack_uniforms(scene, draw),
                                                  usage="UNIFORM")
        group = device.create_bind_group(layout=pipeline.get_bind_group_layout(0), entries=[
            {"binding": 0, "resource": {"buffer": uniforms}}])
        rp.set_pipeline(pipeline)
        rp.set_bind_group(0, group)
        streams, idx = vertex_streams(draw, sh.interpolation)
        for slot, data in enumerate(streams):
            rp.set_vertex_buffer(slot, device.create_buffer_with_data(data=data.tobytes(),
                                                                      usage="VERTEX"))
        rp.set_index_buffer(device.create_buffer_with_data(data=idx.tobytes(), usage="INDEX"),
                            "uint32")
        rp.set_viewport(*viewport(draw.state, scene.width, scene.height))
        rp.set_stencil_reference(int(draw.state.stencil.ref))
        rp.set_blend_constant(blend_constant(draw.state))
        rp.draw_indexed(len(idx))

    # --- readback -----------------------------------------------------------------------

    def _readout_pipeline(self) -> Any:
        if "readout" not in self._pipelines:
            module = self._module("readout", wgsl_source("readout.wgsl")
                                  + wgsl_source("fullscreen.wgsl"))
            self._pipelines["readout"] = self._device.create_render_pipeline(
                layout="auto", vertex={"module": module, "entry_point": "vs_main"},
                primitive={"topology": "triangle-list"},
                fragment={"module": module, "entry_point": "fs_main",
                          "targets": [{"format": "r32float"}, {"format": "r32uint"}]})
        return self._pipelines["readout"]

    def _readout(self, encoder: Any, t: _Targets) -> None:
        """Depth and stencil into ``t.readout`` (r32float, r32uint) by readout.wgsl."""
        pipeline = self._readout_pipeline()
        group = self._device.create_bind_group(
            layout=pipeline.get_bind_group_layout(0), entries=[
                {"binding": 0, "resource": t.depth.create_view(format="depth32float",
                                                                   aspect="depth-only")},
                {"binding": 1, "resource": t.depth.create_view(format="stencil8",
                                                                   aspect="stencil-only")}])
        rp = encoder.begin_render_pass(color_attachments=[
            {"view": tex.create_view(), "load_op": "clear", "store_op": "store",
             "clear_value": (0, 0, 0, 0)} for tex in t.readout])
        rp.set_pipeline(pipeline)
        rp.set_bind_group(0, group)
        rp.draw(3)
        rp.end()

    def _read(self, encoder: Any, t: _Targets, current: int, storage: str, width: int,
              height: int) -> tuple[Array, Array, Array]:
        """Colour, depth (float32, as stored) and stencil (uint8), each copied to a buffer
        with rows padded to :data:`ROW_ALIGNMENT`; texture row 0 is the top row, as in the
        frame."""
        import wgpu

        self._readout(encoder, t)
        texel = 16 if storage == "float" else 4
        parts = ((t.colors[current], texel), (t.readout[0], 4), (t.readout[1], 4))
        buffers = []
        for texture, size in parts:
            row = padded_row(width, size)
            buf = self._device.create_buffer(
                size=row * height, usage=wgpu.BufferUsage.COPY_DST | wgpu.BufferUsage.MAP_READ)
            encoder.copy_texture_to_buffer(
                {"texture": texture},
                {"buffer": buf, "offset": 0, "bytes_per_row": row, "rows_per_image": height},
                (width, height, 1))
            buffers.append((buf, row, size))
        self._device.queue.submit([encoder.finish()])
        raw = [_unpad(buf, row, size, width, height) for buf, row, size in buffers]
        if storage == "float":
            color = raw[0].view(np.float32).reshape(height, width, 4)
        else:  # 8-bit codes → k/255, correctly rounded (as the GL targets)
            color = raw[0].reshape(height, width, 4).astype(np.float32) / np.float32(255.0)
        depth = raw[1].view(np.float32).reshape(height, width)
        stencil = raw[2].view(np.uint32).reshape(height, width).astype(np.uint8)
        return color.copy(), depth.copy(), stencil


def _unpad(buf: Any, row: int, texel: int, width: int, height: int) -> Array:
    """A mapped copy's bytes, ``height`` rows of ``row`` bytes, without the padding."""
    buf.map_sync("read")
    data = np.frombuffer(buf.read_mapped(), dtype=np.uint8).reshape(height, row)
    out = np.ascontiguousarray(data[:, :width * texel])
    buf.unmap()
    buf.destroy()
    return out
