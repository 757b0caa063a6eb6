"""The verdict: what the judge says of one target's frame of one case.

:func:`renderconf.judge.judge` makes it (the only place one is made from a frame); the
runner carries it into the case's result (:class:`renderconf.running.results.Result`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Every verdict a result can have: the judge gives the first three (and ``error`` for a
#: frame it cannot judge); the runner ``not-supported`` and ``error`` for a case that was
#: never judged.
VERDICTS = ("pass", "warn", "fail", "not-supported", "error")


@dataclass
class Check:
    """One threshold of a verdict policy, applied: ``passed`` is ``value <= limit``."""

    name: str  # e.g. "coverage.missed_must", "value.outside", "deltae.p95"
    value: float
    limit: float
    passed: bool
    policy: str  # the tier: renderconf.model.profiles.TIERS
    reason: str  # why the limit is what it is

    @property
    def margin(self) -> float:
        return self.limit - self.value


@dataclass
class Verdict:
    """``verdict`` (pass | warn | fail | error), ``reason`` (one line: the first failures,
    or for ``warn`` the strict checks missed), every ``check`` of every tier of the
    profile, the ``failures`` (sentences naming pixels and numbers), and the ``metrics``
    and per-pixel ``maps`` of the comparison with the strict reference (the statistical
    test's beside them)."""

    verdict: str
    reason: str = ""
    checks: list[Check] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)
    maps: dict[str, np.ndarray] = field(default_factory=dict)
