"""Numbers and pixel lists as the judge's metrics hold them (JSON-able, finite).

Pixel positions are ``[x, y]`` with ``y`` counted from the top (row 0 of the frame);
what is undefined is ``None``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: How many offending pixels an ``examples`` list holds.
EXAMPLES = 8
#: Channel names, by index.
CHANNELS = "RGBA"


def num(v: Any) -> float | None:
    """A finite Python float, or None."""
    if v is None:
        return None
    f = float(v)
    return f if np.isfinite(f) else None


def xy_list(mask: np.ndarray, limit: int = EXAMPLES) -> list[list[int]]:
    """The first ``limit`` True pixels of an H×W mask, row-major from the top, as [x, y]."""
    ys, xs = np.nonzero(mask)
    return [[int(x), int(y)] for y, x in zip(ys[:limit], xs[:limit], strict=True)]
