"""Known mistakes of culling: back-face culling by window-space winding and the front
face, and normalized frustum culling (docs/diagnosis.md).

Course: Standard Graphics Pipeline — Culling and clipping; OpenGL 4.6 §14.6.1."""

from __future__ import annotations

import numpy as np

from renderconf.diagnosis.case_edits import map_states, with_state
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import Case, State
from renderconf.reference_impl import clip

Array = np.ndarray
CLIP = "renderconf.reference_impl.clip"

BACKFACE = ("Course: Standard Graphics Pipeline — Culling and clipping (back-face culling). "
            "Spec: OpenGL 4.6 §14.6.1 (polygon facing, glCullFace, glFrontFace).")
FRUSTUM = ("Course: Standard Graphics Pipeline — Culling and clipping (normalized frustum "
           "culling).")


def cull_none(case: Case) -> Case:
    return with_state(case, cull="none")


def _cull_back_always(s: State) -> State:
    return s.model_copy(update={"cull": "back"})


def cull_back_always(case: Case) -> Case:
    return map_states(case, _cull_back_always)


def _any_cull_as_back(s: State) -> State:
    return s if s.cull == "none" else s.model_copy(update={"cull": "back"})


def any_cull_as_back(case: Case) -> Case:
    return map_states(case, _any_cull_as_back)


def front_face_ccw(case: Case) -> Case:
    return with_state(case, front_face="ccw")


def _front_face_swapped(s: State) -> State:
    return s.model_copy(update={"front_face": "cw" if s.front_face == "ccw" else "ccw"})


def front_face_swapped(case: Case) -> Case:
    return map_states(case, _front_face_swapped)


def frustum_cull_any_outside(clip_coords: Array, *_codes: Array | None) -> Array:
    """The mistaken frustum cull: a primitive is dropped when *any* vertex is outside a
    plane of the view volume (not all of them outside one and the same plane). It decides
    from the plane distances; the outcodes a pipeline may hand on are not looked at."""
    keep = np.ones(clip_coords.shape[0], dtype=bool)
    for _, plane in clip.PLANES[1:]:
        keep &= ~np.any(clip.plane_distances(clip_coords, plane) < 0.0, axis=1)
    return keep


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="no-backface-culling", stage="culling",
        title="Never culls: back faces are drawn whatever the cull mode",
        looks_like="With culling on, triangles that face away still appear (both triangles "
                   "of a pair, the far faces of a cube drawn over the near ones).",
        fix="Compute the signed window-space area of each triangle after the viewport "
            "transform and drop it when the cull mode names its facing.",
        reads=BACKFACE, transform=cull_none, needs=frozenset({"cull-face"})),
    Mistake(
        id="culling-always-on", stage="culling",
        title="Culls back faces whatever the state (even with culling off)",
        looks_like="Clockwise triangles are missing in cases that never asked for culling.",
        fix="Cull only when culling is enabled (glEnable(GL_CULL_FACE)), and only the faces "
            "glCullFace names.",
        reads=BACKFACE, transform=cull_back_always),
    Mistake(
        id="every-cull-mode-as-back", stage="culling",
        title="Treats every cull mode as GL_BACK (front and front-and-back ignored)",
        looks_like="With cull = front the front faces are kept and the back faces removed; "
                   "with front_and_back the front faces still appear.",
        fix="GL_FRONT drops front faces, GL_FRONT_AND_BACK drops every polygon (lines and "
            "points are still drawn).",
        reads=BACKFACE, transform=any_cull_as_back, needs=frozenset({"cull-face"})),
    Mistake(
        id="front-face-ignored", stage="culling",
        title="Always takes counter-clockwise as front-facing (ignores glFrontFace)",
        looks_like="Only cases with glFrontFace(GL_CW) go wrong: the wrong triangle of a pair "
                   "is culled.",
        fix="A triangle is front-facing when its window-space winding matches glFrontFace "
            "(CCW by default, CW when set).",
        reads=BACKFACE, transform=front_face_ccw, needs=frozenset({"front-face-cw"})),
    Mistake(
        id="front-face-inverted", stage="culling",
        title="Decides facing the wrong way round (CCW taken as back-facing)",
        looks_like="With culling on the wrong triangles disappear: the faces towards the "
                   "camera are removed and the far ones kept.",
        fix="In GL's y-up window space a positive signed area is counter-clockwise, the "
            "front face by default; if you compute the area in y-down image coordinates the "
            "sign is reversed.",
        reads=BACKFACE, transform=front_face_swapped, needs=frozenset({"cull-face"})),
    Mistake(
        id="frustum-cull-any-vertex-outside", stage="culling",
        title="Drops a primitive when any vertex is outside the view volume",
        looks_like="Triangles that stick out of the window vanish entirely instead of being "
                   "clipped to its edge.",
        fix="Cull only primitives whose vertices all lie outside one and the same clip "
            "plane; clip the others.",
        reads=FRUSTUM,
        patches=((CLIP, "frustum_cull", frustum_cull_any_outside),)),
)
