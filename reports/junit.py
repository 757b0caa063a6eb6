"""JUnit XML for a run: one ``<testsuite>`` per target, one ``<testcase>`` per case.

``classname`` is the case's stage and ``name`` its id, so CI systems group the cases by
stage. Verdicts map to JUnit as: ``fail`` → ``<failure>`` (message = the reason, text = the
failures, one a line), ``error`` → ``<error>`` (message = the reason, text = the failures and
the log), ``not-supported`` → ``<skipped>`` (message = the reason), ``warn`` → a passing test
whose ``<system-out>`` says it warned and why, ``pass`` → a passing test.

A ``fail`` or ``error`` that does not gate the run (:mod:`.standing`) is never a
``<failure>`` or ``<error>``: it is ``<skipped>`` whose message says why it does not count
— ``informative: fail: <reason>`` on an informative target, ``known failure (baseline):
fail: …`` or ``flaky (baseline): …`` under a baseline — with the failures as its text, so
that CI reading the file agrees with ``run``'s exit status. A baseline's ``new`` failure is a
``<failure>``; a ``fixed`` case passes and its ``<system-out>`` says ``pass (fixed)``.

Each test case carries ``<properties>``: title, verdict, stage, standing (its word, e.g.
"fail (informative)"), informative (true/false), baseline (when set) and the key metrics
it has (:data:`KEY_METRICS`: ``deltae_p95``, ``ssim_mean``, ``flip_mean``, …). The suite
of an informative target (:func:`.standing.informative_target`) has the suite property
``informative`` = true.

Where diagnosis named the known mistake a failing or warning frame matches
(``Result.diagnosis``, docs/diagnosis.md), the test case also carries ``likely_cause`` (the
mistake's id), ``likely_cause_title``, ``likely_cause_fix`` and ``likely_cause_reads``, and
the message of its ``<failure>`` or ``<error>`` ends with ``likely cause: <title> — <fix>``.
A target with findings (``Run.findings``) has a suite-level property ``likely_causes``
naming its most likely ones.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

from renderconf.running.results import Result, Run, write_atomic

from . import causes, standing

# Characters XML 1.0 cannot hold at all (even escaped): most C0 controls, surrogates,
# U+FFFE/U+FFFF. A target's log (ANSI colours, stray NULs) can contain them.
_NOT_XML = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_text(text: str) -> str:
    """``text`` with the characters XML cannot represent written as ``\\xNN`` escapes."""
    return _NOT_XML.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


def _seconds(result: Result) -> float:
    return float(sum(v for v in result.seconds.values() if isinstance(v, int | float)))


#: The key metrics written as test case properties: (property, metrics section, key).
KEY_METRICS: tuple[tuple[str, str, str], ...] = (
    ("deltae_p95", "deltae", "p95"), ("deltae_max", "deltae", "max"),
    ("ssim_mean", "ssim", "mean"), ("flip_mean", "flip", "mean"),
    ("value_outside", "value", "outside"), ("coverage_missed_must", "coverage", "missed_must"),
    ("coverage_extra_must_not", "coverage", "extra_must_not"),
)

#: How the message of a ``<skipped>`` that stands for a failure that does not gate begins.
NOT_GATING = {"informative": "informative", "known": "known failure (baseline)",
              "flaky": "flaky (baseline)"}


def _metric_text(value: object) -> str:
    """A metric as a property value: integers as they are, floats to 6 significant
    digits."""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _properties(case: ET.Element, r: Result, st: standing.Standing) -> ET.Element:
    """The test case's properties: title, verdict, stage, standing, informative, the
    baseline's word when there is one, and the :data:`KEY_METRICS` the result has."""
    props = ET.SubElement(case, "properties")
    rows = [("title", r.title), ("verdict", r.verdict), ("stage", r.stage),
            ("standing", st.label), ("informative", "true" if r.informative else "false")]
    if r.baseline:
        rows.append(("baseline", r.baseline))
    for name, section, key in KEY_METRICS:
        table = r.metrics.get(section)
        value = table.get(key) if isinstance(table, dict) else None
        if isinstance(value, int | float) and not isinstance(value, bool):
            rows.append((name, _metric_text(value)))
    for name, value in rows:
        ET.SubElement(props, "property", name=name, value=xml_text(value))
    return props


def _testcase(suite: ET.Element, r: Result) -> str:
    """Append ``r`` to ``suite``; returns the JUnit outcome (pass/failure/error/skipped).

    A failure that does not gate (:mod:`.standing`: an informative target's, or one a
    baseline expects) is ``<skipped>``, its message saying why it does not count, so that
    CI reading the file agrees with ``run``'s exit status."""
    case = ET.SubElement(suite, "testcase", classname=xml_text(r.stage or "unknown"),
                         name=xml_text(r.case_id), time=f"{_seconds(r):.3f}")
    st = standing.standing(r)
    props = _properties(case, r, st)
    cause = causes.diagnosis_view(r.diagnosis) if r.verdict in ("fail", "error", "warn") \
        else None
    message = r.reason
    if cause is not None:
        for name, key in (("likely_cause", "mistake"), ("likely_cause_title", "title"),
                          ("likely_cause_fix", "fix"), ("likely_cause_reads", "reads")):
            ET.SubElement(props, "property", name=name, value=xml_text(cause[key]))
        line = f"likely cause: {causes.cause_line(r.diagnosis)}"
        message = f"{r.reason}; {line}" if r.reason else line
    failures = "\n".join(r.failures)
    if st.key in NOT_GATING:
        el = ET.SubElement(case, "skipped", message=xml_text(
            f"{NOT_GATING[st.key]}: {r.verdict}" + (f": {message}" if message else "")))
        el.text = xml_text(failures) if failures else None
        return "skipped"
    if r.verdict == "fail":
        el = ET.SubElement(case, "failure", message=xml_text(message), type="fail")
        el.text = xml_text(failures)
        return "failure"
    if r.verdict == "error":
        el = ET.SubElement(case, "error", message=xml_text(message), type="error")
        parts = [p for p in (failures, r.log) if p]
        el.text = xml_text("\n\n".join(parts))
        return "error"
    if r.verdict == "not-supported":
        ET.SubElement(case, "skipped", message=xml_text(r.reason))
        return "skipped"
    lines = [f"{st.label}: {r.reason}" if r.reason else st.label, *r.failures,
             *causes.cause_lines(r.diagnosis)]
    if r.verdict == "warn" or st.key == "fixed":
        ET.SubElement(case, "system-out").text = xml_text("\n".join(lines))
    return "pass"


def junit_tree(run: Run) -> ET.ElementTree:
    """The JUnit document of ``run`` (targets in order of first appearance)."""
    root = ET.Element("testsuites", name="renderconf")
    by_target: dict[str, list[Result]] = {}
    for r in run.results:
        by_target.setdefault(r.target, []).append(r)
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    total_time = 0.0
    for target, results in by_target.items():
        suite = ET.SubElement(root, "testsuite", name=xml_text(target))
        top = causes.summary(causes.target_findings(run.findings, target))
        rows = [("likely_causes", top)] if top else []
        if standing.informative_target(results):
            rows.append(("informative", "true"))
        if rows:  # suite properties come before the test cases (the JUnit schema)
            props = ET.SubElement(suite, "properties")
            for name, value in rows:
                ET.SubElement(props, "property", name=name, value=xml_text(value))
        counts = {"failure": 0, "error": 0, "skipped": 0, "pass": 0}
        for r in sorted(results, key=lambda r: (r.stage, r.case_id)):
            counts[_testcase(suite, r)] += 1
        seconds = sum(_seconds(r) for r in results)
        total_time += seconds
        suite.set("tests", str(len(results)))
        suite.set("failures", str(counts["failure"]))
        suite.set("errors", str(counts["error"]))
        suite.set("skipped", str(counts["skipped"]))
        suite.set("time", f"{seconds:.3f}")
        stamp = run.meta.get("time")
        if isinstance(stamp, str):
            suite.set("timestamp", xml_text(stamp))
        totals["tests"] += len(results)
        totals["failures"] += counts["failure"]
        totals["errors"] += counts["error"]
        totals["skipped"] += counts["skipped"]
    for key, value in totals.items():
        root.set(key, str(value))
    root.set("time", f"{total_time:.3f}")
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(run: Run, path: str | Path) -> Path:
    """Write ``run`` as JUnit XML to ``path`` (UTF-8, with an XML declaration); returns it."""
    tree = junit_tree(run)
    return write_atomic(Path(path), lambda f: tree.write(f, encoding="utf-8",
                                                         xml_declaration=True))
