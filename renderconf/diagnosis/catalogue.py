"""The catalogue of known mistakes: every classic error of each pipeline stage that
diagnosis can name (docs/diagnosis.md, "The catalogue").

The entries live by stage in ``mistakes_<stage>.py``; :data:`CATALOGUE` holds them all in
pipeline order (the order of :data:`~renderconf.diagnosis.model.STAGES`, then the order of
each module), which is stable: reports and rankings list mistakes in it.
"""

from __future__ import annotations

from renderconf.diagnosis import (
    mistakes_clipping,
    mistakes_color,
    mistakes_culling,
    mistakes_interpolation,
    mistakes_rasterization,
    mistakes_shading,
    mistakes_transform,
    mistakes_visibility,
)
from renderconf.diagnosis.model import STAGES, Mistake

_BY_STAGE = {
    "transform": mistakes_transform.MISTAKES,
    "culling": mistakes_culling.MISTAKES,
    "clipping": mistakes_clipping.MISTAKES,
    "rasterization": mistakes_rasterization.MISTAKES,
    "interpolation": mistakes_interpolation.MISTAKES,
    "shading": mistakes_shading.MISTAKES,
    "visibility": mistakes_visibility.MISTAKES,
    "color": mistakes_color.MISTAKES,
}
assert tuple(_BY_STAGE) == STAGES

#: Every known mistake, in pipeline order.
CATALOGUE: tuple[Mistake, ...] = tuple(m for stage in STAGES for m in _BY_STAGE[stage])

_INDEX: dict[str, Mistake] = {m.id: m for m in CATALOGUE}
assert len(_INDEX) == len(CATALOGUE), "mistake ids must be unique"


class UnknownMistake(KeyError):
    """A mistake id the catalogue does not hold; the message names the known ones."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown mistake"


def by_id(mistake_id: str) -> Mistake:
    """The catalogue's mistake called ``mistake_id``; :class:`UnknownMistake` (a KeyError)
    naming the known ids when there is none."""
    try:
        return _INDEX[mistake_id]
    except KeyError:
        raise UnknownMistake(f"unknown mistake {mistake_id!r}; the catalogue knows: "
                             f"{', '.join(_INDEX)}") from None


def ids() -> tuple[str, ...]:
    """Every mistake id, in catalogue order."""
    return tuple(_INDEX)
