"""Detectors: mistakes found from the images alone, without the catalogue
(docs/diagnosis.md, "Detectors").

Each detector looks at a target's failing frames beside the correct reference, cheaply,
and proposes at most one :class:`~renderconf.diagnosis.model.Mistake` for the target (id
``detector:<name>``), made like a catalogue mistake: a case transform (the offset) or a
frame step with its inverse (the rest). Matching (:mod:`.matching`) then judges every
failing and passing frame against it as it judges catalogue mistakes, so a detector's
finding is held to the same evidence — the detectors only choose *which* variant to try:

- ``offset``: a global sub-pixel shift of coverage edges — the reference re-rendered with
  the image moved by ½ pixel in x, y or both, on a few failing cases with coverage errors;
  the shift that leaves the fewest coverage errors, if it removes most of them (Course:
  Standard Graphics Pipeline — Rasterization; OpenGL 4.6 §14.6.1, pixel centres at
  half-integers);
- ``transfer-curve``: per channel, which of a few curves maps the reference's linear values
  to the target's stored ones on the covered pixels: none (linear values written as
  encoded), sRGB, sRGB twice, ``v^(1/2.2)``, ``v^2.2`` (OpenGL 4.6 §17.3.7, sRGB
  conversion);
- ``channels``: the colour channels in another order (OpenGL 4.6 §8.4.4.2, pixel formats);
- ``flip``: the image mirrored top to bottom, left to right or both (OpenGL 4.6 §14.6.1,
  window coordinates; rows are stored top row first, docs/design.md §2.6).
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from renderconf.judge.compare import coverage_faults, covered
from renderconf.model import encoding as transfer
from renderconf.model.case import Case, MatricesCamera
from renderconf.model.frame import MUST, Frame, ReferenceFrame
from renderconf.model.precision import Precision
from renderconf.model.scene import camera_matrices
from renderconf.running.results import Result

from .model import Mistake

Array = np.ndarray

#: How many failing cases the offset detector tries its shifts on (the cheapest first).
OFFSET_PROBES = 6
#: The shifts tried, in pixels, window coordinates (x to the right, y up).
SHIFTS: tuple[tuple[float, float], ...] = tuple(
    (sx, sy) for sx in (-0.5, 0.0, 0.5) for sy in (-0.5, 0.0, 0.5) if (sx, sy) != (0, 0))
#: A variant is proposed when it leaves at most this share of the error of the correct
#: reference on the case (coverage errors for the offset, RMS error for the rest).
PROPOSE_RATIO = 0.25
#: … and its own RMS error (stored values) is at most this: a little over one 8-bit step,
#: for quantisation and the shading tolerance.
FIT_LIMIT = 3.0 / 255.0
#: A fit needs at least this many covered pixels.
MIN_PIXELS = 4


@dataclass
class Failing:
    """One failing or warning result of a target, with what the detectors look at: its
    case, the target's frame and the correct strict expected frame."""

    case: Case
    frame: Frame
    expected: ReferenceFrame
    result: Result


#: Starts rendering the expected frames of a case as given (the pool's unchanged
#: reference) and returns at once: ``(case, precision) → future of profile → frame``, so
#: that a detector asks for all its renders before it waits for the first.
Render = Callable[[Case, Precision], Future[dict[str, ReferenceFrame]]]


def _half(v: float) -> str:
    return "0" if v == 0 else ("+" if v > 0 else "−") + "½"


# --------------------------------------------------------------------------------------
# A sub-pixel offset
# --------------------------------------------------------------------------------------

def shifted(case: Case, sx: float, sy: float) -> Case:
    """``case`` with its image moved by (``sx``, ``sy``) pixels (x right, y up): the
    projection premultiplied by a translation of NDC by 2·s/size (the viewport of its first
    draw), so every primitive lands moved by that much on the screen."""
    projection, view = camera_matrices(case)
    vp = case.mesh[0].state.viewport if case.mesh else None
    w, h = (vp[2], vp[3]) if vp is not None else (case.output.width, case.output.height)
    move = np.identity(4)
    move[0, 3], move[1, 3] = 2.0 * sx / w, 2.0 * sy / h
    camera = MatricesCamera(type="matrices",
                            projection=tuple(tuple(float(v) for v in row)
                                             for row in move @ projection),
                            view=tuple(tuple(float(v) for v in row) for row in view))
    return case.model_copy(update={"camera": camera})


def _coverage_errors(case: Case, frame: Frame, ref: ReferenceFrame) -> int:
    """``must`` pixels missed and ``must-not`` pixels covered (the judge's counts)."""
    missed, extra = coverage_faults(np.asarray(ref.coverage), covered(frame, case),
                                    covered(ref, case))
    return int(missed.sum() + extra.sum())


def offset(failing: list[Failing], precision: Precision, render: Render) -> Mistake | None:
    """The half-pixel shift that removes most coverage errors of the failing cases that
    have some (:data:`OFFSET_PROBES` of them, the smallest images first), or None."""
    probes = [f for f in failing if f.expected.coverage is not None
              and _coverage_errors(f.case, f.frame, f.expected) > 0]
    probes.sort(key=lambda f: f.case.output.width * f.case.output.height)
    probes = probes[:OFFSET_PROBES]
    if not probes:
        return None
    correct = sum(_coverage_errors(f.case, f.frame, f.expected) for f in probes)
    soon = {s: [render(shifted(f.case, *s), precision) for f in probes] for s in SHIFTS}
    left = {s: sum(_coverage_errors(f.case, f.frame, r.result()["strict"])
                   for f, r in zip(probes, soon[s], strict=True)) for s in SHIFTS}
    best = min(SHIFTS, key=lambda s: (left[s], abs(s[0]) + abs(s[1])))
    if left[best] > PROPOSE_RATIO * correct:
        return None
    sx, sy = best
    where = f"({_half(sx)}, {_half(sy)}) px"
    return Mistake(
        id="detector:offset", stage="rasterization",
        title=f"Your image is shifted by {where} (x to the right, y up)",
        looks_like=f"every edge sits {where} away from where it should: pixels are missing "
                   "on one side of each shape and extra on the other",
        fix="sample each pixel at its centre (x + ½, y + ½), not at its corner, and map "
            "NDC to the window exactly as the viewport transform says",
        reads="Course: Standard Graphics Pipeline — Rasterization; OpenGL 4.6 §14.6.1 "
              "(pixel centres at half-integers) and §13.8.1 (viewport transform)",
        transform=lambda c: shifted(c, sx, sy))


# --------------------------------------------------------------------------------------
# A transfer curve
# --------------------------------------------------------------------------------------

#: curve name → (linear → stored, stored → linear, what it is, for a student)
CURVES: dict[str, tuple[Callable[[Array], Array], Callable[[Array], Array], str]] = {
    "linear": (lambda v: v, lambda v: v, "the linear values, not encoded"),
    "srgb": (transfer.srgb_encode, transfer.srgb_decode, "sRGB-encoded values"),
    "srgb-twice": (lambda v: transfer.srgb_encode(transfer.srgb_encode(v)),
                   lambda v: transfer.srgb_decode(transfer.srgb_decode(v)),
                   "values sRGB-encoded twice"),
    "gamma-2.2": (lambda v: transfer.gamma_encode(v, 2.2),
                  lambda v: transfer.gamma_decode(v, 2.2), "v^(1/2.2)"),
    "power-2.2": (lambda v: transfer.gamma_decode(v, 2.2),
                  lambda v: transfer.gamma_encode(v, 2.2),
                  "v^2.2 (decoded where it should be encoded)"),
}


def expected_curve(case: Case) -> str:
    """The curve the case's output asks for, by :data:`CURVES` name (a power law other than
    2.2 is named ``gamma-<γ>`` and is not among the curves tried)."""
    out = case.output
    if out.encoding == "gamma":
        return f"gamma-{out.gamma:g}"
    return out.encoding


def _stored(case: Case, v: Array) -> Array:
    """Values as the case's output stores them: quantised for ``unorm8``."""
    return transfer.unorm8_value(v) if case.output.format == "unorm8" else v


def _fit(f: Failing) -> tuple[str, ...] | None:
    """The best curve per RGB channel on the covered pixels, when it fits the target's
    values (:data:`FIT_LIMIT`) far better than the case's own curve
    (:data:`PROPOSE_RATIO`); None when nothing fits better."""
    case, ref = f.case, f.expected
    sure = (np.asarray(ref.coverage) == MUST) if ref.coverage is not None \
        else np.ones(ref.color.shape[:2], dtype=bool)
    pixels = sure & covered(f.frame, case) & covered(ref, case)
    if ref.value_mask is not None:
        pixels &= np.asarray(ref.value_mask, dtype=bool)
    if int(pixels.sum()) < MIN_PIXELS:
        return None
    out = case.output
    lin = np.clip(transfer.decode(np.asarray(ref.color, np.float64), out.encoding,
                                  out.gamma)[pixels][:, :3], 0.0, 1.0)
    target = np.asarray(f.frame.color, np.float64)[pixels][:, :3]
    own = np.sqrt(((_stored(case, transfer.encode(lin, out.encoding, out.gamma))
                    - target) ** 2).mean(axis=0))
    errors = {name: np.sqrt(((_stored(case, fwd(lin)) - target) ** 2).mean(axis=0))
              for name, (fwd, _, _) in CURVES.items()}
    best = tuple(min(errors, key=lambda n, c=c: float(errors[n][c])) for c in range(3))
    expected = expected_curve(case)
    if all(b == expected for b in best):
        return None
    fits = all(float(errors[b][c]) <= min(FIT_LIMIT, PROPOSE_RATIO * float(own[c]))
               or b == expected for c, b in enumerate(best))
    return best if fits else None


def _recurved(case: Case, color: Array, curves: tuple[str, ...], forward: bool,
              asked: str) -> Array:
    """``color`` (stored) with each RGB channel's curve changed: ``forward`` turns the
    case's encoding into ``curves`` (what the mistaken renderer stores), otherwise back.
    Only a case whose output asks for the curve ``asked`` is changed: the fit was made
    on such cases, and says nothing of what the renderer does with another encoding."""
    if expected_curve(case) != asked:
        return np.asarray(color, dtype=np.float32)
    out = case.output
    c = np.asarray(color, np.float64).copy()
    lin_all = transfer.decode(c[..., :3], out.encoding, out.gamma)
    for k, name in enumerate(curves):
        if forward:
            c[..., k] = CURVES[name][0](lin_all[..., k])
        else:
            lin = CURVES[name][1](c[..., k])
            c[..., k] = transfer.encode(np.repeat(lin[..., None], 3, -1), out.encoding,
                                        out.gamma)[..., 0]
    return _stored(case, c).astype(np.float32)


def _with_color(frame: Frame, color: Array) -> Frame:
    return Frame(color=color, encoding=frame.encoding, depth=frame.depth,
                 stencil=frame.stencil, meta=dict(frame.meta))


def transfer_curve(failing: list[Failing]) -> Mistake | None:
    """The per-channel curve most failing cases fit better than their own, among the cases
    whose output asks for one encoding (the curve is fitted per encoding asked), or
    None."""
    votes = Counter((expected_curve(f.case), fit) for f in failing
                    if (fit := _fit(f)) is not None)
    if not votes:
        return None
    asked, curves = votes.most_common(1)[0][0]
    names = sorted(set(curves))
    what = " and ".join(CURVES[n][2] if n in CURVES else n for n in names)
    if len(names) > 1:
        what = ", ".join(f"{ch}: {CURVES[n][2] if n in CURVES else n}"
                         for ch, n in zip("RGB", curves, strict=True))
    wanted = CURVES[asked][2] if asked in CURVES else asked
    return Mistake(
        id="detector:transfer-curve", stage="color",
        title=f"Where the output asks for {wanted}, your stored colours are {what} of the "
              "right linear values",
        looks_like="colours too dark or too light by a curve, not by a factor: mid-tones "
                   "off, black and white right",
        fix="compute in linear light and apply the output's encoding once, at the end "
            "(the one the case asks for: linear, sRGB or the power law)",
        reads="Course: \"Let there be Light\" — HDR correction; OpenGL 4.6 §17.3.7 "
              "(sRGB conversion)",
        frame=lambda c, fr: _with_color(fr, _recurved(c, fr.color, curves, True, asked)),
        undo=lambda c, fr: _with_color(fr, _recurved(c, fr.color, curves, False, asked)))


# --------------------------------------------------------------------------------------
# Channel order and flips
# --------------------------------------------------------------------------------------

def _rgb_error(a: Array, b: Array, pixels: Array | None = None) -> float:
    d = np.abs(np.asarray(a, np.float64)[..., :3] - np.asarray(b, np.float64)[..., :3])
    if pixels is not None:
        d = d[pixels]
    return float(d.mean()) if d.size else 0.0


def _permuted(color: Array, order: tuple[int, ...]) -> Array:
    c = np.asarray(color).copy()
    c[..., :3] = np.asarray(color)[..., list(order)]
    return c


ORDERS = tuple(p for p in itertools.permutations(range(3)) if p != (0, 1, 2))


def _channel_errors(f: Failing) -> tuple[float, dict[tuple[int, ...], float]] | None:
    """The mean RGB error of the frame against the reference, as it is and with the
    reference's channels in each other order (on the pixels either covers)."""
    pixels = covered(f.frame, f.case) | covered(f.expected, f.case)
    base = _rgb_error(f.frame.color, f.expected.color, pixels)
    if base <= 1.0 / 255.0:
        return None
    return base, {p: _rgb_error(f.frame.color, _permuted(f.expected.color, p), pixels)
                  for p in ORDERS}


def channels(failing: list[Failing]) -> Mistake | None:
    """The order of the colour channels that removes most of the failing cases' error,
    summed over them (a case with one dominant hue cannot tell two orders apart alone), if
    it removes at least 1 − :data:`PROPOSE_RATIO` of it; or None."""
    measured = [e for f in failing if (e := _channel_errors(f)) is not None]
    if not measured:
        return None
    base = sum(b for b, _ in measured)
    total = {p: sum(errors[p] for _, errors in measured) for p in ORDERS}
    order = min(ORDERS, key=lambda p: total[p])
    if total[order] > PROPOSE_RATIO * base:
        return None
    inverse = tuple(int(i) for i in np.argsort(order))
    name = "".join("RGB"[i] for i in order)
    return Mistake(
        id="detector:channels", stage="color",
        title=f"Your colour channels are in the order {name}, not RGB",
        looks_like="hues are wrong while brightness and shapes are right (red where blue "
                   "should be)",
        fix=f"write the channels as R, G, B (you write {name}): check the pixel format "
            "and the order of the components you store",
        reads="OpenGL 4.6 §8.4.4.2 (pixel formats: the order of the components)",
        frame=lambda c, fr: _with_color(fr, _permuted(fr.color, order).astype(np.float32)),
        undo=lambda c, fr: _with_color(fr, _permuted(fr.color, inverse).astype(np.float32)))


#: flip name → (the axes it mirrors in an H×W image, what it looks like)
FLIPS: dict[str, tuple[tuple[int, ...], str]] = {
    "top to bottom": ((0,), "upside down"),
    "left to right": ((1,), "mirrored left to right"),
    "both ways": ((0, 1), "turned by 180°"),
}


def _flipped(frame: Frame, axes: tuple[int, ...]) -> Frame:
    def f(a: Array | None) -> Array | None:
        return None if a is None else np.flip(np.asarray(a), axes).copy()

    return Frame(color=np.flip(frame.color, axes).copy(), encoding=frame.encoding,
                 depth=f(frame.depth), stencil=f(frame.stencil), meta=dict(frame.meta))


def _flip_vote(f: Failing) -> str | None:
    base = _rgb_error(f.frame.color, f.expected.color)
    if base <= 1.0 / 255.0:
        return None
    errors = {n: _rgb_error(np.flip(f.frame.color, axes), f.expected.color)
              for n, (axes, _) in FLIPS.items()}
    best = min(errors, key=lambda n: errors[n])
    return best if errors[best] <= PROPOSE_RATIO * base else None


def flip(failing: list[Failing]) -> Mistake | None:
    """The mirroring of the image most failing cases match, or None."""
    votes = Counter(v for f in failing if (v := _flip_vote(f)) is not None)
    if not votes:
        return None
    name = votes.most_common(1)[0][0]
    axes, looks = FLIPS[name]
    return Mistake(
        id="detector:flip", stage="transform",
        title=f"Your image is flipped {name}",
        looks_like=f"the picture is {looks}; each shape is right but in the wrong place",
        fix="store the rows top row first (GL's window y points up: turn the rows when "
            "you read back) and keep x to the right",
        reads="Course: Standard Graphics Pipeline — Vertex transform (viewport transform); "
              "OpenGL 4.6 §14.6.1 (window coordinates)",
        frame=lambda c, fr: _flipped(fr, axes), undo=lambda c, fr: _flipped(fr, axes))


def detect(failing: list[Failing], precision: Precision, render: Render) -> list[Mistake]:
    """Every detector's proposal for one target's failing results (at most one each)."""
    found = [offset(failing, precision, render), transfer_curve(failing),
             channels(failing), flip(failing)]
    return [m for m in found if m is not None]
