"""Known mistakes of the colour stage: the output encoding (exact sRGB, a power-law gamma,
none), 8-bit quantisation and the order of the channels (docs/diagnosis.md).

Course: "Let there be Light" — gamma encoding; IEC 61966-2-1 (sRGB); OpenGL 4.6 §2.3.5."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from renderconf.diagnosis.case_edits import with_output
from renderconf.diagnosis.model import Mistake
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.reference_impl import color
from renderconf.reference_impl.visibility import Framebuffer

Array = np.ndarray
COLOR = "renderconf.reference_impl.color"
PIPELINE = "renderconf.reference_impl.pipeline"

GAMMA = "Course: \"Let there be Light\" — RGB(0.5) vs sRGB(0.73), gamma encoding."
SRGB = f"{GAMMA} IEC 61966-2-1 (sRGB)."
UNORM8 = ("Spec: OpenGL 4.6 §2.3.5 (conversion from floating-point to normalized "
          "fixed-point).")


def _recoded(case: Case, frame: Frame, f: Callable[[Array], Array]) -> Frame:
    """The frame's RGB through ``f`` (alpha kept), quantised again for ``unorm8``."""
    c = np.asarray(frame.color, dtype=np.float64).copy()
    c[..., :3] = f(c[..., :3])
    if case.output.format == "unorm8":
        c = color.dequantize_unorm8(color.quantize_unorm8(c))
    frame.color = c.astype(np.float32)
    return frame


def _encode(case: Case) -> Callable[[Array], Array]:
    out = case.output
    return lambda rgb: color.encode(rgb, out.encoding, out.gamma)


def _decode(case: Case) -> Callable[[Array], Array]:
    out = case.output
    return lambda rgb: color.decode(rgb, out.encoding, out.gamma)


def encoded_again(case: Case, frame: Frame) -> Frame:
    """The stored (encoded) values encoded once more."""
    return _recoded(case, frame, _encode(case))


def decoded_once(case: Case, frame: Frame) -> Frame:
    """The stored values decoded once: the inverse of :func:`encoded_again`."""
    return _recoded(case, frame, _decode(case))


def decoding_curve(case: Case, frame: Frame) -> Frame:
    """The decoding curve applied where the encoding was asked: stored ``D(v)`` instead of
    ``E(v)``, i.e. ``D(D(E(v)))`` from a correct frame."""
    d = _decode(case)
    return _recoded(case, frame, lambda rgb: d(d(rgb)))


def encoding_curve_twice(case: Case, frame: Frame) -> Frame:
    """The inverse of :func:`decoding_curve`: ``E(E(·))``."""
    e = _encode(case)
    return _recoded(case, frame, lambda rgb: e(e(rgb)))


def bgr(case: Case, frame: Frame) -> Frame:
    """Red and blue swapped (its own inverse)."""
    frame.color = frame.color[..., [2, 1, 0, 3]].copy()
    return frame


def linear_output(case: Case) -> Case:
    return with_output(case, encoding="linear")


def gamma_for_srgb(case: Case) -> Case:
    if case.output.encoding != "srgb":
        return case
    return with_output(case, encoding="gamma", gamma=2.2)


def eight_bit_output(case: Case) -> Case:
    return with_output(case, format="unorm8")


def truncate_unorm8(v: Array) -> Array:
    """The mistaken 8-bit conversion: ``floor(255·v)``."""
    v = np.nan_to_num(np.asarray(v, dtype=np.float64), nan=0.0)
    return np.floor(255.0 * np.clip(v, 0.0, 1.0)).astype(np.uint8)


class LinearEightBitFramebuffer(Framebuffer):
    """A framebuffer whose colours pass through an 8-bit linear buffer before they are
    encoded: ``E(round(255·v)/255)``."""

    def encode(self, linear: Array) -> Array:
        eight = color.dequantize_unorm8(color.quantize_unorm8(np.asarray(linear)))
        return super().encode(np.concatenate([eight[..., :3], np.asarray(linear)[..., 3:]],
                                             axis=-1))


MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        id="no-srgb-encoding", stage="color",
        title="Writes linear values where the output asks for an encoding (no gamma)",
        looks_like="Mid-tones are too dark on sRGB or gamma output: linear 0.5 is stored as "
                   "0.5 instead of 0.735; black and white are right.",
        fix="Encode the linear colour as the output asks (sRGB: 1.055·v^(1/2.4) − 0.055 "
            "above 0.0031308, 12.92·v below), once, as the last step.",
        reads=SRGB, transform=linear_output, needs=frozenset({"srgb-encoding"})),
    Mistake(
        id="double-encoding", stage="color",
        title="Encodes twice (an sRGB framebuffer fed already-encoded values)",
        looks_like="Mid-tones are too bright and washed out: linear 0.5 is stored as 0.87.",
        fix="Encode exactly once: either in the shader or by the sRGB framebuffer, not both.",
        reads=SRGB, frame=encoded_again, undo=decoded_once,
        needs=frozenset({"srgb-encoding"})),
    Mistake(
        id="decoding-for-encoding", stage="color",
        title="Applies the decoding curve where the encoding is asked (v^2.2, not v^(1/2.2))",
        looks_like="The image is much too dark and contrasty: mid-tones crushed towards black.",
        fix="Encoding raises to 1/γ (or uses the sRGB inverse EOTF); decoding, with γ, is "
            "for reading encoded values back to linear.",
        reads=SRGB, frame=decoding_curve, undo=encoding_curve_twice),
    Mistake(
        id="gamma-2-2-for-srgb", stage="color",
        title="Encodes v^(1/2.2) where exact sRGB (IEC 61966-2-1) is asked",
        looks_like="Near-black values are too bright (no linear toe); mid-tones almost right.",
        fix="sRGB is piecewise: 12.92·v up to 0.0031308, 1.055·v^(1/2.4) − 0.055 above; "
            "v^(1/2.2) is only the course's approximation.",
        reads=f"{SRGB} Course: \"Let there be Light\" — Gamma correction (sRGB ≈ CIE "
              f"RGB^(1/2.2)).",
        transform=gamma_for_srgb, needs=frozenset({"srgb-encoding"})),
    Mistake(
        id="swapped-channels", stage="color",
        title="Writes the channels in the wrong order (BGR for RGB)",
        looks_like="Red and blue are exchanged everywhere: red objects blue, blue red; "
                   "greys and greens right.",
        fix="Write R, G, B, A in that order (check the pixel format you hand to the image "
            "library or glReadPixels: GL_RGBA, not GL_BGRA).",
        reads=SRGB, frame=bgr, undo=bgr),
    Mistake(
        id="truncating-unorm8", stage="color",
        title="Converts to 8 bits with floor(255·v) instead of round(255·v)",
        looks_like="8-bit output is one code too dark on about half the values; nearly "
                   "black values become black.",
        fix="Convert with round(255·clamp(v, 0, 1)), i.e. floor(255·v + ½).",
        reads=UNORM8, patches=((COLOR, "quantize_unorm8", truncate_unorm8),),
        needs=frozenset({"unorm8-output"})),
    Mistake(
        id="linear-8-bit-before-encoding", stage="color",
        title="Stores linear colour in 8 bits and encodes it afterwards",
        looks_like="Dark tones are banded and off (a few linear codes cover all the darks), "
                   "while bright tones are right.",
        fix="Encode first, then quantise: the 8 bits are meant for the encoded value "
            "(or keep the intermediate buffer in float).",
        reads=f"{UNORM8} {GAMMA}",
        patches=((PIPELINE, "Framebuffer", LinearEightBitFramebuffer),)),
    Mistake(
        id="float-output-in-8-bit", stage="color",
        title="Stores float output in an 8-bit buffer",
        looks_like="Float output is quantised to steps of 1/255 and clamped to [0, 1].",
        fix="Render into a floating-point colour buffer (GL_RGBA32F) when float output is "
            "asked, and read it back as float.",
        reads=UNORM8, transform=eight_bit_output, needs=frozenset({"float-output"})),
)
