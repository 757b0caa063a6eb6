"""GLSL ES 3.00 from the GLSL 330 sources of the GL targets, and the recorder that turns
:mod:`renderconf.adapters.gl`'s state calls into WebGL calls.

One derivation, :func:`to_es`: the course lighting (``adapters/glsl/lighting.glsl``) and the
built-in pair are the moderngl target's, with the ``#version 330 core`` line replaced by
the ES header — ``#version 300 es``, the extensions used, and ``highp`` default precision
for floats, ints and samplers (GLSL ES 3.00 §4.5.4: the fragment stage has no default float
precision; ``highp`` is IEEE binary32 on ANGLE). Nothing else differs: the sources use no
implicit conversions and only ES 3.00 built-ins.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

#: the first line of the GL targets' sources
DESKTOP_VERSION = "#version 330 core"
#: ``noperspective`` is not GLSL ES 3.00; NV_shader_noperspective_interpolation adds it
NOPERSPECTIVE = "GL_NV_shader_noperspective_interpolation"


def es_header(extensions: Iterable[str] = ()) -> str:
    """``#version 300 es``, one ``#extension NAME : require`` per extension, default
    precision ``highp`` (float, int, sampler2D)."""
    lines = ["#version 300 es", *(f"#extension {e} : require" for e in extensions),
             "precision highp float;", "precision highp int;", "precision highp sampler2D;"]
    return "\n".join(lines) + "\n"


def to_es(source: str, extensions: Iterable[str] = ()) -> str:
    """A GLSL 330 source as GLSL ES 3.00: its ``#version 330 core`` line replaced by
    :func:`es_header`. ValueError for a source that does not start with that line."""
    first, _, rest = source.partition("\n")
    if first.strip() != DESKTOP_VERSION:
        raise ValueError(f"expected a source starting with {DESKTOP_VERSION!r}, got {first!r}")
    return es_header(extensions) + rest


def es_pair(pair: tuple[str, str], noperspective: bool = False) -> tuple[str, str]:
    """Both stages of a GLSL 330 pair as GLSL ES 3.00 (:func:`to_es`), with the
    noperspective extension in both when the pair interpolates screen-linearly."""
    ext = (NOPERSPECTIVE,) if noperspective else ()
    return to_es(pair[0], ext), to_es(pair[1], ext)


# --- GL calls -----------------------------------------------------------------------------

#: what desktop GL has and WebGL 2 has not, where leaving it out changes nothing: no
#: GL_FRAMEBUFFER_SRGB switch (an sRGB attachment always encodes and blends in linear
#: light, GL ES 3.0 §4.1.8; the target plans for it), no GL_MULTISAMPLE (its framebuffers
#: are single-sample), and one provoking-vertex convention, the last (GL ES 3.0 §2.18)
ABSENT_NAMES = frozenset({"GL_FRAMEBUFFER_SRGB", "GL_MULTISAMPLE", "GL_LAST_VERTEX_CONVENTION"})
SKIPPED_CALLS = frozenset({"glProvokingVertex"})
#: the value :class:`Recorder` gives an absent name; a call given one is not recorded
ABSENT: Any = object()


def _plain(value: Any) -> Any:
    """A numpy scalar as a JSON number or boolean."""
    return value.item() if hasattr(value, "item") else value


class Recorder:
    """Stands in for PyOpenGL's ``GL`` module in :func:`renderconf.adapters.gl.apply_state`
    and :func:`~renderconf.adapters.gl.clear`: ``GL_X`` is WebGL's constant ``X`` (read from
    the page), ``glFooBar(...)`` is recorded as ``["fooBar", [...]]``, WebGL's name of the
    same call, for the page to replay in order."""

    def __init__(self, constants: Mapping[str, int]) -> None:
        self._constants = dict(constants)
        self.calls: list[list[Any]] = []

    def __getattr__(self, name: str) -> Any:
        if name.startswith("GL_"):
            if name[3:] in self._constants:
                return self._constants[name[3:]]
            if name in ABSENT_NAMES:
                return ABSENT
            raise AttributeError(f"WebGL 2 has no {name}")
        if name.startswith("gl") and name[2:3].isupper():
            return self._call(name)
        raise AttributeError(name)

    def _call(self, name: str) -> Callable[..., None]:
        webgl = name[2].lower() + name[3:]

        def record(*args: Any) -> None:
            if name in SKIPPED_CALLS or any(a is ABSENT for a in args):
                return
            self.calls.append([webgl, [_plain(a) for a in args]])

        return record

    def take(self) -> dict[str, Any]:
        """The recorded calls as a ``calls`` operation of a job; the recorder is emptied."""
        op = {"op": "calls", "calls": self.calls}
        self.calls = []
        return op


#: the largest student shader file read: a course shader is a few KiB
MAX_SHADER_BYTES = 1 << 20


def read_shader(path: Path, limit: int = MAX_SHADER_BYTES) -> str:
    """A student's shader file as text, at most ``limit`` bytes read (a longer file is
    refused, not truncated). RenderError naming the file when it is longer, unreadable or
    not UTF-8."""
    from renderconf.adapters import RenderError

    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
        if len(data) > limit:
            raise RenderError(f"the student's shader {path} is over {limit} bytes")
        return data.decode("utf-8")
    except OSError as exc:
        raise RenderError(f"the student's shader {path} cannot be read: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise RenderError(f"the student's shader {path} is not UTF-8 text: {exc}") from exc


_COMMENT = re.compile(r"/\*.*?(?:\*/|\Z)|//[^\n]*", re.S)


def strip_comments(source: str) -> str:
    """``source`` with its comments — ``/* … */`` (an unterminated one to the end) and
    ``// …`` to the line's end — each replaced by one space, as GLSL ES 3.00 §3.4's
    preprocessor does before anything reads the tokens."""
    return _COMMENT.sub(" ", source)
