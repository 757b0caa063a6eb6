"""Validation: whether a target's frame can be judged at all.

A frame that cannot be compared (wrong size or type, NaN or infinite values, samples of
the wrong shape) is an ``error`` verdict naming what is wrong, never a comparison.
Pixel positions are ``(x, y)`` with ``y`` counted from the top (row 0 of the frame).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from renderconf.judge.numbers import CHANNELS
from renderconf.model.case import Case
from renderconf.model.frame import Frame

Array = np.ndarray


def _first_bad(bad: Array) -> str:
    """``(x, y)`` (and the channel) of the first True element of an H×W(×C) mask."""
    idx = np.unravel_index(int(np.flatnonzero(bad)[0]), bad.shape)
    where = f"({int(idx[1])}, {int(idx[0])})"
    if len(idx) == 3:
        where += f" channel {CHANNELS[int(idx[2])] if idx[2] < 4 else idx[2]}"
    return where


def non_finite(values: Array, what: str) -> str | None:
    """A sentence counting the NaN and infinite values of ``what`` and naming the first,
    or None when all are finite."""
    nan, inf = np.isnan(values), np.isinf(values)
    n_nan, n_inf = int(nan.sum()), int(inf.sum())
    if not (n_nan or n_inf):
        return None
    parts = []
    if n_nan:
        parts.append(f"{n_nan} NaN")
    if n_inf:
        parts.append(f"{n_inf} Inf")
    return (f"{what} has {' and '.join(parts)} value{'s' if n_nan + n_inf > 1 else ''}, "
            f"first at {_first_bad(nan | inf)} (x, y from the top)")


def _colour_problem(c: Any, frame: Frame, case: Case) -> str | None:
    out = case.output
    if not isinstance(c, np.ndarray):
        return f"colour: expected a numpy array, got {type(c).__name__}"
    if c.ndim != 3:
        return f"colour: expected an H×W×4 array, got shape {tuple(c.shape)}"
    h, w, ch = c.shape
    if (h, w) != (out.height, out.width):
        return (f"wrong size: expected {out.width}×{out.height} (width×height), "
                f"got {w}×{h}")
    if ch != 4:
        return f"colour: expected 4 channels (RGBA), got {ch}"
    if not np.issubdtype(c.dtype, np.floating):
        return (f"colour: expected float32 values (unorm8 output as the 8-bit value / 255), "
                f"got {c.dtype}")
    if frame.encoding != out.encoding:
        return (f"colour: expected values in the case's encoding {out.encoding!r}, "
                f"the frame says {frame.encoding!r}")
    return non_finite(c, "colour")


def _depth_problem(d: Any, case: Case) -> str | None:
    out = case.output
    if not isinstance(d, np.ndarray) or d.shape != (out.height, out.width):
        shape = tuple(d.shape) if isinstance(d, np.ndarray) else type(d).__name__
        return f"depth: expected an H×W array of {out.height}×{out.width}, got {shape}"
    if not np.issubdtype(d.dtype, np.floating):
        return f"depth: expected floating-point values, got {d.dtype}"
    return non_finite(d, "depth")


def check_samples(samples: Any, height: int, width: int) -> str | None:
    """What is wrong with a frame's ``samples`` for an H×W case, or None: a K×H×W×3 (or
    ×4, alpha ignored) floating-point array, K ≥ 2, all finite."""
    if not isinstance(samples, np.ndarray) or samples.ndim != 4:
        shape = tuple(samples.shape) if isinstance(samples, np.ndarray) else \
            type(samples).__name__
        return f"samples: expected a K×H×W×3 array of independent renders, got {shape}"
    k, h, w, c = samples.shape
    if (h, w) != (height, width) or c not in (3, 4):
        return (f"samples: expected K×{height}×{width}×3, got {k}×{h}×{w}×{c}")
    if k < 2:
        return "samples: the statistical test needs at least 2 independent renders"
    if not np.issubdtype(samples.dtype, np.floating) or not np.isfinite(samples).all():
        return "samples: expected finite floating-point values"
    return None


def validate_frame(frame: Frame, case: Case) -> str | None:
    """What is wrong with a target's frame for ``case``, as one line of text, or ``None``
    when it can be compared: an H×W×4 floating-point colour array of the case's size,
    in the case's encoding, all values finite; depth, when present, H×W and finite;
    samples, when present, K×H×W×3 and finite."""
    problem = _colour_problem(frame.color, frame, case)
    if problem is None and frame.depth is not None:
        problem = _depth_problem(frame.depth, case)
    if problem is None and frame.samples is not None:
        problem = check_samples(frame.samples, case.output.height, case.output.width)
    return problem
