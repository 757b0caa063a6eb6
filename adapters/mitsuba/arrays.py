"""Arrays between NumPy and the loaded variant: one value per ray as an (n,) or (n, k)
array, and NumPy arrays as the variant's Float / Point3f / Vector3f (in ``scalar_*``
variants one ray at a time)."""

from __future__ import annotations

from typing import Any

import numpy as np

from renderconf.adapters.mitsuba.variant import is_scalar, loaded

Array = np.ndarray


def to_numpy(x: Any, n: int, k: int | None = None) -> Array:
    """A variant value as NumPy: (n,) for a scalar per ray (``k`` None), (n, k) for a
    k-vector per ray; literals (one value for all rays) are broadcast."""
    a = np.asarray(x.numpy() if hasattr(x, "numpy") else x, dtype=np.float64)
    if k is None:
        return np.broadcast_to(a.reshape(-1), (n,)).copy()
    if a.ndim == 2:
        return np.broadcast_to(a.T, (n, k)).copy()
    return np.broadcast_to(a.reshape(1, k), (n, k)).copy()


def floats(x: Array) -> Any:
    """An (n,) array as the variant's Float (float32)."""
    return loaded()[0].Float(np.ascontiguousarray(x, np.float32))


def vec3(a: Array, cls: Any) -> Any:
    """An (n, 3) array as ``cls`` (Point3f, Vector3f); its first row in a scalar variant."""
    if is_scalar():
        return cls(*map(float, a[0]))
    return cls(floats(a[:, 0]), floats(a[:, 1]), floats(a[:, 2]))


def mask(m: Array) -> Any:
    """A boolean (n,) array as the variant's Bool; its first entry in a scalar variant."""
    mi, _ = loaded()
    return mi.Bool(bool(m[0])) if is_scalar() else mi.Bool(m)
