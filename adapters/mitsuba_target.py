"""Mitsuba 3 as a target: a physically based ray tracer run on the cases.

Two targets share this module:

- ``mitsuba`` — **exact** evaluation: one camera ray through each pixel centre
  (``sensor.sample_ray`` at the centre's film position, no jitter, no reconstruction
  filter), ``scene.ray_intersect``, then for each delta light ``emitter.sample_direction``,
  a shadow ray (``scene.ray_test``) and ``bsdf.eval``; no noise, so it is judged by the
  case's own (strict) policy.
- ``mitsuba-path`` — Mitsuba's ``path`` integrator with ``spp`` samples per pixel and a box
  filter: what a Mitsuba user sees (soft, antialiased edges; interreflection). It is
  stochastic and declared so: its frame carries ``renders`` independent renders, and the
  judge's per-pixel statistical test (``renderconf.judge.statistical``) compares their mean with
  the reference's pixel integrals; its verdicts are informative.

A case is converted from the resolved :class:`~renderconf.model.scene.Scene` (world-space meshes
with normals, the camera from P and V, lights with their units converted exactly). Whatever
a physical renderer cannot express — per-vertex lighting, GL attenuation other than the
inverse-square law, GL spot exponents, stencil, blending, lines, points, clip-space input…
— is ``not-supported`` with the reason; nothing is approximated (docs/targets/mitsuba.md).

Variants: ``llvm_ad_rgb`` when a subprocess probe with ``DRJIT_LIBLLVM_PATH`` renders a tiny
scene (a bad libLLVM aborts the whole process, so it is never tried in this one), else
``scalar_rgb`` (the same code, one ray at a time: slower).
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case, ClipCamera
from renderconf.model.frame import Frame
from renderconf.model.scene import Scene, resolve
from renderconf.reference_impl import color as colour

Array = np.ndarray

# --------------------------------------------------------------------------------------
# Capabilities
# --------------------------------------------------------------------------------------

#: Features a physical ray tracer cannot express, with the reason (shown in verdicts).
UNSUPPORTED: dict[str, str] = {
    "clip-space-input": "a ray tracer needs a camera; vertices given in clip space have none",
    "per-vertex-lighting": "Gouraud shading lights the vertices and interpolates colours; "
                           "light transport is evaluated where a ray hits",
    "gl-fixed-function": "the GL 2.1 lighting equation (emission, attenuated per-light "
                         "ambient, half-vector highlight gated by n·l) is not a BSDF under "
                         "physical lights",
    "attenuation-klq": "a physical point source falls off as 1/d² exactly; k_c and k_l have "
                       "no counterpart",
    "spot-light-gl": "Mitsuba's spot has a cut-off and a linear beam-width falloff; GL's "
                     "cos^exponent falloff has no counterpart",
    "hdr-max-normalize": "the divisor is a bound computed from the course's equation, not "
                         "a camera exposure",
    "stencil": "a ray tracer has no stencil buffer",
    "additive-blend": "a ray tracer has no framebuffer blending",
    "alpha-blend": "a ray tracer has no framebuffer blending",
    "blend-equations": "a ray tracer has no framebuffer blending",
    "blend-encoded-space": "a ray tracer has no framebuffer blending",
    "lines": "lines have no area: a ray never hits them",
    "wide-lines": "lines have no area: a ray never hits them",
    "points": "points have no area: a ray never hits them",
    "flat-interpolation": "a physical renderer has no provoking vertex",
    "noperspective-interpolation": "a ray tracer interpolates attributes on the surface "
                                   "(perspective-correct); screen-linear has no counterpart",
    "depth-functions": "a ray finds the nearest surface: only the depth function less",
    "depth-write-mask": "a ray finds the nearest surface: depth writes cannot be turned off",
    "depth-range": "depth is read back in [0, 1] only",
    "viewport-offset": "the film is the whole output",
    "color-mask": "a ray tracer writes every channel",
    "color-material": "material colours are the material's; glColorMaterial has no "
                      "counterpart",
}

SUPPORTED = frozenset(FEATURES) - frozenset(UNSUPPORTED)

#: Where Debian and others put libLLVM; the newest that probes well is used.
LLVM_GLOBS = ("/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
              "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*",
              "/usr/local/lib/libLLVM*.so*", "/opt/homebrew/opt/llvm/lib/libLLVM.dylib")

#: Dr.Jit's LLVM backend needs LLVM ≥ 17 in practice (15 and 16 abort on ``fmaximum``).
MIN_LLVM = 17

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


def _llvm_version(path: str) -> tuple[int, ...]:
    """The LLVM version a file name says (libLLVM-19.so, libLLVM.so.19.1, llvm-19/lib/…),
    from the name or the file it links to; (0,) when none."""
    best: tuple[int, ...] = (0,)
    for name in (path, os.path.realpath(path)):
        base = os.path.basename(name)
        for pattern in (r"LLVM-(\d+)(?:\.(\d+))?", r"\.so\.(\d+)(?:\.(\d+))?",
                        r"llvm-(\d+)"):
            m = re.search(pattern, base if pattern != r"llvm-(\d+)" else name)
            if m:
                best = max(best, tuple(int(g) for g in m.groups() if g))
    return best


def llvm_candidates() -> list[str]:
    """libLLVM files here of version ≥ :data:`MIN_LLVM`, newest first (DRJIT_LIBLLVM_PATH,
    when set, comes first whatever its name)."""
    found = {os.path.realpath(p): p for g in LLVM_GLOBS for p in glob.glob(g)}
    good = sorted((p for p in found.values() if _llvm_version(p)[0] >= MIN_LLVM),
                  key=lambda p: (_llvm_version(p), len(p)), reverse=True)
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


_CHOSEN: tuple[str, str | None, str] | None = None


def choose_variant(prefer: str | None = None) -> tuple[str, str | None, str]:
    """(variant, libLLVM path or None, why): ``llvm_ad_rgb`` with the first libLLVM that
    probes well, else ``scalar_rgb``. ``prefer`` (or env ``RENDERCONF_MITSUBA_VARIANT``)
    forces one. Decided once per process."""
    global _CHOSEN
    prefer = prefer or os.environ.get("RENDERCONF_MITSUBA_VARIANT") or None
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


# --------------------------------------------------------------------------------------
# Conversion: case → what Mitsuba is given
# --------------------------------------------------------------------------------------

#: Eye space (GL: x right, y up, looking down −z) → Mitsuba's camera frame (x left, y up,
#: looking down +z).
GL_TO_MITSUBA_CAMERA = np.diag([-1.0, 1.0, -1.0, 1.0])

REL = 1e-9  # how close numbers in a matrix must be to the form recognised


@dataclass(frozen=True)
class CameraSpec:
    kind: str  # "perspective" | "orthographic"
    to_world: Array  # 4×4, Mitsuba camera frame → world
    fovy_deg: float = 0.0
    near: float = 0.0  # Mitsuba near_clip / far_clip
    far: float = 0.0
    reversed_depth: bool = False  # window depth grows towards the viewer


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= REL * max(1.0, abs(a), abs(b))


def camera_spec(scene: Scene) -> CameraSpec:
    """Recognise P as a GL perspective (centred frustum, square pixels) or orthographic
    projection and V as a rigid transform; anything else is not expressible."""
    case = scene.case
    if isinstance(case.camera, ClipCamera):
        raise NotSupported(UNSUPPORTED["clip-space-input"])
    P, V = scene.projection, scene.view
    R = V[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
            and np.allclose(V[3], [0, 0, 0, 1])):
        raise NotSupported("the view matrix is not a rigid motion (rotation and translation): "
                           "a camera cannot express it")
    cam_to_world = np.linalg.inv(V) @ GL_TO_MITSUBA_CAMERA
    W, H = scene.width, scene.height
    off = [P[0, 1], P[1, 0], P[2, 0], P[2, 1]]
    if not np.allclose(off, 0.0, atol=1e-12):
        raise NotSupported("the projection matrix is neither a centred perspective nor an "
                           "axis-aligned orthographic projection")
    if np.allclose(P[3], [0, 0, -1, 0], atol=1e-12):
        a, b, c, d, A, B = P[0, 0], P[1, 1], P[0, 2], P[1, 2], P[2, 2], P[2, 3]
        if max(abs(c), abs(d), abs(P[0, 3]), abs(P[1, 3])) > 1e-12:
            raise NotSupported("an off-centre perspective frustum (Mitsuba's camera is "
                               "centred on its axis)")
        if a <= 0 or b <= 0:
            raise NotSupported("a mirrored perspective projection")
        if not _close(b / a, W / H):
            raise NotSupported(f"the projection's aspect {b / a:.6g} differs from the "
                               f"output's {W / H:.6g}: Mitsuba's pixels are square")
        if _close(A, 1.0) or _close(A, -1.0):
            raise NotSupported("a perspective projection with an infinite far plane")
        near, far = B / (A - 1.0), B / (A + 1.0)
        if not 0 < near < far:
            raise NotSupported("a perspective projection whose near and far are not "
                               "0 < near < far")
        fovy = float(np.degrees(2.0 * np.arctan(1.0 / b)))
        return CameraSpec("perspective", cam_to_world, fovy, near, far)
    if np.allclose(P[3], [0, 0, 0, 1], atol=1e-12) and abs(P[0, 2]) < 1e-12 \
            and abs(P[1, 2]) < 1e-12:
        sx, tx, sy, ty, sz, tz = P[0, 0], P[0, 3], P[1, 1], P[1, 3], P[2, 2], P[2, 3]
        if sx <= 0 or sy <= 0:
            raise NotSupported("a mirrored orthographic projection")
        if sz == 0:
            raise NotSupported("an orthographic projection that flattens depth")
        left, right = (-1 - tx) / sx, (1 - tx) / sx
        bottom, top = (-1 - ty) / sy, (1 - ty) / sy
        z1, z2 = (-1 - tz) / sz, (1 - tz) / sz  # eye z at z_ndc = −1 and +1
        near, far = -max(z1, z2), -min(z1, z2)  # distances along the view direction
        aspect = W / H
        # Mitsuba's orthographic camera sees x ∈ [−1, 1] (left to right: +1 to −1 in its
        # frame, whose x points left) and y ∈ [−1/aspect, 1/aspect]; scale and shift that
        # onto [left, right] × [bottom, top], and start its rays 1 unit before the near plane.
        delta = 1.0
        shape = np.array([[(right - left) / 2, 0, 0, -(right + left) / 2],
                          [0, aspect * (top - bottom) / 2, 0, (top + bottom) / 2],
                          [0, 0, 1, near - delta],
                          [0, 0, 0, 1]])
        return CameraSpec("orthographic", cam_to_world @ shape, 0.0, delta,
                          far - near + delta, reversed_depth=sz > 0)
    raise NotSupported("the projection matrix is neither a perspective nor an orthographic "
                       "projection")


@dataclass(frozen=True)
class Geometry:
    """Every triangle draw merged into one world-space mesh (exact mode), and per draw."""

    positions: Array  # V×3 world
    normals: Array  # V×3 world (zeros where a draw has none)
    colors: Array  # V×4 linear RGBA
    faces: Array  # F×3
    face_normals: Array  # F×3 geometric (winding) normals, world
    face_draw: Array  # F: draw index
    draw_faces: Array  # D+1: face offsets per draw
    draw_vertices: Array  # D+1: vertex offsets per draw


def geometry(scene: Scene) -> Geometry:
    pos, nrm, col, fac = [], [], [], []
    vbase, fbase = [0], [0]
    for draw in scene.draws:
        if draw.primitive != "triangles":
            raise NotSupported(UNSUPPORTED[draw.primitive])
        M = draw.model
        hom = draw.positions @ M.T
        if np.any(np.abs(hom[:, 3]) < 1e-300):
            raise NotSupported("a vertex at infinity (w = 0)")
        p = hom[:, :3] / hom[:, 3:4]
        if draw.normals is not None:
            # normals transform with the inverse transpose of M's upper 3×3 (the normal matrix)
            n = draw.normals @ np.linalg.inv(M[:3, :3])
            length = np.linalg.norm(n, axis=1, keepdims=True)
            n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
        else:
            n = np.zeros_like(p)
        pos.append(p)
        nrm.append(n)
        col.append(draw.colors)
        fac.append(draw.indices + vbase[-1])
        vbase.append(vbase[-1] + len(p))
        fbase.append(fbase[-1] + len(draw.indices))
    positions = np.concatenate(pos)
    faces = np.concatenate(fac).astype(np.int64)
    tri = positions[faces]
    face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    face_draw = np.repeat(np.arange(len(scene.draws)), np.diff(fbase))
    return Geometry(positions, np.concatenate(nrm), np.concatenate(col), faces, face_normals,
                    face_draw, np.array(fbase), np.array(vbase))


@dataclass(frozen=True)
class LightSpec:
    plugin: dict[str, Any]  # for mi.load_dict
    spectrum: Array  # RGB the emitter carries


def _rgb(v: Any) -> Array:
    return np.asarray(v, dtype=np.float64)[..., :3]


def light_specs(scene: Scene) -> list[LightSpec]:
    """Each light as a Mitsuba delta emitter; the spectrum is the one the model's BSDF is
    lit by (lambert: the light's diffuse; Phong: I_D = I_S, or whichever the materials use)."""
    model = scene.shading.model
    specs = []
    mats = [d.material for d in scene.draws]
    uses_d = any(np.any(_rgb(m.diffuse) != 0) for m in mats)
    uses_s = model in ("phong", "blinn-phong") and any(np.any(_rgb(m.specular) != 0)
                                                        for m in mats)
    for i, light in enumerate(scene.lights):
        I_D, I_S = _rgb(light.diffuse), _rgb(light.specular)
        if model == "lambert" or not uses_s:
            spectrum = I_D
        elif not uses_d:
            spectrum = I_S
        elif np.array_equal(I_D, I_S):
            spectrum = I_D
        else:
            raise NotSupported(f"light {i} has diffuse {I_D.tolist()} and specular "
                               f"{I_S.tolist()}: a physical light has one colour")
        rgb = {"type": "rgb", "value": spectrum.tolist()}
        if light.type == "directional":
            assert light.direction is not None
            plugin = {"type": "directional", "direction": list(light.direction),
                      "irradiance": rgb}
        else:
            if tuple(light.attenuation) != (0.0, 0.0, 1.0):
                raise NotSupported(UNSUPPORTED["attenuation-klq"])
            assert light.position is not None
            if light.type == "point":
                plugin = {"type": "point", "position": list(light.position), "intensity": rgb}
            else:
                if light.spot_model != "mitsuba":
                    raise NotSupported(UNSUPPORTED["spot-light-gl"])
                assert light.direction is not None and light.spot_beam_width_deg is not None
                p = np.asarray(light.position, dtype=np.float64)
                d = np.asarray(light.direction, dtype=np.float64)
                up = [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 * np.linalg.norm(d) else [0.0, 1.0, 0.0]
                plugin = {"type": "spot", "intensity": rgb,
                          "cutoff_angle": float(light.spot_cutoff_deg),
                          "beam_width": float(light.spot_beam_width_deg),
                          "to_world": ("look_at", p.tolist(), (p + d).tolist(), up)}
        specs.append(LightSpec(plugin, spectrum))
    return specs


def check_case(case: Case, scene: Scene, cam: CameraSpec) -> None:
    """What :class:`Capabilities` cannot see from the feature names alone."""
    states = {(d.state.depth.test, d.state.cull, d.state.front_face) for d in scene.draws}
    if len({s[0] for s in states}) > 1:
        raise NotSupported("some draws test depth and others do not: a ray picks either the "
                           "nearest surface or the last drawn, not a mixture")
    if cam.reversed_depth and scene.draws[0].state.depth.test:
        raise NotSupported("the projection reverses depth, so 'less' keeps the farthest "
                           "surface; a ray finds the nearest")
    sh = scene.shading
    if sh.model in ("phong", "blinn-phong"):
        ambient = _rgb(sh.scene_ambient) + sum((_rgb(li.ambient) for li in scene.lights),
                                              np.zeros(3))
        if any(np.any(ambient * _rgb(d.material.ambient) != 0) for d in scene.draws):
            raise NotSupported("the course's ambient term A·(a_cs + Σ I_A) is a constant, not "
                               "light from anywhere: set the ambient to 0 for a physical "
                               "renderer")
        specular = any(np.any(_rgb(d.material.specular) * _rgb(li.specular) != 0)
                       for d in scene.draws for li in scene.lights)
        local = cam.kind == "perspective"
        if specular and (sh.viewer == "local") != local:
            raise NotSupported(
                f"the highlight uses the {sh.viewer} viewer, but the camera's rays come from "
                f"{'one point (a local viewer)' if local else 'one direction (an infinite viewer)'}"
                f": use viewer = '{'local' if local else 'infinite'}'")
    elif sh.model == "lambert" and np.any(_rgb(sh.scene_ambient) != 0) \
            and not unoccluded(scene):
        raise NotSupported("scene ambient as a constant environment gives D·a_cs only on an "
                           "unoccluded surface; this scene may occlude it")


def unoccluded(scene: Scene) -> bool:
    """One planar draw: nothing can block the environment above it."""
    if len(scene.draws) != 1:
        return False
    g = geometry(scene)
    n = g.face_normals / np.maximum(np.linalg.norm(g.face_normals, axis=1, keepdims=True),
                                    1e-300)
    if not np.allclose(np.abs(n @ n[0]), 1.0, atol=1e-9):
        return False
    return bool(np.allclose((g.positions - g.positions[0]) @ n[0], 0.0, atol=1e-9))


def convex(scene: Scene, k: int) -> bool:
    """Whether draw k is planar or a closed convex surface (every vertex on one side of every
    face's plane). Its tessellation can shadow only itself near the terminator, where the
    smooth surface it stands for is still lit (nᵀl > 0)."""
    from renderconf.model.case import Grid, UVSphere

    gen = scene.case.mesh[k].generator
    if isinstance(gen, (Grid, UVSphere)) and np.allclose(scene.draws[k].model[3], [0, 0, 0, 1]):
        return True  # affine images of a plane and a sphere stay planar and convex
    sub = resolve_draw(scene, k)
    tri = sub.positions[sub.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if len(sub.faces) * len(sub.positions) > 4_000_000:
        return False
    side = sub.positions @ n.T - np.einsum("ij,ij->i", tri[:, 0], n)[None, :]
    tol = 1e-9 * (1.0 + np.abs(side).max())
    return bool(np.all((side.max(axis=0) <= tol) | (side.min(axis=0) >= -tol)))


#: Most faces :func:`planar_without_overlap` compares pairwise.
MAX_PLANAR_FACES = 256


def single_layer(scene: Scene, g: Geometry) -> bool:
    """Whether no ray can meet two surfaces (so draw order cannot matter): one draw that is
    a grid, or planar with no two faces overlapping (:func:`planar_without_overlap`)."""
    from renderconf.model.case import Grid

    if len(scene.draws) != 1 or not unoccluded(scene):
        return False
    if isinstance(scene.case.mesh[0].generator, Grid) or len(g.faces) == 1:
        return True
    return planar_without_overlap(g.positions[g.faces])


def planar_without_overlap(tri: Array) -> bool:
    """Whether triangles (F×3×3) lie in one plane and no two overlap there (they may share
    edges and vertices): then a ray meets the mesh at most once. Two triangles in a plane
    are disjoint, apart from their boundaries, exactly when one of their six edge normals
    is a separating axis (the separating axis theorem)."""
    if len(tri) > MAX_PLANAR_FACES:
        return False
    scale = 1.0 + np.abs(tri).max()
    p0 = tri[0, 0]
    n = np.cross(tri[0, 1] - p0, tri[0, 2] - p0)
    if np.linalg.norm(n) <= 1e-12 * scale**2:
        return False
    n = n / np.linalg.norm(n)
    if np.abs((tri - p0) @ n).max() > 1e-9 * scale:
        return False  # not planar
    u = tri[0, 1] - p0
    u = u / np.linalg.norm(u)
    v = np.cross(n, u)
    flat = np.stack([(tri - p0) @ u, (tri - p0) @ v], axis=-1)  # F×3×2
    edges = np.roll(flat, -1, axis=1) - flat
    axes = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # F×3×2 edge normals
    i, j = np.triu_indices(len(tri), k=1)
    pair_axes = np.concatenate([axes[i], axes[j]], axis=1)  # P×6×2
    proj_i = np.einsum("pak,pvk->pav", pair_axes, flat[i])  # P×6×3
    proj_j = np.einsum("pak,pvk->pav", pair_axes, flat[j])
    tol = 1e-9 * scale * np.linalg.norm(pair_axes, axis=-1)
    apart = (proj_i.max(-1) <= proj_j.min(-1) + tol) | (proj_j.max(-1) <= proj_i.min(-1) + tol)
    return bool(apart.any(axis=1).all())


# --------------------------------------------------------------------------------------
# Mitsuba objects (created lazily, once a variant is set)
# --------------------------------------------------------------------------------------

_mi: Any = None
_dr: Any = None


def _load(variant: str, llvm: str | None) -> None:
    global _mi, _dr
    if llvm:
        os.environ["DRJIT_LIBLLVM_PATH"] = llvm
    import drjit as dr
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)
    _mi, _dr = mi, dr
    _register_phong(mi, dr)


def _register_phong(mi: Any, dr: Any) -> None:
    class CoursePhong(mi.BSDF):
        """The course's Phong (or Blinn-Phong) model as a BSDF, un-normalised: under a
        delta light of spectrum I, ``eval`` (which includes the cosine towards the light)
        times I gives ``I·D·(lᵀn)₊ + I·S·(rᵀv)₊^s`` — the course's equation, with no
        1/π and no energy normalisation. ``wi`` is v, ``wo`` is l, in the shading frame.
        Like the course's shader, the highlight is not switched off when lᵀn ≤ 0."""

        def __init__(self, props: Any) -> None:
            mi.BSDF.__init__(self, props)
            self.diffuse = mi.Color3f(props.get("diffuse_rgb", [0.0, 0.0, 0.0]))
            self.specular = mi.Color3f(props.get("specular_rgb", [0.0, 0.0, 0.0]))
            self.shininess = float(props.get("shininess", 0.0))
            self.blinn = bool(props.get("blinn", False))
            self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection \
                | mi.BSDFFlags.FrontSide
            self.m_components = [mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide,
                                 mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide]

        def _value(self, si: Any, wo: Any) -> Any:
            wi = si.wi
            cos_o = dr.maximum(mi.Frame3f.cos_theta(wo), 0.0)
            if self.blinn:
                cos_s = mi.Frame3f.cos_theta(dr.normalize(wo + wi))
            else:
                r = mi.Vector3f(-wo.x, -wo.y, wo.z)  # 2(nᵀl)n − l with n = (0, 0, 1)
                cos_s = dr.dot(r, wi)
            cos_s = dr.maximum(cos_s, 0.0)
            spec = 1.0 if self.shininess == 0 else dr.power(cos_s, self.shininess)
            return self.diffuse * cos_o + self.specular * spec

        def eval(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return dr.select(active, self._value(si, wo), 0.0)

        def pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return dr.select(active, mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx: Any, si: Any, sample1: Any, sample2: Any,
                   active: Any = True) -> Any:
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = mi.warp.square_to_cosine_hemisphere(sample2)
            bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            bs.sampled_component = mi.UInt32(0)
            ok = active & (bs.pdf > 0)
            weight = self._value(si, bs.wo) / dr.select(ok, bs.pdf, 1.0)
            return bs, dr.select(ok, weight, 0.0)

        def eval_diffuse_reflectance(self, si: Any, active: Any = True) -> Any:
            return self.diffuse

        def traverse(self, callback: Any) -> None:
            pass

        def parameters_changed(self, keys: Any) -> None:
            pass

        def to_string(self) -> str:
            return f"CoursePhong[blinn={self.blinn}, shininess={self.shininess}]"

    mi.register_bsdf("course_phong", lambda props: CoursePhong(props))


def _bsdf_dict(model: str, material: Any) -> dict[str, Any]:
    D = _rgb(material.diffuse).tolist()
    if model == "lambert":
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": D}}
    return {"type": "course_phong", "diffuse_rgb": D,
            "specular_rgb": _rgb(material.specular).tolist(),
            "shininess": float(material.shininess), "blinn": model == "blinn-phong"}


def _transform(m: Array) -> Any:
    return _mi.ScalarTransform4f(np.asarray(m, dtype=np.float64).tolist())


def _emitter_dict(spec: LightSpec) -> dict[str, Any]:
    plugin = dict(spec.plugin)
    tw = plugin.get("to_world")
    if isinstance(tw, tuple) and tw[0] == "look_at":
        plugin["to_world"] = _mi.ScalarTransform4f().look_at(origin=tw[1], target=tw[2],
                                                             up=tw[3])
    return plugin


def _sensor_dict(cam: CameraSpec, W: int, H: int, spp: int = 1) -> dict[str, Any]:
    d: dict[str, Any] = {
        "type": cam.kind, "to_world": _transform(cam.to_world),
        "near_clip": float(cam.near), "far_clip": float(cam.far),
        "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"},
                 "pixel_format": "rgba"},
        "sampler": {"type": "independent", "sample_count": spp},
    }
    if cam.kind == "perspective":
        d.update(fov=float(cam.fovy_deg), fov_axis="y")
    return d


def _make_mesh(name: str, positions: Array, normals: Array | None, faces: Array,
               colors: Array | None, props: Any = None) -> Any:
    mi = _mi
    has_n = normals is not None
    mesh = mi.Mesh(name, len(positions), len(faces), props=props or mi.Properties(),
                   has_vertex_normals=has_n)
    params = mi.traverse(mesh)
    FloatBuf = type(params["vertex_positions"])
    UIntBuf = type(params["faces"])
    params["vertex_positions"] = FloatBuf(np.ascontiguousarray(positions, np.float32).ravel())
    params["faces"] = UIntBuf(np.ascontiguousarray(faces, np.uint32).ravel())
    if has_n:
        params["vertex_normals"] = FloatBuf(np.ascontiguousarray(normals, np.float32).ravel())
    params.update()
    if colors is not None:
        mesh.add_attribute("vertex_color", 3, FloatBuf(
            np.ascontiguousarray(colors[:, :3], np.float32).ravel()))
        mesh.add_attribute("vertex_alpha", 1, FloatBuf(
            np.ascontiguousarray(colors[:, 3], np.float32).ravel()))
    return mesh


# --------------------------------------------------------------------------------------
# Arrays between NumPy and the variant
# --------------------------------------------------------------------------------------

def _np(x: Any, n: int, k: int | None = None) -> Array:
    """A variant value as NumPy: (n,) for a scalar per ray (``k`` None), (n, k) for a
    k-vector per ray; literals (one value for all rays) are broadcast."""
    a = np.asarray(x.numpy() if hasattr(x, "numpy") else x, dtype=np.float64)
    if k is None:
        return np.broadcast_to(a.reshape(-1), (n,)).copy()
    if a.ndim == 2:
        return np.broadcast_to(a.T, (n, k)).copy()
    return np.broadcast_to(a.reshape(1, k), (n, k)).copy()


def _scalar() -> bool:
    return bool(_mi.variant().startswith("scalar"))


def _f(x: Array) -> Any:
    return _mi.Float(np.ascontiguousarray(x, np.float32))


def _v3(a: Array, cls: Any) -> Any:
    if _scalar():
        return cls(*map(float, a[0]))
    return cls(_f(a[:, 0]), _f(a[:, 1]), _f(a[:, 2]))


# --------------------------------------------------------------------------------------
# Exact mode
# --------------------------------------------------------------------------------------

MAX_LAYERS = 16


class _Exact:
    """One case's Mitsuba scene for exact evaluation."""

    def __init__(self, case: Case) -> None:
        mi = _mi
        scene = resolve(case)
        self.case, self.scene = case, scene
        self.cam = camera_spec(scene)
        check_case(case, scene, self.cam)
        self.geo = geometry(scene)
        self.model = scene.shading.model
        self.lit = self.model != "unlit"
        st = scene.draws[0].state
        self.depth_test = st.depth.test
        self.lights = light_specs(scene) if self.lit else []
        g = self.geo
        if self.lit:
            missing = [d.index for d in scene.draws if d.normals is None]
            if missing:
                raise NotSupported(f"mesh {missing[0]} has no normals")
        self.mesh = _make_mesh("all", g.positions, g.normals if self.lit else None, g.faces,
                               g.colors)
        W, H = scene.width, scene.height
        desc: dict[str, Any] = {"type": "scene", "sensor": _sensor_dict(self.cam, W, H),
                                "mesh": self.mesh}
        for i, spec in enumerate(self.lights):
            desc[f"light{i}"] = _emitter_dict(spec)
        self.ambient = _rgb(scene.shading.scene_ambient) if self.model == "lambert" else \
            np.zeros(3)
        if np.any(self.ambient != 0):
            desc["environment"] = {"type": "constant",
                                   "radiance": {"type": "rgb", "value": self.ambient.tolist()}}
        self.mi_scene = mi.load_dict(desc)
        # Shadow rays of draw k test the other draws, and draw k itself unless it is convex
        self.occluders: list[Any] = []
        if self.lit:
            for k in range(len(scene.draws)):
                others = [j for j in range(len(scene.draws)) if j != k or not convex(scene, j)]
                if not others:
                    self.occluders.append(None)
                    continue
                occ: dict[str, Any] = {"type": "scene"}
                for j in others:
                    sub = resolve_draw(scene, j)
                    occ[f"draw{j}"] = _make_mesh(f"occluder{j}", sub.positions, None,
                                                 sub.faces, None)
                self.occluders.append(mi.load_dict(occ))
        self.sensor = self.mi_scene.sensors()[0]
        self.emitters = [e for e in self.mi_scene.emitters() if not e.is_environment()]
        self.environment = self.mi_scene.environment()
        self.bsdfs = [mi.load_dict(_bsdf_dict(self.model, d.material)) for d in scene.draws] \
            if self.lit else []
        self.alpha = np.array([d.material.diffuse[3] for d in scene.draws])

    # -- rays -------------------------------------------------------------------------
    def camera_rays(self) -> tuple[Array, Array, Array]:
        """Origins, directions and lengths of the rays through every pixel centre, row 0 at
        the top: film position ((i + ½)/W, (j + ½)/H)."""
        mi = _mi
        W, H = self.scene.width, self.scene.height
        j, i = np.mgrid[0:H, 0:W]
        u = ((i + 0.5) / W).ravel()
        v = ((j + 0.5) / H).ravel()
        if _scalar():
            rays = [self.sensor.sample_ray(0.0, 0.5, mi.Point2f(float(a), float(b)),
                                           mi.Point2f(0.5, 0.5))[0] for a, b in zip(u, v,
                                                                                   strict=True)]
            o = np.array([list(r.o) for r in rays])
            d = np.array([list(r.d) for r in rays])
            t = np.array([float(r.maxt) for r in rays])
            return o, d, t
        ray, _ = self.sensor.sample_ray(0.0, 0.5, mi.Point2f(_f(u), _f(v)),
                                        mi.Point2f(0.5, 0.5))
        n = W * H
        return _np(ray.o, n, 3), _np(ray.d, n, 3), _np(ray.maxt, n)

    def _intersect(self, o: Array, d: Array, t: Array) -> tuple[Array, Array]:
        """(hit distance or inf, global face index or −1) per ray."""
        mi = _mi
        n = len(o)
        if _scalar():
            dist, prim = np.full(n, np.inf), np.full(n, -1, np.int64)
            for k in range(n):
                si = self.mi_scene.ray_intersect(mi.Ray3f(mi.Point3f(*o[k]), mi.Vector3f(*d[k]),
                                                          float(t[k])))
                if si.is_valid():
                    dist[k], prim[k] = si.t, si.prim_index
            return dist, prim
        ray = mi.Ray3f(_v3(o, mi.Point3f), _v3(d, mi.Vector3f), _f(t))
        si = self.mi_scene.ray_intersect(ray)
        valid = _np(si.is_valid(), n).astype(bool)
        dist = np.where(valid, _np(si.t, n), np.inf)
        prim = np.where(valid, _np(si.prim_index, n).astype(np.int64), -1)
        return dist, prim

    def _accepted(self, prim: Array, d: Array) -> Array:
        """Hits that culling keeps: a face is front-facing when its winding normal points
        back along the ray (CCW in window space ⇔ towards the camera)."""
        hit = prim >= 0
        out = hit.copy()
        if not np.any(hit):
            return out
        fd = self.geo.face_draw[prim[hit]]
        facing = np.einsum("ij,ij->i", self.geo.face_normals[prim[hit]], d[hit]) < 0
        keep = np.ones(len(fd), bool)
        for k, draw in enumerate(self.scene.draws):
            st = draw.state
            if st.cull == "none":
                continue
            front = facing if st.front_face == "ccw" else ~facing
            sel = fd == k
            if st.cull == "back":
                keep[sel] = front[sel]
            elif st.cull == "front":
                keep[sel] = ~front[sel]
            else:
                keep[sel] = False
        out[hit] = keep
        return out

    def visible(self) -> tuple[Array, Array, Array, Array]:
        """Per pixel: the ray (o, d, maxt) whose first hit is the visible surface, and that
        face (−1: background). With the depth test the first hit culling keeps; without it
        the last drawn (highest face index) along the ray — the painter's order of GL."""
        o, d, t = self.camera_rays()
        n = len(o)
        best = np.full(n, -1, np.int64)
        bo, bt = o.copy(), t.copy()
        # the rays still travelling: their pixel indices, origins, directions, lengths
        todo, co, cd, ct = np.arange(n), o, d, t
        for _ in range(MAX_LAYERS):
            if len(todo) == 0:
                return bo, d, bt, best
            dist, prim = self._intersect(co, cd, ct)
            ok = self._accepted(prim, cd)
            take = ok & (prim > best[todo]) if not self.depth_test else ok
            idx = todo[take]
            best[idx] = prim[take]
            bo[idx], bt[idx] = co[take], ct[take]
            hit = prim >= 0
            if self.depth_test:
                hit &= ~ok
            p = co + cd * np.where(hit, dist, 0.0)[:, None]
            eps = 1e-4 * (1.0 + np.abs(p).max(axis=1))
            adv = np.where(hit, dist + eps, 0.0)
            co = co + cd * adv[:, None]
            ct = ct - adv
            going = hit & (ct > 0)
            todo, co, cd, ct = todo[going], co[going], cd[going], ct[going]
        if len(todo):
            raise NotSupported(f"more than {MAX_LAYERS} surfaces overlap along a ray")
        return bo, d, bt, best

    # -- shading ----------------------------------------------------------------------
    def _shade_batch(self, o: Array, d: Array, t: Array, face: Array | None = None
                     ) -> tuple[Array, Array, Array]:
        """Linear RGB, alpha and hit distance for rays whose first hit is ``face`` (None:
        whatever each ray hits first; the caller reads misses from the distance, inf)."""
        mi, dr = _mi, _dr
        n = len(o)
        ray = mi.Ray3f(_v3(o, mi.Point3f), _v3(d, mi.Vector3f), _f(t) if not _scalar()
                       else float(t[0]))
        si = self.mi_scene.ray_intersect(ray)
        valid = si.is_valid()
        dr.eval(si, valid)
        ok = _np(valid, n) > 0
        dist = np.where(ok, _np(si.t, n), np.inf)
        if face is None:
            face = np.where(ok, _np(si.prim_index, n).astype(np.int64), -1)
        if not self.lit:
            rgb = _np(self.mesh.eval_attribute("vertex_color", si), n, 3)
            alpha = _np(self.mesh.eval_attribute_1("vertex_alpha", si), n)
            return rgb.reshape(n, 3), alpha.reshape(n), dist.reshape(n)
        ctx = mi.BSDFContext()
        draw = np.where(face >= 0, self.geo.face_draw[np.maximum(face, 0)], -1)
        total = mi.Color3f(0.0)
        for emitter in self.emitters:
            ds, weight = emitter.sample_direction(si, mi.Point2f(0.5, 0.5))
            shadow = si.spawn_ray_to(ds.p)
            wo = si.to_local(ds.d)
            value = mi.Color3f(0.0)
            for k, bsdf in enumerate(self.bsdfs):
                mask = draw == k
                if not np.any(mask):
                    continue
                active = mi.Bool(bool(mask[0])) if _scalar() else mi.Bool(mask)
                occluders = self.occluders[k]
                if occluders is not None:
                    active = active & ~occluders.ray_test(shadow, active)
                value = dr.select(active, bsdf.eval(ctx, si, wo, active), value)
            total = total + value * weight
        if self.environment is not None:
            env = dr.zeros(mi.SurfaceInteraction3f)
            env.wi = -ray.d
            radiance = self.environment.eval(env)
            for k, bsdf in enumerate(self.bsdfs):
                mask = draw == k
                if not np.any(mask):
                    continue
                active = mi.Bool(bool(mask[0])) if _scalar() else mi.Bool(mask)
                # ∫ f·cos·L dω over the unoccluded hemisphere = reflectance·L for diffuse
                total = total + dr.select(active, bsdf.eval_diffuse_reflectance(si, active)
                                          * radiance, 0.0)
        rgb = _np(total, n, 3)
        return rgb, self.alpha[np.maximum(draw, 0)].astype(np.float64), dist.reshape(n)

    def render(self) -> tuple[Array, Array]:
        """(H×W×4 linear RGBA before HDR, with the clear colour where nothing is hit;
        H×W window depth)."""
        scene, out = self.scene, self.case.output
        W, H = scene.width, scene.height
        n = W * H
        rgba = np.zeros((n, 4))
        depth = np.full(n, out.clear_depth)
        fast = not _scalar() and all(draw.state.cull == "none" for draw in scene.draws) \
            and (self.depth_test or single_layer(scene, self.geo))
        if fast:  # the first hit is the visible one: one pass, shaded at once
            o, d, t = self.camera_rays()
            rgb, alpha, dist = self._shade_batch(o, d, t)
            hit = np.isfinite(dist)
            rgb, alpha, dist = rgb[hit], alpha[hit], dist[hit]
        else:
            o, d, t, face = self.visible()
            hit = face >= 0
        if np.any(hit):
            if fast:
                pass
            elif _scalar():
                parts = [self._shade_batch(o[k:k + 1], d[k:k + 1], t[k:k + 1], face[k:k + 1])
                         for k in np.flatnonzero(hit)]
                rgb = np.concatenate([p[0] for p in parts])
                alpha = np.concatenate([p[1] for p in parts])
                dist = np.concatenate([p[2] for p in parts])
            else:
                rgb, alpha, dist = self._shade_batch(o[hit], d[hit], t[hit], face[hit])
            rgba[hit, :3] = rgb
            rgba[hit, 3] = alpha
            p = o[hit] + d[hit] * dist[:, None]
            clip = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ \
                (scene.projection @ scene.view).T
            depth[hit] = (clip[:, 2] / clip[:, 3] + 1.0) / 2.0
            if self.depth_test:
                # the depth buffer starts at clear_depth: 'less' keeps only what is nearer
                hit &= depth < out.clear_depth
                depth[~hit] = out.clear_depth
                rgba[~hit] = 0.0
        return rgba.reshape(H, W, 4), depth.reshape(H, W), hit.reshape(H, W)


def finish(case: Case, rgba: Array, hit: Array) -> Array:
    """HDR clamp (``clamp``) of the surface colours, the clear colour elsewhere, then the
    colour stage: encoding and, for unorm8, quantisation (round(255·v) after encoding)."""
    out = case.output
    mode = case.shading.hdr
    if mode == "clamp":
        rgba = np.clip(rgba, 0.0, 1.0)
    elif mode != "none":
        raise NotSupported(UNSUPPORTED["hdr-max-normalize"])
    rgba = np.where(hit[..., None], rgba, np.asarray(out.clear_color, dtype=np.float64))
    enc = colour.encode(rgba, out.encoding, out.gamma)
    if out.format == "unorm8":
        enc = colour.quantize_unorm8(enc).astype(np.float64) / 255.0
    return enc.astype(np.float32)


# --------------------------------------------------------------------------------------
# The adapters
# --------------------------------------------------------------------------------------

class MitsubaExact:
    """Target ``mitsuba``: exact pixel-centre evaluation."""

    name = "mitsuba"
    capabilities = Capabilities(features=SUPPORTED, subpixel_bits=None, tie_rule=None,
                                output="float32", reasons=dict(UNSUPPORTED))

    def __init__(self, variant: str | None = None) -> None:
        self._prefer = variant
        self._variant: str | None = None
        self._llvm: str | None = None
        self._why = ""

    def _ensure(self) -> None:
        if self._variant is None:
            self._variant, self._llvm, self._why = choose_variant(self._prefer)
            _load(self._variant, self._llvm)

    def available(self) -> tuple[bool, str]:
        try:
            import mitsuba  # noqa: F401
        except ImportError as exc:
            return False, f"mitsuba is not installed ({exc}); pip install 'renderconf[mitsuba]'"
        try:
            self._ensure()
        except Exception as exc:
            return False, f"mitsuba does not start: {type(exc).__name__}: {exc}"
        return True, f"Mitsuba {_mi.__version__}, variant {self._variant} ({self._why})"

    def info(self) -> dict[str, str]:
        self._ensure()
        return {"renderer": f"Mitsuba 3 ({self.name})", "mitsuba": _mi.__version__,
                "drjit": _dr.__version__, "variant": str(self._variant),
                "libllvm": self._llvm or "none (scalar)", "variant_choice": self._why}

    def render(self, case: Case) -> Frame:
        self._ensure()
        t0 = time.perf_counter()
        job = _Exact(case)
        rgba, depth, hit = job.render()
        color = finish(case, rgba, hit)
        return Frame(color=color, encoding=case.output.encoding,
                     depth=depth.astype(np.float32),
                     meta={"renderer": "Mitsuba 3 exact", "variant": str(self._variant),
                           "seconds": time.perf_counter() - t0})

    def close(self) -> None:
        pass


class MitsubaPath(MitsubaExact):
    """Target ``mitsuba-path``: Mitsuba's path integrator, ``spp`` samples per pixel (in
    ``renders`` independent renders of ``spp/renders`` each, seeds apart), box filter;
    stochastic, judged statistically."""

    name = "mitsuba-path"
    capabilities = Capabilities(features=SUPPORTED - {"depth-readback"}, subpixel_bits=None,
                                tie_rule=None, output="float32", stochastic=True,
                                judged_as="statistical", informative=True,
                                reasons={**UNSUPPORTED, "depth-readback":
                                         "the path integrator gives no depth buffer"})

    def __init__(self, variant: str | None = None, spp: int = 256, renders: int = 16,
                 max_depth: int = 8, seed: int = 0) -> None:
        super().__init__(variant)
        self.renders = int(renders)
        if self.renders < 2 or int(spp) < self.renders:
            raise ValueError(f"mitsuba-path: renders must be at least 2 and spp at least "
                             f"renders (got spp={spp}, renders={renders})")
        self.spp = int(spp) // self.renders * self.renders
        self.max_depth, self.seed = int(max_depth), int(seed)

    def render(self, case: Case) -> Frame:
        self._ensure()
        mi = _mi
        t0 = time.perf_counter()
        scene = resolve(case)
        cam = camera_spec(scene)
        check_case(case, scene, cam)
        model = scene.shading.model
        lit = model != "unlit"
        if lit and any(d.normals is None for d in scene.draws):
            raise NotSupported("a lit mesh has no normals")
        if any(d.state.cull != "none" for d in scene.draws):
            raise NotSupported("back-face culling: the path integrator sees both sides")
        if len(scene.draws) > 1 and not scene.draws[0].state.depth.test:
            raise NotSupported("several draws without the depth test: the path integrator "
                               "shows the nearest surface, not the last drawn")
        W, H = scene.width, scene.height
        desc: dict[str, Any] = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": self.max_depth,
                           "hide_emitters": lit},
            "sensor": _sensor_dict(cam, W, H, self.spp // self.renders)}
        for k, draw in enumerate(scene.draws):
            sub = resolve_draw(scene, k)
            props = mi.Properties()
            if lit:
                props["bsdf"] = mi.load_dict(_bsdf_dict(model, draw.material))
            else:
                # an unlit surface is black and glows with its interpolated vertex colour
                props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {
                    "type": "rgb", "value": [0.0, 0.0, 0.0]}})
                props["emitter"] = mi.load_dict({"type": "area", "radiance": {
                    "type": "mesh_attribute", "name": "vertex_color"}})
            faces = sub.faces if lit else _faces_towards(sub, scene, cam)
            mesh = _make_mesh(f"draw{k}", sub.positions, sub.normals if lit else None,
                              faces, sub.colors, props)
            desc[f"draw{k}"] = mesh
        if lit:
            for i, spec in enumerate(light_specs(scene)):
                desc[f"light{i}"] = _emitter_dict(spec)
            if model == "lambert" and np.any(_rgb(scene.shading.scene_ambient) != 0):
                desc["environment"] = {"type": "constant", "radiance": {
                    "type": "rgb", "value": _rgb(scene.shading.scene_ambient).tolist()}}
        mi_scene = mi.load_dict(desc)
        # independent renders (seeds apart) of spp/renders samples each: their spread is
        # the noise the judge's statistical test needs; their mean is the image
        each = self.spp // self.renders
        batches = np.stack([np.array(mi.render(mi_scene, spp=each,
                                               seed=self.seed * self.renders + k),
                                     dtype=np.float64) for k in range(self.renders)])
        img = batches.mean(axis=0)
        rgb, cover = img[..., :3], np.clip(img[..., 3:4], 0.0, 1.0)
        clear = np.asarray(case.output.clear_color, dtype=np.float64)

        def over_clear(radiance: np.ndarray, covered: np.ndarray) -> np.ndarray:
            # the film's alpha is the covered fraction of each pixel: composite over the
            # clear colour (what the film shows of the background is black)
            return radiance + (1.0 - covered) * clear[:3]

        samples = over_clear(batches[..., :3],
                             np.clip(batches[..., 3:4], 0.0, 1.0)).astype(np.float32)
        alphas = np.array([d.material.diffuse[3] if lit else 1.0 for d in scene.draws])
        surface_alpha = float(alphas.mean())
        if case.shading.hdr == "clamp":
            rgb = np.clip(rgb, 0.0, 1.0)
        elif case.shading.hdr != "none":
            raise NotSupported(UNSUPPORTED["hdr-max-normalize"])
        out_rgb = over_clear(rgb, cover)
        out_a = cover[..., 0] * surface_alpha + (1.0 - cover[..., 0]) * clear[3]
        rgba = np.concatenate([out_rgb, out_a[..., None]], axis=-1)
        enc = colour.encode(rgba, case.output.encoding, case.output.gamma)
        if case.output.format == "unorm8":
            enc = colour.quantize_unorm8(enc).astype(np.float64) / 255.0
        return Frame(color=enc.astype(np.float32), encoding=case.output.encoding,
                     samples=samples,
                     meta={"renderer": f"Mitsuba 3 path ({self.spp} spp in {self.renders} "
                                       f"independent renders)",
                           "variant": str(self._variant), "spp": self.spp,
                           "renders": self.renders, "seconds": time.perf_counter() - t0})


@dataclass(frozen=True)
class _DrawArrays:
    positions: Array
    normals: Array
    faces: Array
    colors: Array


def resolve_draw(scene: Scene, k: int) -> _DrawArrays:
    g = geometry(scene)
    v0, v1 = g.draw_vertices[k], g.draw_vertices[k + 1]
    f0, f1 = g.draw_faces[k], g.draw_faces[k + 1]
    return _DrawArrays(g.positions[v0:v1], g.normals[v0:v1], g.faces[f0:f1] - v0,
                       g.colors[v0:v1])


def _faces_towards(sub: _DrawArrays, scene: Scene, cam: CameraSpec) -> Array:
    """The faces wound so that each faces the camera: an area emitter emits on its front
    side only, while an unlit GL surface shows its colour from both sides."""
    tri = sub.positions[sub.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if cam.kind == "perspective":
        towards = scene.eye[None, :] - tri[:, 0]
    else:
        towards = np.broadcast_to(scene.viewer_direction, tri[:, 0].shape)
    facing = np.einsum("ij,ij->i", n, towards) >= 0
    return np.where(facing[:, None], sub.faces, sub.faces[:, ::-1])
