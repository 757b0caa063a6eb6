"""The materials as BSDFs: ``lambert`` → Mitsuba's ``diffuse`` with reflectance D;
``phong`` and ``blinn-phong`` → ``course_phong``, the course's model as a Python BSDF
(``mi.BSDF`` subclass registered with ``mi.register_bsdf``).

``course_phong`` is un-normalised: under a delta light of spectrum I, ``eval`` (which
includes the cosine towards the light) times I gives ``I·D·(lᵀn)₊ + I·S·(rᵀv)₊^s``
(Blinn: ``(nᵀh)₊^s``) — the course's equation, with no 1/π and no energy normalisation.
Like the course's shader, the highlight is not switched off when lᵀn ≤ 0.
"""

from __future__ import annotations

from typing import Any

from renderconf.adapters.mitsuba.support import rgb
from renderconf.model.case import Shading
from renderconf.model.scene import COLOR_MATERIAL_TRACKS, Draw

#: The plugin name ``course_phong`` is registered under.
COURSE_PHONG = "course_phong"


#: the mesh attribute holding the (linear sRGB) vertex colours (geometry.make_mesh)
VERTEX_COLOR = {"type": "mesh_attribute", "name": "vertex_color"}


def bsdf_dict(model: str, material: Any, tracked: tuple[str, ...] = ()) -> dict[str, Any]:
    """The plugin dictionary of a material under the shading ``model``; the colours named
    in ``tracked`` (glColorMaterial, GL 2.1 §2.14.3) are the interpolated vertex colour
    instead: Mitsuba's ``mesh_attribute`` texture for ``diffuse``, and the vertex-colour
    flags of ``course_phong``."""
    D = rgb(material.diffuse).tolist()
    if model == "lambert":
        reflectance = VERTEX_COLOR if "diffuse" in tracked else {"type": "rgb", "value": D}
        return {"type": "diffuse", "reflectance": reflectance}
    return {"type": COURSE_PHONG, "diffuse_rgb": D,
            "specular_rgb": rgb(material.specular).tolist(),
            "shininess": float(material.shininess), "blinn": model == "blinn-phong",
            "diffuse_from_vertex": "diffuse" in tracked,
            "specular_from_vertex": "specular" in tracked}


def draw_bsdf_dict(shading: Shading, draw: Draw) -> dict[str, Any]:
    """The BSDF of a draw: its material's (:func:`bsdf_dict`), or under two-sided lighting
    Mitsuba's ``twosided`` of the front and the back material. ``twosided`` takes its two
    nested BSDFs in order (front, then back) and, seen from behind the shading normal,
    evaluates the second with the frame flipped: lit with −n, as GL 2.1 §2.14.1 lights a
    back face."""
    tracked = COLOR_MATERIAL_TRACKS[shading.color_material]
    front = bsdf_dict(shading.model, draw.material, tracked)
    if not shading.two_sided:
        return front
    return {"type": "twosided", "front": front,
            "back": bsdf_dict(shading.model, draw.back, tracked)}


def course_phong_value(mi: Any, dr: Any, bsdf: Any, si: Any, wo: Any,
                       active: Any = True) -> Any:
    """``D·(cos θ_o)₊ + S·(cos θ_s)₊^s`` in the shading frame (n = +z), ``si.wi`` = v and
    ``wo`` = l: Phong's cos θ_s = rᵀv with r = 2(nᵀl)n − l = (−l_x, −l_y, l_z), Blinn's
    nᵀh with h = normalize(l + v); s = 0 gives 1. D and S are the vertex colour where the
    material tracks it (:func:`bsdf_dict`)."""
    wi = si.wi
    cos_o = dr.maximum(mi.Frame3f.cos_theta(wo), 0.0)
    if bsdf.blinn:
        cos_s = mi.Frame3f.cos_theta(dr.normalize(wo + wi))
    else:
        cos_s = dr.dot(mi.Vector3f(-wo.x, -wo.y, wo.z), wi)
    cos_s = dr.maximum(cos_s, 0.0)
    spec = 1.0 if bsdf.shininess == 0 else dr.power(cos_s, bsdf.shininess)
    return _colour(bsdf, "diffuse", si, active) * cos_o \
        + _colour(bsdf, "specular", si, active) * spec


def _colour(bsdf: Any, name: str, si: Any, active: Any) -> Any:
    """The material colour ``name`` of ``course_phong`` at ``si``: its constant, or the
    interpolated vertex colour when the material tracks it."""
    if getattr(bsdf, f"{name}_from_vertex"):
        return si.shape.eval_attribute_3("vertex_color", si, active)
    return getattr(bsdf, name)


def register_course_phong(mi: Any, dr: Any) -> None:
    """Register ``course_phong`` with the loaded variant. It samples cosine-weighted
    directions (for the path integrator); its diffuse reflectance is D (for the constant
    environment of exact mode)."""

    class CoursePhong(mi.BSDF):
        def __init__(self, props: Any) -> None:
            mi.BSDF.__init__(self, props)
            self.diffuse = mi.Color3f(props.get("diffuse_rgb", [0.0, 0.0, 0.0]))
            self.specular = mi.Color3f(props.get("specular_rgb", [0.0, 0.0, 0.0]))
            self.shininess = float(props.get("shininess", 0.0))
            self.blinn = bool(props.get("blinn", False))
            self.diffuse_from_vertex = bool(props.get("diffuse_from_vertex", False))
            self.specular_from_vertex = bool(props.get("specular_from_vertex", False))
            self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection \
                | mi.BSDFFlags.FrontSide
            self.m_components = [mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide,
                                 mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide]

        def eval(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return dr.select(active, course_phong_value(mi, dr, self, si, wo, active), 0.0)

        def pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return dr.select(active, mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx: Any, si: Any, sample1: Any, sample2: Any,
                   active: Any = True) -> Any:
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = mi.warp.square_to_cosine_hemisphere(sample2)
            bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            bs.sampled_component = mi.UInt32(0)
            ok = active & (bs.pdf > 0)
            weight = course_phong_value(mi, dr, self, si, bs.wo, active) \
                / dr.select(ok, bs.pdf, 1.0)
            return bs, dr.select(ok, weight, 0.0)

        def eval_diffuse_reflectance(self, si: Any, active: Any = True) -> Any:
            return _colour(self, "diffuse", si, active)

        def traverse(self, callback: Any) -> None:
            pass

        def parameters_changed(self, keys: Any) -> None:
            pass

        def to_string(self) -> str:
            return f"CoursePhong[blinn={self.blinn}, shininess={self.shininess}]"

    mi.register_bsdf(COURSE_PHONG, lambda props: CoursePhong(props))
