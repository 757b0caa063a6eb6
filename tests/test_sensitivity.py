"""Suite sensitivity: the reference passes every case, and every known-bad renderer
(:mod:`mutants`, one per mistake of the catalogue) fails at least one case of its stage —
or, for the few whose mistake shows only in another stage's cases (:data:`OTHER_STAGE`),
of the library.

A mutant counts as *caught* by a case when its verdict there is ``fail`` and at least one
of the failing checks is one the reference itself passes on that case — so a case the
judge gets wrong for everyone never counts as evidence. Every judgement is made once per
(mutant, case) and shared by the tests of this module, with one :class:`ReferenceCache`.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from mutants import MUTANTS, FloatOutputIn_8Bit, Mutant, TruncatingUnorm8

from renderconf.adapters import Adapter
from renderconf.adapters.reference import ReferenceAdapter
from renderconf.diagnosis import mistaken
from renderconf.diagnosis.catalogue import CATALOGUE, by_id
from renderconf.model.case import STAGES, Case
from renderconf.model.frame import Frame, identical
from renderconf.model.library import load_library
from renderconf.running.runner import ReferenceCache, judged

#: One worker runs the whole module (make test: pytest --dist loadgroup), so that its
#: module-scoped renders are made once, not once per worker.
pytestmark = pytest.mark.xdist_group("sensitivity")

CASES: list[Case] = load_library()
BY_ID: dict[str, Case] = {c.id: c for c in CASES}

#: Mutants the suite cannot catch today, and why (each one flips to XPASS — a failure —
#: the day the gap is closed, so that its entry here is then removed).
#: Mutants whose mistake is, by design, within the weak policy: they must miss the strict
#: policy (verdict ``warn``), since the weak one allows them. Truncating instead of rounding
#: to 8 bits is at most one code off, and the weak profile's arithmetic error
#: (2^-8·(1 + |v|)) spans more than one code, so truncation is reported but not failed;
#: storing float output in 8 bits moves each value by at most half a code, less still.
WEAK_BY_DESIGN: set[str] = {TruncatingUnorm8.name, FloatOutputIn_8Bit.name}

#: Mutants whose mistake shows, by its nature, only in cases of another stage, and why:
#: they must fail some case of the library instead.
#: - ``no-far-clipping``: what lies beyond the far plane gets window depth 1 (clamped to the
#:   depth range), which fails the depth test ``less`` against a cleared depth of 1, so a
#:   clipping case cannot see it; it shows where a primitive wholly beyond the far plane is
#:   no longer culled (``cull.frustum.*``).
OTHER_STAGE: set[str] = {"no-far-clipping"}


@dataclass(frozen=True)
class Outcome:
    """One target's result on one case."""

    verdict: str
    reason: str
    failing: frozenset[tuple[str, str]]  # (check, policy) of the checks that failed
    changed: bool = True  # whether the image differs from the reference target's
    own: frozenset[tuple[str, str]] = field(default=frozenset())  # failing, unlike the ref

    @property
    def caught(self) -> bool:
        return self.verdict == "fail" and bool(self.own)

    @property
    def warned(self) -> bool:
        return self.verdict == "warn" and bool(self.own)

    def line(self, case_id: str) -> str:
        what = "caught" if self.caught else "image unchanged" if not self.changed else \
            "missed"
        text = f"  {case_id}: {self.verdict} ({what})"
        return text + (f" — {self.reason[:160]}" if self.reason else "")


class Bench:
    """Renders and judgements, each made once: the reference target and every mutant."""

    def __init__(self) -> None:
        self.cache = ReferenceCache()
        self.adapter = ReferenceAdapter()
        self._frames: dict[str, Frame] = {}
        self._reference: dict[str, Outcome] = {}
        self._mutants: dict[tuple[str, str], Outcome] = {}

    def _judge(self, case: Case, frame: Frame) -> tuple[str, str, frozenset[tuple[str, str]]]:
        v = judged(case, frame, ReferenceAdapter.capabilities, self.cache)
        return v.verdict, v.reason, frozenset((c.name, c.policy) for c in v.checks
                                              if not c.passed)

    def frame(self, case: Case) -> Frame:
        if case.id not in self._frames:
            self._frames[case.id] = self.adapter.render(case)
        return self._frames[case.id]

    def reference(self, case: Case) -> Outcome:
        if case.id not in self._reference:
            self._reference[case.id] = Outcome(*self._judge(case, self.frame(case)),
                                               changed=False)
        return self._reference[case.id]

    def mutant(self, mutant: Mutant, case: Case) -> Outcome:
        key = (mutant.name, case.id)
        if key not in self._mutants:
            frame = mutant.render(case)
            ref = self.reference(case)
            if identical(frame, self.frame(case)):
                outcome = Outcome(ref.verdict, ref.reason, ref.failing, changed=False)
            else:
                verdict, reason, failing = self._judge(case, frame)
                outcome = Outcome(verdict, reason, failing, own=failing - ref.failing)
            self._mutants[key] = outcome
        return self._mutants[key]


@pytest.fixture(scope="module", autouse=True)
def patches_allowed() -> Iterator[None]:
    """This test process may apply mistakes' patches while this module runs (it renders
    one thing at a time), and not afterwards."""
    before = mistaken.patches_allowed()
    mistaken.allow_patches()
    yield
    mistaken.allow_patches(before)


@pytest.fixture(scope="module")
def bench() -> Bench:
    return Bench()


def _mutant_params() -> list[Any]:
    return [pytest.param(m, id=m.name) for m in MUTANTS]


# --------------------------------------------------------------------------------------
# The mutants themselves
# --------------------------------------------------------------------------------------

def test_mutants_are_adapters_with_a_stage() -> None:
    names = [m.name for m in MUTANTS]
    assert len(set(names)) == len(names), Counter(names).most_common(3)
    for cls in MUTANTS:
        m = cls()
        assert isinstance(m, Adapter), cls
        assert m.stage in STAGES, (m.name, m.stage)
        assert m.description and "\n" not in m.description, m.name
        assert m.capabilities == ReferenceAdapter.capabilities, m.name
        assert m.available()[0]
        assert m.info()["mistake"] == m.description
    stages = {m.stage for m in MUTANTS}
    assert stages == set(STAGES), f"stages without a mutant: {set(STAGES) - stages}"


def _patchable() -> list[object]:
    """Every reference attribute a mistake of the catalogue replaces, as it is now."""
    import importlib

    return [getattr(importlib.import_module(module), attr)
            for m in CATALOGUE for module, attr, _ in m.patches]


def test_mutants_are_the_catalogue() -> None:
    assert [m.name for m in MUTANTS] == [m.id for m in CATALOGUE]
    for cls in MUTANTS:
        assert cls().mistake is by_id(cls.name)
        assert (cls.stage, cls.description) == (by_id(cls.name).stage, by_id(cls.name).title)


def test_patched_reference_functions_are_restored() -> None:
    saved = _patchable()
    case = BY_ID["clip.near.clip_space_crossing"]
    for cls in MUTANTS:
        cls().render(case)
    assert all(a is b for a, b in zip(_patchable(), saved, strict=True))

    def mid_render(case: Case) -> Case:
        raise RuntimeError("mid-render")

    broken = dataclasses.replace(by_id(TruncatingUnorm8.name), transform=mid_render)
    with pytest.raises(RuntimeError):
        mistaken.frame(broken, case)
    assert all(a is b for a, b in zip(_patchable(), saved, strict=True))


# --------------------------------------------------------------------------------------
# Sensitivity
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("case_id", [c.id for c in CASES])
def test_reference_passes(bench: Bench, case_id: str) -> None:
    out = bench.reference(BY_ID[case_id])
    assert out.verdict == "pass", f"{case_id}: the reference gets {out.verdict}: {out.reason}"


@pytest.mark.parametrize("mutant_cls", _mutant_params())
def test_mutant_fails_a_case_of_its_stage(bench: Bench, mutant_cls: type[Mutant]) -> None:
    m = mutant_cls()
    cases = [c for c in CASES if c.stage == m.stage or m.name in OTHER_STAGE]
    outcomes = {c.id: bench.mutant(m, c) for c in cases}
    weak = m.name in WEAK_BY_DESIGN
    caught = [cid for cid, o in outcomes.items() if (o.warned if weak else o.caught)]
    table = "\n".join(o.line(cid) for cid, o in outcomes.items())
    print(f"{m.name} [{m.stage}] caught by {caught or 'nothing'}")
    assert caught, (f"mutant {m.name} ({m.description}) "
                    f"{'is not warned on' if weak else 'passes'} every {m.stage} case:\n"
                    f"{table}")
