"""Known mistakes of rasterization: pixel-centre sampling, the fixed-point grid, the tie
rule, lines by the diamond-exit rule and points (docs/diagnosis.md).

Course: Standard Graphics Pipeline — Rasterization; OpenGL 4.6 §14.4, §14.5.1, §14.6."""

from __future__ import annotations

import numpy as np

from renderconf.diagnosis.case_edits import shifted_projection, with_state
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import Case
from renderconf.model.precision import Precision
from renderconf.reference_impl import raster

Array = np.ndarray
RASTER = "renderconf.reference_impl.raster"

TRIANGLES = ("Course: Standard Graphics Pipeline — Rasterization (triangle rasterization). "
             "Spec: OpenGL 4.6 §14.6.1 (basic polygon rasterization).")
LINES = ("Course: Standard Graphics Pipeline — Rasterization (line rasterization). "
         "Spec: OpenGL 4.6 §14.5.1 (basic line segment rasterization).")

_rasterize_lines = raster.rasterize_lines
_setup_triangles = raster.setup_triangles


def pixel_corners(case: Case) -> Case:
    """Sampling at the corner (i, j) instead of the centre (i + ½, j + ½) is the same as
    moving the whole image by half a pixel up and to the right."""
    return shifted_projection(case, 0.5, 0.5)


def ties_all_in(fixed: Array, orient: Array, tie_rule: str) -> Array:
    """The mistaken tie rule: every centre exactly on an edge is inside (``E ≥ 0``)."""
    return np.zeros((len(fixed), 3), dtype=np.int64)


def ties_all_out(fixed: Array, orient: Array, tie_rule: str) -> Array:
    """The mistaken tie rule: no centre exactly on an edge is inside (``E > 0``)."""
    return np.ones((len(fixed), 3), dtype=np.int64)


def drop_subpixel_triangles(fixed: Array, area2: Array, bits: int) -> raster.TriangleSetup:
    """The mistaken set-up: triangles of less than one pixel of area are given no area,
    so they produce no fragment."""
    s = raster.fixed_scale(bits)
    small = np.abs(area2) < 2 * s * s  # area2 is twice the area, in fixed units²
    return _setup_triangles(fixed, np.where(small, 0, area2), bits)


def snap_to_pixels(xy: Array, bits: int) -> Array:
    """The mistaken snapping: window coordinates rounded to whole pixels (no subpixel
    bits), in the ``2^-(b+1)`` units the rasterizer works in."""
    return (2 * np.rint(np.asarray(xy)).astype(np.int64)) << bits


def lines_one_off(fixed: Array, width: int, height: int, line_width: float, bits: int
                  ) -> raster.LineFragments:
    """The mistaken line rasterizer: every segment moved one pixel along its minor axis
    (a row up for x-major lines, a column right for y-major ones)."""
    minor = np.where(raster.line_x_major(fixed), 1, 0)
    moved = fixed.copy()
    moved[np.arange(len(fixed)), :, minor] += raster.fixed_scale(bits)
    return _rasterize_lines(moved, width, height, line_width, bits)


def point_size_one(case: Case) -> Case:
    return with_state(case, point_size=1.0)


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="pixel-corner-sampling", stage="rasterization",
        title="Samples each pixel at its corner, not its centre",
        looks_like="Every edge is half a pixel off: shapes gain a row and a column on one "
                   "side and lose them on the other, in cases of every stage (culling, "
                   "clipping, viewport) — the image is shifted by (½, ½) pixel.",
        fix="Test coverage and interpolate at the pixel centre (i + ½, j + ½), not at (i, j).",
        reads=TRIANGLES, transform=pixel_corners),
    Mistake(
        id="wrong-tie-rule", stage="rasterization",
        title="Breaks ties on pixel centres right-top instead of GL's left-bottom",
        looks_like="Only pixels whose centre lies exactly on an edge differ: along shared "
                   "diagonals and on vertices at pixel centres, the other triangle gets them.",
        fix="A centre exactly on an edge belongs to the triangle when it is a left edge, or a "
            "bottom edge if horizontal (y up) — the top-left rule in y-down image terms.",
        reads=TRIANGLES, precision=Precision(tie_rule="right-top")),
    Mistake(
        id="ties-all-in", stage="rasterization",
        title="Draws every pixel centre that lies exactly on an edge (E ≥ 0 for all edges)",
        looks_like="Pixels on edges shared by two triangles are drawn twice: with blending "
                   "they come out brighter, and shapes gain pixels along exact edges.",
        fix="Use a tie rule: a centre on an edge is inside only for left (and bottom) edges, "
            "so a shared edge's pixels belong to exactly one triangle.",
        reads=TRIANGLES, patches=((RASTER, "tie_bias", ties_all_in),)),
    Mistake(
        id="ties-all-out", stage="rasterization",
        title="Draws no pixel centre that lies exactly on an edge (E > 0 for all edges)",
        looks_like="Cracks: pixels on edges shared by two triangles are drawn by neither.",
        fix="Use a tie rule: a centre on an edge is inside for left (and bottom) edges and "
            "outside for right (and top) ones.",
        reads=TRIANGLES, patches=((RASTER, "tie_bias", ties_all_out),)),
    Mistake(
        id="subpixel-triangles-dropped", stage="rasterization",
        title="Drops triangles smaller than a pixel",
        looks_like="Tiny triangles that cover a pixel centre produce nothing.",
        fix="A triangle of any size covers the centres inside it; cull only zero-area "
            "triangles.",
        reads=TRIANGLES, patches=((RASTER, "setup_triangles", drop_subpixel_triangles),)),
    Mistake(
        id="no-subpixel-precision", stage="rasterization",
        title="Rounds vertices to whole pixels before rasterizing",
        looks_like="Edges jump a whole pixel at a time: thin and small triangles change "
                   "shape, slivers vanish or widen.",
        fix="Snap window coordinates to a subpixel grid (8 bits: 1/256 pixel), not to whole "
            "pixels, and evaluate edge functions on that grid.",
        reads=TRIANGLES, patches=((RASTER, "snap", snap_to_pixels),)),
    Mistake(
        id="lines-one-pixel-off", stage="rasterization",
        title="Draws every line one pixel off across its length",
        looks_like="Lines are a row too high (or, if steep, a column too far right), with "
                   "the right length.",
        fix="Use the diamond-exit rule: a fragment where the segment leaves the diamond "
            "|x − x_c| + |y − y_c| < ½ of a pixel centre.",
        reads=LINES, patches=((RASTER, "rasterize_lines", lines_one_off),),
        needs=frozenset({"lines"})),
    Mistake(
        id="point-size-ignored", stage="rasterization",
        title="Draws every point one pixel wide (ignores glPointSize)",
        looks_like="Wide points are single pixels.",
        fix="A point covers the pixel centres inside the square of side glPointSize centred "
            "on it.",
        reads="Course: Standard Graphics Pipeline — Rasterization. Spec: OpenGL 4.6 §14.4 "
              "(points).",
        transform=point_size_one, needs=frozenset({"points"})),
)
