"""Capabilities: what a case needs from a renderer, and what a renderer can express.

A case's needs are *derived from its content* (:func:`requirements`) — a case that blends
additively needs ``additive-blend`` whether or not its author wrote it down — and united
with the names its ``requires`` lists (for needs the content cannot show, such as reading
back depth). A target declares the names it supports in :class:`Capabilities`; a case
that needs a name the target lacks is ``not-supported`` there, with the reason, and is
never approximated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from renderconf.model.case import (
    Case,
    ClipCamera,
    MatricesCamera,
    Mesh,
    OrthographicCamera,
    Output,
)
from renderconf.model.features import FEATURES
from renderconf.model.precision import GL, Precision
from renderconf.model.profiles import JudgedProfile

__all__ = ["CHECK_FEATURES", "FEATURES", "Capabilities", "content_requirements",
           "requirements"]

#: Case checks that need a feature of the target (check → feature): reading back depth.
#: A target without the feature still runs a case that checks something else too, judged
#: without that check (docs/design.md §4.2).
CHECK_FEATURES: dict[str, str] = {"depth": "depth-readback"}
#: Why a check is not made on a target that lacks its feature (feature → words).
UNCHECKED_REASONS: dict[str, str] = {
    "depth-readback": "the target does not read back depth"}

def requirements(case: Case) -> set[str]:
    """The capabilities the case's content needs, plus those its ``requires`` names."""
    return content_requirements(case) | set(case.case.requires)


def content_requirements(case: Case) -> set[str]:
    """The capabilities the case's content and checks need, without its ``requires``: its
    output, camera, shading, draw calls and state, ``depth-readback`` for a ``depth``
    check, and ``alpha-output`` where the output's alpha can differ from 1."""
    need: set[str] = set()
    out = case.output
    need.add("float-output" if out.format == "float32" else "unorm8-output")
    if out.encoding == "srgb":
        need.add("srgb-encoding")
    elif out.encoding == "gamma":
        need.add("gamma-encoding")
    cam = case.camera
    if isinstance(cam, ClipCamera):
        need.add("clip-space-input")
    elif isinstance(cam, MatricesCamera):
        need.add("explicit-matrices")
    elif isinstance(cam, OrthographicCamera):
        need.add("orthographic-camera")
    else:
        need.add("perspective-camera")
    sh = case.shading
    need.add(sh.model)
    if sh.model != "unlit":
        need.add(f"{sh.frequency}-lighting")
    if sh.interpolation != "smooth":
        need.add(f"{sh.interpolation}-interpolation")
    if sh.hdr == "max-normalize":
        need.add("hdr-max-normalize")
    if sh.color_material != "none" and sh.model != "unlit":
        need.add("color-material")
    if sh.model != "unlit":
        if sh.two_sided:
            need.add("two-sided-lighting")
            # the winding then also chooses the side lit (GL 2.1 §2.14.1), culling or not
            if any(m.state.front_face == "cw" for m in case.mesh):
                need.add("front-face-cw")
        if not sh.normalize:
            need.add("unnormalized-normals")
        if len(case.light) > 1:
            need.add("multiple-lights")
        for light in case.light:
            if light.type == "directional":
                need.add("directional-light")
                continue
            need.add("point-light" if light.type == "point" else f"spot-light-{light.spot_model}")
            if tuple(light.attenuation) != (0.0, 0.0, 1.0):
                need.add("attenuation-klq")
    for mesh in case.mesh:
        need |= _mesh_needs(mesh, out)
    if "depth" in case.case.checks:
        need.add("depth-readback")
    if _alpha_matters(case):
        need.add("alpha-output")
    return need


def _mesh_needs(mesh: Mesh, out: Output) -> set[str]:
    """What one draw call needs: its primitive and the fixed-function state it sets."""
    need: set[str] = set()
    st = mesh.state
    if mesh.color_space == "cie-xyz":
        need.add("xyz-colors")
    if mesh.primitive == "lines":
        need.add("lines")
        if round(st.line_width) > 1:
            need.add("wide-lines")
    elif mesh.primitive == "points":
        need.add("points")
    if st.cull != "none":
        need.add("cull-face")
    if st.front_face == "cw" and st.cull != "none":
        need.add("front-face-cw")
    if st.depth.test:
        need.add("depth-test")
        if st.depth.func != "less":
            need.add("depth-functions")
        if not st.depth.write:
            need.add("depth-write-mask")
    if st.stencil.test:
        need.add("stencil")
    if not all(st.color_mask):
        need.add("color-mask")
    if st.viewport is not None and tuple(st.viewport) != (0, 0, out.width, out.height):
        need.add("viewport-offset")
    if tuple(st.depth_range) != (0.0, 1.0):
        need.add("depth-range")
    b = st.blend
    if b.enabled:
        factors = {b.src, b.dst, b.src_alpha or b.src, b.dst_alpha or b.dst}
        if factors <= {"one", "zero"}:
            need.add("additive-blend")
        else:
            need.add("alpha-blend")
        if {b.equation, b.equation_alpha or b.equation} != {"add"}:
            need.add("blend-equations")
        if b.space == "encoded" and out.encoding != "linear":
            need.add("blend-encoded-space")
    return need


def _alpha_matters(case: Case) -> bool:
    """Whether the output's alpha can differ from 1: blending, a clear alpha other than 1,
    a vertex colour or (lit) a material colour with alpha other than 1."""
    if case.output.clear_color[3] != 1.0:
        return True
    lit = case.shading.model != "unlit"
    for mesh in case.mesh:
        if mesh.state.blend.enabled:
            return True
        if any(len(c) == 4 and c[3] != 1.0 for c in mesh.colors or ()):
            return True
    if lit:
        for material in case.materials.values():
            if any(c[3] != 1.0 for c in (material.ambient, material.diffuse,
                                          material.specular, material.emission)):
                return True
    return False


@dataclass(frozen=True)
class Capabilities:
    """What a target can express and how precisely it rasterizes.

    ``features`` — the :data:`FEATURES` it supports; ``reasons`` — for features it lacks,
    why (shown in ``not-supported`` verdicts); ``precision`` (its subpixel bits and tie
    rule, :class:`~renderconf.model.precision.Precision`) decides the reference's coverage
    classes;
    ``output`` is the precision of its colour readback; ``stochastic`` says its frames carry
    Monte-Carlo noise (shown by ``doctor``; ``mitsuba-path`` returns independent renders
    with its frames and is judged ``statistical``ly, :mod:`renderconf.judge.statistical`);
    ``judged_as`` overrides every case's tolerance profile.
    """

    features: frozenset[str]
    precision: Precision = GL
    output: str = "float32"
    stochastic: bool = False
    reasons: dict[str, str] = field(default_factory=dict)
    #: a tolerance profile every case is judged with on this target, whatever the case
    #: says (``perceptual`` for a renderer whose model differs from the reference's on
    #: purpose, such as pyrender's own PBR shading; ``statistical`` for a stochastic one
    #: whose frames carry independent renders); None: the case's own profile
    judged_as: JudgedProfile | None = None
    #: its verdicts inform but do not gate a run (exit status, pytest outcome)
    informative: bool = False
    #: features the adapter carries out itself in Python on the renderer's output (the
    #: shared output stage, adapters/output.py: compositing, HDR, encoding, quantisation)
    #: rather than the renderer: a case that needs one judges the adapter there, not the
    #: renderer, and is not counted as the target's own conformance
    emulated: frozenset[str] = frozenset()

    def unchecked(self, case: Case) -> dict[str, str]:
        """The case's checks this target cannot make, each with why (check → reason):
        those of :data:`CHECK_FEATURES` whose feature it lacks, as long as the case checks
        something else too. A case whose every check is one the target cannot make is not
        skipped but not-supported (:meth:`missing`)."""
        lacking = {check: CHECK_FEATURES[check] for check in case.case.checks
                   if check in CHECK_FEATURES and CHECK_FEATURES[check] not in self.features}
        if len(lacking) == len(case.case.checks):
            return {}
        return {check: UNCHECKED_REASONS[feature] for check, feature in lacking.items()}

    def checks_made(self, case: Case) -> tuple[str, ...]:
        """The case's ``checks`` this target is judged on: all but :meth:`unchecked`."""
        skipped = self.unchecked(case)
        return tuple(c for c in case.case.checks if c not in skipped)

    def missing(self, case: Case) -> list[str]:
        """The case's requirements this target lacks, sorted; the feature of a check it
        cannot make (:meth:`unchecked`) is not among them: the case runs without it."""
        skipped = {CHECK_FEATURES[c] for c in self.unchecked(case)}
        return sorted(requirements(case) - self.features - skipped)

    def emulated_for(self, case: Case) -> list[str]:
        """The case's requirements this target's adapter emulates (:attr:`emulated`),
        sorted."""
        return sorted(requirements(case) & self.emulated)

    def why_not(self, case: Case) -> str | None:
        """A sentence saying why the case is not supported here, or None."""
        missing = self.missing(case)
        if not missing:
            return None
        parts = [f"{m} ({self.reasons[m]})" if m in self.reasons else m for m in missing]
        return "needs " + ", ".join(parts)
