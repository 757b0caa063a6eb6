"""What diagnosis works with: a known :class:`Mistake` and the :class:`Finding` that names
one for a target (docs/diagnosis.md).

A mistake is a named, documented variant of the reference pipeline — the classic error of
one stage — made by the most honest means there is, in this order:

1. ``transform``: the case as the mistaken renderer reads it (k_l and k_q swapped, the spot
   exponent ignored, ``blinn-phong`` drawn where ``phong`` was asked …), rendered by the
   unchanged reference; ``precision``, when set, is how the mistaken renderer rasterizes
   (another tie rule);
2. ``patches``: reference functions replaced while the mistaken frame is rendered —
   ``(module, attribute, replacement)``, e.g. ``("renderconf.reference_impl.clip",
   "clip_triangles", no_near_plane)`` — applied only in a diagnosis worker process, never
   where the real reference renders;
3. ``frame``: a mistake made to a finished frame (rows stored bottom-up, channels swapped,
   the encoding applied twice); ``undo`` is its inverse, and the mistake is recognised by
   undoing it on the *target's* frame and judging the result against the correct
   reference.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision

#: The pipeline stages, as the case library groups cases (docs/design.md §2).
STAGES = ("transform", "culling", "clipping", "rasterization", "interpolation", "shading",
          "visibility", "color")


@dataclass(frozen=True)
class Mistake:
    """One known mistake: who, what it looks like, what to change, where to read; and how
    the reference makes it (one of ``transform``/``precision``, ``patches``, ``undo``)."""

    id: str  # kebab-case, stable: "pixel-corner-sampling"
    stage: str  # one of STAGES
    title: str  # a short sentence: "Samples each pixel at its corner, not its centre"
    looks_like: str  # what a student sees in the images
    fix: str  # what to change in the renderer
    reads: str  # the course slide or spec section it breaks
    transform: Callable[[Case], Case] | None = None
    precision: Precision | None = None
    patches: tuple[tuple[str, str, Callable[..., Any]], ...] = ()
    frame: Callable[[Case, Frame], Frame] | None = None  # what it does to a correct frame
    undo: Callable[[Case, Frame], Frame] | None = None  # the inverse, on a target's frame
    #: capability names a target must have for the mistake to be possible at all
    needs: frozenset[str] = field(default_factory=frozenset)

    @property
    def kind(self) -> str:
        """``case``, ``patch`` or ``frame``: how the mistake is made."""
        if self.frame is not None:
            return "frame"
        return "patch" if self.patches else "case"


@dataclass
class Finding:
    """A mistake (or a detector's result) named for one target across a run."""

    target: str
    mistake: str  # a Mistake id, or a detector's id ("detector:offset", …)
    title: str
    explanation: str  # for a student: what is wrong, what to change, where to read
    fix: str
    reads: str
    explains: list[str]  # case ids whose failure or warning it accounts for
    contradicts: list[str]  # case ids the target passes that the mistake would break
    confidence: float  # 0..1
    rank: int = 1
    kind: str = "catalogue"  # catalogue | pair | detector
    parts: list[str] = field(default_factory=list)  # the mistake ids of a pair

    def as_dict(self) -> dict[str, Any]:
        return {"target": self.target, "mistake": self.mistake, "title": self.title,
                "explanation": self.explanation, "fix": self.fix, "reads": self.reads,
                "explains": list(self.explains), "contradicts": list(self.contradicts),
                "confidence": self.confidence, "rank": self.rank, "kind": self.kind,
                "parts": list(self.parts)}
