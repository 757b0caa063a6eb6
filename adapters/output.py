"""The output stage, for the targets that carry it out in Python on a renderer's result.

A renderer hands back linear light (or values it encoded its own way); what a frame holds
is the case's output (docs/reference.md, stage 6): the surface composited over the clear
colour, HDR handled, encoded, and for ``unorm8`` quantised. A target whose renderer does
none of these itself runs them here — this module, not the reference's colour stage, so that
a verdict on an encoding judges the target's code and never the oracle against itself —
and declares them in ``Capabilities(emulated=...)`` (:data:`STEP_FEATURES`): a case that
needs one judges the adapter there, not the renderer.

Conventions: float64 arrays, colours on the last axis (RGB or RGBA); the transfer functions
are odd (``sign(v)·f(|v|)``, the extended-range convention) and never touch alpha.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from renderconf.model.case import Output
from renderconf.model.encoding import encode, gamma_encode, srgb_encode, unorm8

#: The transfer functions and the 8-bit quantisation are the model's
#: (renderconf/model/encoding.py, colour-science's sRGB curves), shared with the judge.
__all__ = ["STEP_FEATURES", "apply_hdr", "emulated", "encode", "finish", "gamma_encode",
           "over_clear", "srgb_encode", "unorm8"]

Array = np.ndarray

#: the capability names each step of this stage stands for, for ``Capabilities.emulated``
STEP_FEATURES: dict[str, frozenset[str]] = {
    "composite": frozenset({"alpha-output"}),
    "hdr": frozenset({"hdr-max-normalize"}),
    "encode": frozenset({"srgb-encoding", "gamma-encoding"}),
    "quantise": frozenset({"unorm8-output"}),
}


def emulated(*steps: str) -> frozenset[str]:
    """The capability names of the steps a target runs here (keys of :data:`STEP_FEATURES`)."""
    return frozenset().union(*(STEP_FEATURES[s] for s in steps))


def apply_hdr(rgba: Array, mode: str, divisor: float = 1.0) -> Array:
    """HDR handling: ``clamp`` clamps every channel to [0, 1]; ``max-normalize`` divides RGB
    by ``divisor`` (the scene's :attr:`~renderconf.model.scene.Scene.hdr_max`; a divisor
    ≤ 0 divides by nothing) and clamps; ``none`` leaves the values as they are."""
    rgba = np.array(rgba, dtype=np.float64)
    if mode == "none":
        return rgba
    if mode == "max-normalize" and divisor > 0:
        rgba[..., :3] = rgba[..., :3] / divisor
    elif mode not in ("clamp", "max-normalize"):
        raise ValueError(f"unknown hdr mode {mode!r} (expected clamp, max-normalize or none)")
    return np.clip(rgba, 0.0, 1.0)


def over_clear(color: Array, coverage: Array, clear: Sequence[float]) -> Array:
    """A premultiplied surface composited over the clear colour: ``c + (1 − α)·c_clear``
    per channel, ``α`` the covered fraction of the pixel (``…×1``, or a boolean mask:
    covered pixels keep their value, the others show the clear colour)."""
    color = np.asarray(color, dtype=np.float64)
    cover = np.asarray(coverage, dtype=np.float64)
    if cover.ndim == color.ndim - 1:
        cover = cover[..., None]
    background = np.asarray(clear, dtype=np.float64)[: color.shape[-1]]
    return color + (1.0 - cover) * background


def finish(rgba: Array, out: Output) -> tuple[Array, str]:
    """The last two steps for a case's ``output``: encode, and for ``unorm8`` quantise to
    the codes' values ``k/255``. Returns the frame's float32 colour and the encoding it
    holds (for :attr:`~renderconf.model.frame.Frame.encoding`)."""
    enc = encode(rgba, out.encoding, out.gamma)
    if out.format == "unorm8":
        enc = unorm8(enc).astype(np.float64) / 255.0
    return enc.astype(np.float32), out.encoding
