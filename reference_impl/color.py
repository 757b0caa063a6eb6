"""Stage 6 — colour: output encodings, 8-bit quantisation and colour spaces.

The frame the earlier stages produce is *linear light*: RGB values proportional to
radiance, with the sRGB / Rec.709 primaries and the D65 white point (docs/design.md §2.6).
This module turns it into what a display or a file holds:

- an **encoding** (transfer function): ``linear`` (none), ``srgb`` (the exact piecewise
  curve of IEC 61966-2-1) or ``gamma`` (the pure power law ``v^(1/γ)``; the course's
  ``sRGB ≈ CIE RGB^(1/2.2)``);
- **quantisation** to 8 bits, ``round(255·v)`` after encoding;
- **colour spaces** for the colour cases: CIE XYZ ↔ linear sRGB (matrices derived from the
  xy chromaticities of the primaries and the white point) and XYZ → CIE RGB (the course's
  matrix, as printed on its slides).

Conventions:
- arrays are float64, colours on the last axis: ``(..., 3)`` RGB or ``(..., 4)`` RGBA;
- transfer functions are odd: a negative input ``v`` gives ``sign(v)·f(|v|)`` (the
  "mirrored" extension used for extended-range sRGB, e.g. scRGB); an encoder therefore never
  produces NaN, and what is out of [0, 1] is left to quantisation or the HDR stage to clamp;
- alpha is coverage/opacity, not light: the encodings never touch it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

Array = np.ndarray

# --- transfer functions --------------------------------------------------------------------

SRGB_LINEAR_THRESHOLD = 0.0031308
"""Linear value below which the sRGB encoding is the straight line ``12.92·v``."""
SRGB_ENCODED_THRESHOLD = 0.04045
"""Encoded value below which the sRGB decoding is the straight line ``v / 12.92``."""


def _mirrored(f: Callable[[Array], Array], v: Array) -> Array:
    """Extend ``f`` (defined on v ≥ 0) to all reals as the odd function ``sign(v)·f(|v|)``."""
    v = np.asarray(v, dtype=np.float64)
    return np.sign(v) * f(np.abs(v))


def srgb_encode(v: Array) -> Array:
    """Linear → sRGB, IEC 61966-2-1:1999 (the "inverse EOTF"):

    ``V = 12.92·v``                 for ``0 ≤ v ≤ 0.0031308``,
    ``V = 1.055·v^(1/2.4) − 0.055`` for ``v > 0.0031308``;

    negative ``v`` mirrored: ``V(−v) = −V(v)``. Example: ``srgb_encode(0.5) = 0.735357``
    (the course's "RGB(0.5) vs. sRGB(0.73)").
    """

    def f(a: Array) -> Array:
        return np.where(a <= SRGB_LINEAR_THRESHOLD, 12.92 * a, 1.055 * a ** (1.0 / 2.4) - 0.055)

    return _mirrored(f, v)


def srgb_decode(v: Array) -> Array:
    """sRGB → linear, IEC 61966-2-1:1999 (the EOTF), the inverse of :func:`srgb_encode`:

    ``v = V / 12.92``                for ``0 ≤ V ≤ 0.04045``,
    ``v = ((V + 0.055) / 1.055)^2.4`` for ``V > 0.04045``;

    negative ``V`` mirrored.
    """

    def f(a: Array) -> Array:
        return np.where(a <= SRGB_ENCODED_THRESHOLD, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)

    return _mirrored(f, v)


def gamma_encode(v: Array, gamma: float = 2.2) -> Array:
    """Linear → gamma-encoded, the pure power law ``V = v^(1/γ)`` (the course's "gamma
    encoding", ``sRGB ≈ CIE RGB^(1/2.2)``); negative ``v`` mirrored."""
    return _mirrored(lambda a: a ** (1.0 / gamma), v)


def gamma_decode(v: Array, gamma: float = 2.2) -> Array:
    """Gamma-encoded → linear, ``v = V^γ`` (the course's "gamma decoding"); negative ``V``
    mirrored."""
    return _mirrored(lambda a: a**gamma, v)


def _on_rgb(rgba: Array, f: Callable[[Array], Array]) -> Array:
    """Apply ``f`` to the first three channels of ``(..., 3|4)`` colours; alpha passes through."""
    rgba = np.asarray(rgba, dtype=np.float64)
    out = rgba.copy()
    out[..., :3] = f(rgba[..., :3])
    return out


def encode(rgba: Array, encoding: str, gamma: float = 2.2) -> Array:
    """Linear RGB(A) → the output ``encoding``: ``"linear"`` (identity), ``"srgb"``
    (:func:`srgb_encode`) or ``"gamma"`` (:func:`gamma_encode` with exponent ``gamma``).

    Applied to R, G, B only; alpha is returned unchanged."""
    if encoding == "linear":
        return np.array(rgba, dtype=np.float64)  # the identity, as a copy
    if encoding == "srgb":
        return _on_rgb(rgba, srgb_encode)
    if encoding == "gamma":
        return _on_rgb(rgba, lambda c: gamma_encode(c, gamma))
    raise ValueError(f"unknown encoding {encoding!r} (expected linear, srgb or gamma)")


def decode(rgba: Array, encoding: str, gamma: float = 2.2) -> Array:
    """Encoded RGB(A) → linear: the inverse of :func:`encode`; alpha unchanged."""
    if encoding == "linear":
        return np.array(rgba, dtype=np.float64)  # the identity, as a copy
    if encoding == "srgb":
        return _on_rgb(rgba, srgb_decode)
    if encoding == "gamma":
        return _on_rgb(rgba, lambda c: gamma_decode(c, gamma))
    raise ValueError(f"unknown encoding {encoding!r} (expected linear, srgb or gamma)")


# --- quantisation --------------------------------------------------------------------------


def quantize_unorm8(v: Array) -> Array:
    """Encoded value → 8-bit unsigned normalised integer (OpenGL 4.6 §2.3.5, conversion
    from floating-point to normalized fixed-point):

    ``u = floor(255·clamp(v, 0, 1) + ½)``, i.e. ``round(255·v)`` with halves rounded up.

    Applied to every channel (alpha too). NaN has no 8-bit value and becomes 0; a NaN is an
    error the comparison must catch *before* quantising.
    """
    v = np.nan_to_num(np.asarray(v, dtype=np.float64), nan=0.0)
    return np.floor(255.0 * np.clip(v, 0.0, 1.0) + 0.5).astype(np.uint8)


def dequantize_unorm8(u: Array) -> Array:
    """8-bit unsigned normalised integer → value in [0, 1]: ``v = u / 255``."""
    return np.asarray(u, dtype=np.float64) / 255.0


# --- colour spaces -------------------------------------------------------------------------

Chromaticity = tuple[float, float]

SRGB_PRIMARIES: tuple[Chromaticity, Chromaticity, Chromaticity] = (
    (0.64, 0.33),
    (0.30, 0.60),
    (0.15, 0.06),
)
"""xy chromaticities of the sRGB / Rec.709 red, green and blue primaries (ITU-R BT.709-6)."""
D65: Chromaticity = (0.3127, 0.3290)
"""xy chromaticity of CIE standard illuminant D65, as IEC 61966-2-1 and BT.709 round it."""


def xy_to_xyz(xy: Array, Y: float = 1.0) -> Array:
    """CIE xyY → XYZ: ``X = x·Y/y``, ``Z = (1 − x − y)·Y/y`` (the inverse of
    ``x = X/(X+Y+Z)``, ``y = Y/(X+Y+Z)``). ``xy`` is ``(..., 2)``."""
    xy = np.asarray(xy, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([x * Y / y, np.full_like(x, Y), (1.0 - x - y) * Y / y], axis=-1)


def rgb_to_xyz_matrix(primaries: Sequence[Chromaticity], whitepoint: Chromaticity) -> Array:
    """The normalised primary matrix ``M`` with ``XYZ = M·RGB`` (SMPTE RP 177-1993):

    1. ``P`` = the XYZ of each primary at ``Y = 1``, as columns (:func:`xy_to_xyz`);
    2. ``W`` = the white point's XYZ at ``Y = 1``;
    3. ``S = P⁻¹·W``, the luminance of each primary in the white;
    4. ``M = P·diag(S)``, so that ``RGB = (1, 1, 1)`` maps exactly to ``W``.

    The middle row of ``M`` holds the luminance coefficients (Y of each unit primary).
    """
    p = xy_to_xyz(np.asarray(primaries, dtype=np.float64)).T  # columns: R, G, B
    w = xy_to_xyz(np.asarray(whitepoint, dtype=np.float64))
    s = np.linalg.solve(p, w)
    return p * s  # scales column j by s[j]: P·diag(S)


LINEAR_SRGB_TO_XYZ: Array = rgb_to_xyz_matrix(SRGB_PRIMARIES, D65)
"""Linear sRGB → CIE XYZ (D65, white Y = 1); ≈ [[0.4124, 0.3576, 0.1805],
[0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]."""
XYZ_TO_LINEAR_SRGB: Array = np.linalg.inv(LINEAR_SRGB_TO_XYZ)
"""CIE XYZ → linear sRGB, the inverse of :data:`LINEAR_SRGB_TO_XYZ`."""

XYZ_TO_CIE_RGB: Array = np.array(
    [
        [0.41847, -0.15866, -0.082835],
        [-0.091169, 0.25243, 0.015708],
        [0.00092090, -0.0025498, 0.17860],
    ]
)
"""CIE XYZ → CIE 1931 RGB, verbatim from the course's slides ("Linearity of color spaces").

Primaries at 700 nm, 546.1 nm and 435.8 nm, equal-energy white E. Its scale is the classic
CIE one (as on Wikipedia's "CIE 1931 color space"): the inverse matrix is
``(1/0.17697)·[[0.49, 0.31, 0.20], [0.17697, 0.81240, 0.01063], [0.00, 0.01, 0.99]]``, so
``Y = R + 4.5907·G + 0.0601·B`` — a unit of R has luminance 1. A white-normalised CIE RGB
(RGB (1, 1, 1) = E with Y = 1, as colour-science's ``"CIE RGB"``) is this matrix divided
by 0.17697, the luminance share of the red primary in E.
"""


def _apply(matrix: Array, v: Array) -> Array:
    """``matrix · v`` for every colour in ``(..., 3)``."""
    return np.asarray(v, dtype=np.float64) @ matrix.T


def linear_srgb_to_xyz(rgb: Array) -> Array:
    """Linear sRGB → CIE XYZ: ``XYZ = M·RGB`` with ``M`` = :data:`LINEAR_SRGB_TO_XYZ`."""
    return _apply(LINEAR_SRGB_TO_XYZ, rgb)


def xyz_to_linear_srgb(xyz: Array) -> Array:
    """CIE XYZ → linear sRGB: ``RGB = M⁻¹·XYZ`` (:data:`XYZ_TO_LINEAR_SRGB`). Colours outside
    the sRGB gamut come out with negative components; nothing is clipped here."""
    return _apply(XYZ_TO_LINEAR_SRGB, xyz)


def xyz_to_cie_rgb(xyz: Array) -> Array:
    """CIE XYZ → CIE 1931 RGB with the course's matrix (:data:`XYZ_TO_CIE_RGB`)."""
    return _apply(XYZ_TO_CIE_RGB, xyz)


def luminance(rgb: Array) -> Array:
    """Relative luminance of linear sRGB: ``Y = 0.2126·R + 0.7152·G + 0.0722·B`` (the middle
    row of :data:`LINEAR_SRGB_TO_XYZ`; BT.709). ``(..., 3|4)`` → ``(...)``; alpha ignored."""
    rgb = np.asarray(rgb, dtype=np.float64)[..., :3]
    return rgb @ LINEAR_SRGB_TO_XYZ[1]


def vertex_colors_linear(rgba: Array, color_space: str) -> Array:
    """A draw's vertex colours ``(N, 4)`` in linear sRGB, from the space its mesh gives them
    in (docs/cases.md, ``color_space``):

    - ``"linear-srgb"``: as they are;
    - ``"cie-xyz"``: the RGB channels hold CIE XYZ (D65, white Y = 1) and become
      ``RGB = M⁻¹·XYZ`` (:func:`xyz_to_linear_srgb`); alpha as is.

    Converted at the vertices: the map is linear, so it commutes with the interpolation
    between them (and with glColorMaterial's use of the colour)."""
    rgba = np.asarray(rgba, dtype=np.float64)
    if color_space == "linear-srgb":
        return rgba.copy()
    if color_space == "cie-xyz":
        out = rgba.copy()
        out[..., :3] = xyz_to_linear_srgb(rgba[..., :3])
        return out
    raise ValueError(f"unknown color_space {color_space!r} (expected linear-srgb or cie-xyz)")
