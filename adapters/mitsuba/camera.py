"""Camera recognition: P and V of the resolved scene as a Mitsuba sensor.

The camera is read from P and V, not from the case's parameters, so explicit matrices work
where they are expressible: V a rigid motion, P a centred GL perspective frustum with square
pixels or an axis-aligned orthographic box (docs/targets/mitsuba.md, "How a case becomes a
Mitsuba scene"). Anything else is ``not-supported`` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.variant import loaded
from renderconf.model.case import Case, ClipCamera
from renderconf.model.scene import Scene
from renderconf.model.unprojection import UnprojectionError, unproject

Array = np.ndarray

#: Eye space (GL: x right, y up, looking down −z) → Mitsuba's camera frame (x left, y up,
#: looking down +z).
GL_TO_MITSUBA_CAMERA = np.diag([-1.0, 1.0, -1.0, 1.0])

REL = 1e-9  # how close numbers in a matrix must be to the form recognised
ZERO = 1e-12  # how close to 0 an entry that must vanish has to be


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


def world_case(case: Case) -> Case:
    """The case a camera can see: a clip-space case un-projected into a world under the
    projection P0 that keeps GL's coverage, clipping, depth and interpolation
    (:func:`renderconf.model.unprojection.unproject`), every other case as it is. Where no
    world exists (a vertex at w ≤ 0, vertices that fit no camera) it is not supported, with
    the reason."""
    if not isinstance(case.camera, ClipCamera):
        return case
    try:
        return unproject(case)
    except UnprojectionError as exc:
        raise NotSupported(f"clip-space input: {exc}") from None


def farthest_depth(scene: Scene) -> float:
    """The largest eye-space depth −z_e of any vertex of the scene (V·M·x, divided by w)."""
    depth = 0.0
    for draw in scene.draws:
        eye = draw.positions @ (scene.view @ draw.model).T
        depth = max(depth, float(np.max(-eye[:, 2] / eye[:, 3])))
    return depth


def require_rigid(V: Array) -> None:
    """NotSupported unless V is a rigid motion: R·Rᵀ = I, det R > 0, last row (0, 0, 0, 1)."""
    R = V[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
            and np.allclose(V[3], [0, 0, 0, 1])):
        raise NotSupported("the view matrix is not a rigid motion (rotation and translation): "
                           "a camera cannot express it")


def camera_spec(scene: Scene) -> CameraSpec:
    """Recognise P as a GL perspective (centred frustum, square pixels) or orthographic
    projection and V as a rigid transform; anything else is not expressible. The camera's
    ``to_world`` is V⁻¹·diag(−1, 1, −1, 1). A clip-space case must be un-projected first
    (:func:`world_case`)."""
    if isinstance(scene.case.camera, ClipCamera):
        raise NotSupported("clip-space input: un-project the case first (world_case)")
    P, V = scene.projection, scene.view
    require_rigid(V)
    cam_to_world = np.linalg.inv(V) @ GL_TO_MITSUBA_CAMERA
    if not np.allclose([P[0, 1], P[1, 0], P[2, 0], P[2, 1]], 0.0, atol=ZERO):
        raise NotSupported("the projection matrix is neither a centred perspective nor an "
                           "axis-aligned orthographic projection")
    if np.allclose(P[3], [0, 0, -1, 0], atol=ZERO):
        return _perspective(P, cam_to_world, scene.width / scene.height,
                            farthest_depth(scene))
    if np.allclose(P[3], [0, 0, 0, 1], atol=ZERO) and abs(P[0, 2]) < ZERO \
            and abs(P[1, 2]) < ZERO:
        return _orthographic(P, cam_to_world, scene.width / scene.height)
    raise NotSupported("the projection matrix is neither a perspective nor an orthographic "
                       "projection")


def _perspective(P: Array, cam_to_world: Array, aspect: float, reach: float) -> CameraSpec:
    """A GL frustum P = [[a,0,c,0],[0,b,d,0],[0,0,A,B],[0,0,−1,0]] with c = d = 0 and
    b/a = W/H: fovy = 2·atan(1/b), near = B/(A − 1), far = B/(A + 1).

    Mitsuba clips along the camera's z axis, as GL's z planes do: its rays start on the
    plane z = near and end on z = far (the ray's length is far/d_z − near/d_z). With
    −1 ≤ A < 1 the plane z_ndc = 1 is at or beyond infinity (z_ndc = −A + B/d tends to
    −A ≤ 1): nothing in front of the near plane is clipped by far, so the far clip is put
    beyond ``reach``, the farthest vertex (no point of a triangle is farther)."""
    a, b, c, d, A, B = P[0, 0], P[1, 1], P[0, 2], P[1, 2], P[2, 2], P[2, 3]
    if max(abs(c), abs(d), abs(P[0, 3]), abs(P[1, 3])) > ZERO:
        raise NotSupported("an off-centre perspective frustum (Mitsuba's camera is "
                           "centred on its axis)")
    if a <= 0 or b <= 0:
        raise NotSupported("a mirrored perspective projection")
    if not _close(b / a, aspect):
        raise NotSupported(f"the projection's aspect {b / a:.6g} differs from the "
                           f"output's {aspect:.6g}: Mitsuba's pixels are square")
    near, far = near_far(A, B, reach)
    fovy = float(np.degrees(2.0 * np.arctan(1.0 / b)))
    return CameraSpec("perspective", cam_to_world, fovy, near, far)


def near_far(A: float, B: float, reach: float) -> tuple[float, float]:
    """The near and far distances of a GL perspective P with P[2, 2] = A, P[2, 3] = B:
    near = B/(A − 1), far = B/(A + 1). With −1 ≤ A < 1 the plane z_ndc = 1 is at or beyond
    infinity: the far plane is put beyond ``reach`` (the farthest vertex) instead."""
    if _close(A, 1.0):
        raise NotSupported("a perspective projection whose near plane is at infinity")
    near = B / (A - 1.0)
    far = B / (A + 1.0) if A < -1.0 and not _close(A, -1.0) else 2.0 * max(reach, near) + 1.0
    if not 0 < near < far:
        raise NotSupported("a perspective projection whose near and far are not "
                           "0 < near < far")
    return near, far


def _orthographic(P: Array, cam_to_world: Array, aspect: float) -> CameraSpec:
    """An axis-aligned box P = [[sx,0,0,tx],[0,sy,0,ty],[0,0,sz,tz],[0,0,0,1]]: left, right
    = (∓1 − tx)/sx, bottom, top = (∓1 − ty)/sy, eye z at z_ndc = ∓1 is (∓1 − tz)/sz."""
    sx, tx, sy, ty, sz, tz = P[0, 0], P[0, 3], P[1, 1], P[1, 3], P[2, 2], P[2, 3]
    if sx <= 0 or sy <= 0:
        raise NotSupported("a mirrored orthographic projection")
    if sz == 0:
        raise NotSupported("an orthographic projection that flattens depth")
    left, right = (-1 - tx) / sx, (1 - tx) / sx
    bottom, top = (-1 - ty) / sy, (1 - ty) / sy
    z1, z2 = (-1 - tz) / sz, (1 - tz) / sz  # eye z at z_ndc = −1 and +1
    near, far = -max(z1, z2), -min(z1, z2)  # distances along the view direction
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


def transform(m: Array) -> Any:
    """A 4×4 matrix as Mitsuba's ``ScalarTransform4f``."""
    mi, _ = loaded()
    return mi.ScalarTransform4f(np.asarray(m, dtype=np.float64).tolist())


def sensor_dict(cam: CameraSpec, W: int, H: int, spp: int = 1) -> dict[str, Any]:
    """The sensor for ``mi.load_dict``: a W×H RGBA ``hdrfilm`` with a box filter, an
    ``independent`` sampler; a perspective camera's fov measured along y (Mitsuba's default
    axis is x)."""
    d: dict[str, Any] = {
        "type": cam.kind, "to_world": transform(cam.to_world),
        "near_clip": float(cam.near), "far_clip": float(cam.far),
        "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"},
                 "pixel_format": "rgba"},
        "sampler": {"type": "independent", "sample_count": spp},
    }
    if cam.kind == "perspective":
        d.update(fov=float(cam.fovy_deg), fov_axis="y")
    return d
