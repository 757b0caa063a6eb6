"""Known mistakes of the vertex transform stage: x' = P·V·M·x, the normal matrix, the
viewport and depth-range transform, and the image's row order (docs/diagnosis.md).

Course: Standard Graphics Pipeline — Vertex transform; OpenGL 4.6 §13.8.1."""

from __future__ import annotations

import numpy as np

from renderconf.diagnosis.case_edits import map_meshes, map_states, with_state
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import Case, MatricesCamera, Mesh, PerspectiveCamera, State
from renderconf.model.frame import Frame

Array = np.ndarray
TRANSFORM = "renderconf.reference_impl.transform"

VERTEX_TRANSFORM = "Course: Standard Graphics Pipeline — Vertex transform (x' = PVMx)."
VIEWPORT = ("Course: Standard Graphics Pipeline — Vertex transform (viewport transform). "
            "Spec: OpenGL 4.6 §13.8.1.")


def rows_flipped(case: Case, frame: Frame) -> Frame:
    """The frame's rows in the other order (colour, depth and stencil): its own inverse."""
    frame.color = frame.color[::-1].copy()
    if frame.depth is not None:
        frame.depth = frame.depth[::-1].copy()
    if frame.stencil is not None:
        frame.stencil = frame.stencil[::-1].copy()
    return frame


def full_depth_range(case: Case) -> Case:
    return with_state(case, depth_range=(0.0, 1.0))


def _viewport_at_origin(s: State) -> State:
    if s.viewport is None:
        return s
    return s.model_copy(update={"viewport": (0, 0, s.viewport[2], s.viewport[3])})


def viewport_at_origin(case: Case) -> Case:
    return map_states(case, _viewport_at_origin)


def viewport_y_from_top(case: Case) -> Case:
    height = case.output.height

    def f(s: State) -> State:
        if s.viewport is None:
            return s
        x0, y0, w, h = s.viewport
        return s.model_copy(update={"viewport": (x0, height - y0 - h, w, h)})

    return map_states(case, f)


def aspect_one(case: Case) -> Case:
    cam = case.camera
    if not isinstance(cam, PerspectiveCamera) or cam.aspect is not None:
        return case
    return case.model_copy(update={"camera": cam.model_copy(update={"aspect": 1.0})})


def _transposed(m: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
    return tuple(zip(*m, strict=True))


def _mesh_transposed(mesh: Mesh) -> Mesh:
    return mesh.model_copy(update={"model": _transposed(mesh.model)})


def matrices_transposed(case: Case) -> Case:
    """Every matrix the case gives as a row-major list read column-major."""
    cam = case.camera
    if isinstance(cam, MatricesCamera):
        case = case.model_copy(update={"camera": cam.model_copy(update={
            "projection": _transposed(cam.projection), "view": _transposed(cam.view)})})
    return map_meshes(case, _mesh_transposed)


def normals_by_model(model: Array) -> Array:
    """The mistaken normal matrix: M's upper 3×3 itself."""
    return np.asarray(model)[:3, :3]


def mvp_reversed(projection: Array, view: Array, model: Array) -> Array:
    """The mistaken product M·V·P."""
    return model @ view @ projection


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="y-flip", stage="transform",
        title="Returns the image upside down (rows stored bottom row first)",
        looks_like="Everything is mirrored top to bottom: what should be at the top of the "
                   "image is at the bottom, on every case.",
        fix="Window space has y up and row 0 at the bottom; turn the rows over once when "
            "writing the image (row 0 of the file is the top), or flip y in the viewport "
            "transform — not both, not neither.",
        reads=VIEWPORT, frame=rows_flipped, undo=rows_flipped),
    Mistake(
        id="depth-range-ignored", stage="transform",
        title="Maps depth to [0, 1] whatever glDepthRange says",
        looks_like="Depth values and depth-test results differ only in cases that set a "
                   "depth range: surfaces missing or stored depths off.",
        fix="Use z_w = z_ndc·(f − n)/2 + (f + n)/2 with the case's depth range (n, f), "
            "which may be reversed (n > f).",
        reads="Spec: OpenGL 4.6 §13.8.1 (controlling the viewport, glDepthRange).",
        transform=full_depth_range, needs=frozenset({"depth-range"})),
    Mistake(
        id="viewport-offset-ignored", stage="transform",
        title="Uses the viewport's size but places it at the bottom-left corner",
        looks_like="With a viewport that does not start at (0, 0) the picture is the right "
                   "size but sits in the lower-left corner of the image.",
        fix="Add the viewport's origin: x_w = (x_ndc + 1)·W/2 + X0, y_w = (y_ndc + 1)·H/2 + Y0.",
        reads=VIEWPORT, transform=viewport_at_origin, needs=frozenset({"viewport-offset"})),
    Mistake(
        id="viewport-y-from-top", stage="transform",
        title="Measures the viewport's y origin from the top of the image",
        looks_like="With a viewport offset the picture is shifted vertically: as far from "
                   "the top as it should be from the bottom.",
        fix="glViewport's (X0, Y0) is the lower-left corner in window space, y up; convert "
            "to image rows only when the image is written.",
        reads=VIEWPORT, transform=viewport_y_from_top, needs=frozenset({"viewport-offset"})),
    Mistake(
        id="aspect-ignored", stage="transform",
        title="Builds the perspective projection with aspect 1 instead of W/H",
        looks_like="On a non-square output objects are stretched sideways (squares drawn "
                   "as wide rectangles).",
        fix="Use aspect = W/H in gluPerspective's matrix: x_clip = f/aspect·x.",
        reads="Course: Standard Graphics Pipeline — Vertex transform (viewport transform). "
              "Spec: OpenGL 2.1 §2.11.2 (gluPerspective).",
        transform=aspect_one, needs=frozenset({"perspective-camera"})),
    Mistake(
        id="matrices-transposed", stage="transform",
        title="Reads row-major matrices as column-major (every matrix transposed)",
        looks_like="Cases with explicit or translated matrices are distorted: translations "
                   "end up in w, objects squashed or thrown off screen.",
        fix="The job gives matrices row by row; load them as rows (or transpose once when "
            "handing them to a column-major API such as glUniformMatrix4fv without "
            "transpose=GL_TRUE).",
        reads=VERTEX_TRANSFORM, transform=matrices_transposed),
    Mistake(
        id="normals-by-model-matrix", stage="transform",
        title="Transforms normals by M instead of the inverse transpose (M⁻¹)ᵀ",
        looks_like="Lighting is wrong only on objects with a non-uniform scale or shear: "
                   "they are lit as if tilted the other way.",
        fix="Carry normals by the normal matrix (M₃ₓ₃⁻¹)ᵀ (gl_NormalMatrix), then normalise.",
        reads="Course: \"Let there be Light\" — Phong model (normal = gl_NormalMatrix · "
              "gl_Normal).",
        patches=((TRANSFORM, "normal_matrix", normals_by_model),)),
    Mistake(
        id="reversed-matrix-order", stage="transform",
        title="Multiplies M·V·P instead of P·V·M",
        looks_like="Objects appear in the wrong place, rotated about the wrong point or "
                   "projected wrongly; simple cases with identity matrices look right.",
        fix="With column vectors the vertex transform is x_clip = P·V·M·x: the model matrix "
            "acts first.",
        reads=VERTEX_TRANSFORM,
        patches=((TRANSFORM, "model_view_projection", mvp_reversed),)),
)
