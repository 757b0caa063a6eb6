"""Stage 4 — fragment shading: the colour of a surface point under the case's lights.

The same :func:`shade` serves both frequencies (docs/design.md §2.4): per vertex (Gouraud —
light the vertices, then interpolate the colours) and per fragment (interpolate normals,
light every fragment). It is given N surface points at once and returns N linear RGBA colours.

Lighting is computed in **world space**. (OpenGL lights in eye space; as long as the view
matrix is rigid, the angles and distances — and so the result — are the same.)

Vectors, all ``(N, 3)`` and unit length unless said otherwise:

- ``n`` the surface normal (normalised here, as the course's shader does, unless the case
  turns GL_NORMALIZE off: then it keeps its length and every cosine with it scales by it);
- ``l`` towards the light: ``−normalize(direction)`` for a directional light (a light's
  ``direction`` is where its light *travels*, see :mod:`renderconf.model.case`),
  ``normalize(position − p)`` for a point or spot light, at distance ``d = |position − p|``;
- ``v`` towards the viewer: ``viewer_direction`` for the infinite viewer,
  ``normalize(eye − p)`` for the local viewer;
- ``r = 2(nᵀl)n − l``, the mirror image of ``l`` about ``n`` (Phong);
- ``h = normalize(l + v)``, the half vector (Blinn-Phong, GL).

Models (A, D, S, E the material's ambient, diffuse, specular, emission colours; s its
shininess; I_A, I_D, I_S a light's ambient, diffuse, specular colours; a_cs the scene
ambient; ``(x)₊ = max(x, 0)``):

- ``unlit``: the interpolated vertex colour;
- ``phong``, the course's model (slides "Phong model", "Ambient light", "Spotlights"):
  ``a_cs·A + Σ_l [ I_A·A + att·spot·( I_D·D·(lᵀn)₊ + I_S·S·(rᵀv)₊^s ) ]``;
- ``blinn-phong``: the same with ``(nᵀh)₊^s`` in place of ``(rᵀv)₊^s``;
- ``gl-fixed-function``, OpenGL 2.1 §2.14.1:
  ``E + a_cs·A + Σ_l att·spot·( I_A·A + (nᵀl)₊·I_D·D + f·(nᵀh)₊^s·I_S·S )``,
  ``f = 1`` if ``nᵀl > 0`` else 0;
- ``lambert``, physically based diffuse: ``a_cs·D + D/π · Σ_l att·spot·E_l·(nᵀl)₊``.

Alpha is the diffuse alpha in every lit model (GL 2.1 §2.14.1: "the alpha value associated
with d_cm"). ``0⁰ = 1`` throughout (NumPy's ``0.0 ** 0.0``): with shininess 0 the highlight
is the full ``I_S·S`` wherever it is not switched off — under GL wherever ``nᵀl > 0``, under
the course's Phong and Blinn-Phong everywhere, even behind the surface, because those have no
special case for ``nᵀl ≤ 0`` (the course's shader has none).

Two-sided lighting (GL_LIGHT_MODEL_TWO_SIDE, GL 2.1 §2.14.1): a back-facing polygon is lit
with ``−n`` and the back material (:func:`shade_back`, :func:`shade_faces`); without it every
polygon is lit with ``n`` and the front material, whichever side is seen.

The result is *before* HDR handling: values above 1 are kept; :func:`apply_hdr` then clamps
or normalises (by :func:`hdr_max`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from renderconf.model.case import Light, Material, Shading
from renderconf.model.scene import COLOR_MATERIAL_TRACKS, reachable_max

Array = np.ndarray

# --- vectors -------------------------------------------------------------------------------


def dot(a: Array, b: Array) -> Array:
    """Row-wise dot product ``aᵀb`` of ``(N, 3)`` arrays → ``(N,)``."""
    return np.einsum("ij,ij->i", a, b)


def length(v: Array) -> Array:
    """``|v| = √(x² + y² + z²)`` row-wise for ``(N, 3)`` (or a single ``(3,)``), the squares
    added in that order: the value ``np.linalg.norm(v, axis=-1)`` computes, without its
    reduction over a short axis (a third of the time)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.sqrt(x * x + y * y + z * z)


def normalize(v: Array) -> Array:
    """``v / |v|`` row-wise for ``(N, 3)`` (or a single ``(3,)``). A zero vector stays zero
    (it has no direction; every cosine with it is then 0)."""
    v = np.asarray(v, dtype=np.float64)
    n = length(v)[..., None]
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def reflect(l: Array, n: Array) -> Array:
    """The mirror direction of ``l`` about ``n``: ``r = 2(nᵀl)n − l`` (the course's shader:
    ``r = n*2*dot(n, l) - l``). For unit ``l``, ``n``, ``r`` is unit and ``rᵀn = lᵀn``."""
    return 2.0 * dot(n, l)[:, None] * n - l


def half_vector(l: Array, v: Array) -> Array:
    """The half vector ``h = normalize(l + v)`` (Blinn 1977; GL 2.1 §2.14.1 ``h_i``)."""
    return normalize(l + v)


def view_vectors(positions: Array, eye: Array, viewer_direction: Array, viewer: str) -> Array:
    """``v``, towards the viewer, per point: the constant ``viewer_direction`` for
    ``viewer = "infinite"`` (GL's ``(0, 0, 1)`` in eye space, i.e. the camera's backward
    axis in world space), ``normalize(eye − p)`` for ``"local"`` (GL_LIGHT_MODEL_LOCAL_VIEWER)."""
    if viewer == "infinite":
        v = normalize(np.asarray(viewer_direction, dtype=np.float64))
        return np.broadcast_to(v, positions.shape)  # one vector for all: a read-only view
    if viewer == "local":
        return normalize(np.asarray(eye, dtype=np.float64) - positions)
    raise ValueError(f"unknown viewer {viewer!r} (expected infinite or local)")


# --- lights --------------------------------------------------------------------------------


def light_vectors(light: Light, positions: Array) -> tuple[Array, Array]:
    """``(l, d)``: the unit vector towards the light and the distance to it, per point.

    - directional: ``l = −normalize(direction)``, ``d = ∞`` (the light is at infinity);
    - point, spot: ``l = normalize(position − p)``, ``d = |position − p|``.
    """
    if light.type == "directional":
        assert light.direction is not None
        l = -normalize(np.asarray(light.direction, dtype=np.float64))
        # one vector for all points: a read-only view
        return np.broadcast_to(l, positions.shape), np.full(len(positions), np.inf)
    assert light.position is not None
    to_light = np.asarray(light.position, dtype=np.float64) - positions
    return normalize(to_light), length(to_light)


def attenuation(light: Light, d: Array) -> Array:
    """Distance attenuation ``att = 1 / (k_c + k_l·d + k_q·d²)`` for point and spot lights,
    ``att = 1`` for directional ones (the course's "Physically correct attenuation"; GL 2.1
    §2.14.1). ``(k_c, k_l, k_q) = (0, 0, 1)`` is the inverse-square law."""
    if light.type == "directional":
        return np.ones_like(d)
    k_c, k_l, k_q = light.attenuation
    return 1.0 / (k_c + k_l * d + k_q * d * d)


def spot_gl(cos_angle: Array, cutoff_deg: float, exponent: float) -> Array:
    """GL spotlight factor (GL 2.1 §2.14.1), with ``c = cos`` of the angle between the spot
    axis and the ray from the light to the point:

    ``spot = 0`` if ``c < cos(cutoff)``, else ``(c)₊^exponent``.
    """
    c = cos_angle
    inside = c >= np.cos(np.radians(cutoff_deg))
    return np.where(inside, np.maximum(c, 0.0) ** exponent, 0.0)


def spot_mitsuba(cos_angle: Array, cutoff_deg: float, beam_width_deg: float) -> Array:
    """Mitsuba 3 ``spot`` emitter falloff (plugin reference, "Spot light source"), with
    ``θ = acos(c)`` the angle off the spot axis:

    ``spot = 1`` for ``θ ≤ beam_width``; ``(cutoff − θ)/(cutoff − beam_width)`` for
    ``beam_width < θ < cutoff``; ``0`` for ``θ ≥ cutoff`` — flat in the beam, then linear in
    angle down to zero at the cutoff. (Clipping the middle expression to [0, 1] gives all
    three pieces.)
    """
    theta = np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0)))
    return np.clip((cutoff_deg - theta) / (cutoff_deg - beam_width_deg), 0.0, 1.0)


def spot_factor(light: Light, l: Array) -> Array:
    """The spotlight factor per point: 1 for directional and point lights; for a spot light
    :func:`spot_gl` or :func:`spot_mitsuba` (``spot_model``) of
    ``c = (−l)ᵀ·normalize(direction)``, the cosine between the spot axis and the ray from
    the light to the point."""
    if light.type != "spot":
        return np.ones(len(l))
    assert light.direction is not None
    c = dot(-l, np.broadcast_to(normalize(np.asarray(light.direction, float)), l.shape))
    if light.spot_model == "mitsuba":
        assert light.spot_beam_width_deg is not None
        return spot_mitsuba(c, light.spot_cutoff_deg, light.spot_beam_width_deg)
    return spot_gl(c, light.spot_cutoff_deg, light.spot_exponent)


def light_factor(light: Light, l: Array, d: Array) -> Array:
    """``att·spot`` per point, as a ``(N, 1)`` column to scale RGB rows."""
    return (attenuation(light, d) * spot_factor(light, l))[:, None]


# --- the terms of the reflection models ----------------------------------------------------


def diffuse_term(n: Array, l: Array) -> Array:
    """Lambert's cosine ``(nᵀl)₊`` (the course's ``clamp(dot(n, l), 0, 1)``)."""
    return np.maximum(dot(n, l), 0.0)


def specular_phong(n: Array, l: Array, v: Array, shininess: float) -> Array:
    """Phong's highlight ``(rᵀv)₊^s`` with ``r = 2(nᵀl)n − l`` (the course's
    ``pow(clamp(dot(r, v), 0, 1), shininess)``: ``cos(β)^s``, β the angle between ``r`` and
    ``v``). No test of ``nᵀl`` — the course's shader has none, so a light just below the
    horizon can still give a highlight."""
    return np.maximum(dot(reflect(l, n), v), 0.0) ** shininess


def specular_blinn(n: Array, h: Array, shininess: float) -> Array:
    """Blinn's highlight ``(nᵀh)₊^s``, ``h = normalize(l + v)``; no test of ``nᵀl``."""
    return np.maximum(dot(n, h), 0.0) ** shininess


def specular_gl(n: Array, l: Array, h: Array, shininess: float) -> Array:
    """GL 2.1 §2.14.1's highlight ``f·(nᵀh)₊^s``, ``f = 1`` if ``nᵀl > 0`` else 0: no
    highlight from a light behind the surface. ``0⁰ = 1``."""
    f = dot(n, l) > 0.0
    return np.where(f, np.maximum(dot(n, h), 0.0) ** shininess, 0.0)


# --- materials -----------------------------------------------------------------------------


class MaterialColors(NamedTuple):
    """The material's colours per point, each RGBA: ``(N, 4)`` where it follows the
    points' colours, ``(1, 4)`` — one row that broadcasts to every point — where it is the
    material's own; and its shininess."""

    ambient: Array
    diffuse: Array
    specular: Array
    emission: Array
    shininess: float


def material_colors(material: Material, color_material: str, colors: Array) -> MaterialColors:
    """The material per point: each colour named by ``color_material`` is replaced by the
    point's interpolated colour, the others are the material's (glColorMaterial, GL 2.1
    §2.14.3). A colour the points share stays one row: the models' products of constants
    (``I_D·D``, ``I_A·A``, …) are then formed once, with the same values as row by row."""
    tracked = COLOR_MATERIAL_TRACKS[color_material]
    per_point = {
        name: colors if name in tracked
        else np.asarray(getattr(material, name), dtype=np.float64)[None]
        for name in ("ambient", "diffuse", "specular", "emission")
    }
    return MaterialColors(**per_point, shininess=material.shininess)


# --- the models ----------------------------------------------------------------------------


def _rgb(colour: Sequence[float] | Array) -> Array:
    """The RGB part of a colour as a float64 ``(3,)`` (or ``(N, 3)`` for rows)."""
    return np.asarray(colour, dtype=np.float64)[..., :3]


def phong(p: Array, n: Array, v: Array, m: MaterialColors, lights: Sequence[Light],
          scene_ambient: Array, half: bool = False) -> Array:
    """The course's Phong model (slides "Phong model"), ``(N, 3)`` RGB:

    ``a_cs·A + Σ_l [ I_A·A + att·spot·( I_D·D·(lᵀn)₊ + I_S·S·(rᵀv)₊^s ) ]``.

    Per-light ambient and scene ambient are not attenuated (ambient light "simulates
    reflections scattered from all over"). With ``half=True``, Blinn-Phong: ``(nᵀh)₊^s``.
    """
    A, D, S = _rgb(m.ambient), _rgb(m.diffuse), _rgb(m.specular)
    rgb = _rgb(scene_ambient) * A
    for light in lights:
        l, d = light_vectors(light, p)
        if half:
            spec = specular_blinn(n, half_vector(l, v), m.shininess)
        else:
            spec = specular_phong(n, l, v, m.shininess)
        rgb = rgb + _rgb(light.ambient) * A + light_factor(light, l, d) * (
            _rgb(light.diffuse) * D * diffuse_term(n, l)[:, None]
            + _rgb(light.specular) * S * spec[:, None]
        )
    return rgb


def gl_fixed_function(p: Array, n: Array, v: Array, m: MaterialColors,
                      lights: Sequence[Light], scene_ambient: Array) -> Array:
    """OpenGL 2.1 §2.14.1, the fixed-function lighting equation, ``(N, 3)`` RGB:

    ``c = e_cm + a_cm·a_cs + Σ_i att_i·spot_i·( a_cm·a_cli + (nᵀl_i)₊·d_cm·d_cli
    + f_i·(nᵀh_i)₊^{s_rm}·s_cm·s_cli )``,

    ``f_i = 1`` if ``nᵀl_i > 0`` else 0, ``h_i = normalize(l_i + v)``. Unlike the course's
    Phong, the per-light ambient *is* attenuated, and there is an emission term.
    """
    A, D, S, E = _rgb(m.ambient), _rgb(m.diffuse), _rgb(m.specular), _rgb(m.emission)
    rgb = E + _rgb(scene_ambient) * A
    for light in lights:
        l, d = light_vectors(light, p)
        spec = specular_gl(n, l, half_vector(l, v), m.shininess)
        rgb = rgb + light_factor(light, l, d) * (
            _rgb(light.ambient) * A
            + _rgb(light.diffuse) * D * diffuse_term(n, l)[:, None]
            + _rgb(light.specular) * S * spec[:, None]
        )
    return rgb


def lambert(p: Array, n: Array, m: MaterialColors, lights: Sequence[Light],
            scene_ambient: Array) -> Array:
    """Physically based diffuse, outgoing radiance ``(N, 3)``:

    ``L_o = a_cs·D + D/π · Σ_l att·spot·E_l·(nᵀl)₊``

    — the Lambertian BRDF ``f_r = D/π`` integrated against each light (pbrt 4th ed.,
    §9.2 "Diffuse Reflection"). ``E_l`` is the light's ``diffuse``: the irradiance on a
    surface facing a directional light; the radiant intensity of a point or spot light,
    whose attenuation ``(0, 0, 1)`` then gives ``E = I/d²``. The scene ambient is a
    constant environment of radiance ``a_cs``: on an unoccluded diffuse surface it gives
    ``∫ D/π · a_cs · cos θ dω = D·a_cs``. Per-light ambient, specular and emission play no
    part.
    """
    D = _rgb(m.diffuse)
    rgb = _rgb(scene_ambient) * D
    for light in lights:
        l, d = light_vectors(light, p)
        E_l = _rgb(light.diffuse)
        rgb = rgb + D / np.pi * E_l * light_factor(light, l, d) * diffuse_term(n, l)[:, None]
    return rgb


def _as_rgba_rows(colors: Array) -> Array:
    """``(N, 3|4)`` colours as float64 ``(N, 4)``, alpha 1 where none is given."""
    colors = np.asarray(colors, dtype=np.float64)
    if colors.shape[-1] == 3:
        colors = np.concatenate([colors, np.ones((len(colors), 1))], axis=-1)
    return colors


def shade(model: str, positions: Array, normals: Array | None, colors: Array,
          material: Material, lights: Sequence[Light], shading: Shading,
          eye: Array, viewer_direction: Array) -> Array:
    """Shade N surface points; ``(N, 4)`` float64 linear RGBA, *before* HDR handling.

    ``positions`` ``(N, 3)`` world positions; ``normals`` ``(N, 3)`` world normals (any
    length; normalised here under GL_NORMALIZE, ``shading.normalize``, else used with their
    length, so that every ``nᵀ·`` scales with ``|n|``; may be None only for ``unlit``);
    ``colors`` ``(N, 4)`` the
    interpolated vertex colours; ``eye`` the camera position; ``viewer_direction`` the unit
    vector towards the viewer for ``shading.viewer == "infinite"``.

    ``model`` is one of ``unlit``, ``phong``, ``blinn-phong``, ``gl-fixed-function``,
    ``lambert`` (see the module docstring for each equation). ``shading.color_material``
    picks which material colours follow ``colors``; ``shading.scene_ambient`` is ``a_cs``.
    Alpha is the (possibly colour-tracked) diffuse alpha.
    """
    colors = _as_rgba_rows(colors)
    if model == "unlit":
        return colors.copy()
    if normals is None:
        raise ValueError(f"shading model {model!r} needs normals")
    p = np.asarray(positions, dtype=np.float64)[:, :3]
    n = np.asarray(normals, dtype=np.float64)
    if shading.normalize:
        n = normalize(n)
    v = view_vectors(p, eye, viewer_direction, shading.viewer)
    m = material_colors(material, shading.color_material, colors)
    a_cs = np.asarray(shading.scene_ambient, dtype=np.float64)
    if model == "phong":
        rgb = phong(p, n, v, m, lights, a_cs)
    elif model == "blinn-phong":
        rgb = phong(p, n, v, m, lights, a_cs, half=True)
    elif model == "gl-fixed-function":
        rgb = gl_fixed_function(p, n, v, m, lights, a_cs)
    elif model == "lambert":
        rgb = lambert(p, n, m, lights, a_cs)
    else:
        raise ValueError(f"unknown shading model {model!r}")
    rgb = np.broadcast_to(rgb, (len(p), 3))
    return np.concatenate([rgb, np.broadcast_to(m.diffuse[:, 3:4], (len(p), 1))], axis=1)


# --- two-sided lighting ---------------------------------------------------------------------


def shade_back(model: str, positions: Array, normals: Array, colors: Array,
               back_material: Material, lights: Sequence[Light], shading: Shading,
               eye: Array, viewer_direction: Array) -> Array:
    """The back colour of two-sided lighting (GL_LIGHT_MODEL_TWO_SIDE, GL 2.1 §2.14.1: "the
    back color is computed with the back material and with n replaced by −n"):

    ``c_back = shade(p, −n, back material)``

    — the model's equation on the reversed normal, so a light on the back side of the
    surface lights it and one on the front side gives ambient (and emission) only.
    ``color_material`` tracks the back material too (glColorMaterial's default face,
    GL_FRONT_AND_BACK, GL 2.1 §2.14.3)."""
    reversed_n = -np.asarray(normals, dtype=np.float64)
    return shade(model, positions, reversed_n, colors, back_material, lights, shading, eye,
                 viewer_direction)


def shade_faces(model: str, positions: Array, normals: Array, colors: Array,
                materials: tuple[Material, Material], back_facing: Array,
                lights: Sequence[Light], shading: Shading, eye: Array,
                viewer_direction: Array) -> Array:
    """Per-fragment two-sided lighting, ``(N, 4)``: each point of a front-facing polygon
    takes :func:`shade` with ``n`` and the front material, each point of a back-facing one
    (``back_facing``, the polygon's facing as GL 2.1 §2.14.1 / §3.5.1 decide it: the sign
    of its window-space area and the front face) :func:`shade_back` with ``−n`` and the
    back material. ``materials`` is ``(front, back)``."""
    front, back = materials
    colors = _as_rgba_rows(colors)
    out = np.empty((len(colors), 4))
    b = np.asarray(back_facing, dtype=bool)
    f = ~b
    rest = (lights, shading, eye, viewer_direction)
    p, n = np.asarray(positions, dtype=np.float64), np.asarray(normals, dtype=np.float64)
    if f.any():
        out[f] = shade(model, p[f], n[f], colors[f], front, *rest)
    if b.any():
        out[b] = shade_back(model, p[b], n[b], colors[b], back, *rest)
    return out


# --- HDR -----------------------------------------------------------------------------------


def hdr_max(material: Material, lights: Sequence[Light], shading: Shading,
            colors: Array | None = None) -> float:
    """The largest value one draw can reach, for ``hdr = "max-normalize"``: a property of
    the case, defined in the model (:func:`renderconf.model.scene.reachable_max`, whose
    docstring states the formula) so that the reference and the targets share it."""
    return reachable_max(material, lights, shading, colors)


def apply_hdr(rgba: Array, mode: str, max_value: float = 1.0) -> Array:
    """HDR handling of shaded colours (docs/design.md §2.4):

    - ``"clamp"``: every channel clamped to [0, 1] (GL's colour clamp);
    - ``"max-normalize"``: RGB divided by ``max_value`` (:func:`hdr_max`), then clamped to
      [0, 1]; a ``max_value ≤ 0`` (a black scene) divides by nothing;
    - ``"none"``: unchanged (float targets that keep HDR values).
    """
    rgba = np.asarray(rgba, dtype=np.float64)
    if mode == "none":
        return rgba.copy()
    if mode == "clamp":
        return np.clip(rgba, 0.0, 1.0)
    if mode == "max-normalize":
        out = rgba.copy()
        if max_value > 0:
            out[..., :3] = out[..., :3] / max_value
        return np.clip(out, 0.0, 1.0)
    raise ValueError(f"unknown hdr mode {mode!r} (expected clamp, max-normalize or none)")
