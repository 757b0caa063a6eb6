"""The case-level refusals: what a case's feature names cannot show but its content makes
inexpressible for a physical renderer, raised when rendering with the reason
(docs/targets/mitsuba.md, "Not supported, and why")."""

from __future__ import annotations

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.camera import CameraSpec
from renderconf.adapters.mitsuba.geometry import Geometry, unoccluded
from renderconf.adapters.mitsuba.support import rgb
from renderconf.model.scene import Scene

Array = np.ndarray


def check_case(scene: Scene, cam: CameraSpec) -> None:
    """Raise :class:`NotSupported` for what :class:`Capabilities` cannot see from the
    feature names alone: mixed depth-test state or depth ranges, a projection or depth
    range that reverses depth under the depth test (both together keep the nearest), and
    the shading terms that are not light from anywhere."""
    if len({d.state.depth.test for d in scene.draws}) > 1:
        raise NotSupported("some draws test depth and others do not: a ray picks either the "
                           "nearest surface or the last drawn, not a mixture")
    if len({tuple(d.state.depth_range) for d in scene.draws}) > 1:
        raise NotSupported("the draws have different depth ranges: the depth read back from "
                           "the nearest hit has one")
    near, far = scene.draws[0].state.depth_range
    if cam.reversed_depth != (near > far) and scene.draws[0].state.depth.test:
        which = "projection" if cam.reversed_depth else "depth range"
        raise NotSupported(f"the {which} reverses depth, so 'less' keeps the farthest "
                           "surface; a ray finds the nearest")
    sh = scene.shading
    if sh.model in ("phong", "blinn-phong"):
        _check_phong(scene, cam)
    elif sh.model == "lambert" and np.any(rgb(sh.scene_ambient) != 0) \
            and not unoccluded(scene):
        raise NotSupported("scene ambient as a constant environment gives D·a_cs only on an "
                           "unoccluded surface; this scene may occlude it")


def _check_phong(scene: Scene, cam: CameraSpec) -> None:
    """The course's ambient term must vanish, and the highlight's viewer must be the
    camera's: a perspective camera's rays give a local viewer, an orthographic one an
    infinite viewer."""
    sh = scene.shading
    ambient = rgb(sh.scene_ambient) + sum((rgb(li.ambient) for li in scene.lights),
                                          np.zeros(3))
    if any(np.any(ambient * rgb(d.material.ambient) != 0) for d in scene.draws):
        raise NotSupported("the course's ambient term A·(a_cs + Σ I_A) is a constant, not "
                           "light from anywhere: set the ambient to 0 for a physical "
                           "renderer")
    specular = any(np.any(rgb(d.material.specular) * rgb(li.specular) != 0)
                   for d in scene.draws for li in scene.lights)
    local = cam.kind == "perspective"
    if specular and (sh.viewer == "local") != local:
        raise NotSupported(
            f"the highlight uses the {sh.viewer} viewer, but the camera's rays come from "
            f"{'one point (a local viewer)' if local else 'one direction (an infinite viewer)'}"
            f": use viewer = '{'local' if local else 'infinite'}'")


def gl_front_facing(scene: Scene, g: Geometry) -> Array:
    """Per face of the merged geometry ``g``, whether GL calls it front-facing (GL 2.1
    §2.14.1): the window-space signed area ``a = ½ Σ x_i·y_{i⊕1} − x_{i⊕1}·y_i`` is
    positive under ``front_face = "ccw"`` (negative under ``"cw"``). With clip coordinates
    ``c_i = P·V·(p_i, 1)`` it has the sign of ``det[(x, y, w)_0; (x, y, w)_1; (x, y, w)_2]``,
    which the part of the triangle in front of the eye (w > 0) shares: the viewport scales
    x and y by positive factors."""
    clip = _clip(scene, g.positions)
    ccw = np.linalg.det(clip[g.faces][:, :, [0, 1, 3]]) > 0
    cw_draws = np.array([d.state.front_face == "cw" for d in scene.draws])
    return ccw != cw_draws[g.face_draw]


def _clip(scene: Scene, positions: Array) -> Array:
    """World positions (V×3) in clip space, ``P·V·(p, 1)``."""
    hom = np.concatenate([positions, np.ones((len(positions), 1))], axis=1)
    return hom @ (scene.projection @ scene.view).T


def check_sides(scene: Scene, front: Array, viewer_above: Array, lit_above: Array) -> None:
    """For the lit pixels a ray sees: ``front`` (GL's facing of the face hit,
    :func:`gl_front_facing`), ``viewer_above`` (the viewer on the side of the shading
    normal, Mitsuba's ``cos θ_i > 0``) and ``lit_above`` (a light on that side). Raise
    :class:`NotSupported` where Mitsuba's BSDF would see another side than GL lights:

    - two-sided lighting lights a back face with −n and the back material; Mitsuba's
      ``twosided`` picks the side by the shading normal, so the two must agree;
    - GL's one-sided lighting lights every face with n and the front material, whichever
      side is seen; Mitsuba's ``diffuse`` reflects nothing towards a viewer behind n, so a
      lit surface seen from behind its normal differs (the course's Phong BSDF evaluates
      the equation on either side, as GL does)."""
    if scene.shading.two_sided:
        wrong = int(np.count_nonzero(front != viewer_above))
        if wrong:
            raise NotSupported(
                f"two-sided lighting: at {wrong} visible pixels the shading normal points to "
                "the other side than the polygon's winding faces; GL picks the side (n or −n, "
                "front or back material) by the winding in window space, Mitsuba's twosided "
                "BSDF by the shading normal")
    elif scene.shading.model == "lambert":
        wrong = int(np.count_nonzero(~viewer_above & lit_above))
        if wrong:
            raise NotSupported(
                f"one-sided lighting of a surface seen from behind its normal ({wrong} "
                "visible pixels): GL lights it with n and the front material, lit on the "
                "side the camera does not see; Mitsuba's diffuse BSDF reflects no light "
                "through the surface (use two_sided = true for a physical renderer)")


def check_ties(scene: Scene, g: Geometry) -> None:
    """Raise :class:`NotSupported` where a pixel centre lies exactly on an edge shared by two
    triangles whose colours (or normals, or materials) differ along it: which of them covers
    the centre is GL's tie rule (GL 2.1 §3.5.1), and a ray exactly on a shared edge hits
    either, so the pixel's colour is not the renderer's to choose."""
    clip = _clip(scene, g.positions)
    win = (clip[:, :2] / clip[:, 3:4] + 1.0) / 2.0 * np.array([scene.width, scene.height])
    ends, first = _shared_edges(g.faces, g.positions)
    if len(ends) == 0:
        return
    materials = [d.material for d in scene.draws]
    material = np.array([materials.index(m) for m in materials])[g.face_draw]
    face = np.tile(np.arange(len(g.faces)), 3)
    differ = material[face] != material[face[first]]
    for values in (g.colors, g.normals):
        for k in (0, 1):
            differ |= np.any(values[ends[:, k]] != values[ends[first, k]], axis=1)
    for e in np.unique(first[differ]):
        if _centre_on_segment(win[ends[e, 0]], win[ends[e, 1]]):
            raise NotSupported(
                "a pixel centre lies exactly on an edge shared by two triangles of different "
                "colours: which one covers it is GL's tie rule, and a ray exactly on a "
                "shared edge may hit either")


def _shared_edges(faces: Array, positions: Array) -> tuple[Array, Array]:
    """Every edge of every face (3F×2 vertex indices, face f's edges at f, F + f, 2F + f),
    its ends ordered by position, and per edge the first edge with the same two (world)
    positions (itself when none came before); all empty when no two edges coincide.
    Equal positions get one id (``np.unique`` over the vertices), an edge the key
    ``id_a·V + id_b`` with ``id_a ≤ id_b``."""
    _, pid = np.unique(positions, axis=0, return_inverse=True)
    pid = pid.ravel().astype(np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    ends = np.where((pid[e[:, 0]] > pid[e[:, 1]])[:, None], e[:, ::-1], e)
    key = pid[ends[:, 0]] * len(positions) + pid[ends[:, 1]]
    _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True,
                                          return_counts=True)
    if np.all(counts < 2):
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    return ends, first[inverse.ravel()]


def _centre_on_segment(a: Array, b: Array) -> bool:
    """Whether some pixel centre (i + ½, j + ½) lies exactly on the window-space segment
    a–b: the edge function ``(b − a) × (c − a)`` vanishes at a centre within its extent."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    xs = np.arange(np.ceil(lo[0] - 0.5), np.floor(hi[0] - 0.5) + 1) + 0.5
    ys = np.arange(np.ceil(lo[1] - 0.5), np.floor(hi[1] - 0.5) + 1) + 0.5
    if len(xs) * len(ys) == 0 or len(xs) * len(ys) > 1_000_000:
        return False
    cx, cy = np.meshgrid(xs, ys)
    d = b - a
    edge = d[0] * (cy - a[1]) - d[1] * (cx - a[0])
    return bool(np.any(np.abs(edge) <= 1e-9 * (1.0 + np.abs(d).sum())))
