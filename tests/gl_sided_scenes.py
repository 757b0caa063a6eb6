"""Scenes for two-sided lighting, GL_NORMALIZE off and CIE XYZ vertex colours, shared by
the GL target tests, each with its value in closed form.

The lit scenes are one flat quad (z = 0, the whole of an orthographic view from
``eye = (0, 0, 3)``) with constant normals, one directional light, no specular highlight
on the front material; every covered pixel then has one colour, the OpenGL 2.1 §2.14.1
lighting equation for a directional light and the infinite viewer ``v = (0, 0, 1)``:

    c = e_m + a_cs·a_m + a_l·a_m + max(0, nᵀl)·d_l·d_m + [nᵀl > 0]·s_l·s_m·max(0, nᵀh)^s,

``l`` the unit vector towards the light, ``h = normalize(l + v)``, alpha = ``d_m``'s.
Two-sided lighting (``GL_LIGHT_MODEL_TWO_SIDE``) replaces ``n`` by ``−n`` and the front
material by the back one for a back-facing polygon; one-sided lighting uses ``n`` and the
front material whichever side is seen.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from renderconf.model.case import Case, parse_case

Array = np.ndarray
SIZE = 16
SCENE_AMBIENT = (0.1, 0.1, 0.1)
FRONT = {"ambient": [0.1, 0.2, 0.3], "diffuse": [0.6, 0.4, 0.2, 0.9],
         "specular": [0.0, 0.0, 0.0], "shininess": 10.0}
BACK = {"ambient": [0.3, 0.1, 0.05], "diffuse": [0.1, 0.5, 0.7, 0.6],
        "specular": [0.2, 0.3, 0.1], "shininess": 7.0, "emission": [0.05, 0.0, 0.1]}
LIGHT = {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.9, 0.8, 0.7], "specular": [0.5, 0.5, 0.5]}
#: the quad's corners, counter-clockwise seen from +z (the viewer's side)
CCW_FROM_VIEWER = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]]
#: where the light is: on the quad's front side (the side its normal points to, away from
#: the viewer) or behind it (the viewer's side); unit directions the light travels
LIGHTS = {"on-front": [0.6, 0.0, 0.8], "behind": [0.0, 0.0, -1.0]}


def _case(id_: str, shading: dict[str, Any], meshes: list[dict[str, Any]],
          materials: dict[str, Any], lights: list[dict[str, Any]],
          size: tuple[int, int] = (SIZE, SIZE)) -> Case:
    return parse_case({
        "case": {"id": f"gltest.{id_}", "title": id_, "stage": "shading",
                 "why": "Two-sided lighting, GL_NORMALIZE or XYZ colours on a GL target.",
                 "checks": ["color"]},
        "output": {"width": size[0], "height": size[1], "clear_color": [0.0, 0.0, 0.0, 0.0]},
        "camera": {"type": "orthographic", "left": -0.9, "right": 0.9, "bottom": -0.9,
                   "top": 0.9, "near": 1.0, "far": 5.0, "eye": [0.0, 0.0, 3.0]},
        "shading": shading, "materials": materials, "light": lights, "mesh": meshes})


def quad(normal: list[float], facing: str, front_face: str, **mesh: Any) -> dict[str, Any]:
    """The quad as two triangles wound so that the viewer sees its ``facing`` side
    (``front`` or ``back``) under ``front_face``, every vertex with ``normal``."""
    corners = CCW_FROM_VIEWER
    if (facing == "front") != (front_face == "ccw"):
        corners = corners[::-1]
    return {"positions": corners, "normals": [normal] * 4, "indices": [[0, 1, 2], [0, 2, 3]],
            "state": {"front_face": front_face}, **mesh}


def sided_case(two_sided: bool, light: str, *, facing: str = "back", front_face: str = "ccw",
               frequency: str = "per-vertex", model: str = "gl-fixed-function") -> Case:
    """The quad with its normal on its front side: ``(0, 0, −1)`` when the viewer sees its
    back, ``(0, 0, 1)`` when the front; the light ``on-front`` of it or ``behind`` it."""
    side = -1.0 if facing == "back" else 1.0
    direction = LIGHTS[light] if facing == "back" else [-c for c in LIGHTS[light]]
    mesh = quad([0.0, 0.0, side], facing, front_face, material="front")
    materials = {"front": FRONT}
    if two_sided:
        materials["back"] = BACK
        mesh["back_material"] = "back"
    shading = {"model": model, "frequency": frequency, "two_sided": two_sided,
               "scene_ambient": list(SCENE_AMBIENT), "hdr": "none"}
    name = (f"sided.{'two' if two_sided else 'one'}.{light}.{facing}.{front_face}."
            f"{frequency}.{model}")
    return _case(name, shading, [mesh], materials,
                 [{"type": "directional", "direction": direction, **LIGHT}])


def gl_color(material: dict[str, Any], n: Array, l: Array) -> Array:
    """The closed form of the module docstring for one material, normal ``n`` (used as
    given: its length counts) and unit ``l`` towards the light."""
    def rgb(key: str) -> Array:
        return np.asarray((material.get(key) or [0.0, 0.0, 0.0])[:3], dtype=np.float64)

    a_l, d_l, s_l = (np.asarray(LIGHT[k], dtype=np.float64)
                     for k in ("ambient", "diffuse", "specular"))
    nl = float(n @ l)
    spec = 0.0
    if nl > 0:  # then l ≠ −v, and h is defined
        h = (l + np.array([0.0, 0.0, 1.0])) / np.linalg.norm(l + np.array([0.0, 0.0, 1.0]))
        spec = max(0.0, float(n @ h)) ** material["shininess"]
    c = (rgb("emission") + np.asarray(SCENE_AMBIENT) * rgb("ambient") + a_l * rgb("ambient")
         + max(0.0, nl) * d_l * rgb("diffuse") + spec * s_l * rgb("specular"))
    return np.append(c, material["diffuse"][3])


def sided_expected(two_sided: bool, light: str, facing: str = "back") -> Array:
    """What :func:`sided_case` must show: the back material and ``−n`` when the viewer sees
    the back under two-sided lighting, else the front material and ``n``."""
    side = -1.0 if facing == "back" else 1.0
    n = np.array([0.0, 0.0, side])
    direction = np.asarray(LIGHTS[light]) * side * -1.0 if facing == "front" else \
        np.asarray(LIGHTS[light])
    l = -direction / np.linalg.norm(direction)
    if two_sided and facing == "back":
        return gl_color(BACK, -n, l)
    return gl_color(FRONT, n, l)


# --- GL_NORMALIZE ------------------------------------------------------------------------

HALF_SHINY = {"ambient": [0.1, 0.2, 0.3], "diffuse": [0.6, 0.4, 0.2, 1.0],
              "specular": [0.4, 0.5, 0.6], "shininess": 2.0}


def normals_case(normalize: bool, length: float = 0.5, frequency: str = "per-vertex",
                 model: str = "gl-fixed-function") -> Case:
    """The quad facing the viewer with normals ``(0, 0, length)``, the light straight from
    the viewer (``l = h = (0, 0, 1)``): ``nᵀl = nᵀh = length`` unless normalised."""
    mesh = quad([0.0, 0.0, length], "front", "ccw", material="m")
    shading = {"model": model, "frequency": frequency, "normalize": normalize,
               "scene_ambient": list(SCENE_AMBIENT), "hdr": "none"}
    name = f"normals.{'on' if normalize else 'off'}.length_{round(100 * length)}"
    return _case(f"{name}.{frequency}.{model}", shading, [mesh], {"m": HALF_SHINY},
                 [{"type": "directional", "direction": [0.0, 0.0, -1.0], **LIGHT}])


def normals_expected(normalize: bool, length: float = 0.5) -> Array:
    """``gl_color`` with ``n = (0, 0, length)``, or unit when normalised: diffuse
    ``length·d_l·d_m``, highlight ``length^s·s_l·s_m`` (Blinn-Phong and GL alike here)."""
    n = np.array([0.0, 0.0, 1.0 if normalize else length])
    return gl_color(HALF_SHINY, n, np.array([0.0, 0.0, 1.0]))


# --- CIE XYZ vertex colours --------------------------------------------------------------

def srgb_to_xyz_matrix() -> Array:
    """``M`` with ``XYZ = M·RGB`` for linear sRGB, derived by hand (SMPTE RP 177-1993)
    from the primaries' chromaticities R (0.64, 0.33), G (0.30, 0.60), B (0.15, 0.06) and
    the D65 white (0.3127, 0.3290) of IEC 61966-2-1: with ``xyz(x, y) = (x/y, 1,
    (1 − x − y)/y)``, ``P`` the primaries' ``xyz`` as columns and ``W = xyz(white)``,
    ``M = P·diag(P⁻¹·W)`` — so that ``M·(1, 1, 1) = W``, white at ``Y = 1``."""
    def xyz(x: float, y: float) -> Array:
        return np.array([x / y, 1.0, (1.0 - x - y) / y])

    p = np.stack([xyz(0.64, 0.33), xyz(0.30, 0.60), xyz(0.15, 0.06)], axis=1)
    return p * np.linalg.solve(p, xyz(0.3127, 0.3290))


#: linear sRGB RGBA of the XYZ quads: white, the three primaries, a grey, a colour with
#: alpha 0.5 (kept as is)
XYZ_TARGETS = [(1.0, 1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0),
               (0.0, 0.0, 1.0, 1.0), (0.25, 0.25, 0.25, 1.0), (0.2, 0.5, 0.8, 0.5)]


def xyz_case(model: str = "unlit") -> Case:
    """Six quads in a 3×2 grid (16×16 pixels each, a 48×32 frame) whose
    vertex colours are the CIE XYZ of :data:`XYZ_TARGETS`, ``M·RGB``; ``model`` unlit, or
    ``gl-fixed-function`` with the diffuse colour tracking them (``color_material``) under
    a light of diffuse 1 straight from the viewer and nothing else."""
    m = srgb_to_xyz_matrix()
    meshes = []
    for k, rgba in enumerate(XYZ_TARGETS):
        x0, y0 = -0.9 + 0.6 * (k % 3), -0.9 + 0.9 * (k // 3)
        corners = [[x0, y0, 0.0], [x0 + 0.6, y0, 0.0], [x0 + 0.6, y0 + 0.9, 0.0],
                   [x0, y0 + 0.9, 0.0]]
        color = [*(m @ np.asarray(rgba[:3])), rgba[3]]
        meshes.append({"positions": corners, "normals": [[0.0, 0.0, 1.0]] * 4,
                       "indices": [[0, 1, 2], [0, 2, 3]], "colors": [color] * 4,
                       "color_space": "cie-xyz"})
    shading: dict[str, Any] = {"model": model, "hdr": "none"}
    lights: list[dict[str, Any]] = []
    if model != "unlit":
        shading.update(scene_ambient=[0.0, 0.0, 0.0], color_material="diffuse",
                       frequency="per-vertex")
        lights = [{"type": "directional", "direction": [0.0, 0.0, -1.0],
                   "ambient": [0.0, 0.0, 0.0], "diffuse": [1.0, 1.0, 1.0],
                   "specular": [0.0, 0.0, 0.0]}]
    return _case(f"xyz.{model}", shading, meshes, {}, lights, size=(3 * SIZE, 2 * SIZE))


def xyz_centres() -> list[tuple[int, int]]:
    """(row, column) of each XYZ quad's centre pixel in the frame (row 0 at the top)."""
    out = []
    for k in range(len(XYZ_TARGETS)):
        col = (k % 3) * SIZE + SIZE // 2
        row = (1 - k // 3) * SIZE + SIZE // 2
        out.append((row, col))
    return out
