"""How a result stands for the run, in one place for the HTML report and JUnit XML.

A result *gates* the run when it is ``fail`` or ``error`` on a target whose verdicts count
(``Result.informative`` false) and no baseline expects it (``Result.baseline`` neither
``known`` nor ``flaky``): exactly the results that make ``renderconf run`` exit 1
(docs/design.md §7). Everything else informs: an informative target's failure, a failure a
baseline expects, a flaky case. Each standing has a word for people, so that a failure that
does not count never looks like one that does.

=================================  =================  ======================  =====
verdict and fields                 key (CSS, JUnit)   label                   gates
=================================  =================  ======================  =====
fail/error, informative            ``informative``    "fail (informative)"    no
fail/error, baseline "known"       ``known``          "known fail"            no
fail/error, baseline "flaky"       ``flaky``          "flaky"                 no
fail/error, baseline "new"         the verdict        "fail (new)"            yes
fail/error otherwise               the verdict        "fail"                  yes
pass, baseline "fixed"             ``fixed``          "pass (fixed)"          no
warn, informative                  ``warn``           "warn (informative)"    no
anything else                      the verdict        the verdict             no
=================================  =================  ======================  =====
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from renderconf.running.results import FAILING, VERDICT_ORDER, Result


@dataclass(frozen=True)
class Standing:
    """A result's standing: ``key`` names its style, ``label`` is its word for people,
    ``gates`` whether it counts against the run."""

    key: str
    label: str
    gates: bool

    @property
    def order(self) -> int:
        """Its place when sorting worst first (:data:`VERDICT_ORDER`): a failure that gates
        ranks as its verdict, one that does not ranks with the warnings, a fixed one with
        the passes."""
        return VERDICT_ORDER.get(self.key, VERDICT_ORDER["pass" if self.key == "fixed"
                                                         else "warn"])


def standing(r: Result) -> Standing:
    """The standing of ``r`` by the table of this module."""
    v = r.verdict
    if v in FAILING:
        if r.informative:
            return Standing("informative", f"{v} (informative)", False)
        if r.baseline == "known":
            return Standing("known", f"known {v}", False)
        if r.baseline == "flaky":
            return Standing("flaky", "flaky", False)
        return Standing(v, f"{v} (new)" if r.baseline == "new" else v, r.gates)
    if v == "pass" and r.baseline == "fixed":
        return Standing("fixed", "pass (fixed)", False)
    if v == "warn" and r.informative:
        return Standing("warn", "warn (informative)", False)
    return Standing(v, v, False)


def failing_cases(results: Iterable[Result]) -> list[str]:
    """The cases, in order of first appearance, with at least one result that gates."""
    return list(dict.fromkeys(r.case_id for r in results if r.gates))


def informative_target(results: Iterable[Result]) -> bool:
    """Whether the results of one target are an informative target's: every judged one
    (not ``not-supported``, which is decided before the target's verdicts are marked) is
    informative, and there is at least one."""
    judged = [r for r in results if r.verdict != "not-supported"]
    return bool(judged) and all(r.informative for r in judged)
