"""Known mistakes of the visibility tests and blending: the Z-buffer and its function and
mask, the stencil buffer, blend factors, equations and the space blending happens in
(docs/diagnosis.md).

Course: Standard Graphics Pipeline — Visibility tests & blending; OpenGL 4.6 §17.3."""

from __future__ import annotations

from renderconf.diagnosis.case_edits import map_blend, map_depth, map_states
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import BlendState, Case, DepthState, State, StencilState

VIS = "Course: Standard Graphics Pipeline — Visibility tests & blending"
ZBUFFER = f"{VIS} (Z-buffer; glDepthFunc). Spec: OpenGL 4.6 §17.3.4 (depth buffer test)."
BLENDING = f"{VIS} (Blending). Spec: OpenGL 4.6 §17.3.6 (blending)."

#: Each depth function and the one a renderer comparing the wrong way round uses.
REVERSED_DEPTH = {"less": "greater", "greater": "less", "lequal": "gequal", "gequal": "lequal"}


def _depth_reversed(d: DepthState) -> DepthState:
    return d.model_copy(update={"func": REVERSED_DEPTH.get(d.func, d.func)})


def _state_depth_reversed(s: State) -> State:
    return s.model_copy(update={"depth": _depth_reversed(s.depth)})


def depth_reversed(case: Case) -> Case:
    return map_states(case, _state_depth_reversed)


def depth_always_written(case: Case) -> Case:
    return map_depth(case, write=True)


def no_depth_test(case: Case) -> Case:
    return map_depth(case, test=False)


def _encoded(b: BlendState) -> BlendState:
    return b.model_copy(update={"space": "encoded"})


def _linear(b: BlendState) -> BlendState:
    return b.model_copy(update={"space": "linear"})


def blend_encoded(case: Case) -> Case:
    return map_blend(case, _encoded)


def blend_linear(case: Case) -> Case:
    return map_blend(case, _linear)


def _premultiplied(b: BlendState) -> BlendState:
    update = {key: "one" for key in ("src", "src_alpha")
              if getattr(b, key) == "src_alpha"}
    return b.model_copy(update=update)


def premultiplied(case: Case) -> Case:
    return map_blend(case, _premultiplied)


def _add_only(b: BlendState) -> BlendState:
    return b.model_copy(update={"equation": "add", "equation_alpha": None})


def add_only(case: Case) -> Case:
    return map_blend(case, _add_only)


def _stencil_kept(st: StencilState) -> StencilState:
    return st.model_copy(update={"fail": "keep", "depth_fail": "keep", "pass_": "keep"})


def _state_stencil_kept(s: State) -> State:
    return s.model_copy(update={"stencil": _stencil_kept(s.stencil)})


def stencil_kept(case: Case) -> Case:
    return map_states(case, _state_stencil_kept)


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="depth-test-reversed", stage="visibility",
        title="Compares depth the wrong way round (less ↔ greater, lequal ↔ gequal)",
        looks_like="The farthest surface wins: objects behind show through those in front.",
        fix="With GL_LESS a fragment passes when its depth is smaller than the stored one "
            "(nearer, with the default depth range).",
        reads=ZBUFFER, transform=depth_reversed, needs=frozenset({"depth-test"})),
    Mistake(
        id="no-depth-test", stage="visibility",
        title="Draws without the depth test (the last triangle drawn wins)",
        looks_like="Surfaces appear in drawing order, not by distance: a far object drawn "
                   "last covers a near one.",
        fix="Keep a depth buffer, test each fragment against it and write the depth of the "
            "fragments that pass (glEnable(GL_DEPTH_TEST)).",
        reads=ZBUFFER, transform=no_depth_test, needs=frozenset({"depth-test"})),
    Mistake(
        id="depth-write-mask-ignored", stage="visibility",
        title="Writes depth even with glDepthMask(GL_FALSE)",
        looks_like="Surfaces drawn with depth writes off still hide what is drawn after them.",
        fix="Write the depth buffer only when the depth mask allows it; the test still runs.",
        reads=f"{VIS} (Z-buffer; glDepthMask). Spec: OpenGL 4.6 §17.4.2.",
        transform=depth_always_written, needs=frozenset({"depth-write-mask"})),
    Mistake(
        id="stencil-op-ignored", stage="visibility",
        title="Tests the stencil but never updates it (every stencil op taken as keep)",
        looks_like="Stencil counting and masking draws as if the stencil buffer stayed "
                   "cleared.",
        fix="After the stencil and depth tests apply glStencilOp's fail, zfail or zpass "
            "operation through the write mask.",
        reads=f"{VIS} (Stencil buffer; glStencilOp). Spec: OpenGL 4.6 §17.3.3.",
        transform=stencil_kept, needs=frozenset({"stencil"})),
    Mistake(
        id="blend-in-encoded-space", stage="visibility",
        title="Blends encoded values where linear-light (sRGB framebuffer) blending is asked",
        looks_like="Translucent and additive surfaces on sRGB output are too dark where they "
                   "mix.",
        fix="Decode the stored colour to linear, blend in linear light, encode the result "
            "(what GL_FRAMEBUFFER_SRGB does).",
        reads=f"{BLENDING} Course: \"Let there be Light\" — gamma encoding.",
        transform=blend_encoded, needs=frozenset({"srgb-encoding"})),
    Mistake(
        id="blend-in-linear-space", stage="visibility",
        title="Blends in linear light where blending of the encoded values is asked",
        looks_like="Translucent surfaces on a non-sRGB framebuffer are too bright where they "
                   "mix.",
        fix="Without an sRGB framebuffer GL blends the stored (encoded) values as they are.",
        reads=BLENDING, transform=blend_linear, needs=frozenset({"blend-encoded-space"})),
    Mistake(
        id="premultiplied-alpha", stage="visibility",
        title="Blends as if colours were premultiplied by alpha (source factor 1, not α)",
        looks_like="Translucent surfaces are too bright and opaque-looking: the source colour "
                   "is added in full, not weighted by its alpha.",
        fix="For straight (non-premultiplied) colours use GL_SRC_ALPHA, "
            "GL_ONE_MINUS_SRC_ALPHA; use GL_ONE only with colours multiplied by alpha.",
        reads=BLENDING, transform=premultiplied, needs=frozenset({"alpha-blend"})),
    Mistake(
        id="blend-equation-ignored", stage="visibility",
        title="Always adds (ignores glBlendEquation: subtract, reverse subtract, min, max)",
        looks_like="Subtractive and min/max blending brighten instead.",
        fix="Apply the blend equation: s·F_s − d·F_d, d·F_d − s·F_s, min or max (without "
            "the factors).",
        reads=f"{BLENDING} §17.3.6.1 (blend equation; MIN/MAX ignore the factors).",
        transform=add_only, needs=frozenset({"blend-equations"})),
)
