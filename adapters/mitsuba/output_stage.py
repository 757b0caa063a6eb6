"""The output stage of both Mitsuba targets: what the film's linear radiance becomes.

- **HDR**: ``clamp`` clamps to [0, 1] (``max-normalize`` is not supported: its divisor is a
  bound from the course's equation, not an exposure).
- **Compositing** over the clear colour, in Python (a ray tracer has no clear colour):
  ``c + (1 − α)·c_clear`` with α the covered fraction of the pixel.
- **Encoding**: sRGB is **Mitsuba's own** step, ``Bitmap.convert(RGBA, Float32,
  srgb_gamma=True)`` — float output, no dithering; it leaves alpha linear. Mitsuba has no
  power-law gamma (a bitmap is linear or sRGB), so ``gamma`` is emulated by the shared
  output stage (adapters/output.py).
- **Quantisation** to unorm8 is emulated too, ``round(255·v)`` after encoding (GL 4.6
  §2.3.5.2): Mitsuba's own 8-bit conversion (``Struct.Type.UInt8``) dithers, so a pixel's
  code could differ by one from the rounded value.

The emulated steps are declared in the targets' ``Capabilities(emulated=...)``
(:data:`EMULATED`).
"""

from __future__ import annotations

import numpy as np

from renderconf.adapters import NotSupported, output
from renderconf.adapters.mitsuba.support import UNSUPPORTED
from renderconf.adapters.mitsuba.variant import loaded
from renderconf.model.case import Case, Output

Array = np.ndarray

#: The features whose step runs in Python here rather than in Mitsuba: compositing over the
#: clear colour (alpha), the power-law gamma and the 8-bit quantisation.
EMULATED = output.emulated("composite", "quantise") | {"gamma-encoding"}


def clamp_hdr(case: Case, rgba: Array) -> Array:
    """The case's HDR mode on linear radiance: ``clamp`` or ``none``."""
    mode = case.shading.hdr
    if mode not in ("clamp", "none"):
        raise NotSupported(UNSUPPORTED["hdr-max-normalize"])
    return output.apply_hdr(rgba, mode)


def srgb_bitmap(rgba: Array) -> tuple[Array, str]:
    """H×W×4 linear RGBA through Mitsuba's ``Bitmap.convert`` with ``srgb_gamma=True`` to
    float32 RGBA: (the values, the encoding the converted bitmap says it holds)."""
    mi, _ = loaded()
    rgba_format = mi.Bitmap.PixelFormat.RGBA
    bitmap = mi.Bitmap(np.ascontiguousarray(rgba, dtype=np.float64), pixel_format=rgba_format)
    converted = bitmap.convert(rgba_format, mi.Struct.Type.Float32, srgb_gamma=True)
    return np.array(converted, dtype=np.float64), "srgb" if converted.srgb_gamma() else "linear"


def finish(out: Output, rgba: Array) -> tuple[Array, str]:
    """Encode H×W×4 linear RGBA (after HDR and compositing) for the case's ``output``, and
    quantise for unorm8: (float32 colour, the encoding it holds)."""
    if out.encoding == "srgb":
        enc, encoding = srgb_bitmap(rgba)
    else:
        enc, encoding = output.encode(rgba, out.encoding, out.gamma), out.encoding
    if out.format == "unorm8":
        enc = output.unorm8(enc).astype(np.float64) / 255.0
    return enc.astype(np.float32), encoding
