"""A rasterizer's precision: how finely it snaps window coordinates and how it breaks ties.

One type, :class:`Precision`, says it everywhere: what a target declares in its
capabilities or its renderer file, how the reference rasterizes, what the expected frame's
coverage classes are worked out for, and what a rubric requires (docs/precision.md,
docs/design.md "The precision model").

- ``subpixel_bits`` — window coordinates are snapped to a grid of ``2^-b`` pixel; None
  means unsnapped floating point (a ray tracer).
- ``tie_rule`` — which edges own a pixel centre that lies exactly on them, in GL's y-up
  window space; None means unknown (every centre exactly on an edge may then go either
  way).
"""

from __future__ import annotations

from dataclasses import dataclass

#: The consistent tie rules, by name: (horizontal preference: +1 left edges in, −1 right
#: edges in; vertical preference: +1 bottom edges in, −1 top edges in), y-up window space.
#: ``left-bottom`` is GL's ("top-left" in y-down image terms).
TIE_RULES: dict[str, tuple[int, int]] = {
    "left-bottom": (1, 1),
    "left-top": (1, -1),
    "right-bottom": (-1, 1),
    "right-top": (-1, -1),
}
DEFAULT_TIE_RULE = "left-bottom"
#: Mesa's llvmpipe and the Khronos reference rasterizer snap to 8 bits.
DEFAULT_SUBPIXEL_BITS = 8
#: The most subpixel bits a target may declare (coordinates stay exact in int64).
MAX_SUBPIXEL_BITS = 16


@dataclass(frozen=True)
class Precision:
    """What a rasterizer declares: subpixel bits (None: floating point) and a tie rule
    (None: unknown). The default is GL's: 8 bits, ``left-bottom``."""

    subpixel_bits: int | None = DEFAULT_SUBPIXEL_BITS
    tie_rule: str | None = DEFAULT_TIE_RULE

    def __post_init__(self) -> None:
        bits = self.subpixel_bits
        if bits is not None and (isinstance(bits, bool) or not isinstance(bits, int)
                                 or not 0 <= bits <= MAX_SUBPIXEL_BITS):
            raise ValueError(f"subpixel_bits: expected an integer 0..{MAX_SUBPIXEL_BITS} "
                             f"or None (floating point), got {bits!r}")
        if self.tie_rule is not None and self.tie_rule not in TIE_RULES:
            raise ValueError(f"tie_rule: expected one of {', '.join(TIE_RULES)} or None "
                             f"(unknown), got {self.tie_rule!r}")

    @property
    def snapped(self) -> bool:
        """Whether window coordinates are snapped to a fixed-point grid."""
        return self.subpixel_bits is not None

    def as_dict(self) -> dict[str, int | str | None]:
        """The JSON form, as results and renderer files write it."""
        return {"subpixel_bits": self.subpixel_bits, "tie_rule": self.tie_rule}

    def describe(self) -> str:
        """``8 subpixel bits, left-bottom`` — for people."""
        bits = "float" if self.subpixel_bits is None else str(self.subpixel_bits)
        return f"{bits} subpixel bits, {self.tie_rule or 'unknown tie rule'}"


#: GL's precision, the reference's own.
GL = Precision()
