"""Words for people from a target's metadata mapping and a run's timings.

A target reports what it runs on as a mapping (``run.meta["targets"][t]``, and
``Result.target_info``): GL strings (``GL_RENDERER``, ``GL_VERSION``), library versions
(``moderngl``, ``pyrender``, ``PyOpenGL``, ``mitsuba``, ``drjit``), a ``renderer`` name and
its ``version``. :func:`renderer_text` turns it into one line such as "Mesa llvmpipe (LLVM
15.0.6, 256 bits), OpenGL 4.5 core, Mesa 22.3.6, moderngl 5.13.0"; it never shows the raw
mapping.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

#: Library keys of a target's metadata and how their names are written.
LIBRARIES: tuple[tuple[str, str], ...] = (
    ("moderngl", "moderngl"), ("pyrender", "pyrender"), ("PyOpenGL", "PyOpenGL"),
    ("mitsuba", "Mitsuba"), ("drjit", "Dr.Jit"),
)

# "4.5 (Core Profile) Mesa 22.3.6", "3.3.0 NVIDIA 550.54", "2.1 Mesa 23.0"
_GL_VERSION = re.compile(r"^\s*(\d+\.\d+)(?:\.\d+)?\s*(?:\((Core|Compatibility) Profile\))?"
                         r"\s*(.*)$")


def gl_text(info: Mapping[str, Any]) -> list[str]:
    """The GL renderer and version in words: ``["Mesa llvmpipe (…)", "OpenGL 4.5 core",
    "Mesa 22.3.6"]`` (the vendor is prefixed where the renderer string lacks it)."""
    renderer, version = str(info.get("GL_RENDERER", "")), str(info.get("GL_VERSION", ""))
    out: list[str] = []
    if renderer:
        driver = "Mesa" if "Mesa" in version and "mesa" not in renderer.lower() else ""
        out.append(f"{driver} {renderer}".strip())
    m = _GL_VERSION.match(version)
    if m:
        profile = f" {m.group(2).lower()}" if m.group(2) else ""
        out.append(f"OpenGL {m.group(1)}{profile}")
        if m.group(3):
            out.append(m.group(3))
    elif version:
        out.append(f"OpenGL {version}")
    return out


def renderer_text(info: Mapping[str, Any]) -> str:
    """One line naming a target's renderer and versions: its ``renderer`` name (with its
    ``version``, or the version of the library it is named after; left out when it only
    repeats ``GL_RENDERER``), the GL renderer and version (:func:`gl_text`), and the
    versions of the other libraries of :data:`LIBRARIES` (Mitsuba's with its variant).
    With none of these, its ``why`` sentence; else ""."""
    name = str(info.get("renderer", "") or info.get("name", ""))
    if name == info.get("GL_RENDERER"):
        name = ""
    version = info.get("version")
    libraries: list[str] = []
    for key, label in LIBRARIES:
        if info.get(key):
            extra = f" ({info['variant']})" if key == "mitsuba" and info.get("variant") else ""
            if name and not version and name.lower().startswith(label.lower()):
                version = f"{info[key]}{extra}"  # "Mitsuba 3 (mitsuba) 3.9.1 (llvm_ad_rgb)"
            else:
                libraries.append(f"{label} {info[key]}{extra}")
    parts = [f"{name} {version}" if version else name] if name else []
    parts += gl_text(info) + libraries
    if parts:
        return ", ".join(dict.fromkeys(parts))
    why = info.get("why")
    return str(why) if isinstance(why, str) else ""


def fmt_seconds(value: Any) -> str:
    """A duration for people, to about three significant digits: 0.123 s, 1.23 s, 12.3 s,
    123 s; below a millisecond "< 0.001 s". Not a number: as it is."""
    try:
        s = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(s) or math.isinf(s):
        return str(value)
    if 0 < s < 0.0005:
        return "< 0.001 s"
    digits = 3 if s < 1 else 2 if s < 10 else 1 if s < 100 else 0
    return f"{s:.{digits}f} s"


def info_items(info: Mapping[str, Any]) -> list[tuple[str, str]]:
    """A target's information as (key, text) rows, durations (keys that start with
    ``seconds``) rounded by :func:`fmt_seconds`."""
    return [(str(k), fmt_seconds(v) if str(k).startswith("seconds") else str(v))
            for k, v in info.items()]
