"""A case's camera as matrices: the projection P and the view V, as ``gluPerspective``,
``glOrtho`` and ``gluLookAt`` build them (OpenGL 2.1 §2.11.2, the GLU reference), and
positions as homogeneous points.

They are part of the case's definition, not of a renderer: the resolved scene
(:mod:`renderconf.model.scene`) carries them to the reference (stage 1,
:mod:`renderconf.reference_impl.transform`) and to every target alike, and the job file
of an external renderer spells them out. Matrices act on column vectors, row-major.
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


def to_homogeneous(positions: Array) -> Array:
    """``(x, y, z) → (x, y, z, 1)``; 4-component positions are kept as they are."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[1] == 4:
        return positions
    return np.concatenate([positions, np.ones((len(positions), 1))], axis=1)
