"""Comparison: a target's frame against the reference's, as numbers and per-pixel maps.

Every metric is always computed (docs/design.md, "The judge"); whether a number is good
enough is the verdict policy's question (:mod:`renderconf.judge.policy`). Families, as nested in
:attr:`Comparison.metrics`:

- ``coverage`` — the target's coverage against the reference's classes: a pixel is *covered*
  by the target when it differs from the case's clear colour (as stored: encoded, and for
  ``unorm8`` quantised) by more than half an 8-bit step in any channel. Counts of ``must``
  pixels missed, ``must-not`` pixels covered, ``may`` pixels filled and left empty. A
  ``must`` pixel the reference itself draws in the clear colour cannot show coverage: it
  is counted as ``must_hidden``, never as missed.
- ``value`` — at the pixels the reference value-checks (``value_mask``), how many lie outside
  the tolerance interval ``[lo, hi]`` in any channel (alpha included), by how much, and the
  absolute error ``|test − reference|`` in the stored (encoded) values and in linear light.
- ``depth`` — the same for window-space depth against ``[depth_lo, depth_hi]``, when both
  frames have depth (``None`` otherwise).
- ``ssim``, ``deltae``, ``flip`` — perceptual metrics on what a display shows: both images
  decoded to linear light, clipped to [0, 1] and sRGB-encoded; alpha ignored.
  SSIM (Wang et al. 2004, scikit-image), CIEDE2000 ΔE (Sharma, Wu & Dalal 2005;
  colour-science, encoded → linear → CIE XYZ (D65) → CIE L*a*b*), and NVIDIA's FLIP
  (Andersson et al. 2020, flip-evaluator, LDR).

Pixel positions are ``[x, y]`` with ``y`` counted from the top (row 0 of the frame).
Metrics hold only JSON-able finite numbers; what is undefined is ``None``.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes
import ctypes.util
import functools
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from renderconf.judge.numbers import CHANNELS, EXAMPLES, num, xy_list
from renderconf.judge.validation import non_finite, validate_frame
from renderconf.model import encoding as transfer
from renderconf.model.case import Case
from renderconf.model.frame import MAY, MUST, MUST_NOT, Frame, ReferenceFrame

Array = np.ndarray

#: A pixel is covered by the target when some channel differs from the clear colour by more
#: than this (half an 8-bit step: below any visible difference, above float noise).
COVERAGE_THRESHOLD = 0.5 / 255.0
#: SSIM's window (Wang et al.'s 7×7 uniform window, scikit-image's default) and the smallest
#: odd window still used on images smaller than that.
SSIM_WIN = 7
SSIM_MIN_WIN = 3

# coverage error map codes
COVERAGE_OK = 0
COVERAGE_MISSED_MUST = 1
COVERAGE_EXTRA_MUST_NOT = 2
COVERAGE_MAY_FILLED = 3
COVERAGE_MAY_EMPTY = 4


@dataclass
class Comparison:
    """The metrics of one comparison (JSON-able, nested by family) and its per-pixel maps
    (row 0 at the top): ``coverage_errors`` (uint8 codes :data:`COVERAGE_OK` …
    :data:`COVERAGE_MAY_EMPTY`), ``value_errors`` (bool), ``depth_errors`` (bool), ``diff``
    (H×W×3 absolute difference of the stored values), ``ssim``, ``deltae``, ``flip``
    (H×W float32)."""

    metrics: dict[str, Any] = field(default_factory=dict)
    maps: dict[str, Array] = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------

def _argmax_xy(a: Array) -> list[int]:
    y, x = np.unravel_index(int(np.argmax(a)), a.shape[:2])
    return [int(x), int(y)]


def _argmin_xy(a: Array) -> list[int]:
    y, x = np.unravel_index(int(np.argmin(a)), a.shape[:2])
    return [int(x), int(y)]


def any_channel(b: Array) -> Array:
    """H×W×C bool → H×W: whether any channel is set, as C − 1 ORs of H×W planes (numpy's
    ``any`` along a last axis of 4 is ten times slower)."""
    out = np.array(b[..., 0], dtype=bool, copy=True)
    for c in range(1, b.shape[-1]):
        out |= b[..., c]
    return out


def clear_stored(case: Case) -> Array:
    """The case's clear colour as a frame stores it: encoded, and for ``unorm8`` quantised
    (and divided by 255 again)."""
    out = case.output
    v = transfer.encode(np.asarray(out.clear_color, dtype=np.float64), out.encoding, out.gamma)
    if out.format == "unorm8":
        v = transfer.unorm8_value(v)
    return v


def covered(frame: Frame, case: Case) -> Array:
    """H×W bool: where the frame differs from the stored clear colour by more than
    :data:`COVERAGE_THRESHOLD` in any channel — the pixels the target drew."""
    c = np.asarray(frame.color, dtype=np.float64)
    return any_channel(np.abs(c - clear_stored(case)) > COVERAGE_THRESHOLD)


def _rgb(a: Array) -> Array:
    """H×W×C (C = 1, 3 or 4) or H×W → H×W×3 float64 (grey replicated, alpha dropped)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 2, 3, 4):
        raise ValueError(f"expected an H×W, H×W×1, H×W×3 or H×W×4 image, got {a.shape}")
    if a.shape[2] <= 2:
        return np.repeat(a[..., :1], 3, axis=2)
    return a[..., :3]


def to_linear(stored: Array, encoding: str, gamma: float = 2.2) -> Array:
    """Stored (encoded) RGB → linear light (:func:`renderconf.model.encoding.decode`)."""
    return transfer.decode(_rgb(stored), encoding, gamma)


def to_display(stored: Array, encoding: str, gamma: float = 2.2,
               linear: Array | None = None) -> Array:
    """What a display shows, as sRGB-encoded RGB in [0, 1]: decode with the frame's
    encoding, clip the linear values to [0, 1], sRGB-encode (IEC 61966-2-1). For sRGB
    frames that is clipping the stored values to [0, 1] (the decoding is monotonic and
    fixes 0 and 1), done directly. ``linear`` is the decoded image when already at hand."""
    if encoding == "srgb":
        return np.clip(_rgb(stored), 0.0, 1.0)
    lin = to_linear(stored, encoding, gamma) if linear is None else linear
    return transfer.srgb_encode(np.clip(lin, 0.0, 1.0))


# --------------------------------------------------------------------------------------
# Coverage, values, depth
# --------------------------------------------------------------------------------------

def coverage_metrics(ref_classes: Array, target_covered: Array,
                     ref_visible: Array | None = None) -> tuple[dict[str, Any], Array]:
    """Counts of the target's coverage against the reference's classes, and the H×W uint8
    error map (:data:`COVERAGE_OK` … :data:`COVERAGE_MAY_EMPTY`).

    ``ref_visible`` marks the pixels where the reference's own colour differs from the clear
    colour: a ``must`` pixel that the reference draws in the clear colour (an unlit, black
    part of a surface on a black background) cannot show whether the target drew it, so it
    is counted as ``must_hidden`` and not as missed (the value check still applies there)."""
    must, may = ref_classes == MUST, ref_classes == MAY
    hidden = must & ~ref_visible if ref_visible is not None else np.zeros_like(must)
    missed, extra = coverage_faults(ref_classes, target_covered, ref_visible)
    must_not = ref_classes == MUST_NOT
    may_filled = may & target_covered
    may_empty = may & ~target_covered
    codes = np.zeros(ref_classes.shape, dtype=np.uint8)
    codes[missed] = COVERAGE_MISSED_MUST
    codes[extra] = COVERAGE_EXTRA_MUST_NOT
    codes[may_filled] = COVERAGE_MAY_FILLED
    codes[may_empty] = COVERAGE_MAY_EMPTY
    metrics = {
        "pixels": int(ref_classes.size),
        "must": int(must.sum()),
        "may": int(may.sum()),
        "must_not": int(must_not.sum()),
        "must_hidden": int(hidden.sum()),
        "covered": int(target_covered.sum()),
        "missed_must": int(missed.sum()),
        "extra_must_not": int(extra.sum()),
        "may_filled": int(may_filled.sum()),
        "may_empty": int(may_empty.sum()),
        "examples": {
            "missed_must": xy_list(missed),
            "extra_must_not": xy_list(extra),
            "may_filled": xy_list(may_filled),
        },
    }
    return metrics, codes


def coverage_faults(ref_classes: Array, target_covered: Array,
                    ref_visible: Array | None = None) -> tuple[Array, Array]:
    """H×W bool: the ``must`` pixels the target missed (not those the reference draws in
    the clear colour, ``ref_visible`` False: :func:`coverage_metrics`), and the
    ``must-not`` pixels it covered."""
    missed = (ref_classes == MUST) & ~target_covered
    if ref_visible is not None:
        missed &= ref_visible
    return missed, (ref_classes == MUST_NOT) & target_covered


def interval_excess(v: Array, lo: Array, hi: Array, mask: Array) -> Array:
    """H×W×C: how far each value of ``v`` lies outside ``[lo, hi]``,
    ``max(lo − v, v − hi, 0)``, and 0 off ``mask`` (H×W); ``v``, ``lo``, ``hi`` H×W×C."""
    excess = np.maximum(np.maximum(lo - v, v - hi), 0.0)
    excess[~mask] = 0.0
    return excess


def _interval_metrics(v: Array, lo: Array, hi: Array, mask: Array,
                      ref: Array) -> tuple[dict[str, Any], Array]:
    """Values ``v`` (H×W×C) against ``[lo, hi]`` at the pixels of ``mask``."""
    if v.ndim == 2:
        v, lo, hi, ref = v[..., None], lo[..., None], hi[..., None], ref[..., None]
    excess = interval_excess(v, lo, hi, mask)
    outside_c = excess > 0
    outside = any_channel(outside_c)
    n_checked = int(mask.sum())
    err = np.abs(v - ref)[mask]
    ys, xs = np.nonzero(outside)
    examples = []
    for y, x in zip(ys[:EXAMPLES], xs[:EXAMPLES], strict=True):
        c = int(np.argmax(excess[y, x]))
        examples.append(_pixel_record(int(x), int(y), c, v, lo, hi, excess))
    worst = None
    if outside.any():
        flat = int(np.argmax(excess))
        y, x, c = np.unravel_index(flat, excess.shape)
        worst = _pixel_record(int(x), int(y), int(c), v, lo, hi, excess)
    metrics = {
        "checked": n_checked,
        "outside": int(outside.sum()),
        "outside_fraction": num(outside.sum() / n_checked) if n_checked else 0.0,
        "max_abs_error": num(err.max()) if err.size else 0.0,
        "mean_abs_error": num(err.mean()) if err.size else 0.0,
        "max_excess": num(excess.max()) if excess.size else 0.0,
        "examples": examples,
        "worst": worst,
    }
    return metrics, outside


def _pixel_record(x: int, y: int, c: int, v: Array, lo: Array, hi: Array,
                  excess: Array) -> dict[str, Any]:
    rec: dict[str, Any] = {"x": x, "y": y}
    if v.shape[-1] > 1:
        rec["channel"] = CHANNELS[c] if c < 4 else str(c)
    rec.update(value=num(v[y, x, c]), lo=num(lo[y, x, c]), hi=num(hi[y, x, c]),
               excess=num(excess[y, x, c]))
    return rec


def value_metrics(ref: ReferenceFrame, test: Frame, encoding: str, gamma: float = 2.2,
                  linear: tuple[Array, Array] | None = None) -> tuple[dict[str, Any], Array]:
    """Stored values against the reference's intervals at its value-checked pixels (all four
    channels), and the absolute errors, encoded and in linear light. ``linear``: both
    colours decoded (reference, test; :func:`renderconf.model.encoding.decode` of their
    float64 values) when already at hand."""
    t = np.asarray(test.color, dtype=np.float64)
    r = np.asarray(ref.color, dtype=np.float64)
    h, w = t.shape[:2]
    mask = (np.asarray(ref.value_mask, dtype=bool) if ref.value_mask is not None
            else np.ones((h, w), dtype=bool))
    lo = np.asarray(ref.lo, dtype=np.float64) if ref.lo is not None else r
    hi = np.asarray(ref.hi, dtype=np.float64) if ref.hi is not None else r
    metrics, outside = _interval_metrics(t, lo, hi, mask, r)
    r_lin, t_lin = linear if linear is not None else (transfer.decode(r, encoding, gamma),
                                                      transfer.decode(t, encoding, gamma))
    lin_err = np.abs(t_lin - r_lin)[mask]
    metrics["max_abs_error_linear"] = num(lin_err.max()) if lin_err.size else 0.0
    metrics["mean_abs_error_linear"] = num(lin_err.mean()) if lin_err.size else 0.0
    return metrics, outside


def depth_metrics(ref: ReferenceFrame, test: Frame) -> tuple[dict[str, Any] | None, Array | None]:
    """Depth against ``[depth_lo, depth_hi]`` at the value-checked pixels; None when either
    frame has no depth."""
    if ref.depth is None or test.depth is None:
        return None, None
    d = np.asarray(test.depth, dtype=np.float64)
    r = np.asarray(ref.depth, dtype=np.float64)
    mask = (np.asarray(ref.value_mask, dtype=bool) if ref.value_mask is not None
            else np.ones(d.shape, dtype=bool))
    lo = np.asarray(ref.depth_lo, dtype=np.float64) if ref.depth_lo is not None else r
    hi = np.asarray(ref.depth_hi, dtype=np.float64) if ref.depth_hi is not None else r
    return _interval_metrics(d, lo, hi, mask, r)


# --------------------------------------------------------------------------------------
# Perceptual metrics
# --------------------------------------------------------------------------------------

def load_libraries() -> None:
    """Import what the perceptual metrics import on first use (scikit-image, colour-
    science, FLIP): a process that is about to judge frames pays it as part of its start
    (a pool process's targets' probe), not in its first case."""
    import flip_evaluator  # noqa: F401
    from skimage.metrics import structural_similarity  # noqa: F401

    transfer.colour_science()


def ssim(a: Array, b: Array) -> tuple[dict[str, Any], Array | None]:
    """SSIM (Wang, Bovik, Sheikh & Simoncelli 2004) of two H×W×3 display images in [0, 1]:
    scikit-image's ``structural_similarity`` with a 7×7 uniform window (``data_range=1``,
    so ``C1 = (0.01)², C2 = (0.03)²``), the mean over channels. Images smaller than 7
    pixels on a side use the largest odd window that fits, down to 3; below that SSIM is
    undefined (``None``)."""
    from skimage.metrics import structural_similarity

    win = ssim_window(a.shape[0], a.shape[1])
    if win is None:
        return _ssim_summary(None, None, None)
    # float32 is a third faster and changes the mean by ~1e-7
    mean, full = structural_similarity(a.astype(np.float32), b.astype(np.float32),
                                       channel_axis=-1, data_range=1.0, full=True,
                                       win_size=win)
    return _ssim_summary(mean, full.mean(axis=-1).astype(np.float32), win)


def ssim_window(height: int, width: int) -> int | None:
    """SSIM's window on an image of this size: :data:`SSIM_WIN`, or on a smaller image the
    largest odd side that fits, down to :data:`SSIM_MIN_WIN`; None below that."""
    side = min(height, width)
    win = SSIM_WIN if side >= SSIM_WIN else (side if side % 2 else side - 1)
    return win if win >= SSIM_MIN_WIN else None


def _ssim_summary(mean: Any, smap: Array | None, win: int | None
                  ) -> tuple[dict[str, Any], Array | None]:
    """SSIM's metrics from its mean and its map (both None where it is undefined)."""
    if smap is None or win is None:
        return {"mean": None, "min": None, "win_size": None}, None
    return {"mean": num(mean), "min": num(smap.min()), "min_at": _argmin_xy(smap),
            "win_size": int(win)}, smap


def linear_to_lab(linear: Array) -> Array:
    """Linear sRGB (…×3, clipped at 0) → CIE L*a*b* (L in 0–100): ``XYZ = M·RGB`` with the
    sRGB primaries and D65 (IEC 61966-2-1), then CIE 1976 L*a*b* relative to the D65 white
    (colour-science's ``RGB_to_XYZ`` and ``XYZ_to_Lab``)."""
    colour = transfer.colour_science()
    cs = colour.RGB_COLOURSPACES["sRGB"]
    rgb = np.maximum(np.asarray(linear, dtype=np.float64), 0.0)
    # colour.RGB_to_XYZ(rgb, cs, apply_cctf_decoding=False) with no chromatic adaptation is
    # this product with the colourspace's matrix; spelled out it is 10× faster (512×512:
    # 3 ms against 35 ms; benchmarks/compare.py), and a test holds the two equal.
    xyz = rgb @ np.asarray(cs.matrix_RGB_to_XYZ).T
    return colour.XYZ_to_Lab(xyz, cs.whitepoint)


def stored_to_lab(stored: Array, encoding: str, gamma: float = 2.2) -> Array:
    """Stored (encoded) RGB(A) → CIE L*a*b*: decode to linear (alpha dropped), then
    :func:`linear_to_lab`."""
    return linear_to_lab(to_linear(stored, encoding, gamma))


def delta_e2000(lab_a: Array, lab_b: Array) -> Array:
    """CIEDE2000 colour difference (CIE 142-2001; Sharma, Wu & Dalal 2005) of L*a*b*
    colours on the last axis (colour-science's ``delta_E(method='CIE 2000')``)."""
    colour = transfer.colour_science()
    return np.asarray(colour.delta_E(lab_a, lab_b, method="CIE 2000"), dtype=np.float64)


def deltae(a_linear: Array, b_linear: Array) -> tuple[dict[str, Any], Array]:
    """ΔE2000 per pixel of two H×W×3 linear images: mean, 95th percentile, max, and where
    the max is. Both images are converted in one call (half the fixed overhead)."""
    lab = linear_to_lab(np.stack([a_linear, b_linear]))
    return _deltae_summary(delta_e2000(lab[0], lab[1]).astype(np.float32))


def _deltae_summary(de: Array) -> tuple[dict[str, Any], Array]:
    """ΔE2000's metrics from its map."""
    return {"mean": num(de.mean()), "p95": num(np.percentile(de, 95)),
            "max": num(de.max()), "max_at": _argmax_xy(de)}, de


#: Images of at most this many pixels are compared by FLIP on one thread: the runner
#: already judges one job per core, and flip-evaluator's OpenMP threads on a small image
#: spend more time waiting for a busy core than computing (a 64² pair: 12–14 ms on one
#: thread, 32–92 ms on two with the other core busy). Each pixel's error is computed
#: alone and the mean is summed in a fixed order, so the result does not depend on it.
FLIP_ONE_THREAD_PIXELS = 256 * 256


@functools.lru_cache(maxsize=1)
def _openmp_runtime() -> ctypes.CDLL | None:
    """The OpenMP runtime (libgomp) that flip-evaluator's extension is linked against:
    the copy its wheel bundles in ``flip_evaluator.libs``, else the system's. Opening a
    library that is already loaded returns the loaded one, so its settings are FLIP's.
    ``None`` where neither is found (FLIP then keeps OpenMP's default)."""
    import flip_evaluator

    package = Path(flip_evaluator.__file__).resolve().parent
    candidates = sorted(package.parent.glob("flip_evaluator.libs/libgomp*.so*"))
    system = ctypes.util.find_library("gomp")
    for path in [*map(str, candidates), *([system] if system else [])]:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        lib.omp_get_max_threads.restype = ctypes.c_int
        lib.omp_set_num_threads.argtypes = [ctypes.c_int]
        return lib
    return None


@contextlib.contextmanager
def _openmp_threads(threads: int | None) -> Iterator[None]:
    """Run the block with OpenMP's ``nthreads-var`` set to ``threads`` (OpenMP 5.2 §2.4:
    ``omp_set_num_threads`` sets it for the calling thread's later parallel regions) and
    put the old value back after; ``None`` leaves it alone."""
    lib = _openmp_runtime() if threads is not None else None
    if lib is None:
        yield
        return
    before = lib.omp_get_max_threads()
    lib.omp_set_num_threads(threads)
    try:
        yield
    finally:
        lib.omp_set_num_threads(before)


def flip(a: Array, b: Array) -> tuple[dict[str, Any], Array]:
    """NVIDIA FLIP (LDR; Andersson et al. 2020) of reference ``a`` and test ``b``, H×W×3
    sRGB-encoded display values in [0, 1]; default viewing conditions (67 pixels per
    degree). The inputs are checked here because flip-evaluator calls ``sys.exit`` on bad
    arguments."""
    import flip_evaluator

    for name, img in (("reference", a), ("test", b)):
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"FLIP {name}: expected H×W×3, got {img.shape}")
        if not np.isfinite(img).all() or img.min() < 0.0 or img.max() > 1.0:
            raise ValueError(f"FLIP {name}: expected finite values in [0, 1]")
    if a.shape != b.shape:
        raise ValueError(f"FLIP: shapes differ: {a.shape} and {b.shape}")
    ref = np.ascontiguousarray(a, dtype=np.float32)
    test = np.ascontiguousarray(b, dtype=np.float32)
    threads = 1 if a.shape[0] * a.shape[1] <= FLIP_ONE_THREAD_PIXELS else None
    with _openmp_threads(threads):
        emap, mean, _ = flip_evaluator.evaluate(ref, test, "LDR", applyMagma=False)
    return _flip_summary(mean, np.asarray(emap, dtype=np.float32).reshape(a.shape[:2]))


def _flip_summary(mean: Any, emap: Array) -> tuple[dict[str, Any], Array]:
    """FLIP's metrics from its mean and its map."""
    return {"mean": num(mean), "p99": num(np.percentile(emap, 99)),
            "max": num(emap.max()), "max_at": _argmax_xy(emap)}, emap


class _Recent:
    """The last ``size`` values computed from images, by a key that holds the images'
    digests (:func:`_digest`); thread-safe (the runner's jobs judge side by side)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[tuple[Any, ...], Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[Any, ...]) -> Any:
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key: tuple[Any, ...], value: Any) -> None:
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


#: The last few perceptual metrics, by the bytes of both images and the metric's name: the
#: runner compares a frame once per tolerance profile, and the reference's image (its
#: centre samples) is the same for every profile, so each metric is computed once.
_PERCEPTUAL_CACHE = _Recent(12)
#: What :func:`compare` derives from one frame alone — its coverage, its colours decoded
#: to linear light — by the frame's digest: a target's frame is compared once per
#: profile, and a case's reference with every target's frame.
_DERIVED = _Recent(16)

Digest = tuple[Any, ...]
#: The perceptual metrics, cheapest first (64×64 on one thread: SSIM ~2 ms, ΔE2000 ~4 ms,
#: FLIP ~12 ms; benchmarks/compare.py): :func:`perceptual_steps` yields them in this order.
PERCEPTUAL_ORDER = ("ssim", "deltae", "flip")
#: One perceptual metric of one pair of images: its numbers and its map (None: undefined).
Metric = tuple[dict[str, Any], Array | None]


def _digest(a: Array) -> Digest:
    a = np.ascontiguousarray(a)
    return a.shape, a.dtype.str, hashlib.blake2b(a.data, digest_size=16).digest()


def _derived(key: tuple[Any, ...], make: Callable[[], Array]) -> Array:
    """``make()``, or the array it gave for ``key`` before (read-only: it is shared)."""
    value = _DERIVED.get(key)
    if value is None:
        value = make()
        value.flags.writeable = False
        _DERIVED.put(key, value)
    return value


def perceptual_steps(a_stored: Array, b_stored: Array, encoding: str, gamma: float = 2.2,
                     digests: tuple[Digest, Digest] | None = None
                     ) -> Iterator[tuple[dict[str, Any], dict[str, Array]]]:
    """SSIM, ΔE2000 and FLIP of reference ``a`` and test ``b`` (stored values; alpha
    ignored) one at a time, in :data:`PERCEPTUAL_ORDER`: each step yields ``({name:
    numbers}, {name: map})`` (no map where the metric is undefined; maps are read-only:
    they may be shared between comparisons), and computes nothing until it is asked for —
    a caller that has what it needs stops early. ``digests``: those of ``a`` and ``b``
    (:func:`_digest`) when already at hand."""
    a_key, b_key = digests if digests is not None else (_digest(a_stored), _digest(b_stored))
    key = (a_key, b_key, encoding, float(gamma))
    pair: _Pair | None = None
    for name in PERCEPTUAL_ORDER:
        hit = _PERCEPTUAL_CACHE.get((*key, name))
        if hit is None:
            pair = pair or _Pair(a_stored, b_stored, encoding, gamma)
            hit = pair.metric(name)
            if hit[1] is not None:
                hit[1].flags.writeable = False
            _PERCEPTUAL_CACHE.put((*key, name), hit)
        yield _step(name, (copy.deepcopy(hit[0]), hit[1]))


def perceptual(a_stored: Array, b_stored: Array, encoding: str, gamma: float = 2.2,
               digests: tuple[Digest, Digest] | None = None
               ) -> tuple[dict[str, Any], dict[str, Array]]:
    """SSIM, ΔE2000 and FLIP of reference ``a`` and test ``b``, and their maps: every step
    of :func:`perceptual_steps`."""
    return _gathered(perceptual_steps(a_stored, b_stored, encoding, gamma, digests))


def _step(name: str, metric: Metric) -> tuple[dict[str, Any], dict[str, Array]]:
    """One metric as a step of :func:`perceptual_steps`: ``({name: numbers}, {name: map})``,
    no map where it is undefined."""
    numbers, m = metric
    return {name: numbers}, ({} if m is None else {name: m})


def _gathered(steps: Iterable[tuple[dict[str, Any], dict[str, Array]]]
              ) -> tuple[dict[str, Any], dict[str, Array]]:
    """The steps' metrics and maps, together."""
    metrics: dict[str, Any] = {}
    maps: dict[str, Array] = {}
    for m, mp in steps:
        metrics.update(m)
        maps.update(mp)
    return metrics, maps


class _Pair:
    """Two stored images about to be compared perceptually: whether their colours are the
    same (then :func:`_identical_metric` knows each metric without computing it), and
    otherwise both decoded to linear light and to display values, once, when a metric
    first needs them."""

    def __init__(self, a_stored: Array, b_stored: Array, encoding: str, gamma: float,
                 same: bool | None = None) -> None:
        """``same``: whether the colours are the same, when the caller says (None: they
        are compared)."""
        self.a, self.b, self.encoding, self.gamma = a_stored, b_stored, encoding, gamma
        self.same = np.array_equal(_rgb(a_stored), _rgb(b_stored)) if same is None else same

    @functools.cached_property
    def linear(self) -> tuple[Array, Array]:
        return (to_linear(self.a, self.encoding, self.gamma),
                to_linear(self.b, self.encoding, self.gamma))

    @functools.cached_property
    def display(self) -> tuple[Array, Array]:
        (a_lin, b_lin) = self.linear
        return (to_display(self.a, self.encoding, self.gamma, a_lin),
                to_display(self.b, self.encoding, self.gamma, b_lin))

    def metric(self, name: str) -> Metric:
        if self.same:
            return _identical_metric(name, self.a.shape[0], self.a.shape[1])
        if name == "ssim":
            return ssim(*self.display)
        if name == "deltae":
            return deltae(*self.linear)
        if name == "flip":
            return flip(*self.display)
        raise ValueError(f"no perceptual metric {name!r}; expected one of {PERCEPTUAL_ORDER}")


def _perceptual(a_stored: Array, b_stored: Array, encoding: str,
                gamma: float = 2.2) -> tuple[dict[str, Any], dict[str, Array]]:
    """SSIM, ΔE2000 and FLIP, computed unless the colours of both are the same
    (:func:`_identical`); nothing cached."""
    pair = _Pair(a_stored, b_stored, encoding, gamma)
    return _gathered(_step(name, pair.metric(name)) for name in PERCEPTUAL_ORDER)


def _computed(a_stored: Array, b_stored: Array, encoding: str,
              gamma: float = 2.2) -> tuple[dict[str, Any], dict[str, Array]]:
    """SSIM, ΔE2000 and FLIP of two images, computed by the libraries."""
    pair = _Pair(a_stored, b_stored, encoding, gamma, same=False)
    return _gathered(_step(name, pair.metric(name)) for name in PERCEPTUAL_ORDER)


def _identical_metric(name: str, height: int, width: int) -> Metric:
    """A perceptual metric of two images whose colours are the same, without computing
    it: a target that draws what the reference draws (the reference itself, and most
    frames of an exact renderer on simple cases) is a third of a run's comparisons.

    Each is exact in floating point, not only in the limit. SSIM: with ``x = y`` scikit-image
    forms ``A₁ = 2·μx·μy + C₁`` and ``B₁ = μx² + μy² + C₁``, equal bit for bit (doubling is
    exact), and likewise ``A₂ = 2·σxy + C₂ = B₂``, so every pixel is ``A₁A₂ / (B₁B₂) = 1``
    and so is their mean. ΔE2000 (Sharma, Wu & Dalal 2005, eq. 1-21): ΔL′ = ΔC′ = ΔH′ = 0,
    so ΔE = √0 = 0. FLIP (Andersson et al. 2020, eqs. 1-8): the filtered images and their
    features are the same, so the colour error is 0 and ``0^(1 − feature error) = 0``.
    A test holds these equal to what the libraries compute."""
    shape = (height, width)
    if name == "ssim":
        win = ssim_window(height, width)
        return _ssim_summary(1.0, np.ones(shape, np.float32) if win else None, win)
    if name == "deltae":
        return _deltae_summary(np.zeros(shape, np.float32))
    if name == "flip":
        return _flip_summary(0.0, np.zeros(shape, np.float32))
    raise ValueError(f"no perceptual metric {name!r}; expected one of {PERCEPTUAL_ORDER}")


def _identical(height: int, width: int) -> tuple[dict[str, Any], dict[str, Array]]:
    """Every perceptual metric of two images whose colours are the same
    (:func:`_identical_metric`)."""
    return _gathered(_step(n, _identical_metric(n, height, width)) for n in PERCEPTUAL_ORDER)


# --------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------

def compare(ref: ReferenceFrame, test: Frame, case: Case, perceptual_metrics: bool = True
            ) -> Comparison:
    """Every metric of ``test`` against the reference frame ``ref`` of ``case``; with
    ``perceptual_metrics`` False, all but SSIM, ΔE2000 and FLIP (the costly part; their
    keys are then absent).

    Raises ValueError when :func:`~renderconf.judge.validation.validate_frame` finds the
    test frame unusable (the judge checks first and makes that an ``error`` verdict)."""
    problem = validate_frame(test, case)
    if problem:
        raise ValueError(problem)
    out = case.output
    metrics: dict[str, Any] = {}
    maps: dict[str, Array] = {}
    t = np.asarray(test.color, dtype=np.float64)
    r = np.asarray(ref.color, dtype=np.float64)
    t_key, r_key = _digest(test.color), _digest(ref.color)
    clear = tuple(clear_stored(case).tolist())

    if ref.coverage is not None:
        metrics["coverage"], maps["coverage_errors"] = coverage_metrics(
            np.asarray(ref.coverage),
            _derived(("covered", t_key, clear), lambda: covered(test, case)),
            _derived(("covered", r_key, clear), lambda: covered(ref, case)))
    else:
        metrics["coverage"] = None
    linear = ("linear", out.encoding, float(out.gamma))
    metrics["value"], maps["value_errors"] = value_metrics(
        ref, test, out.encoding, out.gamma,
        (_derived((*linear, r_key), lambda: transfer.decode(r, out.encoding, out.gamma)),
         _derived((*linear, t_key), lambda: transfer.decode(t, out.encoding, out.gamma))))
    maps["diff"] = np.abs(t[..., :3] - r[..., :3]).astype(np.float32)
    metrics["depth"], depth_map = depth_metrics(ref, test)
    if depth_map is not None:
        maps["depth_errors"] = depth_map
    if perceptual_metrics:
        pm, pmaps = _gathered(perceptual_of(ref, test, case, (r_key, t_key)))
        metrics.update(pm)
        maps.update(pmaps)
    return Comparison(metrics, maps)


def perceptual_of(ref: ReferenceFrame, test: Frame, case: Case,
                  digests: tuple[Digest, Digest] | None = None
                  ) -> Iterator[tuple[dict[str, Any], dict[str, Array]]]:
    """The perceptual metrics :func:`compare` gives ``test`` against ``ref``, one at a
    time (:func:`perceptual_steps`). Where coverage is "may" either answer is right and the
    coverage check judges it: the perceptual metrics see the reference's value there, so
    they measure the rest. ``digests``: those of ``ref.color`` and ``test.color``."""
    r_key, t_key = digests if digests is not None else (_digest(ref.color),
                                                        _digest(test.color))
    shown, shown_key = test.color, t_key
    if ref.coverage is not None:
        may = np.asarray(ref.coverage) == MAY
        if may.any():
            shown = np.where(may[..., None], ref.color, test.color).astype(np.float32)
            shown_key = _digest(shown)
    return perceptual_steps(ref.color, shown, case.output.encoding, case.output.gamma,
                            (r_key, shown_key))


def compare_images(a: Array, b: Array, encoding: str = "srgb",
                   gamma: float = 2.2) -> Comparison:
    """Compare two images (``a`` the reference) without reference classes or intervals, as
    ``renderconf compare A B`` does: absolute differences (stored and linear, alpha
    included when both have it), SSIM, ΔE2000 and FLIP, and their maps."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape[:2] != b.shape[:2]:
        raise ValueError(f"the images differ in size: {a.shape[1]}×{a.shape[0]} and "
                         f"{b.shape[1]}×{b.shape[0]} (width×height)")
    for name, img in (("first", a), ("second", b)):
        bad = non_finite(img, f"the {name} image")
        if bad:
            raise ValueError(bad)
    both_alpha = a.ndim == 3 and b.ndim == 3 and a.shape[2] == 4 and b.shape[2] == 4
    ea = a if both_alpha else _rgb(a)
    eb = b if both_alpha else _rgb(b)
    err = np.abs(ea - eb)
    lin = np.abs(transfer.decode(ea, encoding, gamma) - transfer.decode(eb, encoding, gamma))
    diff = np.abs(_rgb(a) - _rgb(b)).astype(np.float32)
    metrics: dict[str, Any] = {
        "value": {
            "pixels": int(a.shape[0] * a.shape[1]),
            "differing": int(any_channel(err > 0).sum()),
            "max_abs_error": num(err.max()),
            "mean_abs_error": num(err.mean()),
            "max_abs_error_linear": num(lin.max()),
            "mean_abs_error_linear": num(lin.mean()),
            "max_at": _argmax_xy(err.max(axis=-1)),
        },
    }
    pm, pmaps = perceptual(_rgb(a), _rgb(b), encoding, gamma)
    metrics.update(pm)
    return Comparison(metrics, {"diff": diff, **pmaps})



def suggest_tie_rule(case: Case, test: Frame, alternatives: dict[str, ReferenceFrame]
                     ) -> dict[str, Any]:
    """Which tie rule the target's coverage agrees with best.

    ``alternatives`` holds the reference's frame under each tie rule
    (:func:`renderconf.expectation.tie_rules.tie_rule_frames`). On the pixels where the
    rules' coverage differs (leaving out any pixel whose coverage is uncertain for another
    reason, or drawn in the clear colour under some rule, which no image can show), the
    target's coverage (pixels differing from the clear colour) is compared with each
    rule's. ``best`` is the rule with the highest agreement, None when no pixel tells the
    rules apart or several rules agree equally well (those are listed in ``candidates``)."""
    rules = list(alternatives)
    cov = {}
    uncertain = np.zeros((case.output.height, case.output.width), dtype=bool)
    for rule, frame in alternatives.items():
        classes = np.asarray(frame.coverage)
        cov[rule] = classes == MUST
        uncertain |= classes == MAY
        uncertain |= cov[rule] & ~covered(frame, case)  # drawn in the clear colour: unseen
    stack = np.stack([cov[r] for r in rules])
    differ = (stack.any(axis=0) != stack.all(axis=0)) & ~uncertain
    n = int(differ.sum())
    if n == 0:
        return {"best": None, "agreement": dict.fromkeys(rules), "pixels": 0,
                "candidates": []}
    target = covered(test, case)
    agreement = {r: float((cov[r][differ] == target[differ]).mean()) for r in rules}
    top = max(agreement.values())
    candidates = [r for r in rules if agreement[r] == top]
    return {"best": candidates[0] if len(candidates) == 1 else None,
            "agreement": agreement, "pixels": n, "candidates": candidates}
