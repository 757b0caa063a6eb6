"""The cost of diagnosis (docs/diagnosis.md) on a run where a target fails about half the
library: a planted-mistake target — the reference with one catalogue mistake
(renderconf.diagnosis.mistaken.frame, rendered in the diagnosis pool, so this process
never patches the reference) — judged on every case, then diagnosed as the runner does.

Prints the number of failing cases, the mistakes tried, the renders the pool made, the
seconds of each part and the findings. Asserts nothing.

    .venv/bin/python benchmarks/diagnosis.py
    .venv/bin/python benchmarks/diagnosis.py --mistakes pixel-corner-sampling,y-flip --jobs 2
"""

from __future__ import annotations

import argparse
import time

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.diagnosis import matching
from renderconf.diagnosis.catalogue import CATALOGUE
from renderconf.diagnosis.worker import MistakePool
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.library import load_library
from renderconf.running.results import Result
from renderconf.running.runner import ReferenceCache, judged

CAPS = ReferenceAdapter.capabilities


def planted(mistake: str, cases: list[Case], pool: MistakePool, refs: ReferenceCache
            ) -> tuple[dict[str, Frame], list[Result]]:
    """The frames of a target with ``mistake`` and its judged results."""
    soon = {c.id: pool.frame_soon((mistake,), c) for c in cases}
    frames = {i: f.result() for i, f in soon.items()}
    results = []
    for c in cases:
        v = judged(c, frames[c.id], CAPS, refs)
        results.append(Result.judged(v, case_id=c.id, target=mistake, stage=c.stage,
                                     title=c.case.title))
    return frames, results


def one(mistake: str, cases: list[Case], jobs: int) -> None:
    refs = ReferenceCache()
    t0 = time.perf_counter()
    with MistakePool(jobs) as pool:
        frames, results = planted(mistake, cases, pool, refs)
        made = len(pool)
        t1 = time.perf_counter()
        found = matching.diagnose(cases, results, lambda r: frames[r.case_id],
                                  lambda t: CAPS, refs, pool)
        t2 = time.perf_counter()
        renders = len(pool) - made
    failing = sum(r.verdict in ("fail", "warn") for r in results)
    print(f"{mistake}: {failing} of {len(cases)} cases fail or warn; "
          f"{len(CATALOGUE)} catalogue mistakes; jobs {jobs}")
    print(f"  planting and judging: {t1 - t0:7.2f} s")
    print(f"  diagnosis:            {t2 - t1:7.2f} s  ({renders} pool requests, "
          f"{(t2 - t1) / max(failing, 1):.2f} s per failing case)")
    for f in found.findings[:5]:
        print(f"  {f.rank}. {f.mistake} ({f.kind}): explains {len(f.explains)}, "
              f"contradicts {len(f.contradicts)}, confidence {f.confidence:.2f}")
    if found.errors:
        print(f"  not tried: {len(found.errors)} (first: {found.errors[0]})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mistakes", default="y-flip",
                        help="planted mistakes, comma-separated, one run each "
                             "[default: y-flip, which fails about 60 %% of the "
                             "library]")
    parser.add_argument("--jobs", type=int, default=2, help="diagnosis worker processes")
    parser.add_argument("--cases", default="", help="only case ids starting with this")
    args = parser.parse_args()
    cases = [c for c in load_library() if c.id.startswith(args.cases)]
    for mistake in args.mistakes.split(","):
        one(mistake.strip(), cases, max(1, args.jobs))


if __name__ == "__main__":
    main()
