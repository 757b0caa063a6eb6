"""The ``webgl`` target: WebGL 2 (GLSL ES 3.00) in headless Chromium, ANGLE on SwiftShader.

One browser and one page per adapter, kept for the whole run (:mod:`.browser`). Python
plans each case exactly as the ``moderngl`` target does — the resolved scene, the colour
storage and the space each draw writes in (:func:`~renderconf.adapters.moderngl_target.plan`),
the built-in programs (the course lighting of ``adapters/glsl/`` derived to GLSL ES by
:func:`~.shaders.to_es`), the uniforms (:func:`~renderconf.adapters.moderngl_target.scene_uniforms`)
and each draw's state through :func:`renderconf.adapters.gl.apply_state`, recorded as WebGL
calls (:class:`~.shaders.Recorder`) — and sends the case to the page as one JSON job
(``page.js``), which replays it and reads back colour (``readPixels``, RGBA32F as FLOAT with
EXT_color_buffer_float) and depth (copied from the depth texture, WebGL 2 cannot read a depth
buffer). What WebGL 2 cannot express exactly is ``not-supported`` with the reason
(docs/targets/webgl.md); nothing is approximated.
"""

from __future__ import annotations

import base64
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.adapters import RenderError
from renderconf.adapters import gl as glcore
from renderconf.adapters.gl import ENCODINGS, MAX_LIGHTS
from renderconf.adapters.moderngl_target import (
    _check_student,
    builtin_sources,
    converter_sources,
    plan,
    program_key,
    scene_uniforms,
    student_pair,
    student_refusals,
)
from renderconf.adapters.output import encode
from renderconf.adapters.webgl import browser
from renderconf.adapters.webgl.shaders import (
    NOPERSPECTIVE,
    Recorder,
    es_pair,
    read_shader,
    strip_comments,
)
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import Draw, Scene, resolve

Array = np.ndarray
MODES = {"triangles": "TRIANGLES", "lines": "LINES", "points": "POINTS"}


def _flat(value: Any) -> list[float]:
    """A uniform's value as the flat list WebGL's ``uniform*v`` takes: matrices
    column-major (GLSL's order), arrays of vectors concatenated."""
    if isinstance(value, np.ndarray):
        return [float(x) for x in np.asarray(value, dtype=np.float64).T.reshape(-1)]
    return [float(x) for x in np.asarray(value, dtype=np.float64).reshape(-1)]


def _b64(data: Any, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(data, dtype=dtype).tobytes()).decode()


def _unb64(text: str, dtype: str) -> Array:
    return np.frombuffer(base64.b64decode(text), dtype=dtype)


class WebGLAdapter:
    """WebGL 2 in headless Chromium through Playwright (see the module docstring)."""

    name = "webgl"

    def __init__(self, shaders: Sequence[str | os.PathLike[str]] | None = None,
                 models: Sequence[str] = ("phong",),
                 call_timeout_s: float = browser.CALL_TIMEOUT_S) -> None:
        self.shaders = student_pair(shaders)
        self.student_models = tuple(models)
        self.call_timeout_s = call_timeout_s
        self._sources: tuple[str, str] | None = None
        self._browser: browser.Browser | None = None
        self._error: str | None = None
        self._init: dict[str, Any] = {}
        self._programs: dict[str, list[str] | RenderError] = {}

    # --- the browser ---------------------------------------------------------------------

    def _session(self) -> browser.Browser:
        if self._browser is not None:
            return self._browser
        if self._error is not None:
            raise RuntimeError(self._error)
        self._error = self._missing()
        if self._error is None:
            try:
                self._browser = browser.Browser(self.call_timeout_s)
                self._init = self._browser.call("init", list(browser.EXTENSIONS))
                if not self._init.get("ok"):
                    self._error = f"Chromium {self._browser.version}: {self._init.get('why')}"
            except Exception as exc:  # Playwright's errors carry Chromium's output
                self._error = f"Chromium did not start: {type(exc).__name__}: {exc}"
        if self._error is not None:
            self.close()
            raise RuntimeError(self._error)
        assert self._browser is not None
        return self._browser

    def _call(self, name: str, arg: Any) -> Any:
        """``RC[name](arg)`` in the page. When the page crashed, outran its bound or lost
        its WebGL context, the browser is closed and the programs forgotten, so the next
        case starts afresh, and this one is a RenderError saying what happened."""
        try:
            got = self._session().call(name, arg)
        except browser.PageError as exc:
            self.close()
            raise RenderError(f"webgl: {exc}; the next case starts a new browser") from exc
        if isinstance(got, dict) and got.get("lost"):
            self.close()
            raise RenderError(f"webgl: {got['error']} (a shader that ran too long, or out "
                              "of memory); the next case starts a new browser")
        return got

    @staticmethod
    def _missing() -> str | None:
        """Why the browser cannot start here (Playwright or Chromium missing), or None."""
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError as exc:
            return f"Playwright for Python is not installed ({exc}): pip install playwright"
        exe = browser.executable()
        if not (os.path.isfile(exe) or shutil.which(exe)):
            return (f"no Chromium at {exe} (apt-get install chromium, or set "
                    "RENDERCONF_CHROMIUM)")
        return None

    def available(self) -> tuple[bool, str]:
        try:
            session = self._session()
        except RuntimeError as exc:
            return False, str(exc)
        if self.shaders is not None:  # a student's pair that does not build is said once
            try:
                self._student()
            except RenderError as exc:
                return False, f"{exc}\n{exc.log}".rstrip()
        info = self._init["info"]
        return True, f"Chromium {session.version}, {info['VERSION']} on {info['UNMASKED_RENDERER']}"

    def info(self) -> dict[str, str]:
        from importlib.metadata import version

        session = self._session()
        info = self._init["info"]
        out = {"chromium": session.version, "playwright": version("playwright"),
               "UNMASKED_VENDOR": str(info["UNMASKED_VENDOR"]),
               "UNMASKED_RENDERER": str(info["UNMASKED_RENDERER"]),
               "VERSION": str(info["VERSION"]),
               "SHADING_LANGUAGE_VERSION": str(info["SHADING_LANGUAGE_VERSION"]),
               "SUBPIXEL_BITS": str(info["SUBPIXEL_BITS"]),
               "ALIASED_LINE_WIDTH_RANGE": str(info["ALIASED_LINE_WIDTH_RANGE"]),
               "ALIASED_POINT_SIZE_RANGE": str(info["ALIASED_POINT_SIZE_RANGE"]),
               "extensions": ", ".join(k for k, v in self._init["extensions"].items() if v)}
        if self.shaders is not None:
            out["shaders"] = ", ".join(str(s) for s in self.shaders)
        return out

    def _has(self, extension: str) -> bool:
        return bool(self._init.get("extensions", {}).get(extension))

    @property
    def capabilities(self) -> Capabilities:
        """Every feature but what this context cannot do exactly, each with its reason;
        the precision is the context's SUBPIXEL_BITS, the tie rule unknown (neither
        GL ES 3.0 §3.6.1 nor ANGLE's Vulkan back end fixes which edge owns a centre)."""
        self._session()
        reasons = dict(self._refusals())
        features = set(FEATURES) - set(reasons)
        return Capabilities(features=frozenset(features),
                            precision=Precision(int(self._init["info"]["SUBPIXEL_BITS"]), None),
                            output="float32", reasons=reasons)

    def _refusals(self) -> dict[str, str]:
        """Feature → why this context lacks it."""
        out: dict[str, str] = {}
        widths = self._init["info"]["ALIASED_LINE_WIDTH_RANGE"]
        if widths[1] <= 1:
            out["wide-lines"] = (f"ALIASED_LINE_WIDTH_RANGE is {widths}: WebGL 2 draws "
                                 "lines one pixel wide")
        if not self._has("EXT_color_buffer_float"):
            out["float-output"] = "no EXT_color_buffer_float: RGBA32F is not renderable"
        if not self._has(NOPERSPECTIVE[3:]):
            out["noperspective-interpolation"] = ("GLSL ES 3.00 has no noperspective and "
                                                  f"{NOPERSPECTIVE[3:]} is absent")
        if self.shaders is not None:
            out.update(student_refusals(self.student_models))
        return out

    def close(self) -> None:
        """Close the browser and forget what lived in its page (programs, the context's
        answers to ``init``); the next call starts a new one."""
        try:
            if self._browser is not None:
                self._browser.close()
        finally:
            self._browser = None
            self._init = {}
            self._programs.clear()

    # --- programs ------------------------------------------------------------------------

    def _compile(self, key: str, vertex: str, fragment: str, names: Sequence[Path] = ()
                 ) -> list[str]:
        """Compile and link a program in the page once; its active uniform names.
        RenderError naming the files of a student's pair, with the compiler's log."""
        if key not in self._programs:
            got = self._call("program", {"key": key, "vertex": vertex,
                                                   "fragment": fragment})
            if got["ok"]:
                self._programs[key] = list(got["uniforms"])
            else:
                log = str(got["error"])
                where = ""
                if names:
                    stage = 0 if log.startswith("vertex") else 1
                    where = f" ({names[stage]})" if not log.startswith("link") else (
                        f" ({names[0]}, {names[1]})")
                self._programs[key] = RenderError(
                    f"the shaders do not compile or link{where}", log)
        value = self._programs[key]
        if isinstance(value, RenderError):
            raise value
        return value

    def _student_sources(self) -> tuple[str, str]:
        """The student's vertex and fragment sources, read once (each at most
        :data:`~.shaders.MAX_SHADER_BYTES`; RenderError naming the file otherwise)."""
        assert self.shaders is not None
        if self._sources is None:
            vert, frag = (read_shader(p) for p in self.shaders)
            self._sources = (vert, frag)
        return self._sources

    def _student(self) -> list[str]:
        assert self.shaders is not None
        return self._compile("student", *self._student_sources(), self.shaders)

    def _program(self, scene: Scene, draw: Draw, encode_out: bool) -> tuple[str, list[str]]:
        """The program key and its active uniforms for one draw."""
        if self.shaders is not None:
            return "student", self._student()
        key = program_key(scene, draw, encode_out)
        name = repr(key)
        pair = es_pair(builtin_sources(key), key.interpolation == "noperspective")
        return name, self._compile(name, *pair)

    def _converter(self, to_encoded: bool) -> str:
        name = f"convert-{int(to_encoded)}"
        self._compile(name, *es_pair(converter_sources(to_encoded)))
        return name

    # --- rendering -----------------------------------------------------------------------

    def _refuse(self, case: Case, scene: Scene, storage: str, spaces: list[str]) -> None:
        """NotSupported, with the reason, for what WebGL 2 rejects or cannot do exactly."""
        from renderconf.adapters import NotSupported

        if len(scene.lights) > MAX_LIGHTS:
            raise NotSupported(f"{len(scene.lights)} lights; the shaders have {MAX_LIGHTS}")
        if storage == "srgb8" and "encoded" in spaces:
            raise NotSupported("blending in encoded space on an sRGB 8-bit buffer: WebGL 2 "
                               "has no GL_FRAMEBUFFER_SRGB switch, an sRGB attachment always "
                               "encodes and blends in linear light (GL ES 3.0 §4.1.8)")
        for d in scene.draws:
            near, far = d.state.depth_range
            if near > far:
                raise NotSupported(f"depth_range = [{near}, {far}]: WebGL rejects a near "
                                   "value above the far one (WebGL 1.0 §6.12)")
            b = d.state.blend
            if b.enabled and storage == "float" and not self._has("EXT_float_blend"):
                raise NotSupported("blending into RGBA32F needs EXT_float_blend, absent here")
            kinds = {f.replace("one_minus_", "") for f in (b.src, b.dst)}
            if b.enabled and {"constant_color", "constant_alpha"} <= kinds:
                raise NotSupported("a constant-colour and a constant-alpha factor in one "
                                   "blend function: WebGL forbids it (WebGL 1.0 §6.13)")
            if d.primitive == "points":
                self._refuse_points(d)

    def _refuse_points(self, draw: Draw) -> None:
        """NotSupported for a point size beyond ALIASED_POINT_SIZE_RANGE (GL ES 3.0 §3.4:
        the size is clamped to it, which is not the case's size), and for a student's
        vertex shader that does not write gl_PointSize (GLSL ES has no glPointSize; a
        mention in a comment does not count)."""
        from renderconf.adapters import NotSupported

        low, high = self._init["info"]["ALIASED_POINT_SIZE_RANGE"]
        if draw.state.point_size > high:
            raise NotSupported(f"point_size = {draw.state.point_size:g}: "
                               f"ALIASED_POINT_SIZE_RANGE is [{low:g}, {high:g}] here")
        if (self.shaders is not None
                and "gl_PointSize" not in strip_comments(self._student_sources()[0])):
            raise NotSupported("points: GLSL ES sizes points only by gl_PointSize, which "
                               "the student's vertex shader does not write")

    def render(self, case: Case) -> Frame:
        t0 = time.perf_counter()
        self._session()
        scene = resolve(case)
        out = case.output
        storage, spaces = plan(case, scene, student=self.shaders is not None)
        self._refuse(case, scene, storage, spaces)
        rec = Recorder(self._init["constants"])
        depth_format, _, _ = glcore.depth_storage(rec, case)
        ops: list[dict[str, Any]] = [{"op": "target", "width": out.width, "height": out.height,
                                      "storage": storage, "depth_format": depth_format}]
        glcore.reset_state(rec)
        rec.glViewport(0, 0, out.width, out.height)
        space = self._draw_all(scene, storage, spaces, rec, ops)
        got = self._call("run", {"ops": ops, "depth": True})
        if not got["ok"]:
            raise RenderError(f"webgl: {got['error']} while drawing {case.id}")
        H, W = out.height, out.width
        if storage == "float":
            color = _unb64(got["color"], "<f4").reshape(H, W, 4)
        else:
            color = glcore.unorm8_to_float(_unb64(got["color"], "u1").reshape(H, W, 4))
        depth = _unb64(got["depth"], "<f4").reshape(H, W)
        # what the buffer holds: an sRGB attachment stores sRGB, the others what was written
        produced = ("srgb" if storage == "srgb8"
                    else out.encoding if space == "encoded" else "linear")
        return Frame(color=color[::-1].copy(), encoding=produced, depth=depth[::-1].copy(),
                     meta={"renderer": str(self._init["info"]["UNMASKED_RENDERER"]),
                           "storage": storage, "seconds": time.perf_counter() - t0})

    def _draw_all(self, scene: Scene, storage: str, spaces: list[str], rec: Recorder,
                  ops: list[dict[str, Any]]) -> str:
        """Clear and draw (the operations appended to ``ops``); returns the space of the
        result (``linear`` or ``encoded``). Float storage holds linear light until a draw
        needs encoded values (a full-screen pass converts, and at the end); 8-bit storage
        holds what the output stores (an sRGB attachment encodes, the clear colour too)."""
        out = scene.case.output
        clear = tuple(out.clear_color)
        float_encoded = storage == "float" and out.encoding != "linear"
        space = "linear"
        if storage == "unorm8" and out.encoding == "gamma":
            clear = tuple(float(c) for c in encode(clear, "gamma", out.gamma))
            space = "encoded"
        glcore.clear(rec, scene.case, clear)
        ops.append(rec.take())
        for draw, want in zip(scene.draws, spaces, strict=True):
            if float_encoded and want != space:
                ops.append(self._convert_op(want == "encoded", scene))
                space = want
            self._draw_op(scene, draw, want == "encoded", rec, ops)
        if float_encoded and space == "linear":
            ops.append(self._convert_op(True, scene))
            space = "encoded"
        return space

    def _convert_op(self, to_encoded: bool, scene: Scene) -> dict[str, Any]:
        out = scene.case.output
        return {"op": "convert", "program": self._converter(to_encoded),
                "uniforms": {"u_encoding": [ENCODINGS[out.encoding]],
                             "u_gamma": [float(out.gamma)], "u_source": [0]}}

    def _draw_op(self, scene: Scene, draw: Draw, encode_out: bool, rec: Recorder,
                 ops: list[dict[str, Any]]) -> None:
        """The draw's state (:func:`~renderconf.adapters.gl.apply_state`, recorded) and the
        draw itself: uniforms, attributes (float32), indices (uint32)."""
        key, uniforms = self._program(scene, draw, encode_out)
        if self.shaders is not None:
            _check_student(uniforms, scene.shading)
        if len(draw.indices) == 0:
            return
        n = len(draw.positions)
        normals = draw.normals if draw.normals is not None else np.zeros((n, 3))
        glcore.apply_state(rec, draw.state, scene.width, scene.height)
        ops.append(rec.take())
        values = {k: _flat(v) for k, v in scene_uniforms(scene, draw).items() if k in uniforms}
        ops.append({"op": "draw", "program": key, "uniforms": values, "mode": MODES[draw.primitive],
                    "attributes": {"in_position": [_b64(draw.positions, "<f4"), 4],
                                   "in_normal": [_b64(normals, "<f4"), 3],
                                   "in_color": [_b64(glcore.vertex_colors(draw), "<f4"), 4]},
                    "indices": _b64(draw.indices, "<u4")})
