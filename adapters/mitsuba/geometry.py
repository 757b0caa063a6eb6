"""Geometry: the scene's triangle draws in world space, as Mitsuba meshes, and what can be
told of them before a ray is traced (planarity, convexity, overlap).

Positions are transformed by M and divided by w; normals by the inverse transpose of M's
upper 3×3 (the normal matrix) and normalised (docs/targets/mitsuba.md, "Meshes").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.support import UNSUPPORTED
from renderconf.adapters.mitsuba.variant import loaded
from renderconf.model.case import Grid, UVSphere
from renderconf.model.encoding import xyz_to_linear_srgb
from renderconf.model.scene import Draw, Scene

Array = np.ndarray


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


def world_space(draw: Draw) -> tuple[Array, Array]:
    """A draw's positions p = (M·x)_xyz / (M·x)_w and unit normals n = N·M₃ₓ₃⁻¹ (row
    vectors: the inverse transpose applied), zeros where it has none."""
    if draw.primitive != "triangles":
        raise NotSupported(UNSUPPORTED[draw.primitive])
    M = draw.model
    hom = draw.positions @ M.T
    if np.any(np.abs(hom[:, 3]) < 1e-300):
        raise NotSupported("a vertex at infinity (w = 0)")
    p = hom[:, :3] / hom[:, 3:4]
    if draw.normals is None:
        return p, np.zeros_like(p)
    n = draw.normals @ np.linalg.inv(M[:3, :3])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return p, np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def linear_colors(draw: Draw) -> Array:
    """The draw's vertex colours in linear sRGB: CIE XYZ colours (``color_space =
    "cie-xyz"``) converted by ``RGB = M⁻¹·XYZ`` (colour-science's sRGB matrix), alpha as
    is; Mitsuba's RGB variants take linear sRGB."""
    if draw.color_space == "cie-xyz":
        return xyz_to_linear_srgb(draw.colors)
    return draw.colors


def face_normals(tri: Array) -> Array:
    """The winding normals (b − a) × (c − a) of triangles (F×3×3), unnormalised."""
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def geometry(scene: Scene) -> Geometry:
    """All triangle draws in world space, merged, with the offsets of each draw."""
    pos, nrm, col, fac = [], [], [], []
    vbase, fbase = [0], [0]
    for draw in scene.draws:
        p, n = world_space(draw)
        pos.append(p)
        nrm.append(n)
        col.append(linear_colors(draw))
        fac.append(draw.indices + vbase[-1])
        vbase.append(vbase[-1] + len(p))
        fbase.append(fbase[-1] + len(draw.indices))
    positions = np.concatenate(pos)
    faces = np.concatenate(fac).astype(np.int64)
    face_draw = np.repeat(np.arange(len(scene.draws)), np.diff(fbase))
    return Geometry(positions, np.concatenate(nrm), np.concatenate(col), faces,
                    face_normals(positions[faces]), face_draw, np.array(fbase),
                    np.array(vbase))


@dataclass(frozen=True)
class DrawArrays:
    """One draw's part of the merged geometry, its faces indexing its own vertices."""

    positions: Array
    normals: Array
    faces: Array
    colors: Array


def resolve_draw(scene: Scene, k: int) -> DrawArrays:
    """Draw k of :func:`geometry` on its own."""
    g = geometry(scene)
    v0, v1 = g.draw_vertices[k], g.draw_vertices[k + 1]
    f0, f1 = g.draw_faces[k], g.draw_faces[k + 1]
    return DrawArrays(g.positions[v0:v1], g.normals[v0:v1], g.faces[f0:f1] - v0,
                      g.colors[v0:v1])


def faces_towards(sub: DrawArrays, eye: Array | None, direction: Array) -> Array:
    """The faces wound so that each faces the camera (at ``eye`` for a perspective camera,
    else the ``direction`` towards the viewer): an area emitter emits on its front side
    only, while an unlit GL surface shows its colour from both sides."""
    tri = sub.positions[sub.faces]
    towards = eye[None, :] - tri[:, 0] if eye is not None else \
        np.broadcast_to(direction, tri[:, 0].shape)
    facing = np.einsum("ij,ij->i", face_normals(tri), towards) >= 0
    return np.where(facing[:, None], sub.faces, sub.faces[:, ::-1])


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
    gen = scene.case.mesh[k].generator
    if isinstance(gen, (Grid, UVSphere)) and np.allclose(scene.draws[k].model[3], [0, 0, 0, 1]):
        return True  # affine images of a plane and a sphere stay planar and convex
    sub = resolve_draw(scene, k)
    tri = sub.positions[sub.faces]
    n = face_normals(tri)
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


def _buffer(like: Any, a: Array, dtype: type) -> Any:
    """A NumPy array, flattened, as a Dr.Jit buffer of the type of ``like``."""
    return type(like)(np.ascontiguousarray(a, dtype).ravel())


def make_mesh(name: str, positions: Array, normals: Array | None, faces: Array,
              colors: Array | None, props: Any = None) -> Any:
    """An ``mi.Mesh`` filled through ``mi.traverse`` (``vertex_positions``, ``faces``,
    ``vertex_normals``), with vertex colours as the attributes ``vertex_color`` (RGB) and
    ``vertex_alpha``."""
    mi, _ = loaded()
    has_n = normals is not None
    mesh = mi.Mesh(name, len(positions), len(faces), props=props or mi.Properties(),
                   has_vertex_normals=has_n)
    params = mi.traverse(mesh)
    floats, ints = params["vertex_positions"], params["faces"]
    params["vertex_positions"] = _buffer(floats, positions, np.float32)
    params["faces"] = _buffer(ints, faces, np.uint32)
    if has_n:
        params["vertex_normals"] = _buffer(floats, normals, np.float32)
    params.update()
    if colors is not None:
        mesh.add_attribute("vertex_color", 3, _buffer(floats, colors[:, :3], np.float32))
        mesh.add_attribute("vertex_alpha", 1, _buffer(floats, colors[:, 3], np.float32))
    return mesh
