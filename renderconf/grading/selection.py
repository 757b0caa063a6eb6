"""The cases a class is graded on: the library's (all, or the rubric's or the command
line's selection) and the instructor's hidden cases (docs/grading.md, "Hidden cases")."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from renderconf.errors import UsageError
from renderconf.model.case import Case, CaseError, load_case

from .rubric import Rubric, matches


def load_hidden_cases(folder: Path) -> list[Case]:
    """Every ``*.toml`` under ``folder`` (any depth), as cases; all problems at once."""
    from renderconf.model.library import LibraryError

    folder = Path(folder)
    if not folder.is_dir():
        raise UsageError(f"--hidden-cases {folder}: not a folder")
    errors: list[CaseError] = []
    cases: dict[str, tuple[Case, Path]] = {}
    for f in sorted(folder.rglob("*.toml")):
        try:
            case = load_case(f)
        except CaseError as exc:
            errors.append(exc)
            continue
        if case.id in cases:
            errors.append(CaseError(f, [("case.id", f"expected a unique id; {case.id!r} is "
                                         f"also the id of {cases[case.id][1]}")]))
            continue
        cases[case.id] = (case, f)
    if errors:
        raise LibraryError(errors)
    if not cases:
        raise UsageError(f"--hidden-cases {folder}: no case files (*.toml) in it")
    return [cases[k][0] for k in sorted(cases)]


def select_cases(rubric: Rubric, library: Sequence[Case], hidden: Sequence[Case],
                 patterns: Sequence[str] = ()) -> tuple[list[Case], list[Case]]:
    """The visible and hidden cases graded: the library cases that ``patterns`` (else the
    rubric's ``[rubric] cases``, else all) name, and every hidden case. Checks the
    rubric's patterns against every case there is."""
    clash = sorted({c.id for c in library} & {c.id for c in hidden})
    if clash:
        raise UsageError(f"hidden case ids also in the library: {', '.join(clash)}")
    rubric.check_patterns([c.id for c in (*library, *hidden)], [c.id for c in library])
    for p in patterns:
        if not any(matches(p, c.id) for c in library):
            raise UsageError(f"--cases: no case id of the library matches {p!r}")
    chosen = list(patterns) or list(rubric.head.cases or ())
    if not chosen:
        return list(library), list(hidden)
    return [c for c in library if any(matches(p, c.id) for p in chosen)], list(hidden)
