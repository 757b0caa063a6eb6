"""Frames: what any renderer hands back, and what the reference adds to it.

A :class:`Frame` is an H×W×4 float32 array, **row 0 at the top**, holding the values as the
case's output encoding says (linear, sRGB- or gamma-encoded; for ``unorm8`` the 8-bit
values divided by 255), plus depth when there is one, and metadata.

A :class:`ReferenceFrame` also carries, for every pixel, the coverage class (:data:`MUST`,
:data:`MAY`, :data:`MUST_NOT`), the tolerance interval ``[lo, hi]`` per channel, and the mask
of pixels whose value is checked (docs/precision.md). An :class:`Expectation` is what a
stochastic target's independent renders are expected to average to.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

MUST_NOT = 0
MAY = 1
MUST = 2
COVERAGE_NAMES = {MUST_NOT: "must-not", MAY: "may", MUST: "must"}


@dataclass
class Frame:
    color: np.ndarray  # H×W×4 float32, row 0 at the top
    encoding: str = "linear"
    depth: np.ndarray | None = None  # H×W float32 window-space depth, row 0 at the top
    stencil: np.ndarray | None = None  # H×W uint8
    meta: dict[str, Any] = field(default_factory=dict)
    #: a stochastic target's K independent renders, K×H×W×3 float32, row 0 at the top: each
    #: the linear radiance before the output stage (no clamp, no encoding), averaged over
    #: its own samples per pixel; the judge's statistical test reads them
    #: (renderconf.judge.statistical)
    samples: np.ndarray | None = None

    @property
    def height(self) -> int:
        return int(self.color.shape[0])

    @property
    def width(self) -> int:
        return int(self.color.shape[1])


@dataclass
class ReferenceFrame(Frame):
    coverage: np.ndarray | None = None  # H×W uint8: MUST_NOT / MAY / MUST
    lo: np.ndarray | None = None  # H×W×4 float32
    hi: np.ndarray | None = None  # H×W×4 float32
    value_mask: np.ndarray | None = None  # H×W bool: where [lo, hi] is checked
    depth_lo: np.ndarray | None = None  # H×W float32
    depth_hi: np.ndarray | None = None  # H×W float32


@dataclass(frozen=True)
class Expectation:
    """What a correct box-filtered Monte-Carlo estimator averages to, pixel by pixel (row 0
    at the top): ``mean`` and ``allowance`` H×W×3 linear RGB, ``edge`` H×W (an edge
    crosses the pixel), and the supersampling ``s`` they came from — the expected frame of
    a stochastic target (made by :mod:`renderconf.expectation.statistical`, tested by
    :mod:`renderconf.judge.statistical`)."""

    mean: np.ndarray
    allowance: np.ndarray
    edge: np.ndarray
    s: int


def _identical_arrays(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))


def identical(a: Frame, b: Frame) -> bool:
    """Whether two frames are the same bit for bit: encoding, colour, depth and stencil
    (NaN equal to NaN)."""
    return a.encoding == b.encoding and all(
        _identical_arrays(x, y) for x, y in ((a.color, b.color), (a.depth, b.depth),
                                             (a.stencil, b.stencil)))
