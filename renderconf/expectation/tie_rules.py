"""Tie-rule alternatives: the reference's coverage under each consistent tie rule.

Where a target's coverage differs from the reference's along shared edges, the question is
which tie rule it follows (docs/precision.md). The reference is rendered once per rule of
:data:`renderconf.model.precision.TIE_RULES`, with the target's subpixel bits and centre
samples only; :func:`renderconf.judge.compare.suggest_tie_rule` compares the target's
coverage with each.
"""

from __future__ import annotations

from renderconf.model.case import Case
from renderconf.model.frame import ReferenceFrame
from renderconf.model.precision import DEFAULT_SUBPIXEL_BITS, TIE_RULES, Precision


def tie_rule_frames(case: Case, precision: Precision) -> dict[str, ReferenceFrame]:
    """Rule name → the reference's frame of ``case`` rasterized with that tie rule at the
    subpixel bits of ``precision`` (:data:`DEFAULT_SUBPIXEL_BITS` for floating point),
    its coverage classes worked out for that same rule (centre samples only)."""
    from renderconf.expectation.expected import expected_frame

    bits = DEFAULT_SUBPIXEL_BITS if precision.subpixel_bits is None \
        else precision.subpixel_bits
    return {rule: expected_frame(case, Precision(bits, rule), case.tolerance.profile,
                                 reference=Precision(bits, rule), tolerances=False)
            for rule in TIE_RULES}
