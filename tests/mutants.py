"""Known-bad renderers: the reference with one mistake of the catalogue each (suite
sensitivity, planted-mistake targets).

Every mistake of :data:`renderconf.diagnosis.catalogue.CATALOGUE` becomes a target like
:class:`~renderconf.adapters.reference.ReferenceAdapter` (same protocol, same capabilities)
whose ``name`` is the mistake's id, whose ``stage`` is its stage and whose
``description`` is its title; it renders what
:func:`renderconf.diagnosis.mistaken.frame` says a renderer with that mistake draws. The
class of a mistake is named after its id in CamelCase (``no-srgb-encoding`` →
``NoSrgbEncoding``), so a run can use one as a target: ``--target mutants:NoSrgbEncoding``
with this folder on ``sys.path``. Such a target renders in a worker process of its own
(docs/design.md §8.1), where it may patch the reference (renderconf.diagnosis.mistaken).
"""

from __future__ import annotations

import multiprocessing
from typing import ClassVar

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.diagnosis import mistaken
from renderconf.diagnosis.catalogue import CATALOGUE, by_id
from renderconf.diagnosis.model import Mistake
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame


class Mutant:
    """The reference pipeline as a target, with the catalogue's mistake ``mistake_id``."""

    mistake_id: ClassVar[str] = ""
    name: ClassVar[str] = "mutant"
    stage: ClassVar[str] = ""
    description: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = ReferenceAdapter.capabilities

    def __init__(self) -> None:
        if multiprocessing.parent_process() is not None:
            mistaken.allow_patches()  # a target's own worker: no reference judges here

    @property
    def mistake(self) -> Mistake:
        return by_id(self.mistake_id)

    def available(self) -> tuple[bool, str]:
        return True, f"the reference with one mistake: {self.description}"

    def info(self) -> dict[str, str]:
        return {**ReferenceAdapter().info(), "renderer": f"mutant {self.name}",
                "mistake": self.description}

    def render(self, case: Case) -> Frame:
        frame = mistaken.frame(self.mistake, case)
        frame.meta = {**frame.meta, "renderer": f"mutant {self.name}"}
        return frame

    def close(self) -> None:
        pass


def class_name(mistake_id: str) -> str:
    """``no-srgb-encoding`` → ``NoSrgbEncoding``; a digit after a dash keeps a ``_``
    (``gamma-2-2-for-srgb`` → ``Gamma_2_2ForSrgb``)."""
    out = ""
    for part in mistake_id.split("-"):
        out += ("_" + part) if part[:1].isdigit() else part.capitalize()
    return out


def _mutant(mistake: Mistake) -> type[Mutant]:
    return type(class_name(mistake.id), (Mutant,), {
        "mistake_id": mistake.id, "name": mistake.id, "stage": mistake.stage,
        "description": mistake.title, "__module__": __name__,
        "__doc__": f"The reference, except that it {mistake.title[:1].lower()}"
                   f"{mistake.title[1:]}."})


#: Every mutant, in catalogue (pipeline) order.
MUTANTS: tuple[type[Mutant], ...] = tuple(_mutant(m) for m in CATALOGUE)
globals().update({cls.__name__: cls for cls in MUTANTS})

__all__ = ["MUTANTS", "Mutant", "class_name", *(cls.__name__ for cls in MUTANTS)]
