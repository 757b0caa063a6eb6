"""The platform probe: which Mitsuba variant runs here, and loading it.

``llvm_ad_rgb`` when a subprocess probe with ``DRJIT_LIBLLVM_PATH`` renders a tiny scene (a
bad libLLVM aborts the whole process, so it is never tried in this one), else ``scalar_rgb``
(the same code, one ray at a time: slower). Dr.Jit's LLVM backend needs LLVM ≥ 17 in
practice (15 and 16 abort on ``fmaximum``); docs/targets/mitsuba.md.
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys
from typing import Any

#: Where Debian and others put libLLVM; the newest that probes well is used.
LLVM_GLOBS = ("/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
              "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*",
              "/usr/local/lib/libLLVM*.so*", "/opt/homebrew/opt/llvm/lib/libLLVM.dylib")

#: Dr.Jit's LLVM backend needs LLVM ≥ 17 in practice (15 and 16 abort on ``fmaximum``).
MIN_LLVM = 17

#: The environment variable that forces a variant (``scalar_rgb`` or ``llvm_ad_rgb``).
VARIANT_ENV = "RENDERCONF_MITSUBA_VARIANT"

PROBE = """
import json, sys
import numpy as np
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
import drjit as dr
scene = mi.load_dict({"type": "scene", "integrator": {"type": "direct"},
    "shape": {"type": "rectangle", "bsdf": {"type": "diffuse"}},
    "light": {"type": "directional", "direction": [0, 0, -1]},
    "sensor": {"type": "perspective", "fov": 40,
               "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0],
                                                          up=[0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 4, "height": 4}}})
img = mi.render(scene, spp=1)
value = float(np.mean(np.array(img)))
print(json.dumps({"ok": value > 0, "value": value}))
"""

#: (file-name pattern, whether it is matched against the whole path rather than the name)
_VERSION_PATTERNS = ((r"LLVM-(\d+)(?:\.(\d+))?", False), (r"\.so\.(\d+)(?:\.(\d+))?", False),
                     (r"llvm-(\d+)", True))


def llvm_version(path: str) -> tuple[int, ...]:
    """The LLVM version a file name says (libLLVM-19.so, libLLVM.so.19.1, llvm-19/lib/…),
    from the name or the file it links to; (0,) when none."""
    best: tuple[int, ...] = (0,)
    for name in (path, os.path.realpath(path)):
        for pattern, whole in _VERSION_PATTERNS:
            m = re.search(pattern, name if whole else os.path.basename(name))
            if m:
                best = max(best, tuple(int(g) for g in m.groups() if g))
    return best


def llvm_candidates() -> list[str]:
    """libLLVM files here of version ≥ :data:`MIN_LLVM`, newest first (DRJIT_LIBLLVM_PATH,
    when set, comes first whatever its name)."""
    found = {os.path.realpath(p): p for g in LLVM_GLOBS for p in glob.glob(g)}
    good = sorted((p for p in found.values() if llvm_version(p)[0] >= MIN_LLVM),
                  key=lambda p: (llvm_version(p), len(p)), reverse=True)
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    return ([env] if env else []) + [p for p in good if p != env]


def probe_llvm(path: str, timeout_s: float = 120.0) -> tuple[bool, str]:
    """Render a tiny scene with ``llvm_ad_rgb`` in a subprocess with ``DRJIT_LIBLLVM_PATH``
    set to ``path``: (worked, what happened)."""
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=path)
    try:
        proc = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                              text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return False, f"the LLVM probe with {path} did not finish within {timeout_s:g} s"
    lines = proc.stdout.strip().splitlines()
    if proc.returncode == 0 and lines:
        try:
            answer = json.loads(lines[-1])
        except ValueError:
            answer = {}
        if answer.get("ok"):
            return True, f"llvm_ad_rgb works with {path}"
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return False, f"llvm_ad_rgb with {path} failed (exit {proc.returncode}): {tail[0][:200]}"


#: The variant chosen in this process: (variant, libLLVM path or None, why).
_CHOSEN: tuple[str, str | None, str] | None = None


def choose_variant(prefer: str | None = None) -> tuple[str, str | None, str]:
    """(variant, libLLVM path or None, why): ``llvm_ad_rgb`` with the first libLLVM that
    probes well, else ``scalar_rgb``. ``prefer`` (or env ``RENDERCONF_MITSUBA_VARIANT``)
    forces one. Decided once per process."""
    global _CHOSEN
    prefer = prefer or os.environ.get(VARIANT_ENV) or None
    if prefer == "scalar_rgb":
        return "scalar_rgb", None, "scalar_rgb as asked"
    if _CHOSEN is not None:
        return _CHOSEN
    tried = []
    for path in llvm_candidates():
        ok, why = probe_llvm(path)
        if ok:
            _CHOSEN = ("llvm_ad_rgb", path, why)
            return _CHOSEN
        tried.append(why)
    if prefer == "llvm_ad_rgb":
        raise RuntimeError("llvm_ad_rgb asked for but unusable: " + ("; ".join(tried)
                           or f"no libLLVM ≥ {MIN_LLVM} found"))
    why = "; ".join(tried) if tried else f"no libLLVM ≥ {MIN_LLVM} found " \
        "(Debian: apt-get install libllvm19)"
    _CHOSEN = ("scalar_rgb", None, "scalar_rgb: " + why)
    return _CHOSEN


#: (mitsuba, drjit) once a variant is set; None before.
_MODULES: tuple[Any, Any] | None = None


def load(variant: str, llvm: str | None) -> tuple[Any, Any]:
    """Import Mitsuba and Dr.Jit with ``DRJIT_LIBLLVM_PATH`` = ``llvm`` and set the
    variant: (mitsuba, drjit)."""
    global _MODULES
    if llvm:
        os.environ["DRJIT_LIBLLVM_PATH"] = llvm
    import drjit as dr
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)
    _MODULES = (mi, dr)
    return _MODULES


def loaded() -> tuple[Any, Any]:
    """(mitsuba, drjit) with the variant :func:`load` set; RuntimeError before."""
    if _MODULES is None:
        raise RuntimeError("no Mitsuba variant is loaded yet (call variant.load first)")
    return _MODULES


def is_scalar() -> bool:
    """Whether the loaded variant traces one ray at a time (``scalar_*``)."""
    return bool(loaded()[0].variant().startswith("scalar"))
