"""Known-bad renderers: the reference with one classic mistake each (suite sensitivity).

Every mutant is a target like :class:`~renderconf.adapters.reference.ReferenceAdapter`
(same protocol, same capabilities) that belongs to one pipeline ``stage`` and makes one
mistake, said in its ``description``. Each is built from the unchanged reference by the
most honest means available, in this order of preference:

1. a **transformed case** rendered by the reference (``transform_case``): the mistake is
   the renderer reading one setting of the case wrongly — swapping k_l and k_q, ignoring
   the spot exponent, drawing ``blinn-phong`` where ``phong`` was asked …;
2. the reference's own **settings** (``settings``): a different tie rule;
3. **post-processing** of the reference's frame (``postprocess``): an encoding applied
   twice, rows stored bottom-up …;
4. a reference function **patched** for the duration of one render (``patched``), restored
   in ``finally``: no near plane in the clipper, normals transformed by M, truncating
   8-bit conversion ….

The mutants live with the tests; the reference never knows about them. A run can use
one as a target: ``--target mutants:NoGamma`` with this folder on ``sys.path``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any, ClassVar

import numpy as np

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import (
    BlendState,
    Case,
    DepthState,
    Grid,
    Light,
    MatricesCamera,
    Mesh,
    PerspectiveCamera,
    State,
    StencilState,
    UVSphere,
)
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision
from renderconf.model.scene import camera_matrices, grid, uv_sphere
from renderconf.reference_impl import clip, color, raster, shade, transform
from renderconf.reference_impl.pipeline import render

Array = np.ndarray


# --------------------------------------------------------------------------------------
# The base: the reference, with hooks for one mistake
# --------------------------------------------------------------------------------------

class Mutant:
    """The reference pipeline as a target, with one mistake (override one hook)."""

    name: ClassVar[str] = "mutant"
    stage: ClassVar[str] = ""
    description: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = ReferenceAdapter.capabilities
    settings: ClassVar[Precision] = Precision()  # how the mistaken renderer rasterizes

    def available(self) -> tuple[bool, str]:
        return True, f"the reference with one mistake: {self.description}"

    def info(self) -> dict[str, str]:
        return {**ReferenceAdapter().info(), "renderer": f"mutant {self.name}",
                "mistake": self.description}

    def transform_case(self, case: Case) -> Case:
        """The case as the mistaken renderer understands it."""
        return case

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        """Reference functions replaced while this mutant renders."""
        yield

    def postprocess(self, case: Case, frame: Frame) -> Frame:
        """What the mistaken renderer does to a correct frame."""
        return frame

    def render(self, case: Case) -> Frame:
        with self.patched():
            ref = render(self.transform_case(case), self.settings).frame
        frame = Frame(color=ref.color, encoding=case.output.encoding, depth=ref.depth,
                      stencil=ref.stencil, meta={**ref.meta, "renderer": f"mutant {self.name}"})
        return self.postprocess(case, frame)

    def close(self) -> None:
        pass


@contextlib.contextmanager
def patch(module: Any, attr: str, value: Any) -> Iterator[None]:
    """``module.attr = value`` for the duration of the block, restored in ``finally``."""
    saved = getattr(module, attr)
    setattr(module, attr, value)
    try:
        yield
    finally:
        setattr(module, attr, saved)


# --------------------------------------------------------------------------------------
# Case transforms
# --------------------------------------------------------------------------------------

def map_states(case: Case, f: Callable[[State], State]) -> Case:
    """Every draw's state (and the case's ``[state]``) through ``f``."""
    return case.model_copy(update={
        "state": f(case.state),
        "mesh": [m.model_copy(update={"state": f(m.state)}) for m in case.mesh],
    })


def map_depth(case: Case, **update: Any) -> Case:
    return map_states(case, lambda s: s.model_copy(update={
        "depth": s.depth.model_copy(update=update)}))


def map_blend(case: Case, f: Callable[[BlendState], BlendState]) -> Case:
    return map_states(case, lambda s: s.model_copy(update={"blend": f(s.blend)}))


def map_lights(case: Case, f: Callable[[Light], Light]) -> Case:
    return case.model_copy(update={"light": [f(light) for light in case.light]})


def with_shading(case: Case, **update: Any) -> Case:
    return case.model_copy(update={"shading": case.shading.model_copy(update=update)})


def explicit(mesh: Mesh) -> Mesh:
    """A sphere or grid generator expanded into the positions, normals, colours and
    indices it makes (the same draw, spelled out), so that a mutant can edit them."""
    gen = mesh.generator
    if not isinstance(gen, UVSphere | Grid):
        return mesh
    positions, normals, indices = uv_sphere(gen) if isinstance(gen, UVSphere) else grid(gen)
    return mesh.model_copy(update={
        "generator": None,
        "positions": [tuple(p) for p in positions.tolist()],
        "normals": [tuple(n) for n in normals.tolist()],
        "colors": [tuple(gen.color)] * len(positions),
        "indices": indices.tolist(),
    })


def map_meshes(case: Case, f: Callable[[Mesh], Mesh]) -> Case:
    return case.model_copy(update={"mesh": [f(m) for m in case.mesh]})


def _tuple4(m: Array) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)


def _reencode(frame: Frame, case: Case, f: Callable[[Array], Array]) -> Frame:
    """The frame's RGB through ``f`` (alpha kept), quantised again for ``unorm8``."""
    c = np.asarray(frame.color, dtype=np.float64).copy()
    c[..., :3] = f(c[..., :3])
    if case.output.format == "unorm8":
        c = color.dequantize_unorm8(color.quantize_unorm8(c))
    frame.color = c.astype(np.float32)
    return frame


# --------------------------------------------------------------------------------------
# colour
# --------------------------------------------------------------------------------------

class NoGamma(Mutant):
    name = "no_gamma"
    stage = "color"
    description = "writes linear values where the output asks for an encoding (no gamma)"

    def transform_case(self, case: Case) -> Case:
        return case.model_copy(update={"output": case.output.model_copy(
            update={"encoding": "linear"})})


class DoubleGamma(Mutant):
    name = "double_gamma"
    stage = "color"
    description = "encodes twice (an sRGB framebuffer fed already-encoded shader output)"

    def postprocess(self, case: Case, frame: Frame) -> Frame:
        out = case.output
        return _reencode(frame, case, lambda rgb: color.encode(rgb, out.encoding, out.gamma))


class Gamma22ForSRGB(Mutant):
    name = "gamma_2_2_for_srgb"
    stage = "color"
    description = "encodes v^(1/2.2) where exact sRGB (IEC 61966-2-1) is asked"

    def transform_case(self, case: Case) -> Case:
        if case.output.encoding != "srgb":
            return case
        return case.model_copy(update={"output": case.output.model_copy(
            update={"encoding": "gamma", "gamma": 2.2})})


class TruncatingUnorm8(Mutant):
    name = "truncating_unorm8"
    stage = "color"
    description = "converts to 8 bits with floor(255·v) instead of round(255·v)"

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        def truncate(v: Array) -> Array:
            v = np.nan_to_num(np.asarray(v, dtype=np.float64), nan=0.0)
            return np.floor(255.0 * np.clip(v, 0.0, 1.0)).astype(np.uint8)

        with patch(color, "quantize_unorm8", truncate):
            yield


# --------------------------------------------------------------------------------------
# transform
# --------------------------------------------------------------------------------------

class YFlipped(Mutant):
    name = "y_flipped"
    stage = "transform"
    description = "returns the image bottom row first (window y-up rows never turned)"

    def postprocess(self, case: Case, frame: Frame) -> Frame:
        frame.color = frame.color[::-1].copy()
        if frame.depth is not None:
            frame.depth = frame.depth[::-1].copy()
        if frame.stencil is not None:
            frame.stencil = frame.stencil[::-1].copy()
        return frame


class DepthRangeIgnored(Mutant):
    name = "depth_range_ignored"
    stage = "transform"
    description = "maps NDC depth to [0, 1] whatever glDepthRange says"

    def transform_case(self, case: Case) -> Case:
        return map_states(case, lambda s: s.model_copy(update={"depth_range": (0.0, 1.0)}))


class ViewportOffsetIgnored(Mutant):
    name = "viewport_offset_ignored"
    stage = "transform"
    description = "uses the viewport's size but places it at (0, 0)"

    def transform_case(self, case: Case) -> Case:
        def f(s: State) -> State:
            if s.viewport is None:
                return s
            return s.model_copy(update={"viewport": (0, 0, s.viewport[2], s.viewport[3])})

        return map_states(case, f)


class AspectIgnored(Mutant):
    name = "aspect_ignored"
    stage = "transform"
    description = "builds the perspective projection with aspect 1 instead of W/H"

    def transform_case(self, case: Case) -> Case:
        cam = case.camera
        if not isinstance(cam, PerspectiveCamera) or cam.aspect is not None:
            return case
        return case.model_copy(update={"camera": cam.model_copy(update={"aspect": 1.0})})


class NormalsByModelMatrix(Mutant):
    name = "normals_by_model_matrix"
    stage = "transform"
    description = "transforms normals by M instead of (M⁻¹)ᵀ"

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        with patch(transform, "normal_matrix", lambda model: np.asarray(model)[:3, :3]):
            yield


class ReversedMatrixOrder(Mutant):
    name = "reversed_matrix_order"
    stage = "transform"
    description = "multiplies M·V·P instead of P·V·M"

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        with patch(transform, "model_view_projection",
                   lambda projection, view, model: model @ view @ projection):
            yield


# --------------------------------------------------------------------------------------
# culling
# --------------------------------------------------------------------------------------

class NoBackfaceCulling(Mutant):
    name = "no_backface_culling"
    stage = "culling"
    description = "never culls (cull none whatever the case asks)"

    def transform_case(self, case: Case) -> Case:
        return map_states(case, lambda s: s.model_copy(update={"cull": "none"}))


class FrontFaceIgnored(Mutant):
    name = "front_face_ignored"
    stage = "culling"
    description = "always takes counter-clockwise as front-facing (ignores glFrontFace)"

    def transform_case(self, case: Case) -> Case:
        return map_states(case, lambda s: s.model_copy(update={"front_face": "ccw"}))


# --------------------------------------------------------------------------------------
# clipping
# --------------------------------------------------------------------------------------

class NoNearClipping(Mutant):
    name = "no_near_clipping"
    stage = "clipping"
    description = "does not clip against the near plane (w > 0 still kept, so no division by 0)"

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        with patch(clip, "PLANES", tuple(p for p in clip.PLANES if p[0] != "near")):
            yield


# --------------------------------------------------------------------------------------
# rasterization
# --------------------------------------------------------------------------------------

class WrongTieRule(Mutant):
    name = "wrong_tie_rule"
    stage = "rasterization"
    description = "breaks ties on pixel centres right-top instead of GL's left-bottom"
    settings = Precision(tie_rule="right-top")


class HalfPixelOffset(Mutant):
    name = "half_pixel_offset"
    stage = "rasterization"
    description = "samples at pixel corners: every position moved by half a pixel in x and y"

    def transform_case(self, case: Case) -> Case:
        projection, view = camera_matrices(case)
        vp = case.mesh[0].state.viewport
        w, h = (vp[2], vp[3]) if vp is not None else (case.output.width, case.output.height)
        shift = np.identity(4)
        shift[0, 3], shift[1, 3] = 1.0 / w, 1.0 / h  # ½ pixel = 1/W in NDC; times w in clip
        camera = MatricesCamera(type="matrices", projection=_tuple4(shift @ projection),
                                view=_tuple4(view))
        return case.model_copy(update={"camera": camera})


class LinesOneRowOff(Mutant):
    name = "lines_one_row_off"
    stage = "rasterization"
    description = "draws every line one pixel off across its length (a row up, or a column right)"

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        original = raster.rasterize_lines

        def shifted(fixed: Array, width: int, height: int, line_width: float, bits: int
                    ) -> raster.LineFragments:
            minor = np.where(raster.line_x_major(fixed), 1, 0)
            moved = fixed.copy()
            moved[np.arange(len(fixed)), :, minor] += raster.fixed_scale(bits)
            return original(moved, width, height, line_width, bits)

        with patch(raster, "rasterize_lines", shifted):
            yield


class PointSizeIgnored(Mutant):
    name = "point_size_ignored"
    stage = "rasterization"
    description = "draws every point one pixel wide (ignores glPointSize)"

    def transform_case(self, case: Case) -> Case:
        return map_states(case, lambda s: s.model_copy(update={"point_size": 1.0}))


# --------------------------------------------------------------------------------------
# interpolation
# --------------------------------------------------------------------------------------

class AffineInterpolation(Mutant):
    name = "affine_interpolation"
    stage = "interpolation"
    description = "interpolates smooth varyings linearly in window space (no 1/w)"

    def transform_case(self, case: Case) -> Case:
        if case.shading.interpolation != "smooth":
            return case
        return with_shading(case, interpolation="noperspective")


class FlatFirstVertex(Mutant):
    name = "flat_first_vertex"
    stage = "interpolation"
    description = "flat shading takes the first vertex of a triangle, not the last (provoking)"

    def transform_case(self, case: Case) -> Case:
        if case.shading.interpolation != "flat":
            return case

        def rotate(mesh: Mesh) -> Mesh:
            if mesh.primitive != "triangles":
                return mesh
            mesh = explicit(mesh)
            if mesh.positions is None:  # random triangles: no flat case uses them
                return mesh
            tris = mesh.indices or [[3 * i, 3 * i + 1, 3 * i + 2]
                                    for i in range(len(mesh.positions) // 3)]
            # (a, b, c) → (b, c, a): same triangle, same winding, a is now the last vertex
            return mesh.model_copy(update={"indices": [[b, c, a] for a, b, c in tris]})

        return map_meshes(case, rotate)


# --------------------------------------------------------------------------------------
# shading
# --------------------------------------------------------------------------------------

class BlinnForPhong(Mutant):
    name = "blinn_for_phong"
    stage = "shading"
    description = "uses Blinn's (nᵀh)^s where the course's Phong (rᵀv)^s is asked"

    def transform_case(self, case: Case) -> Case:
        if case.shading.model != "phong":
            return case
        return with_shading(case, model="blinn-phong")


class MissingAmbient(Mutant):
    name = "missing_ambient"
    stage = "shading"
    description = "drops every ambient term (scene ambient and each light's ambient)"

    def transform_case(self, case: Case) -> Case:
        case = with_shading(case, scene_ambient=(0.0, 0.0, 0.0, 1.0))
        return map_lights(case, lambda li: li.model_copy(update={"ambient": (0.0, 0.0, 0.0)}))


class FlippedNormals(Mutant):
    name = "flipped_normals"
    stage = "shading"
    description = "lights with inward normals (every normal negated)"

    def transform_case(self, case: Case) -> Case:
        def flip(mesh: Mesh) -> Mesh:
            mesh = explicit(mesh)
            if mesh.normals is None:
                return mesh
            return mesh.model_copy(update={"normals": [(-x, -y, -z)
                                                       for x, y, z in mesh.normals]})

        return map_meshes(case, flip)


class LinearForQuadraticAttenuation(Mutant):
    name = "linear_for_quadratic_attenuation"
    stage = "shading"
    description = "swaps k_l and k_q: attenuation 1/(k_c + k_q·d + k_l·d²)"

    def transform_case(self, case: Case) -> Case:
        def swap(li: Light) -> Light:
            k_c, k_l, k_q = li.attenuation
            return li.model_copy(update={"attenuation": (k_c, k_q, k_l)})

        return map_lights(case, swap)


class SpotExponentIgnored(Mutant):
    name = "spot_exponent_ignored"
    stage = "shading"
    description = "lights the whole GL spot cone evenly (GL_SPOT_EXPONENT taken as 0)"

    def transform_case(self, case: Case) -> Case:
        return map_lights(case, lambda li: li.model_copy(update={"spot_exponent": 0.0}))


class SpotCutoffFullAngle(Mutant):
    name = "spot_cutoff_full_angle"
    stage = "shading"
    description = "takes GL_SPOT_CUTOFF as the full cone angle (half the real half-angle)"

    def transform_case(self, case: Case) -> Case:
        def halve(li: Light) -> Light:
            if li.type != "spot" or li.spot_model != "gl":
                return li
            return li.model_copy(update={"spot_cutoff_deg": li.spot_cutoff_deg / 2.0})

        return map_lights(case, halve)


class PerFragmentForPerVertex(Mutant):
    name = "per_fragment_for_per_vertex"
    stage = "shading"
    description = "lights every fragment where per-vertex (Gouraud) lighting is asked"

    def transform_case(self, case: Case) -> Case:
        return with_shading(case, frequency="per-fragment")


class PerVertexForPerFragment(Mutant):
    name = "per_vertex_for_per_fragment"
    stage = "shading"
    description = "lights the vertices and interpolates colours where per-fragment is asked"

    def transform_case(self, case: Case) -> Case:
        return with_shading(case, frequency="per-vertex")


class NoHDRClamp(Mutant):
    name = "no_hdr_clamp"
    stage = "shading"
    description = "keeps lit values above 1 where the case asks to clamp them"

    def transform_case(self, case: Case) -> Case:
        if case.shading.hdr != "clamp":
            return case
        return with_shading(case, hdr="none")


class GLSpecularWithoutFacingTest(Mutant):
    name = "gl_specular_without_facing_test"
    stage = "shading"
    description = ("gl-fixed-function highlight without the nᵀl > 0 switch: lights behind "
                   "the surface still give a highlight")

    @contextlib.contextmanager
    def patched(self) -> Iterator[None]:
        def no_switch(n: Array, l: Array, h: Array, shininess: float) -> Array:
            return shade.specular_blinn(n, h, shininess)

        with patch(shade, "specular_gl", no_switch):
            yield


class LambertWithoutPi(Mutant):
    name = "lambert_without_pi"
    stage = "shading"
    description = "physically based Lambert with BRDF D instead of D/π (π times too bright)"

    def transform_case(self, case: Case) -> Case:
        if case.shading.model != "lambert":
            return case
        return map_lights(case, lambda li: li.model_copy(
            update={"diffuse": tuple(np.pi * c for c in li.diffuse)}))


# --------------------------------------------------------------------------------------
# visibility
# --------------------------------------------------------------------------------------

REVERSED_DEPTH = {"less": "greater", "greater": "less", "lequal": "gequal", "gequal": "lequal"}


class DepthTestReversed(Mutant):
    name = "depth_test_reversed"
    stage = "visibility"
    description = "compares depth the wrong way round (less ↔ greater, lequal ↔ gequal)"

    def transform_case(self, case: Case) -> Case:
        def f(d: DepthState) -> DepthState:
            return d.model_copy(update={"func": REVERSED_DEPTH.get(d.func, d.func)})

        return map_states(case, lambda s: s.model_copy(update={"depth": f(s.depth)}))


class DepthWriteMaskIgnored(Mutant):
    name = "depth_write_mask_ignored"
    stage = "visibility"
    description = "writes depth even with glDepthMask(GL_FALSE)"

    def transform_case(self, case: Case) -> Case:
        return map_depth(case, write=True)


class BlendInEncodedSpace(Mutant):
    name = "blend_in_encoded_space"
    stage = "visibility"
    description = "blends encoded values where linear-light (sRGB framebuffer) blending is asked"

    def transform_case(self, case: Case) -> Case:
        return map_blend(case, lambda b: b.model_copy(update={"space": "encoded"}))


class BlendInLinearSpace(Mutant):
    name = "blend_in_linear_space"
    stage = "visibility"
    description = "blends in linear light where blending of the encoded values is asked"

    def transform_case(self, case: Case) -> Case:
        return map_blend(case, lambda b: b.model_copy(update={"space": "linear"}))


class StencilOpIgnored(Mutant):
    name = "stencil_op_ignored"
    stage = "visibility"
    description = "tests the stencil but never updates it (every stencil op taken as keep)"

    def transform_case(self, case: Case) -> Case:
        def f(st: StencilState) -> StencilState:
            return st.model_copy(update={"fail": "keep", "depth_fail": "keep", "pass_": "keep"})

        return map_states(case, lambda s: s.model_copy(update={"stencil": f(s.stencil)}))


#: Every mutant, grouped by stage in pipeline order.
MUTANTS: tuple[type[Mutant], ...] = (
    YFlipped, DepthRangeIgnored, ViewportOffsetIgnored, AspectIgnored, NormalsByModelMatrix,
    ReversedMatrixOrder,
    NoBackfaceCulling, FrontFaceIgnored,
    NoNearClipping,
    WrongTieRule, HalfPixelOffset, LinesOneRowOff, PointSizeIgnored,
    AffineInterpolation, FlatFirstVertex,
    BlinnForPhong, MissingAmbient, FlippedNormals, LinearForQuadraticAttenuation,
    SpotExponentIgnored, SpotCutoffFullAngle, PerFragmentForPerVertex, PerVertexForPerFragment,
    NoHDRClamp, GLSpecularWithoutFacingTest, LambertWithoutPi,
    DepthTestReversed, DepthWriteMaskIgnored, BlendInEncodedSpace, BlendInLinearSpace,
    StencilOpIgnored,
    NoGamma, DoubleGamma, Gamma22ForSRGB, TruncatingUnorm8,
)

__all__ = ["MUTANTS", "Mutant", "patch"]
