"""A case as a Blender scene description, the JSON the worker builds the scene from
(adapters/blender/worker.py; docs/targets/blender.md, "How a case becomes a Blender scene").

Everything is converted exactly or refused (:class:`~renderconf.adapters.NotSupported`):

- **camera** from P and V: V must be a rigid motion (the camera's world matrix is V⁻¹:
  Blender's camera, like GL's eye, looks down −z with y up); P a GL frustum (lens, sensor
  height with vertical fit, shift, pixel aspect) or an axis-aligned orthographic box
  (``ortho_scale``, pixel aspect, the box's centre as a move of the camera in its own
  plane); skewed, mirrored or depth-reversing projections are refused;
- **lights**: a directional light of irradiance E → a sun of strength E (W/m²); a point
  light of radiant intensity I (W/sr) → a point light of power P = 4π·I (W), radius 0;
- **materials**: ``lambert`` → Diffuse BSDF (roughness 0: Lambert, ρ/π) of the diffuse
  colour or the vertex colour (colour material); ``unlit`` → Emission (strength 1) of the
  vertex colour; the scene ambient of ``lambert`` → the world's background radiance.

The scene-level refusals shared with Mitsuba's path target (a physical renderer sees the
same way) come from renderconf.adapters.mitsuba (pure numpy: refusals, geometry, camera).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.camera import (
    CameraSpec,
    farthest_depth,
    near_far,
    require_rigid,
)
from renderconf.adapters.mitsuba.geometry import (
    convex,
    face_normals,
    faces_towards,
    geometry,
    planar_without_overlap,
    resolve_draw,
)
from renderconf.adapters.mitsuba.lights import light_specs
from renderconf.adapters.mitsuba.path import _refuse as refuse_for_a_path_tracer
from renderconf.adapters.mitsuba.refusals import check_case, check_ties
from renderconf.model.scene import COLOR_MATERIAL_TRACKS, Scene

Array = np.ndarray

ZERO = 1e-12  # how close to 0 an entry that must vanish has to be
#: the sensor height (mm, vertical fit) the lens is measured against; any value gives the
#: same projection, this one keeps the lens inside Blender's range for the library's fields
SENSOR_HEIGHT = 24.0
#: the largest pixel aspect Blender accepts (RenderSettings.pixel_aspect_x, _y)
MAX_PIXEL_ASPECT = 200.0


@dataclass(frozen=True)
class BlenderCamera:
    """The camera as the worker sets it (see worker.add_camera)."""

    kind: str  # "perspective" | "orthographic"
    spec: dict[str, Any]


def camera(scene: Scene) -> BlenderCamera:
    """Recognise V as a rigid motion and P as a GL perspective or orthographic projection
    (docstring of the module); anything else is not expressible."""
    P, V = scene.projection, scene.view
    require_rigid(V)
    if not np.allclose([P[0, 1], P[1, 0], P[2, 0], P[2, 1]], 0.0, atol=ZERO):
        raise NotSupported("a skewed or rotated projection: a Blender camera's frustum is "
                           "axis-aligned")
    world = np.linalg.inv(V)
    if np.allclose(P[3], [0, 0, -1, 0], atol=ZERO):
        return _perspective(P, world, scene, farthest_depth(scene))
    if np.allclose(P[3], [0, 0, 0, 1], atol=ZERO) and abs(P[0, 2]) < ZERO \
            and abs(P[1, 2]) < ZERO:
        return _orthographic(P, world, scene.width, scene.height)
    raise NotSupported("the projection matrix is neither a perspective nor an orthographic "
                       "projection")


def _perspective(P: Array, world: Array, scene: Scene, reach: float) -> BlenderCamera:
    """P = [[a,0,c,0],[0,b,d,0],[0,0,A,B],[0,0,−1,0]] with a, b > 0.

    Vertical fit: tan(fovy/2) = 1/b = (sensor/2)/lens, so lens = b·sensor/2; the pixels'
    shape (view width over height) is ρ = b·H/(a·W), Blender's pixel aspect. Cycles'
    shift moves the frame by shift × the fitted (vertical) side: the axis lands at NDC
    (−c, −d) for shift_x = c·W·ρ/(2·H) = c·b/(2a) and shift_y = d/2. Near = B/(A − 1),
    far = B/(A + 1) (both planes along the view axis, as Cycles clips); with A ≥ −1 the
    far plane is at or beyond infinity and is put past the farthest vertex."""
    a, b, c, d, A, B = P[0, 0], P[1, 1], P[0, 2], P[1, 2], P[2, 2], P[2, 3]
    W, H = scene.width, scene.height
    if abs(P[0, 3]) > ZERO or abs(P[1, 3]) > ZERO:
        raise NotSupported("a perspective projection with a translation in x or y: no "
                           "camera's frustum")
    if a <= 0 or b <= 0:
        raise NotSupported("a mirrored perspective projection")
    near, far = near_far(A, B, reach)
    return BlenderCamera("perspective", {
        "type": "PERSP", "matrix_world": world.tolist(), "sensor_height": SENSOR_HEIGHT,
        "lens": float(b * SENSOR_HEIGHT / 2.0), "shift_x": float(c * b / (2.0 * a)),
        "shift_y": float(d / 2.0), "clip_start": float(near), "clip_end": float(far),
        "pixel_aspect": pixel_aspect(b * H / (a * W))})


def _orthographic(P: Array, world: Array, W: int, H: int) -> BlenderCamera:
    """P = [[sx,0,0,tx],[0,sy,0,ty],[0,0,sz,tz],[0,0,0,1]]: the box [l, r] × [b, t] with
    l, r = (∓1 − tx)/sx, b, t = (∓1 − ty)/sy; the distance −z_e = (±1 + tz)/sz at
    z_ndc = ∓1 (near at −1 needs sz < 0). The camera moves to the box's centre
    ((l + r)/2, (b + t)/2) and to one unit before the near plane (Blender's clip start must
    be positive); ortho_scale = t − b (vertical fit); the pixels' shape (view width over
    height) ρ = ((r − l)/W)/((t − b)/H) is Blender's pixel aspect."""
    sx, tx, sy, ty, sz, tz = P[0, 0], P[0, 3], P[1, 1], P[1, 3], P[2, 2], P[2, 3]
    if sx <= 0 or sy <= 0:
        raise NotSupported("a mirrored orthographic projection")
    if sz >= 0:
        raise NotSupported("an orthographic projection that reverses or flattens depth")
    left, right = (-1 - tx) / sx, (1 - tx) / sx
    bottom, top = (-1 - ty) / sy, (1 - ty) / sy
    near, far = (1 + tz) / sz, (tz - 1) / sz  # −z_e at z_ndc = −1 and +1
    delta = 1.0
    move = np.eye(4)
    move[:3, 3] = [(left + right) / 2, (bottom + top) / 2, -(near - delta)]
    return BlenderCamera("orthographic", {
        "type": "ORTHO", "matrix_world": (world @ move).tolist(),
        "ortho_scale": float(top - bottom), "shift_x": 0.0, "shift_y": 0.0,
        "clip_start": delta, "clip_end": float(far - near + delta),
        "pixel_aspect": pixel_aspect((right - left) / W / ((top - bottom) / H))})


def pixel_aspect(ratio: float) -> list[float]:
    """Blender's pixel aspect (x, y), each in [1, 200], for pixels ``ratio`` times as wide
    (in the view) as they are high: (ratio, 1) or (1, 1/ratio)."""
    aspect = [ratio, 1.0] if ratio >= 1.0 else [1.0, 1.0 / ratio]
    if max(aspect) > MAX_PIXEL_ASPECT:
        raise NotSupported(f"pixels {ratio:.6g} times as wide as high: Blender's pixel "
                           f"aspect goes up to {MAX_PIXEL_ASPECT:g}")
    return [float(a) for a in aspect]


def _frame(direction: Array) -> Array:
    """A rotation whose −z axis is ``direction`` (where Blender's lights point)."""
    z = -direction / np.linalg.norm(direction)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    return m


def lights(scene: Scene) -> list[dict[str, Any]]:
    """Each light as a sun (strength E = the case's irradiance) or a point light (power
    P = 4π·I for radiant intensity I): ρ/π·E·cosθ and ρ/π·I·cosθ/d² on a Lambert surface.
    Blender's light carries strength × colour: the strength is the largest channel, the
    colour the spectrum divided by it. Spots are refused by the capabilities."""
    out = []
    for light, spec in zip(scene.lights, light_specs(scene), strict=True):
        rgb = spec.spectrum
        peak = float(np.max(rgb))
        if peak <= 0.0:
            continue  # a black light adds nothing
        if light.type == "directional":
            assert light.direction is not None
            m, kind, energy = _frame(np.asarray(light.direction, float)), "SUN", peak
        else:
            assert light.position is not None
            m, kind, energy = np.eye(4), "POINT", 4.0 * np.pi * peak
            m[:3, 3] = light.position
        out.append({"type": kind, "matrix_world": m.tolist(),
                    "color": (rgb / peak).tolist(), "energy": energy})
    return out


def meshes(scene: Scene, lit: bool) -> list[dict[str, Any]]:
    """Every draw in world space (positions divided by w, normals by the normal matrix,
    renderconf.adapters.mitsuba.geometry), its linear vertex colours and its material."""
    tracked = COLOR_MATERIAL_TRACKS[scene.shading.color_material]
    out = []
    for k, draw in enumerate(scene.draws):
        sub = resolve_draw(scene, k)
        if not lit:
            material: dict[str, Any] = {"kind": "emission", "color": None}
        elif "diffuse" in tracked:
            material = {"kind": "diffuse", "color": None}
        else:
            material = {"kind": "diffuse",
                        "color": np.asarray(draw.material.diffuse, float)[:3].tolist()}
        out.append({"positions": sub.positions.tolist(), "faces": sub.faces.tolist(),
                    "normals": sub.normals.tolist() if lit else None,
                    "colors": sub.colors.tolist(), "material": material})
    return out


def refuse(scene: Scene, cam: BlenderCamera) -> None:
    """What the capabilities cannot see but a path tracer cannot show as GL does: the
    refusals of Mitsuba's path target (culling, depth-test mixtures, the ambient term, ties
    on shared edges…), then those of Blender's own model (:func:`_refuse_lit`)."""
    check_case(scene, CameraSpec(cam.kind, np.eye(4)))
    lit = scene.shading.model != "unlit"
    refuse_for_a_path_tracer(scene, lit)
    check_ties(scene, geometry(scene))
    _refuse_coplanar(scene)
    _refuse_alpha(scene, lit)
    if lit:
        _refuse_lit(scene, cam)


def _refuse_coplanar(scene: Scene) -> None:
    """Two draws overlapping in one plane tie in depth everywhere they overlap: GL keeps
    the first (``less``), a ray hits either. Faces are grouped by their plane (unit normal
    n with its first non-zero component positive, offset nᵀp); a group holding faces of
    two draws that overlap (:func:`planar_without_overlap` false) is refused."""
    if len(scene.draws) < 2:
        return
    g = geometry(scene)
    tri = g.positions[g.faces]
    n = face_normals(tri)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    first = n[np.arange(len(n)), np.argmax(np.abs(n) > 1e-12, axis=1)]
    n *= np.where(first < 0, -1.0, 1.0)[:, None]
    planes = np.round(np.concatenate([n, np.einsum("fk,fk->f", n, tri[:, 0])[:, None]],
                                     axis=1), 9)
    _, group = np.unique(planes, axis=0, return_inverse=True)
    for k in np.unique(group.ravel()):
        faces = np.flatnonzero(group.ravel() == k)
        if len(np.unique(g.face_draw[faces])) > 1 and not planar_without_overlap(tri[faces]):
            raise NotSupported("two draws overlap in one plane, a depth tie everywhere they "
                               "overlap: GL keeps the first drawn (less), a ray hits either")


def _refuse_alpha(scene: Scene, lit: bool) -> None:
    """Blender's film alpha is the covered fraction of the pixel: a surface alpha other
    than 1 has no counterpart. GL's surface alpha is the vertex colour's unlit, and lit
    the diffuse alpha — the vertex colour's where ``color_material`` tracks the diffuse
    colour (GL 2.1 §2.14.3, §2.14.1: the lit colour's alpha is the diffuse material's)."""
    vertex = not lit or "diffuse" in COLOR_MATERIAL_TRACKS[scene.shading.color_material]
    for draw in scene.draws:
        alpha = draw.colors[:, 3] if vertex else np.asarray(draw.material.diffuse)[3:]
        if np.any(np.asarray(alpha) != 1.0):
            raise NotSupported("a surface alpha other than 1: Blender's film alpha is the "
                               "covered fraction of the pixel")


def _refuse_lit(scene: Scene, cam: BlenderCamera) -> None:
    """Cycles lights what GL lights only where (a) one draw is seen (a ray tracer casts
    shadows between draws, the course's local model none), convex or planar (it can shadow
    itself only near its terminator); (b) no facet faces away from a light that one of its
    vertex normals faces (there the shadow ray starts into the surface); (c) one-sided
    lighting shows no face from behind (GL lights it with n, Cycles turns the shading
    normal towards the viewer); (d) two-sided lighting uses one material both sides."""
    if len(scene.draws) > 1:
        raise NotSupported("several lit draws: Cycles casts shadows between them; the "
                           "course's local lighting has no shadows")
    if not convex(scene, 0):
        raise NotSupported("a lit surface that is neither planar nor convex can shadow "
                           "itself in Cycles; the course's local lighting has no shadows")
    sub = resolve_draw(scene, 0)
    tri = sub.positions[sub.faces]
    ng = face_normals(tri)
    sides = (1.0, -1.0) if scene.shading.two_sided else (1.0,)
    for (i, light), side in itertools.product(enumerate(scene.lights), sides):
        to_light = np.broadcast_to(
            -np.asarray(light.direction, float)[None, :] if light.type == "directional"
            else np.asarray(light.position, float)[None, None, :] - tri, tri.shape)
        n_dot = side * np.einsum("fvk,fvk->fv", sub.normals[sub.faces], to_light)
        g_dot = side * np.einsum("fk,fvk->fv", ng, to_light)
        if np.any(np.any(n_dot > 0, axis=1) & np.any(g_dot <= 0, axis=1)):
            raise NotSupported(f"light {i}: a facet faces away from it while its vertex "
                               "normals face it; Cycles' shadow ray from the facet starts "
                               "into the surface, the course's model lights it")
    eye = scene.eye if cam.kind == "perspective" else None
    seen_from_behind = np.any(faces_towards(sub, eye, scene.viewer_direction) != sub.faces)
    draw = scene.draws[0]
    if not scene.shading.two_sided and seen_from_behind:
        raise NotSupported("one-sided lighting of a face seen from behind: GL lights it with "
                           "n and the front material, Cycles turns the shading normal "
                           "towards the viewer (use two_sided = true)")
    if scene.shading.two_sided and draw.back != draw.material:
        raise NotSupported("two-sided lighting with a back material other than the front: "
                           "one Diffuse BSDF shades both sides")
