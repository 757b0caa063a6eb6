"""The reference with a mistake: what a renderer that makes it draws, and what a target
that makes it is expected to draw (docs/diagnosis.md, "How a mistake is made").

A :class:`~renderconf.diagnosis.model.Mistake` is made by its transform (the case as the
mistaken renderer reads it), its precision (another tie rule), its patches (reference
functions replaced while it renders) and its frame step (a change to the finished frame,
with its inverse). This module applies them:

- :func:`applied` — the patches, for the duration of a ``with`` block, restored in
  ``finally``. Patching replaces module attributes for the whole process, so it is refused
  unless the process allowed it (:func:`allow_patches`): a diagnosis worker does so in its
  initializer, a test may; a process where the real reference renders for judging (the
  runner, whose reference cache is shared between threads) never does (docs/design.md §8.1);
- :func:`mistaken_case`, :func:`frame` (the mistaken renderer's frame: planted-mistake
  targets), :func:`expected` (the mistaken expected frame, with coverage classes and
  intervals, that a target's frame is judged against), :func:`undone` (a frame step undone
  on a target's frame);
- :func:`combined` — two mistakes made together (the matching tries pairs).
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.diagnosis.model import Mistake
from renderconf.expectation import expected_frames, reference_precision
from renderconf.model.case import Case
from renderconf.model.frame import Frame, ReferenceFrame
from renderconf.model.precision import GL, Precision
from renderconf.reference_impl.pipeline import render

_patches_allowed = False


class PatchesNotAllowed(RuntimeError):
    """Raised by :func:`applied` for a mistake with patches in a process that has not
    called :func:`allow_patches`."""


def allow_patches(allowed: bool = True) -> None:
    """Let this process apply mistakes' patches (:func:`applied`) — or, with ``False``,
    stop it again. Call it only in a process where no reference renders for judging: a
    diagnosis worker's initializer, a planted-mistake target's worker, a test."""
    global _patches_allowed
    _patches_allowed = allowed


def patches_allowed() -> bool:
    """Whether this process may apply patches (:func:`allow_patches`)."""
    return _patches_allowed


@contextlib.contextmanager
def applied(mistake: Mistake) -> Iterator[None]:
    """The mistake's patches in place for the duration of the block (each
    ``(module name, attribute, replacement)``), the originals restored in ``finally``, in
    reverse order. A mistake without patches changes nothing and may be used anywhere;
    one with patches raises :class:`PatchesNotAllowed` unless the process allowed them."""
    if not mistake.patches:
        yield
        return
    if not _patches_allowed:
        raise PatchesNotAllowed(
            f"mistake {mistake.id!r} replaces reference functions, which is allowed only in "
            f"a diagnosis worker process (or one that called allow_patches()): a patched "
            f"reference would corrupt the verdicts of anything rendering beside it")
    saved: list[tuple[Any, str, Any]] = []
    try:
        for module_name, attribute, replacement in mistake.patches:
            module = importlib.import_module(module_name)
            if not hasattr(module, attribute):
                raise AttributeError(f"mistake {mistake.id!r}: {module_name} has no "
                                     f"attribute {attribute!r} to replace")
            saved.append((module, attribute, getattr(module, attribute)))
            setattr(module, attribute, replacement)
        yield
    finally:
        for module, attribute, original in reversed(saved):
            setattr(module, attribute, original)


def mistaken_case(mistake: Mistake, case: Case) -> Case:
    """The case as a renderer with the mistake reads it (the case itself when the mistake
    has no transform)."""
    return mistake.transform(case) if mistake.transform is not None else case


def _precisions(mistake: Mistake, target: Precision) -> tuple[Precision, Precision]:
    """(what the coverage classes are worked out for, how the reference rasterizes): the
    target's own and the reference's for it (:func:`reference_precision`), or with the
    mistake's tie rule in both, at the target's subpixel bits (GL's where the target does
    not snap: the reference always does)."""
    if mistake.precision is None:
        return target, reference_precision(target)
    tie = mistake.precision.tie_rule
    bits = target.subpixel_bits if target.subpixel_bits is not None else GL.subpixel_bits
    return Precision(target.subpixel_bits, tie), Precision(bits, tie)


def frame(mistake: Mistake, case: Case) -> Frame:
    """What a renderer with the mistake draws for ``case``: the reference's frame of the
    mistaken case, rasterized with the mistake's precision, under its patches, then its
    frame step. The frame says the case's encoding, as the mistaken renderer would."""
    with applied(mistake):
        ref = render(mistaken_case(mistake, case), mistake.precision or GL).frame
    out = Frame(color=ref.color, encoding=case.output.encoding, depth=ref.depth,
                stencil=ref.stencil, meta={**ref.meta, "mistake": mistake.id})
    return mistake.frame(case, out) if mistake.frame is not None else out


def expected(mistake: Mistake, case: Case, precision: Precision, profile: str
             ) -> ReferenceFrame:
    """The expected frame (image, coverage classes, intervals) of a target declaring
    ``precision`` that makes the mistake, for the tolerance ``profile``
    (:func:`renderconf.expectation.expected_frame` on the mistaken case, under the
    mistake's patches, with its tie rule when it sets one). A frame step is not part of
    it: a mistake with one is recognised by undoing it on the target's frame
    (:func:`undone`) and judging that against this frame — the correct reference's, for a
    mistake that is a frame step alone."""
    return expected_all(mistake, case, precision, (profile,))[profile]


def expected_all(mistake: Mistake, case: Case, precision: Precision,
                 profiles: tuple[str, ...]) -> dict[str, ReferenceFrame]:
    """:func:`expected` for each of ``profiles``, from one render of the mistaken case
    (:func:`renderconf.expectation.expected_frames`)."""
    target, reference = _precisions(mistake, precision)
    with applied(mistake):
        frames = expected_frames(mistaken_case(mistake, case), target, profiles,
                                 reference=reference)
    for out in frames.values():
        out.encoding = case.output.encoding
        out.meta = {**out.meta, "mistake": mistake.id,
                    "target_precision": precision.as_dict()}
    return frames


def undone(mistake: Mistake, case: Case, target_frame: Frame) -> Frame:
    """A target's frame with the mistake's frame step undone (a new frame; the input is
    not changed). Raises ValueError for a mistake without a frame step."""
    if mistake.undo is None:
        raise ValueError(f"mistake {mistake.id!r} has no frame step to undo (it is a "
                         f"{mistake.kind} mistake: judge against expected() instead)")
    return mistake.undo(case, copy_frame(target_frame))


def copy_frame(f: Frame) -> Frame:
    """A deep copy of a frame's arrays (frame steps may then change them in place)."""
    def c(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.array(a, copy=True)

    return Frame(color=np.array(f.color, copy=True), encoding=f.encoding, depth=c(f.depth),
                 stencil=c(f.stencil), meta=dict(f.meta), samples=c(f.samples))


# --------------------------------------------------------------------------------------
# Pairs
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Then:
    """``second(first(case))``: two case transforms in order."""

    first: Callable[[Case], Case]
    second: Callable[[Case], Case]

    def __call__(self, case: Case) -> Case:
        return self.second(self.first(case))


@dataclass(frozen=True)
class _ThenFrame:
    """``second(case, first(case, frame))``: two frame steps in order."""

    first: Callable[[Case, Frame], Frame]
    second: Callable[[Case, Frame], Frame]

    def __call__(self, case: Case, f: Frame) -> Frame:
        return self.second(case, self.first(case, f))


def _chain(a: Any, b: Any, make: Callable[[Any, Any], Any]) -> Any:
    if a is None or b is None:
        return a if b is None else b
    return make(a, b)


def combined(a: Mistake, b: Mistake) -> Mistake:
    """Both mistakes at once, ``a`` first: transforms composed, patches united, frame
    steps chained (and undone in the reverse order). Raises ValueError when the two cannot
    be made together: both replace the same reference function, or both set a tie rule."""
    if a.id == b.id:
        raise ValueError(f"cannot combine mistake {a.id!r} with itself")
    clash = {(m, attr) for m, attr, _ in a.patches} & {(m, attr) for m, attr, _ in b.patches}
    if clash:
        names = ", ".join(f"{m}.{attr}" for m, attr in sorted(clash))
        raise ValueError(f"mistakes {a.id!r} and {b.id!r} both replace {names}")
    if a.precision is not None and b.precision is not None:
        raise ValueError(f"mistakes {a.id!r} and {b.id!r} both set how triangles are "
                         f"rasterized")
    return Mistake(
        id=f"{a.id}+{b.id}", stage=a.stage, title=f"{a.title}; and {b.title[:1].lower()}"
        f"{b.title[1:]}", looks_like=f"{a.looks_like} {b.looks_like}",
        fix=f"{a.fix} {b.fix}", reads=f"{a.reads} {b.reads}",
        transform=_chain(a.transform, b.transform, _Then),
        precision=a.precision or b.precision, patches=a.patches + b.patches,
        frame=_chain(a.frame, b.frame, _ThenFrame),
        undo=_chain(b.undo, a.undo, _ThenFrame), needs=a.needs | b.needs)
