"""Known mistakes of attribute interpolation: perspective-correct ``smooth``, screen-linear
``noperspective``, ``flat`` with GL's provoking vertex, at the pixel centre
(docs/diagnosis.md).

Course: Standard Graphics Pipeline — Rasterization (attribute interpolation); OpenGL 4.6
§13.6 and eq. 14.9."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from renderconf.diagnosis.case_edits import explicit, map_meshes, with_shading
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import Case, Mesh
from renderconf.reference_impl import pipeline

PIPELINE = "renderconf.reference_impl.pipeline"

INTERPOLATION = ("Course: Standard Graphics Pipeline — Rasterization (attribute "
                 "interpolation). Spec: OpenGL 4.6 §14.6.1, eq. 14.9.")
FLAT = ("Course: \"Let there be Light\" — glShadeModel(GL_FLAT). Spec: OpenGL 4.6 §13.6 "
        "(the provoking vertex is the last).")

_sample_offsets = pipeline._sample_offsets


def affine(case: Case) -> Case:
    if case.shading.interpolation != "smooth":
        return case
    return with_shading(case, interpolation="noperspective")


def perspective_for_noperspective(case: Case) -> Case:
    if case.shading.interpolation != "noperspective":
        return case
    return with_shading(case, interpolation="smooth")


def flat_as_smooth(case: Case) -> Case:
    if case.shading.interpolation != "flat":
        return case
    return with_shading(case, interpolation="smooth")


def _first_vertex_provoking(mesh: Mesh) -> Mesh:
    if mesh.primitive != "triangles":
        return mesh
    mesh = explicit(mesh)
    if mesh.positions is None:  # random triangles have no flat colour to show
        return mesh
    tris = mesh.indices or [[3 * i, 3 * i + 1, 3 * i + 2]
                            for i in range(len(mesh.positions) // 3)]
    # (a, b, c) → (b, c, a): the same triangle, the same winding, a now the last vertex
    return mesh.model_copy(update={"indices": [[b, c, a] for a, b, c in tris]})


def first_vertex_provoking(case: Case) -> Case:
    if case.shading.interpolation != "flat":
        return case
    return map_meshes(case, _first_vertex_provoking)


def at_pixel_corner(variants: Sequence[pipeline.Variant]) -> list[tuple[float, float]]:
    """The mistaken sample positions: attributes and depth evaluated at the pixel's corner
    (i, j), half a pixel left of and below the centre where coverage was decided."""
    return _sample_offsets([dataclasses.replace(v, dx=v.dx - 0.5, dy=v.dy - 0.5)
                            for v in variants])


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="affine-interpolation", stage="interpolation",
        title="Interpolates smooth attributes linearly on the screen (no 1/w)",
        looks_like="Colours and textures on surfaces seen at an angle are bent: gradients "
                   "crowd towards the far end; head-on and orthographic views look right.",
        fix="Interpolate f/w and 1/w linearly on the screen and divide: "
            "f = Σλᵢfᵢ/wᵢ / Σλᵢ/wᵢ.",
        reads=INTERPOLATION, transform=affine),
    Mistake(
        id="perspective-for-noperspective", stage="interpolation",
        title="Interpolates noperspective attributes perspective-correctly",
        looks_like="Only screen-linear (noperspective) varyings are wrong: their gradients "
                   "bend with depth.",
        fix="For noperspective use the screen-space weights directly: f = Σλᵢfᵢ.",
        reads=INTERPOLATION, transform=perspective_for_noperspective,
        needs=frozenset({"noperspective-interpolation"})),
    Mistake(
        id="flat-ignored", stage="interpolation",
        title="Interpolates colours where flat shading is asked",
        looks_like="Flat-shaded triangles show gradients instead of one colour each.",
        fix="With flat interpolation every fragment takes the provoking vertex's value.",
        reads=FLAT, transform=flat_as_smooth, needs=frozenset({"flat-interpolation"})),
    Mistake(
        id="flat-first-vertex", stage="interpolation",
        title="Flat shading takes the first vertex of a triangle, not the last",
        looks_like="Flat-shaded triangles have one colour each, but the wrong one.",
        fix="GL's provoking vertex is the last vertex of each triangle (glProvokingVertex "
            "default GL_LAST_VERTEX_CONVENTION).",
        reads=FLAT, transform=first_vertex_provoking,
        needs=frozenset({"flat-interpolation"})),
    Mistake(
        id="attributes-at-pixel-corner", stage="interpolation",
        title="Evaluates attributes at the pixel's corner, not its centre",
        looks_like="Coverage is right but every gradient is off by half a pixel: colours "
                   "and depths are those of the neighbour below and to the left.",
        fix="Evaluate the barycentric weights at the pixel centre (i + ½, j + ½), where "
            "coverage is decided.",
        reads=INTERPOLATION, patches=((PIPELINE, "_sample_offsets", at_pixel_corner),)),
)
