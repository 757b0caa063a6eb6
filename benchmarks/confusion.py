"""The confusion matrix of diagnosis over the catalogue: numbers to read (docs/diagnosis.md,
"Which mistakes the library can tell apart").

Every mistake of the catalogue is planted into the reference — the frame a renderer with
that mistake draws, :func:`renderconf.diagnosis.mistaken.frame`, exactly what the planted
targets of ``tests/mutants.py`` render — and run on the whole library: each case judged as
the runner judges it, then diagnosed (:func:`renderconf.diagnosis.matching.diagnose`) with
the whole catalogue and the detectors. The matrix says, for each planted mistake, which
mistake diagnosis names first. The diagonal is what should happen; an entry off it is a
pair of mistakes the library cannot tell apart (no case's image separates them), and a
planted mistake with no failing case is one the library does not see at all.

Four shortcuts keep it affordable, none of which changes an answer: planted frames (and
the mistaken references diagnosis asks for) are rendered once, in diagnosis worker
processes, and shared by every planted mistake; a case a transform-only mistake leaves as
it is is not rendered again (its renderer draws the reference's frame); a planted frame
equal to the reference's, array for array, gets the reference's own result instead of
being judged again (the judge would say the same); and a planted frame whose pixel counts
alone make it fail is not given the perceptual metrics, which neither its verdict nor
diagnosis reads (:func:`planted_result`).

    python benchmarks/confusion.py                    # every mistake of the catalogue
    python benchmarks/confusion.py --mistakes y-flip,blinn-for-phong --cases 'shade.*'
    python benchmarks/confusion.py --jobs 2 --json confusion.json

tests/test_diagnosis_validation.py runs :func:`confusion` and asserts its diagonal.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.diagnosis import matching
from renderconf.diagnosis.catalogue import CATALOGUE, by_id
from renderconf.diagnosis.worker import MistakePool
from renderconf.judge import needs_expectation
from renderconf.judge.validation import validate_frame
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame, identical
from renderconf.model.library import find_cases, load_library
from renderconf.running.results import Result
from renderconf.running.runner import ReferenceCache, judged

#: The planted targets declare what the reference declares (tests/mutants.py).
CAPS: Capabilities = ReferenceAdapter.capabilities
#: ``(done, total, what)``, called as the planted mistakes are run.
Progress = Callable[[int, int, str], None]


@dataclass
class Confusion:
    """What diagnosis named for each planted mistake."""

    #: planted mistake id → the findings' mistake ids, rank 1 first (a pair is "a+b", a
    #: detector "detector:…")
    named: dict[str, list[str]] = field(default_factory=dict)
    #: planted mistake id → the cases it fails or warns on
    failing: dict[str, list[str]] = field(default_factory=dict)
    #: planted mistake id → seconds spent judging and diagnosing it
    seconds: dict[str, float] = field(default_factory=dict)
    #: mistakes diagnosis could not try on a case, with why
    errors: list[str] = field(default_factory=list)

    def first(self, planted: str) -> str | None:
        """The mistake named first for ``planted`` (None: no finding)."""
        found = self.named.get(planted) or []
        return found[0] if found else None

    def unseen(self) -> list[str]:
        """Planted mistakes that fail or warn on no case of the library."""
        return [p for p in self.named if not self.failing[p]]

    def confused(self) -> list[tuple[str, str | None]]:
        """(planted, named first instead) for every planted mistake the library does see
        but diagnosis names wrongly (or not at all)."""
        return [(p, self.first(p)) for p in self.named
                if self.failing[p] and self.first(p) != p]

    def as_dict(self) -> dict[str, Any]:
        return {"named": self.named, "failing": self.failing, "seconds": self.seconds,
                "errors": self.errors, "unseen": self.unseen(),
                "confused": [list(c) for c in self.confused()]}


def judge_result(case: Case, target: str, frame: Frame, references: ReferenceCache
                 ) -> Result:
    """The result of a planted target's ``frame`` of ``case``, judged as the runner judges
    it (:func:`renderconf.running.runner.judged`)."""
    return Result.judged(judged(case, frame, CAPS, references), case_id=case.id,
                         target=target, stage=case.stage, title=case.case.title)


def planted_result(case: Case, target: str, frame: Frame, references: ReferenceCache
                   ) -> Result:
    """:func:`judge_result`, except where the pixel counts alone make the frame fail
    (:func:`renderconf.diagnosis.matching.surely_fails`, as diagnosis decides its own
    verdicts) with failing pixels: the verdict is then ``fail``, the judge's, and the
    metrics are the strict comparison's pixel counts, the only ones diagnosis reads of
    such a result (:func:`~renderconf.diagnosis.matching.bad_pixels`; the mean ΔE2000
    only where no pixel fails), without the other statistics and the perceptual metrics,
    the costly part."""
    if validate_frame(frame, case) is None and not needs_expectation(case, CAPS, frame):
        fails, metrics = matching.surely_fails(case, frame, CAPS,
                                               references.expected(case, CAPS))
        if fails and matching.bad_pixels(metrics):
            return Result(case_id=case.id, target=target, stage=case.stage,
                          title=case.case.title, verdict="fail",
                          reason="fails on its pixel counts alone", metrics=metrics)
    return judge_result(case, target, frame, references)


class Planter:
    """Plants mistakes into the reference and diagnoses them, sharing the worker pool,
    the reference cache and the reference's own frames and results between mistakes."""

    def __init__(self, cases: Sequence[Case], pool: MistakePool) -> None:
        self.cases = list(cases)
        self.pool = pool
        self.references = ReferenceCache()
        self._reference: dict[str, tuple[Frame, Result]] = {}

    def reference(self, case: Case) -> tuple[Frame, Result]:
        """The reference target's frame of ``case`` and its result."""
        if case.id not in self._reference:
            frame = ReferenceAdapter().render(case)
            self._reference[case.id] = (frame, judge_result(case, "reference", frame,
                                                            self.references))
        return self._reference[case.id]

    def results(self, mistake_id: str) -> tuple[list[Result], dict[str, Frame]]:
        """Every case's result and frame for the reference with ``mistake_id`` planted.
        A case the mistake leaves as it is (a transform-only mistake whose transform
        changes nothing in it: :func:`renderconf.diagnosis.matching.unchanged_case`) is
        drawn as the reference draws it — the same case rendered at the same precision,
        nothing else changed — so it gets the reference's frame and result unrendered."""
        spec = (mistake_id,)
        candidate = matching.Candidate(by_id(mistake_id), "catalogue", spec)
        unchanged = {c.id for c in self.cases if matching.unchanged_case(candidate, c)}
        soon = {c.id: self.pool.frame_soon(spec, c) for c in self.cases
                if c.id not in unchanged}
        results, frames = [], {}
        for case in self.cases:
            if CAPS.why_not(case):  # the planted targets claim what the reference does
                continue
            ref_frame, ref_result = self.reference(case)
            frame = ref_frame if case.id in unchanged else soon[case.id].result()
            if identical(frame, ref_frame):
                result = dataclasses.replace(ref_result, target=mistake_id)
            else:
                result = planted_result(case, mistake_id, frame, self.references)
            results.append(result)
            frames[case.id] = frame
        return results, frames

    def diagnose(self, mistake_id: str) -> tuple[list[Result], matching.Diagnosis]:
        """The results of ``mistake_id`` planted, and what diagnosis makes of them."""
        results, frames = self.results(mistake_id)
        found = matching.diagnose(self.cases, results, lambda r: frames.get(r.case_id),
                                  lambda _target: CAPS, self.references, self.pool)
        return results, found


def confusion(mistake_ids: Iterable[str] | None = None, cases: Sequence[Case] | None = None,
              jobs: int = 2, progress: Progress | None = None) -> Confusion:
    """Plant each of ``mistake_ids`` (default: the whole catalogue) into the reference, run
    it on ``cases`` (default: the library) and diagnose it."""
    ids = [m.id for m in CATALOGUE] if mistake_ids is None else list(mistake_ids)
    out = Confusion()
    with MistakePool(jobs) as pool:
        planter = Planter(load_library() if cases is None else cases, pool)
        for k, mistake_id in enumerate(ids):
            t0 = time.perf_counter()
            results, found = planter.diagnose(mistake_id)
            ranked = sorted((f for f in found.findings if f.target == mistake_id),
                            key=lambda f: f.rank)
            out.named[mistake_id] = [f.mistake for f in ranked]
            out.failing[mistake_id] = [r.case_id for r in results
                                       if r.verdict in matching.FAILING]
            out.errors.extend(found.errors)
            out.seconds[mistake_id] = round(time.perf_counter() - t0, 3)
            if progress is not None:
                progress(k + 1, len(ids), mistake_id)
    return out


def matrix_lines(c: Confusion) -> list[str]:
    """The matrix as text: one row per planted mistake with what was named first (and
    second), the failing cases and the time; then the pairs off the diagonal."""
    width = max([len(p) for p in c.named] + [12])
    lines = [f"{'planted':<{width}}  {'named first':<{width}}  {'then':<{width}}  "
             f"{'failing':>7}  {'seconds':>7}"]
    for p, named in c.named.items():
        first = named[0] if named else "—"
        then = named[1] if len(named) > 1 else ""
        mark = " " if first == p else "✗" if c.failing[p] else "∅"
        lines.append(f"{p:<{width}}  {first:<{width}}{mark} {then:<{width}}  "
                     f"{len(c.failing[p]):>7}  {c.seconds[p]:>7.1f}")
    right = sum(1 for p in c.named if c.first(p) == p)
    lines += ["", f"named first correctly: {right} of {len(c.named)}; "
              f"not seen by any case: {len(c.unseen())}; confused: {len(c.confused())}"]
    for p, named in c.confused():
        lines.append(f"  {p} is named as {named or 'nothing'}")
    for p in c.unseen():
        lines.append(f"  {p} fails no case of the library")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mistakes", help="comma-separated catalogue ids (default: all)")
    parser.add_argument("--cases", nargs="*", default=None,
                        help="case ids or globs (default: the whole library)")
    parser.add_argument("--jobs", type=int, default=2, help="diagnosis worker processes")
    parser.add_argument("--json", help="also write the matrix as JSON to this file")
    args = parser.parse_args(argv)
    ids = args.mistakes.split(",") if args.mistakes else None
    cases = find_cases(args.cases) if args.cases else None
    t0 = time.perf_counter()

    def tell(done: int, total: int, what: str) -> None:
        print(f"[{done}/{total}] {what}  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    result = confusion(ids, cases, args.jobs, tell)
    print("\n".join(matrix_lines(result)))
    total = sum(result.seconds.values())
    print(f"\n{len(result.named)} mistakes planted, {total:.1f} s in all, "
          f"{total / max(len(result.named), 1):.1f} s per planted mistake")
    if result.errors:
        print(f"not tried ({len(result.errors)}): " + "; ".join(result.errors[:10]))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result.as_dict(), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
