"""Stage 1 — vertex transform.

The course's first stage: ``x' = P·V·M·x``, then perspective division, then the viewport
transform. Matrices act on column vectors; a point is ``(x, y, z, 1)``. The projection P
and the view V are part of the resolved scene: :mod:`renderconf.model.camera` builds them
from the case's camera as ``gluPerspective``, ``glOrtho`` and ``gluLookAt`` do, for the
reference and every target alike.

Window space is OpenGL's: the origin is the *bottom-left* corner of the framebuffer, y grows
upwards, pixel (i, j) covers ``[i, i+1] × [j, j+1]`` and its centre is ``(i + ½, j + ½)``.
Images are turned to row 0 at the top only at the very end (:mod:`.pipeline`).
"""

from __future__ import annotations

import numpy as np

from renderconf.reference_impl.shade import normalize

Array = np.ndarray


def normal_matrix(model: Array) -> Array:
    """The matrix that carries normals: ``N = (M₃ₓ₃⁻¹)ᵀ`` (normals are covectors)."""
    return np.linalg.inv(model[:3, :3]).T


def transform_normals(normals: Array, model: Array, renormalize: bool = True) -> Array:
    """World normals of N×3 object normals (GL 2.1 §2.11.3, "Normal Transformation"):

    ``n' = N·n`` with ``N = (M₃ₓ₃⁻¹)ᵀ`` (:func:`normal_matrix`), then, with GL_NORMALIZE
    (``renormalize``), ``n' / |n'|`` (a zero normal stays zero). Without it the normal keeps
    the length the matrix gives it: a unit normal under ``M = s·I`` comes out of length
    ``1/s``. (GL uses the model-view matrix; with a rigid view matrix the lengths and angles
    are the world space ones, docs/design.md §2.4.)"""
    n = np.asarray(normals, dtype=np.float64) @ normal_matrix(model).T
    return normalize(n) if renormalize else n


def model_view_projection(projection: Array, view: Array, model: Array) -> Array:
    """``P·V·M``: the whole vertex transform in one matrix."""
    return projection @ view @ model


def to_clip(positions: Array, mvp: Array) -> Array:
    """``x_clip = (P·V·M) x`` for every row of ``positions`` (N×4, homogeneous)."""
    return positions @ mvp.T


def perspective_divide(clip: Array) -> Array:
    """``x_ndc = (x, y, z) / w``. Only ever called on clipped geometry, where ``w > 0``."""
    w = clip[:, 3:4]
    if np.any(w <= 0):
        raise ValueError("perspective division by w <= 0: the geometry was not clipped")
    return clip[:, :3] / w


def viewport_transform(ndc: Array, viewport: tuple[int, int, int, int],
                       depth_range: tuple[float, float]) -> Array:
    """NDC → window coordinates (OpenGL 4.6 §13.8.1):

    ``x_w = (x_ndc + 1)·W/2 + X0``, ``y_w = (y_ndc + 1)·H/2 + Y0``,
    ``z_w = z_ndc·(f − n)/2 + (f + n)/2``.
    """
    x0, y0, w, h = viewport
    n, f = depth_range
    out = np.empty_like(ndc)
    out[:, 0] = (ndc[:, 0] + 1.0) * (w / 2.0) + x0
    out[:, 1] = (ndc[:, 1] + 1.0) * (h / 2.0) + y0
    out[:, 2] = ndc[:, 2] * ((f - n) / 2.0) + (f + n) / 2.0
    return out
