"""Make the library's model files (run from the repository root:
``.venv/bin/python cases/models/make_models.py``); the files are committed, this script says
exactly how they were made.

- ``torus.obj``: a torus about the z axis, major radius R = 1, tube radius r = 0.4, 32
  segments around the axis, 16 around the tube; vertex (i, j) at u = 2πi/32, v = 2πj/16:
  ``p = ((R + r cos v) cos u, (R + r cos v) sin u, r sin v)``, exact normal
  ``n = (cos v cos u, cos v sin u, sin v)`` (``vn``); the seams are shared, CCW seen from
  outside. Rings j = 0 and 8 lie on the equator z = 0 (nᵀz = 0 there).
- ``cube.ply`` (ASCII): the cube [−1, 1]³ with flat normals: each face has its own four
  vertices carrying the face's normal (24 vertices, 12 CCW triangles), so no normal is
  averaged across a sharp edge.
- ``capsule.glb``: trimesh's capsule (``trimesh.creation.capsule``: radius 0.5, cylinder
  height 1.0 along z, ``count = [32, 32]``) with its angle-weighted vertex normals written
  as glTF ``NORMAL``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def torus_obj(R: float = 1.0, r: float = 0.4, nu: int = 32, nv: int = 16) -> str:
    """The OBJ text of the torus described in the module docstring."""
    lines = ["# torus R = 1, r = 0.4, 32 x 16 (cases/models/make_models.py)"]
    normals = []
    for i in range(nu):
        u = 2 * math.pi * i / nu
        for j in range(nv):
            v = 2 * math.pi * j / nv
            n = (math.cos(v) * math.cos(u), math.cos(v) * math.sin(u), math.sin(v))
            p = ((R + r * math.cos(v)) * math.cos(u), (R + r * math.cos(v)) * math.sin(u),
                 r * math.sin(v))
            lines.append("v {:.9f} {:.9f} {:.9f}".format(*p))
            normals.append("vn {:.9f} {:.9f} {:.9f}".format(*n))
    lines += normals
    for i in range(nu):
        for j in range(nv):
            a = i * nv + j + 1
            b = ((i + 1) % nu) * nv + j + 1
            c = ((i + 1) % nu) * nv + (j + 1) % nv + 1
            d = i * nv + (j + 1) % nv + 1
            lines.append(f"f {a}//{a} {b}//{b} {c}//{c}")
            lines.append(f"f {a}//{a} {c}//{c} {d}//{d}")
    return "\n".join(lines) + "\n"


def cube_ply() -> str:
    """The ASCII PLY text of the flat-shaded cube described in the module docstring."""
    verts: list[str] = []
    faces: list[str] = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            t = np.roll(np.array([0.0, 1.0, 0.0]), axis)  # a tangent ⟂ n
            b = np.cross(n, t)  # (t, b, n) right-handed, so t → b is CCW seen from n
            k = len(verts)
            for s, q in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = n + s * t + q * b
                verts.append("{:g} {:g} {:g} {:g} {:g} {:g}".format(*p, *n))
            faces += [f"3 {k} {k + 1} {k + 2}", f"3 {k} {k + 2} {k + 3}"]
    header = ["ply", "format ascii 1.0", "comment cube [-1, 1]^3, flat normals",
              f"element vertex {len(verts)}", "property float x", "property float y",
              "property float z", "property float nx", "property float ny",
              "property float nz", f"element face {len(faces)}",
              "property list uchar int vertex_indices", "end_header"]
    return "\n".join(header + verts + faces) + "\n"


def capsule_glb() -> bytes:
    """The binary glTF of trimesh's capsule with its vertex normals."""
    import trimesh

    mesh = trimesh.creation.capsule(height=1.0, radius=0.5, count=[32, 32])
    _ = mesh.vertex_normals  # computed and cached, so that the export writes NORMAL
    data: bytes = trimesh.exchange.gltf.export_glb(trimesh.Scene(mesh), include_normals=True)
    return data


def main() -> None:
    (HERE / "torus.obj").write_text(torus_obj())
    (HERE / "cube.ply").write_text(cube_ply())
    (HERE / "capsule.glb").write_bytes(capsule_glb())


if __name__ == "__main__":
    main()
