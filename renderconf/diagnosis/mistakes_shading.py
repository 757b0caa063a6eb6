"""Known mistakes of fragment shading: the course's Phong model and Blinn-Phong, GL's
fixed-function equation, Lambert, the lights (attenuation, spotlights, directions), the
frequency of lighting and HDR handling (docs/diagnosis.md).

Course: "Let there be Light"; OpenGL 2.1 §2.14.1."""

from __future__ import annotations

import numpy as np

from renderconf.diagnosis.case_edits import explicit, map_lights, map_meshes, with_shading
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import Case, Light, Mesh
from renderconf.reference_impl import shade

Array = np.ndarray
SHADE = "renderconf.reference_impl.shade"

LIGHT = "Course: \"Let there be Light\""
PHONG = f"{LIGHT} — Phong model ((rᵀv)^s); Blinn (1977) uses the half vector (nᵀh)^s."
ATTENUATION = (f"{LIGHT} — Point lights (I/(k_c + k_ℓ·d + k_q·d²)). Spec: GL 2.1 §2.14.1.")
SPOT = (f"{LIGHT} — Spotlights (GL_SPOT_CUTOFF, GL_SPOT_EXPONENT). Spec: GL 2.1 §2.14.1.")
FREQUENCY = f"{LIGHT} — Per-vertex vs per-fragment lighting."
HDR = f"{LIGHT} — HDR correction."



# --- case transforms -----------------------------------------------------------------------

def blinn_for_phong(case: Case) -> Case:
    return with_shading(case, model="blinn-phong") if case.shading.model == "phong" else case


def phong_for_blinn(case: Case) -> Case:
    return with_shading(case, model="phong") if case.shading.model == "blinn-phong" else case


def _no_ambient(light: Light) -> Light:
    return light.model_copy(update={"ambient": (0.0, 0.0, 0.0)})


def no_ambient(case: Case) -> Case:
    return map_lights(with_shading(case, scene_ambient=(0.0, 0.0, 0.0, 1.0)), _no_ambient)


def _inward(mesh: Mesh) -> Mesh:
    mesh = explicit(mesh)
    if mesh.normals is None:
        return mesh
    return mesh.model_copy(update={"normals": [(-x, -y, -z) for x, y, z in mesh.normals]})


def inward_normals(case: Case) -> Case:
    return map_meshes(case, _inward)


def _attenuation(light: Light, k: tuple[float, float, float]) -> Light:
    if light.type == "directional":
        return light
    return light.model_copy(update={"attenuation": k})


def _kl_kq_swapped(light: Light) -> Light:
    k_c, k_l, k_q = light.attenuation
    return _attenuation(light, (k_c, k_q, k_l))


def _kc_kq_swapped(light: Light) -> Light:
    k_c, k_l, k_q = light.attenuation
    return _attenuation(light, (k_q, k_l, k_c))


def _unattenuated(light: Light) -> Light:
    return _attenuation(light, (1.0, 0.0, 0.0))


def kl_kq_swapped(case: Case) -> Case:
    return map_lights(case, _kl_kq_swapped)


def kc_kq_swapped(case: Case) -> Case:
    return map_lights(case, _kc_kq_swapped)


def unattenuated(case: Case) -> Case:
    return map_lights(case, _unattenuated)


def _even_spot(light: Light) -> Light:
    return light.model_copy(update={"spot_exponent": 0.0})


def even_spot(case: Case) -> Case:
    return map_lights(case, _even_spot)


def _cutoff_halved(light: Light) -> Light:
    if light.type != "spot" or light.spot_model != "gl":
        return light
    return light.model_copy(update={"spot_cutoff_deg": light.spot_cutoff_deg / 2.0})


def cutoff_halved(case: Case) -> Case:
    return map_lights(case, _cutoff_halved)


def _direction_negated(light: Light) -> Light:
    if light.type != "directional" or light.direction is None:
        return light
    x, y, z = light.direction
    return light.model_copy(update={"direction": (-x, -y, -z)})


def direction_negated(case: Case) -> Case:
    return map_lights(case, _direction_negated)


def per_fragment(case: Case) -> Case:
    return with_shading(case, frequency="per-fragment")


def per_vertex(case: Case) -> Case:
    return with_shading(case, frequency="per-vertex")


def unclamped(case: Case) -> Case:
    return with_shading(case, hdr="none") if case.shading.hdr == "clamp" else case


def clamped_not_normalised(case: Case) -> Case:
    return with_shading(case, hdr="clamp") if case.shading.hdr == "max-normalize" else case


def infinite_viewer(case: Case) -> Case:
    return with_shading(case, viewer="infinite")


def _lambert_pi(light: Light) -> Light:
    return light.model_copy(update={"diffuse": tuple(np.pi * c for c in light.diffuse)})


def lambert_without_pi(case: Case) -> Case:
    return map_lights(case, _lambert_pi) if case.shading.model == "lambert" else case


# --- replaced reference functions ----------------------------------------------------------

def _power(x: Array, s: float) -> Array:
    """``x^s`` as C's pow: defined for a negative x only with an integer s (else NaN, taken
    here as 0, what an 8-bit buffer makes of it)."""
    if float(s).is_integer():
        return np.power(x, s)
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(np.power(x, s), nan=0.0)


def specular_phong_unclamped(n: Array, l: Array, v: Array, shininess: float) -> Array:
    """Phong's highlight without the clamp: ``(rᵀv)^s``, a negative cosine raised too."""
    return _power(shade.dot(shade.reflect(l, n), v), shininess)


def specular_blinn_unclamped(n: Array, h: Array, shininess: float) -> Array:
    """Blinn's highlight without the clamp: ``(nᵀh)^s``."""
    return _power(shade.dot(n, h), shininess)


def specular_gl_unswitched(n: Array, l: Array, h: Array, shininess: float) -> Array:
    """GL's highlight without the ``f = (nᵀl > 0)`` switch."""
    return shade.specular_blinn(n, h, shininess)


def diffuse_unclamped(n: Array, l: Array) -> Array:
    """Lambert's cosine without the clamp: ``nᵀl``, negative behind the surface."""
    return shade.dot(n, l)


def spot_gl_radians(cos_angle: Array, cutoff_deg: float, exponent: float) -> Array:
    """GL's spot factor with the cut-off's cosine taken of the degrees as radians."""
    inside = cos_angle >= np.cos(cutoff_deg)
    return np.where(inside, np.maximum(cos_angle, 0.0) ** exponent, 0.0)


def never_normalised(case: Case) -> Case:
    """The normal used as it arrives — after the normal matrix scaled, after interpolation
    shorter than 1 between vertices whose normals differ: GL_NORMALIZE off."""
    return with_shading(case, normalize=False)


def always_normalised(case: Case) -> Case:
    """GL_NORMALIZE off ignored: the normals renormalized all the same."""
    return case if case.shading.normalize else with_shading(case, normalize=True)


def _front_material_only(mesh: Mesh) -> Mesh:
    return mesh.model_copy(update={"back_material": None})


def two_sided_ignored(case: Case) -> Case:
    """GL_LIGHT_MODEL_TWO_SIDE ignored: every polygon lit with n and the front material."""
    if not case.shading.two_sided:
        return case
    return map_meshes(with_shading(case, two_sided=False), _front_material_only)


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="blinn-for-phong", stage="shading",
        title="Uses Blinn's (nᵀh)^s where the course's Phong (rᵀv)^s is asked",
        looks_like="Highlights are wider and placed slightly differently than Phong's with "
                   "the same shininess; diffuse and ambient are right.",
        fix="For Phong reflect l about n, r = 2(nᵀl)n − l, and raise (rᵀv)₊ to the "
            "shininess; the half vector belongs to Blinn-Phong and GL.",
        reads=PHONG, transform=blinn_for_phong, needs=frozenset({"phong"})),
    Mistake(
        id="phong-for-blinn", stage="shading",
        title="Uses Phong's (rᵀv)^s where Blinn-Phong (nᵀh)^s is asked",
        looks_like="Blinn-Phong highlights are too small and tight; diffuse and ambient are "
                   "right.",
        fix="For Blinn-Phong use the half vector h = normalize(l + v) and (nᵀh)₊^s.",
        reads=PHONG, transform=phong_for_blinn, needs=frozenset({"blinn-phong"})),
    Mistake(
        id="missing-ambient", stage="shading",
        title="Drops the ambient terms (scene ambient and each light's ambient)",
        looks_like="Surfaces facing away from every light are black instead of dimly lit.",
        fix="Add a_cs·A and each light's I_A·A (GL also adds the emission).",
        reads=f"{LIGHT} — Ambient light (I_A·A + I_D·D·lᵀn). Spec: GL 2.1 §2.14.1.",
        transform=no_ambient),
    Mistake(
        id="flipped-normals", stage="shading",
        title="Lights with inward normals (every normal negated)",
        looks_like="Lit sides are dark and dark sides lit; highlights are missing.",
        fix="Use the normals as given, pointing out of the surface; do not negate them for "
            "the winding.",
        reads=f"{LIGHT} — Lambertian reflection (I·D·lᵀn).", transform=inward_normals),
    Mistake(
        id="light-direction-negated", stage="shading",
        title="Uses a directional light's direction as the vector towards the light",
        looks_like="Directional lights light the far side: surfaces facing the light are "
                   "dark, those facing away lit.",
        fix="A light's direction is where its light travels; the vector towards it is "
            "l = −normalize(direction).",
        reads=f"{LIGHT} — Directional lights (GL_POSITION with w = 0). Spec: GL 2.1 §2.14.1.",
        transform=direction_negated, needs=frozenset({"directional-light"})),
    Mistake(
        id="diffuse-not-clamped", stage="shading",
        title="Uses nᵀl without clamping it at 0 (negative light behind the surface)",
        looks_like="Parts facing away from a light are darker than the ambient alone, and "
                   "other lights on them are cancelled.",
        fix="The diffuse term is max(0, nᵀl).",
        reads=f"{LIGHT} — Lambertian reflection (clamp(dot(n, l), 0, 1)).",
        patches=((SHADE, "diffuse_term", diffuse_unclamped),)),
    Mistake(
        id="specular-not-clamped", stage="shading",
        title="Raises the highlight's cosine to the power without clamping it at 0",
        looks_like="With an even shininess a second highlight appears where r points away "
                   "from the viewer; with an odd one the surface darkens there.",
        fix="Clamp before the power: pow(max(dot(r, v), 0), s) (and max(nᵀh, 0) for Blinn).",
        reads=PHONG,
        patches=((SHADE, "specular_phong", specular_phong_unclamped),
                 (SHADE, "specular_blinn", specular_blinn_unclamped))),
    Mistake(
        id="gl-specular-behind-surface", stage="shading",
        title="Gives a GL highlight for lights behind the surface (no nᵀl > 0 switch)",
        looks_like="Fixed-function lighting shows highlights on surfaces the light cannot "
                   "reach.",
        fix="GL multiplies the specular term by f = 1 only where nᵀl > 0, else 0.",
        reads=f"{LIGHT} — the old-school way (GL_SPECULAR, GL_SHININESS). Spec: GL 2.1 "
              "§2.14.1 (f_i).",
        patches=((SHADE, "specular_gl", specular_gl_unswitched),),
        needs=frozenset({"gl-fixed-function"})),
    Mistake(
        id="normals-not-normalised", stage="shading",
        title="Lights with the interpolated normal without normalising it again",
        looks_like="Curved surfaces are slightly too dark between vertices (a faint facet "
                   "pattern) and scaled objects too bright or dark; flat quads look right.",
        fix="Normalise the normal in the fragment shader, after interpolation (and after "
            "the normal matrix): interpolated unit vectors are shorter than 1.",
        reads=f"{LIGHT} — Phong model (normal = normalize(gl_NormalMatrix · gl_Normal)).",
        transform=never_normalised),
    Mistake(
        id="normalize-off-ignored", stage="shading",
        title="Normalises the normals where the case turns GL_NORMALIZE off",
        looks_like="Only cases with unnormalised normals are wrong: normals given longer or "
                   "shorter than 1, or scaled by the model matrix, light as if unit.",
        fix="Without GL_NORMALIZE use the normal as the normal matrix leaves it: a normal "
            "of length ½ halves nᵀl.",
        reads="Spec: GL 2.1 §2.11.3 (GL_NORMALIZE), §2.14.1.",
        transform=always_normalised, needs=frozenset({"unnormalized-normals"})),
    Mistake(
        id="two-sided-lighting-ignored", stage="shading",
        title="Lights back faces with n and the front material under two-sided lighting",
        looks_like="Polygons seen from behind are lit as their front would be: dark where "
                   "the light is on the viewer's side, lit where it is behind, in the front "
                   "material's colours.",
        fix="With GL_LIGHT_MODEL_TWO_SIDE a back-facing polygon (window-space area and "
            "front face, as for culling) is lit with −n and the back material.",
        reads="Spec: GL 2.1 §2.14.1 (two-sided lighting, colour selection).",
        transform=two_sided_ignored, needs=frozenset({"two-sided-lighting"})),
    Mistake(
        id="kl-kq-swapped", stage="shading",
        title="Swaps the linear and quadratic attenuation terms",
        looks_like="Point lights fall off with distance at the wrong rate: 1/(k_c + k_q·d + "
                   "k_l·d²).",
        fix="att = 1/(k_c + k_l·d + k_q·d²): k_l multiplies d, k_q multiplies d².",
        reads=ATTENUATION, transform=kl_kq_swapped, needs=frozenset({"point-light"})),
    Mistake(
        id="attenuation-terms-reversed", stage="shading",
        title="Reverses the attenuation terms (k_c multiplies d², k_q is the constant)",
        looks_like="Point lights are far too bright or too dim: the default (1, 0, 0) "
                   "becomes an inverse-square falloff and inverse square becomes none.",
        fix="att = 1/(k_c + k_l·d + k_q·d²), in that order.",
        reads=ATTENUATION, transform=kc_kq_swapped, needs=frozenset({"point-light"})),
    Mistake(
        id="attenuation-ignored", stage="shading",
        title="Does not attenuate point and spot lights with distance",
        looks_like="Point lights are as bright far away as near; inverse-square scenes are "
                   "washed out.",
        fix="Multiply each point or spot light's diffuse and specular terms by "
            "1/(k_c + k_l·d + k_q·d²).",
        reads=ATTENUATION, transform=unattenuated, needs=frozenset({"point-light"})),
    Mistake(
        id="spot-exponent-ignored", stage="shading",
        title="Lights the whole GL spot cone evenly (GL_SPOT_EXPONENT taken as 0)",
        looks_like="A spotlight's disc has a hard edge and no falloff towards it.",
        fix="Inside the cone the spot factor is max(0, cos θ)^GL_SPOT_EXPONENT.",
        reads=SPOT, transform=even_spot, needs=frozenset({"spot-light-gl"})),
    Mistake(
        id="spot-cutoff-full-angle", stage="shading",
        title="Takes GL_SPOT_CUTOFF as the full cone angle (half the real half-angle)",
        looks_like="Spotlight discs are too small.",
        fix="GL_SPOT_CUTOFF is the angle between the axis and the cone's edge.",
        reads=SPOT, transform=cutoff_halved, needs=frozenset({"spot-light-gl"})),
    Mistake(
        id="spot-cutoff-radians", stage="shading",
        title="Takes the cosine of GL_SPOT_CUTOFF's degrees as if they were radians",
        looks_like="Spotlight discs have the wrong size (a 30° cut-off lights a cone of "
                   "about 81°).",
        fix="GL_SPOT_CUTOFF is in degrees: compare cos θ with cos(radians(cutoff)).",
        reads=SPOT, patches=((SHADE, "spot_gl", spot_gl_radians),),
        needs=frozenset({"spot-light-gl"})),
    Mistake(
        id="per-fragment-for-per-vertex", stage="shading",
        title="Lights every fragment where per-vertex (Gouraud) lighting is asked",
        looks_like="Gouraud cases show smooth, round highlights where the vertex colours "
                   "should be interpolated (faceted, highlights missed between vertices).",
        fix="With per-vertex lighting compute the colour at the vertices and interpolate "
            "the colours.",
        reads=FREQUENCY, transform=per_fragment, needs=frozenset({"per-vertex-lighting"})),
    Mistake(
        id="per-vertex-for-per-fragment", stage="shading",
        title="Lights the vertices and interpolates colours where per-fragment is asked",
        looks_like="Highlights are faceted, blurred or missing between vertices on coarse "
                   "meshes.",
        fix="Interpolate normals and positions and evaluate the lighting per fragment.",
        reads=FREQUENCY, transform=per_vertex, needs=frozenset({"per-fragment-lighting"})),
    Mistake(
        id="local-viewer-ignored", stage="shading",
        title="Uses an infinite viewer where a local viewer is asked",
        looks_like="Highlights are in the wrong place under a perspective camera: v is the "
                   "same everywhere instead of pointing to the eye.",
        fix="With a local viewer v = normalize(eye − p) per point "
            "(GL_LIGHT_MODEL_LOCAL_VIEWER).",
        reads=f"{LIGHT} — Phong model (local viewer). Spec: GL 2.1 §2.14.1.",
        transform=infinite_viewer),
    Mistake(
        id="no-hdr-clamp", stage="shading",
        title="Keeps lit values above 1 where the case asks to clamp them",
        looks_like="Over-exposed areas hold values above 1 in float output (and blend or "
                   "encode wrongly).",
        fix="Clamp the lit colour to [0, 1] (GL's colour clamp) before it is stored.",
        reads=HDR, transform=unclamped),
    Mistake(
        id="hdr-normalize-ignored", stage="shading",
        title="Clamps where HDR max-normalize (the course's aperture correction) is asked",
        looks_like="Bright scenes are burnt out to white instead of scaled down evenly.",
        fix="Divide RGB by the largest value the scene's lighting can reach, then clamp.",
        reads=HDR, transform=clamped_not_normalised, needs=frozenset({"hdr-max-normalize"})),
    Mistake(
        id="lambert-without-pi", stage="shading",
        title="Uses the BRDF D instead of D/π in physically based Lambert (π times too bright)",
        looks_like="Physically based diffuse scenes are about three times too bright.",
        fix="The Lambertian BRDF is albedo/π.",
        reads=f"{LIGHT} — Lambertian reflection; the Lambertian BRDF is albedo/π.",
        transform=lambert_without_pi, needs=frozenset({"lambert"})),
)
