"""Un-projection: a clip-space case as a world seen through a camera, for renderers that
need one (a ray tracer has no clip space).

A clip-space vertex ``c`` with ``c_w > 0`` is the image of a world point under any
invertible projection ``P0``: with ``h = P0⁻¹·c`` and ``p = h/h_w`` (for ``h_w > 0``),

    ``P0·(p, 1) = P0·h / h_w = c / h_w``,

a positive multiple of ``c``: the same NDC point ``c_xyz/c_w``, on the same side of every
clip plane ``−w ≤ x, y, z ≤ w`` (they are cones through the origin). So coverage, clipping
and window depth (screen-linear in NDC z) are those of the clip-space case.

**Interpolation.** GL interpolates perspective-correctly: a fragment with screen-space
barycentrics ``b_i`` takes ``Σ λ_i a_i`` with ``λ_i ∝ b_i / w_i`` (GL 2.1 §3.5.1).
In the camera's case the vertices are ``c'_i = c_i / s_i`` with ``s_i = (P0⁻¹·c_i)_w``, so
``λ'_i ∝ b_i·s_i / c_w,i``: the same weights exactly when ``s_i`` is one value over each
primitive. Then the world triangle ``p_0 p_1 p_2`` carries the attributes as GL does, and
interpolating on the surface where a ray hits (what a ray tracer does) is GL's
perspective-correct interpolation. The camera is chosen so that this holds:

- **orthographic**, ``P0 = diag(1, 1, −1, 1)`` (glOrtho(−1, 1, −1, 1, −1, 1)): ``s = c_w``,
  so every primitive must have one ``w`` (every case given with ``w = 1`` does);
- **perspective**, ``P0 = [[a, 0, 0, 0], [0, b, 0, 0], [0, 0, A, B], [0, 0, −1, 0]]`` with
  ``b = 1`` (fovy = 90°), ``a = b·H/W`` (square pixels) and ``B = A − 1`` (near = 1): then
  ``s = (c_z + A·c_w)/B``, and ``A`` is fitted so that ``c_z + A·c_w`` is one value over each
  primitive — along every edge ``Δc_z + A·Δc_w = 0`` (least squares, then checked). Its
  near and far planes, ``n = B/(A − 1)`` and ``f = B/(A + 1)``, are the eye-space depths
  of ``z_ndc = ∓1``: a camera that clips along its own z axis at n and f sees exactly the
  points with ``−w ≤ z ≤ w``. It needs ``A < 1`` and ``s > 0`` everywhere. For
  ``−1 ≤ A < 1`` the far plane lies at or beyond infinity (``z_ndc → −A ≤ 1`` as the
  distance grows): only the near plane clips, and a camera's far clip beyond the farthest
  vertex plays its part.

**Depth unseen.** Where no such A exists but the case neither reads nor tests depth, and
every vertex lies inside ``−w ≤ z ≤ w`` (so GL's z planes clip nothing), ``c_z`` is replaced
by the camera's own ``B − A·c_w`` before un-projecting (then ``s = 1``): the world keeps
x, y and w — coverage and interpolation — and the camera's near and far planes lie outside
every vertex.

**No world.** A vertex with ``c_w ≤ 0`` is at infinity or behind every eye: no finite
triangle in any world projects to a primitive through it (GL clips such a primitive in
homogeneous space, which no camera does), so :func:`unproject` refuses it, and so a case
whose vertices fit no such camera. Lighting is refused too: a lit clip-space case is lit
in clip space taken as eye space, which the un-projected world is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderconf.model.case import IDENTITY, Case, ClipCamera, MatricesCamera, Mesh
from renderconf.model.scene import Draw, resolve

Array = np.ndarray

#: relative tolerance of the fitted camera (float64 data written by hand or by a program)
REL = 1e-9

#: The orthographic camera: glOrtho(−1, 1, −1, 1, −1, 1), x and y kept, z mirrored.
ORTHO_P0 = np.diag([1.0, 1.0, -1.0, 1.0])


class UnprojectionError(ValueError):
    """The clip-space case is the image of no world under a camera; ``str`` says why."""


@dataclass(frozen=True)
class Unprojection:
    """The chosen camera: ``projection`` P0 and what it is."""

    projection: Array
    kind: str  # "orthographic" | "perspective"
    #: c_z is replaced by the camera's own depth B − A·c_w (the case does not see depth)
    depth_free: bool = False


def _clip(draw: Draw) -> Array:
    """The draw's clip-space positions ``c = M·x`` (P = V = I)."""
    return draw.positions @ draw.model.T


def _edges(c: Array, indices: Array) -> Array:
    """E×4: every edge of every primitive as ``c_j − c_0`` (j = 1…k−1)."""
    prim = c[indices]
    return (prim[:, 1:] - prim[:, :1]).reshape(-1, 4)


def _close(values: Array, scale: float) -> bool:
    return bool(np.all(np.abs(values) <= REL * max(1.0, scale)))


def choose_camera(clips: list[Array], indices: list[Array], width: int, height: int,
                  depth_seen: bool = True) -> Unprojection:
    """The projection P0 whose un-projection keeps GL's interpolation (module docstring),
    or :class:`UnprojectionError`. ``depth_seen``: whether the case reads or tests depth
    (else a camera that keeps x, y and w but not z may do, :func:`_depth_free`)."""
    used = [c[np.unique(ix)] for c, ix in zip(clips, indices, strict=True)]
    every = np.concatenate(used)
    scale = float(np.abs(every).max())
    bad = every[:, 3] <= 0
    if np.any(bad):
        raise UnprojectionError(
            f"a vertex has clip w = {every[bad][0, 3]:g} ≤ 0: it is at infinity or behind the "
            "eye, so no finite triangle in any world projects to this primitive (GL clips "
            "it in homogeneous space, which a camera cannot)")
    edges = np.concatenate([_edges(c, ix) for c, ix in zip(clips, indices, strict=True)])
    if _close(edges[:, 3], scale):
        return Unprojection(ORTHO_P0, "orthographic")
    try:
        return _fitted(every, edges, scale, width, height)
    except UnprojectionError as exc:
        inside = bool(np.all(np.abs(every[:, 2]) <= every[:, 3]))
        if depth_seen or not inside:
            raise UnprojectionError(
                f"{exc}; nor is depth unseen with every vertex inside −w ≤ z ≤ w") from None
        return _depth_free(every, width, height)


def _perspective(A: float, B: float, width: int, height: int) -> Array:
    """``[[a, 0, 0, 0], [0, 1, 0, 0], [0, 0, A, B], [0, 0, −1, 0]]`` with ``a = H/W``:
    fovy = 90°, square pixels."""
    return np.array([[height / width, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, A, B],
                     [0, 0, -1.0, 0]])


def _fitted(every: Array, edges: Array, scale: float, width: int, height: int
            ) -> Unprojection:
    """The perspective P0 whose depth ``c_z + A·c_w`` is one value over each primitive
    (``Δc_z + A·Δc_w = 0`` along every edge, least squares, then checked), ``B = A − 1``."""
    dz, dw = edges[:, 2], edges[:, 3]
    A = float(-(dz @ dw) / (dw @ dw))
    if not _close(dz + A * dw, scale):
        raise UnprojectionError(
            "the clip-space vertices are the image of no world under one camera: GL "
            "interpolates with 1/w per vertex, and no perspective camera's depth "
            "c_z + A·c_w is constant over every primitive (nor is w, for an orthographic one)")
    if A >= 1.0 - REL:
        raise UnprojectionError(
            f"the fitted perspective camera has A = {A:.6g} ≥ 1: its window depth would "
            "grow towards the eye (a camera's grows away from it)")
    B = A - 1.0
    if np.any((every[:, 2] + A * every[:, 3]) / B <= 0):
        raise UnprojectionError(
            "a vertex un-projects to no finite point in front of the camera (its "
            "homogeneous world w = (c_z + A·c_w)/B is not positive)")
    return Unprojection(_perspective(A, B, width, height), "perspective")


def _depth_free(every: Array, width: int, height: int) -> Unprojection:
    """A perspective P0 that keeps ``c_x``, ``c_y`` and ``c_w`` but not ``c_z``: the world
    point ``P0⁻¹·(c_x, c_y, B − A·c_w, c_w)`` (``h_w = 1``) projects to the same x, y and w,
    so to the same coverage and the same 1/w interpolation; its near and far planes, at
    half the smallest and twice the largest ``c_w``, clip nothing, as GL's z planes clip
    nothing when every vertex has ``−w ≤ z ≤ w``. Only depth differs, which the case
    neither reads nor tests."""
    n, f = float(every[:, 3].min()) / 2.0, float(every[:, 3].max()) * 2.0
    A, B = (f + n) / (n - f), 2.0 * f * n / (n - f)
    return Unprojection(_perspective(A, B, width, height), "perspective", depth_free=True)


def _world_mesh(mesh: Mesh, draw: Draw, cam: Unprojection) -> Mesh:
    """The draw with world positions ``(P0⁻¹·c)/(P0⁻¹·c)_w`` (``c_z`` replaced by
    ``B − A·c_w`` for a depth-free camera), model identity, its resolved colours, normals
    (through M's normal matrix) and indices written out."""
    c = _clip(draw)
    if cam.depth_free:
        c[:, 2] = cam.projection[2, 3] - cam.projection[2, 2] * c[:, 3]
    h = c @ np.linalg.inv(cam.projection).T
    world = h[:, :3] / h[:, 3:4]
    normals = None
    if draw.normals is not None:
        normals = (draw.normals @ np.linalg.inv(draw.model[:3, :3])).tolist()
    return Mesh(primitive=mesh.primitive, name=mesh.name, positions=world.tolist(),
                colors=draw.colors.tolist(), normals=normals, indices=draw.indices.tolist(),
                model=IDENTITY, material=mesh.material, back_material=mesh.back_material,
                color_space=mesh.color_space, state=mesh.state)


def unproject(case: Case) -> Case:
    """The clip-space ``case`` as a world under a camera: camera type ``matrices`` with the
    projection P0 of :func:`choose_camera` and view I, each mesh in world positions with
    model I, everything else equal. :class:`UnprojectionError` (with the reason) where no
    camera sees it as GL draws it."""
    if not isinstance(case.camera, ClipCamera):
        raise UnprojectionError("the case has a camera already: only clip-space cases "
                                "(camera type 'clip') are un-projected")
    if case.shading.model != "unlit":
        raise UnprojectionError(
            "a lit clip-space case is lit in clip space taken as eye space; the "
            "un-projected world is another space, so its lighting would differ")
    scene = resolve(case)
    clips = [_clip(d) for d in scene.draws]
    depth_seen = "depth" in case.case.checks or any(m.state.depth.test for m in case.mesh)
    cam = choose_camera(clips, [d.indices for d in scene.draws], scene.width, scene.height,
                        depth_seen)
    meshes = [_world_mesh(m, d, cam) for m, d in zip(case.mesh, scene.draws, strict=True)]
    camera = MatricesCamera(type="matrices",
                            projection=tuple(map(tuple, cam.projection.tolist())),
                            view=IDENTITY)
    return case.model_copy(update={"camera": camera, "mesh": meshes})
