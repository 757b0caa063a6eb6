"""Known mistakes of clipping: homogeneous clipping against −w ≤ x, y, z ≤ w before the
perspective division, with every attribute interpolated at the new vertices
(docs/diagnosis.md).

Course: Standard Graphics Pipeline — Culling and clipping; OpenGL 4.6 §13.7."""

from __future__ import annotations

import numpy as np

from renderconf.diagnosis.model import Mistake
from renderconf.reference_impl import clip

Array = np.ndarray
CLIP = "renderconf.reference_impl.clip"

CLIPPING = ("Course: Standard Graphics Pipeline — Culling and clipping. Spec: OpenGL 4.6 "
            "§13.7 (primitive clipping).")

_clip_triangles = clip.clip_triangles
_clip_lines = clip.clip_lines

#: The clip planes without the near one (w > 0 is still kept, so nothing divides by 0).
PLANES_WITHOUT_NEAR = tuple(p for p in clip.PLANES if p[0] != "near")
#: The clip planes without the far one.
PLANES_WITHOUT_FAR = tuple(p for p in clip.PLANES if p[0] != "far")


def first_fan_triangle_only(vertices: Array, *codes: Array | None) -> clip.Clipped:
    """The mistaken clipper: of the polygon clipping leaves, only the first triangle of its
    fan is drawn (a quad or pentagon loses the rest). ``codes``: the vertices' outcodes,
    when the pipeline hands them to the clipper (passed on to it as they are)."""
    out = _clip_triangles(vertices, *codes)
    _, first = np.unique(out.source, return_index=True)
    first.sort()
    return clip.Clipped(out.vertices[first], out.source[first], out.generated[first])


def lines_dropped_when_crossing(vertices: Array) -> clip.Clipped:
    """The mistaken line clipper: a segment is drawn only when it is wholly inside."""
    out = _clip_lines(vertices)
    keep = ~out.generated.any(axis=1)
    return clip.Clipped(out.vertices[keep], out.source[keep], out.generated[keep])


def _in_front_only(vertices: Array, *_codes: Array | None) -> clip.Clipped:
    """The mistaken clipper: no clipping at all; a primitive with any vertex at
    ``w ≤ 0`` (on or behind the eye) is dropped whole, every other is kept as it is (the
    outcodes a pipeline may hand on are not looked at)."""
    keep = np.flatnonzero(np.all(vertices[..., 3] > clip.W_EPSILON, axis=1))
    kept = vertices[keep]
    return clip.Clipped(kept, keep, np.zeros(kept.shape[:2], dtype=bool))


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="no-near-clipping", stage="clipping",
        title="Does not clip against the near plane (divides before clipping)",
        looks_like="Triangles that pass behind the camera are drawn wrongly: stretched "
                   "across the image, inverted, or with wrong colours and depths near the "
                   "bottom of a floor.",
        fix="Clip every primitive against z ≥ −w in clip space, interpolating all "
            "attributes at the new vertices, before dividing by w.",
        reads=CLIPPING, patches=((CLIP, "PLANES", PLANES_WITHOUT_NEAR),)),
    Mistake(
        id="behind-camera-dropped", stage="clipping",
        title="Drops every triangle or line with a vertex behind the camera instead of "
              "clipping it",
        looks_like="A floor or a long line that passes the camera vanishes altogether as "
                   "soon as one of its vertices is behind the eye; what is in front of the "
                   "camera is missing too.",
        fix="Do not throw such primitives away: clip them against the near plane "
            "(z ≥ −w) in clip space, keep the part in front of the eye and interpolate its "
            "attributes at the new vertices.",
        reads=CLIPPING, patches=((CLIP, "clip_triangles", _in_front_only),
                                 (CLIP, "clip_lines", _in_front_only))),
    Mistake(
        id="no-far-clipping", stage="clipping",
        title="Does not clip against the far plane",
        looks_like="Geometry beyond the far plane is drawn (with depth clamped to 1) where "
                   "it must be cut away.",
        fix="Clip against z ≤ w as against the other five planes.",
        reads=CLIPPING, patches=((CLIP, "PLANES", PLANES_WITHOUT_FAR),)),
    Mistake(
        id="clipped-polygon-first-triangle-only", stage="clipping",
        title="Keeps only the first triangle of a clipped polygon",
        looks_like="A triangle cut by a clip plane loses a wedge: the clipped part is a "
                   "triangle where it should be a quadrilateral or more.",
        fix="Clipping a triangle against a plane can leave up to one more vertex per plane; "
            "fan-triangulate the whole polygon (v0, vᵢ, vᵢ₊₁) for every i.",
        reads=CLIPPING, patches=((CLIP, "clip_triangles", first_fan_triangle_only),)),
    Mistake(
        id="lines-dropped-when-clipped", stage="clipping",
        title="Drops line segments that cross the view volume instead of clipping them",
        looks_like="Lines that start or end outside the window are missing altogether.",
        fix="Clip segments (Liang–Barsky: shrink the parameter interval [t0, t1] at each "
            "plane) and interpolate their attributes at the new end points.",
        reads=CLIPPING, patches=((CLIP, "clip_lines", lines_dropped_when_crossing),),
        needs=frozenset({"lines"})),
)
