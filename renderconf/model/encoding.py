"""A case's output encodings, as the judge reads frames and emulating adapters write them.

What a frame stores (docs/design.md §2.6): linear light, sRGB (IEC 61966-2-1) or the
course's power-law gamma, in float or as 8-bit codes. The reference encodes with its own,
hand-written stage (:mod:`renderconf.reference_impl.color`); everything else — the judge
decoding a target's frame to linear light for ΔE and FLIP, an adapter whose renderer has
no such step — uses this module, whose sRGB curves are colour-science's. So a verdict on
encoding never compares the reference with itself.

Negative values are mirrored (``f(−v) = −f(v)``) as the reference does; alpha is never
encoded.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

Array = np.ndarray

ENCODINGS = ("linear", "srgb", "gamma")


@functools.cache
def colour_science() -> Any:
    """colour-science, imported once, quietly (its import warns about optional packages
    and changes numpy's print options globally: restored here)."""
    os.environ.setdefault("COLOUR_SCIENCE__FILTER_USAGE_WARNINGS", "True")
    saved = np.get_printoptions()
    try:
        import colour
    finally:
        np.set_printoptions(**saved)
    return colour


def _mirrored(f: Any, v: Array | Sequence[float]) -> Array:
    v = np.asarray(v, dtype=np.float64)
    return np.sign(v) * f(np.abs(v))


def srgb_encode(v: Array | Sequence[float]) -> Array:
    """Linear → sRGB: colour-science's ``eotf_inverse_sRGB``, ``12.92·v`` up to 0.0031308,
    ``1.055·v^(1/2.4) − 0.055`` above."""
    return _mirrored(colour_science().models.eotf_inverse_sRGB, v)


def srgb_decode(v: Array | Sequence[float]) -> Array:
    """sRGB → linear: colour-science's ``eotf_sRGB``, ``V/12.92`` up to 0.04045,
    ``((V + 0.055)/1.055)^2.4`` above."""
    return _mirrored(colour_science().models.eotf_sRGB, v)


def gamma_encode(v: Array | Sequence[float], gamma: float) -> Array:
    """Linear → the power law ``v^(1/γ)``."""
    return _mirrored(lambda a: a ** (1.0 / gamma), v)


def gamma_decode(v: Array | Sequence[float], gamma: float) -> Array:
    """The power law back to linear: ``V^γ``."""
    return _mirrored(lambda a: a**gamma, v)


def _on_rgb(rgba: Array | Sequence[float], encoding: str, srgb: Any, power: Any,
            gamma: float) -> Array:
    out = np.array(rgba, dtype=np.float64)
    if encoding == "srgb":
        out[..., :3] = srgb(out[..., :3])
    elif encoding == "gamma":
        out[..., :3] = power(out[..., :3], gamma)
    elif encoding != "linear":
        raise ValueError(f"unknown encoding {encoding!r} (expected one of "
                         f"{', '.join(ENCODINGS)})")
    return out


def encode(rgba: Array | Sequence[float], encoding: str, gamma: float = 2.2) -> Array:
    """RGB(A) from linear light into ``encoding``; alpha (a fourth channel) unchanged."""
    return _on_rgb(rgba, encoding, srgb_encode, gamma_encode, gamma)


def decode(rgba: Array | Sequence[float], encoding: str, gamma: float = 2.2) -> Array:
    """RGB(A) stored in ``encoding`` back to linear light; alpha unchanged."""
    return _on_rgb(rgba, encoding, srgb_decode, gamma_decode, gamma)


def xyz_to_linear_srgb(rgba: Array | Sequence[float]) -> Array:
    """CIE 1931 XYZ (D65-relative, white ``Y = 1``) in the first three channels → linear
    sRGB, ``RGB = M⁻¹·XYZ``; a fourth channel (alpha) unchanged. ``M`` is colour-science's
    normalised primary matrix of the sRGB primaries and D65 white (SMPTE RP 177-1993), so
    that the white point, ``xy = (0.3127, 0.3290)`` at ``Y = 1`` (``XYZ ≈ (0.9505, 1,
    1.0891)``), gives ``RGB = (1, 1, 1)``."""
    colour = colour_science()
    srgb = colour.RGB_COLOURSPACES["sRGB"]
    m = colour.models.normalised_primary_matrix(srgb.primaries, srgb.whitepoint)
    out = np.array(rgba, dtype=np.float64)
    out[..., :3] = out[..., :3] @ np.linalg.inv(m).T
    return out


def unorm8(v: Array | Sequence[float]) -> Array:
    """Encoded value → 8-bit code, ``floor(255·clamp(v, 0, 1) + ½)`` (OpenGL 4.6 §2.3.5,
    floating point to normalized fixed point); NaN becomes 0."""
    v = np.nan_to_num(np.asarray(v, dtype=np.float64), nan=0.0)
    return np.floor(255.0 * np.clip(v, 0.0, 1.0) + 0.5).astype(np.uint8)


def unorm8_value(v: Array | Sequence[float]) -> Array:
    """The value an 8-bit buffer holds for ``v``: its code divided by 255."""
    return unorm8(v).astype(np.float64) / 255.0
