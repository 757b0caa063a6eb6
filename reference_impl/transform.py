"""Stage 1 — vertex transform.

The course's first stage: ``x' = P·V·M·x``, then perspective division, then the viewport
transform. Matrices act on column vectors; a point is ``(x, y, z, 1)``.

Window space is OpenGL's: the origin is the *bottom-left* corner of the framebuffer, y grows
upwards, pixel (i, j) covers ``[i, i+1] × [j, j+1]`` and its centre is ``(i + ½, j + ½)``.
Images are turned to row 0 at the top only at the very end (:mod:`.pipeline`).
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> Array:
    """gluPerspective: with ``f = cot(fovy/2)``

    ``P = [[f/aspect, 0, 0, 0], [0, f, 0, 0], [0, 0, (f+n)/(n-f), 2fn/(n-f)], [0, 0, -1, 0]]``

    The camera looks down −z; a point at depth ``-n`` lands on ``z_ndc = -1`` and one at
    ``-f`` on ``z_ndc = +1``.
    """
    f = 1.0 / np.tan(np.radians(fovy_deg) / 2.0)
    n, fa = near, far
    return np.array(
        [
            [f / aspect, 0.0, 0.0, 0.0],
            [0.0, f, 0.0, 0.0],
            [0.0, 0.0, (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def orthographic(left: float, right: float, bottom: float, top: float,
                 near: float, far: float) -> Array:
    """glOrtho: maps the box ``[l, r] × [b, t] × [-n, -f]`` (eye space) to the NDC cube.

    ``P = [[2/(r-l), 0, 0, -(r+l)/(r-l)], [0, 2/(t-b), 0, -(t+b)/(t-b)],
    [0, 0, -2/(f-n), -(f+n)/(f-n)], [0, 0, 0, 1]]``
    """
    r_l, t_b, f_n = right - left, top - bottom, far - near
    return np.array(
        [
            [2.0 / r_l, 0.0, 0.0, -(right + left) / r_l],
            [0.0, 2.0 / t_b, 0.0, -(top + bottom) / t_b],
            [0.0, 0.0, -2.0 / f_n, -(far + near) / f_n],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def look_at(eye: Array, target: Array, up: Array) -> Array:
    """gluLookAt: the view matrix ``V`` that puts ``eye`` at the origin looking down −z.

    With ``f = normalize(target − eye)``, ``s = normalize(f × up)``, ``u = s × f``:
    ``V = [[s, -s·eye], [u, -u·eye], [-f, f·eye], [0, 0, 0, 1]]``.
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.identity(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def normal_matrix(model: Array) -> Array:
    """The matrix that carries normals: ``N = (M₃ₓ₃⁻¹)ᵀ`` (normals are covectors)."""
    return np.linalg.inv(model[:3, :3]).T


def to_homogeneous(positions: Array) -> Array:
    """``(x, y, z) → (x, y, z, 1)``; 4-component positions are kept as they are."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[1] == 4:
        return positions
    return np.concatenate([positions, np.ones((len(positions), 1))], axis=1)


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
