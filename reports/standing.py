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

from dataclasses import dataclass

from renderconf.running.results import (  # noqa: F401  (the rule of the run, re-exported)
    FAILING,
    VERDICT_ORDER,
    Result,
    failing_cases,
    informative_target,
)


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
