"""Targets: one module per renderer, all behind the small :class:`Adapter` protocol.

An adapter turns a case into a :class:`~renderconf.model.frame.Frame` with a real renderer.
It never judges: it declares what it can express
(:class:`~renderconf.model.capabilities.Capabilities`), says whether it works on this
machine (:meth:`Adapter.available`), renders, and reports its versions and renderer strings
(:meth:`Adapter.info`). Expensive state (a GL context, a browser page) lives for the
adapter's lifetime, which the runner makes a whole run.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame


class NotSupported(Exception):  # a verdict, not an error
    """Raised by :meth:`Adapter.render` for a case the target cannot express, with the
    reason; the runner records it as ``not-supported``."""


class RenderError(Exception):
    """Raised by :meth:`Adapter.render` when the renderer failed on this case, with a
    one-line message (``timeout: ...``, ``crash: ...``) and the renderer's own log (a
    program's stderr), which the runner records instead of a Python traceback."""

    def __init__(self, message: str, log: str = "") -> None:
        super().__init__(message)
        self.log = log


@runtime_checkable
class Adapter(Protocol):
    name: str
    capabilities: Capabilities

    def available(self) -> tuple[bool, str]:
        """Whether the target is installed and works here, and a sentence saying so."""
        ...

    def info(self) -> dict[str, str]:
        """Versions, renderer and driver strings (shown by ``doctor`` and in reports)."""
        ...

    def render(self, case: Case) -> Frame:
        """Render the case: H×W×4 float32, row 0 at the top, in the case's encoding."""
        ...

    def close(self) -> None:
        """Release whatever the adapter holds."""
        ...


#: target name → "module:attribute" of a zero-argument factory (imported only when used,
#: so that a missing optional dependency of one target never breaks another).
TARGETS: dict[str, str] = {
    "reference": "renderconf.adapters.reference:ReferenceAdapter",
    "pyrender": "renderconf.adapters.pyrender_target:PyrenderAdapter",
    "pyrender-pbr": "renderconf.adapters.pyrender_target:PyrenderPBRAdapter",
    "mitsuba": "renderconf.adapters.mitsuba.exact:MitsubaExact",
    "mitsuba-path": "renderconf.adapters.mitsuba.path:MitsubaPath",
    "moderngl": "renderconf.adapters.moderngl_target:ModernGLAdapter",
    "gl-fixed-function": "renderconf.adapters.gl_fixed_function:FixedFunctionAdapter",
    "wgpu": "renderconf.adapters.wgpu_target:WgpuAdapter",
    "webgl": "renderconf.adapters.webgl:WebGLAdapter",
    "blender-cycles": "renderconf.adapters.blender.target:BlenderCycles",
    "blender-eevee": "renderconf.adapters.blender.target:BlenderEevee",
}


#: target name → what a machine needs to run it, as the worker resources of a cluster
#: (docs/scale.md): "gl" an OpenGL driver (EGL/Mesa), "mitsuba" Mitsuba 3, "vulkan" a
#: Vulkan driver (Mesa's lavapipe) with wgpu-py, "browser" a headless Chromium with
#: Playwright (WebGL 2), "blender" the Blender environment (.venv-blender); a target not
#: named here needs nothing but Python. External programs need "sandbox"
#: (:data:`EXTERNAL_RESOURCE`).
RESOURCES: dict[str, tuple[str, ...]] = {
    "pyrender": ("gl",),
    "pyrender-pbr": ("gl",),
    "mitsuba": ("mitsuba",),
    "mitsuba-path": ("mitsuba",),
    "moderngl": ("gl",),
    "gl-fixed-function": ("gl",),
    "wgpu": ("vulkan",),
    "webgl": ("browser",),
    "blender-cycles": ("blender",),
    "blender-eevee": ("blender", "gl"),
}
#: what an external program (``external:COMMAND``, a renderer file's table) needs: the
#: sandbox it runs in (docs/security.md)
EXTERNAL_RESOURCE = "sandbox"


#: built-in targets that a run uses only when named (``--targets``): each case costs them
#: seconds, so the default run (every target available here) leaves them out; ``doctor``
#: still lists them
OPT_IN: frozenset[str] = frozenset({"blender-cycles", "blender-eevee"})


def target_names() -> list[str]:
    """Every built-in target, in the order ``doctor`` lists them."""
    return list(TARGETS)


def default_targets() -> list[str]:
    """The built-in targets a run uses when none are named: all but :data:`OPT_IN`."""
    return [name for name in TARGETS if name not in OPT_IN]


#: ``external:COMMAND`` — any program, run through the job protocol (docs/external.md).
EXTERNAL_PREFIX = "external:"
EXTERNAL = "renderconf.adapters.external:ExternalAdapter"


def is_target(name: str) -> bool:
    """A built-in target name, ``external:COMMAND``, or ``package.module:Factory`` — any
    importable adapter."""
    return name in TARGETS or (":" in name and all(name.split(":", 1)))


def create(name: str, options: Mapping[str, Any] | None = None) -> Adapter:
    """A new adapter for the named target: a built-in name, or ``module:Factory`` naming a
    callable that returns an adapter (your own renderer, in Python). ``options`` are passed
    to the factory as keyword arguments (e.g. a student's shaders). ``external:COMMAND``,
    or any name whose options hold a ``command`` (a renderer described in a file), is an
    external program. KeyError names the known targets."""
    options = dict(options or {})
    if name not in TARGETS and (name.startswith(EXTERNAL_PREFIX) or "command" in options):
        if name.startswith(EXTERNAL_PREFIX):
            options.setdefault("command", name[len(EXTERNAL_PREFIX):])
        options.setdefault("name", name)
        return _factory(EXTERNAL)(**options)
    spec = TARGETS.get(name, name)
    if ":" not in spec:
        raise KeyError(f"unknown target {name!r}; known targets: {', '.join(TARGETS)}, "
                       "or module:Factory")
    return _factory(spec)(**options)


def _factory(spec: str) -> Any:
    module, attr = spec.split(":", 1)
    return getattr(importlib.import_module(module), attr)
