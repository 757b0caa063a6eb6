"""Diagnosis validated against real renderers (docs/diagnosis.md, "Validation").

- Every deliberately wrong variant of the example C renderer (examples/renderers/) gets its
  mistake named first over the whole library; the correct ``minirast`` gets no finding.
- The correct targets — the reference, moderngl, fixed-function GL, pyrender, Mitsuba —
  get no finding on the whole library.
- moderngl grading a student's shader pair with one classic mistake
  (tests/shaders/light_direction_negated.*) names that mistake first, on the cases the
  correct pair (examples/shaders/phong_per_fragment.*) passes.
- Every catalogue mistake planted into the reference is named first over the whole
  library (the confusion matrix, benchmarks/confusion.py), except for the pairs
  docs/diagnosis.md lists as indistinguishable — and each listed pair must really be
  confused, so that the list stays honest.
- docs/diagnosis.md's catalogue table is the catalogue (docs/catalogue_table.py).
"""

from __future__ import annotations

import importlib.util
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import gltargets
import pytest
from library_runs import library_run, merged
from test_example_renderer import CONFIG, programs  # noqa: F401  (the build fixture)

from renderconf.diagnosis.catalogue import CATALOGUE
from renderconf.model.case import Case
from renderconf.model.library import find_cases
from renderconf.running import renderers, runner
from renderconf.running.results import Run

#: One worker runs the tests sharing the example renderer's run (make test: pytest
#: --dist loadgroup), so that its module-scoped renders are made once, not once per worker;
#: the independent parts below (the correct targets, the student's shader, the confusion
#: matrix) are groups of their own, so that the two workers share the module's work.
pytestmark = pytest.mark.xdist_group("diagnosis-validation")

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "diagnosis.md"
SHADERS = Path(__file__).resolve().parent / "shaders"
EXAMPLE_SHADERS = REPO / "examples" / "shaders"

#: Each wrong variant of the example renderer → the catalogue mistake it makes
#: (examples/renderers/README.md, "Wrong on purpose").
VARIANT_MISTAKES = {
    "minirast-affine": "affine-interpolation",
    "minirast-nogamma": "no-srgb-encoding",
    "minirast-noclip": "behind-camera-dropped",
    "minirast-ties": "ties-all-in",
    "minirast-corners": "pixel-corner-sampling",
    "minirast-yflip": "y-flip",
    "minirast-blinn": "blinn-for-phong",
}
#: Variants whose mistake the catalogue does not hold yet, and why: their test is expected
#: to fail, and this entry must go the day the mistake is added (a test checks that).
NOT_IN_CATALOGUE: dict[str, str] = {}
#: The correct built-in targets that need no GL, and those that do.
CORRECT = ["reference", "mitsuba"]
CORRECT_GL = ["moderngl", "gl-fixed-function", "pyrender"]


def _load(path: Path, name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _run(cases: list[Case], targets: list[str], out: Path,
         options: dict[str, dict[str, Any]] | None = None, diagnose: bool = True) -> Run:
    done = runner.run(cases, runner.RunOptions(targets=targets, out=out, jobs=2,
                                               target_options=options or {},
                                               diagnose=diagnose))
    if diagnose:
        assert "diagnosis_error" not in done.meta, done.meta["diagnosis_error"]
        assert "diagnosis" in done.meta
    return done


def _findings(done: Run, target: str) -> list[dict[str, Any]]:
    return sorted((f for f in done.findings if f["target"] == target), key=lambda f: f["rank"])


def _verdicts(done: Run, target: str) -> dict[str, str]:
    return {r.case_id: r.verdict for r in done.results if r.target == target}


def _available(done: Run, targets: list[str]) -> None:
    """Skip (fail, under CI) unless every target could run in ``done``: a target the run
    found unavailable has every result an ``error`` that says so (the run's own probe
    answers; no target is started only to ask)."""
    for name in targets:
        prefix = f"target {name} unavailable: "
        for r in done.results:
            if r.target == name and r.verdict == "error" and r.reason.startswith(prefix):
                gltargets.unavailable(name, r.reason[len(prefix):])


def _no_findings(done: Run, targets: list[str]) -> None:
    for name in targets:
        verdicts = _verdicts(done, name)
        assert verdicts, f"{name} did not run"
        assert not _findings(done, name), (name, _findings(done, name))
        diagnosed = [r.case_id for r in done.results if r.target == name and r.diagnosis]
        assert not diagnosed, (name, diagnosed)


# --- (a) the example renderer's variants -----------------------------------------------

@pytest.fixture(scope="module")
def example_run(programs: Path, tmp_path_factory: pytest.TempPathFactory  # noqa: F811
                ) -> Run:
    """The correct example renderer and its wrong variants on the whole library: the
    correct one's run first (test_example_renderer.py, on either worker, waits for that
    one only), then the variants' together (one diagnosis worker pool, shared by them)."""
    config = renderers.load_config(CONFIG)
    correct = library_run(tmp_path_factory, ["minirast"], {"minirast": config["minirast"]})
    wrong = library_run(tmp_path_factory, list(VARIANT_MISTAKES),
                        {t: config[t] for t in VARIANT_MISTAKES})
    return merged([correct, wrong])


def _variants() -> list[Any]:
    ids = {m.id for m in CATALOGUE}
    return [pytest.param(v, marks=pytest.mark.xfail(
        VARIANT_MISTAKES[v] not in ids, reason=NOT_IN_CATALOGUE.get(v, ""), strict=True))
        for v in VARIANT_MISTAKES]


def test_every_variant_of_the_example_renderer_is_in_the_renderer_file() -> None:
    assert sorted(renderers.load_config(CONFIG)) == sorted(["minirast", *VARIANT_MISTAKES])
    ids = {m.id for m in CATALOGUE}
    missing = {v for v, m in VARIANT_MISTAKES.items() if m not in ids}
    assert missing == set(NOT_IN_CATALOGUE), "NOT_IN_CATALOGUE must list exactly the " \
        f"variants whose mistake the catalogue lacks: {sorted(missing)}"


@pytest.mark.parametrize("variant", _variants())
def test_wrong_example_variant_is_named_first(example_run: Run, variant: str) -> None:
    findings = _findings(example_run, variant)
    expected = VARIANT_MISTAKES[variant]
    assert findings, f"{variant}: no finding (fails {_failing(example_run, variant)})"
    top = findings[0]
    assert top["mistake"] == expected, [(f["mistake"], len(f["explains"])) for f in findings]
    assert top["kind"] == "catalogue" and top["rank"] == 1
    assert top["explains"] and not top["contradicts"]
    # the failing results it explains carry it as their diagnosis
    by_case = {r.case_id: r for r in example_run.results if r.target == variant}
    assert all(by_case[c].diagnosis and by_case[c].diagnosis["mistake"] == expected
               for c in top["explains"])


def _failing(done: Run, target: str) -> list[str]:
    return [c for c, v in _verdicts(done, target).items() if v in ("fail", "warn")]


def test_correct_example_renderer_gets_no_finding(example_run: Run) -> None:
    assert not _failing(example_run, "minirast")
    _no_findings(example_run, ["minirast"])


# --- (b) the correct targets -----------------------------------------------------------

@pytest.mark.xdist_group("diagnosis-validation-correct")
def test_correct_targets_get_no_finding(tmp_path_factory: pytest.TempPathFactory) -> None:
    done = library_run(tmp_path_factory, CORRECT)
    _available(done, CORRECT)
    _no_findings(done, CORRECT)


@pytest.mark.gl
@pytest.mark.xdist_group("diagnosis-validation-correct-gl")
def test_correct_gl_targets_get_no_finding(tmp_path_factory: pytest.TempPathFactory
                                           ) -> None:
    done = library_run(tmp_path_factory, CORRECT_GL)
    _available(done, CORRECT_GL)
    _no_findings(done, CORRECT_GL)


# --- (c) a student's shaders on moderngl -------------------------------------------------

def _pair(folder: Path, stem: str) -> dict[str, dict[str, Any]]:
    return {"moderngl": {"shaders": [str(folder / f"{stem}.vert"),
                                     str(folder / f"{stem}.frag")]}}


@pytest.mark.gl
@pytest.mark.xdist_group("diagnosis-validation-shader")
def test_mutated_shader_is_named_first(tmp_path: Path) -> None:
    """The cases the correct pair passes (per-fragment Phong; the per-vertex ones are
    another model), graded on the pair with one line changed."""
    shading = find_cases(["shade.*"])
    correct = _run(shading, ["moderngl"], tmp_path / "correct",
                   _pair(EXAMPLE_SHADERS, "phong_per_fragment"), diagnose=False)
    _available(correct, ["moderngl"])
    passed = {c for c, v in _verdicts(correct, "moderngl").items() if v == "pass"}
    cases = [c for c in shading if c.id in passed]
    assert len(cases) >= 8
    done = _run(cases, ["moderngl"], tmp_path / "mistaken",
                _pair(SHADERS, "light_direction_negated"))
    failing = _failing(done, "moderngl")
    assert failing
    findings = _findings(done, "moderngl")
    assert findings and findings[0]["mistake"] == "light-direction-negated", \
        [(f["mistake"], f["explains"]) for f in findings]
    assert set(findings[0]["explains"]) == set(failing)


# --- (d) the confusion matrix ------------------------------------------------------------

@pytest.fixture(scope="module")
def confusion() -> Any:
    bench = _load(REPO / "benchmarks" / "confusion.py", "renderconf_bench_confusion")
    return bench.confusion(jobs=2)


def indistinguishable() -> dict[str, str]:
    """docs/diagnosis.md's list: planted mistake → the mistake named first instead
    (``None`` spelled ``—``: the library does not see it at all)."""
    text = DOC.read_text(encoding="utf-8")
    m = re.search(r"<!-- indistinguishable:begin -->(.*?)<!-- indistinguishable:end -->",
                  text, re.S)
    assert m, "docs/diagnosis.md has no list of indistinguishable mistakes"
    out = {}
    for row in re.findall(r"^\| `([a-z0-9-]+)` \| (`[^`]+`|—) \|", m.group(1), re.M):
        out[row[0]] = row[1].strip("`")
    return out


def test_indistinguishable_list_names_catalogue_mistakes() -> None:
    ids = {m.id for m in CATALOGUE}
    listed = indistinguishable()
    assert set(listed) <= ids, set(listed) - ids
    assert {v for v in listed.values() if v != "—"} <= ids | {
        v for v in listed.values() if v.startswith("detector:") or "+" in v}


@pytest.mark.xdist_group("diagnosis-validation-confusion")
def test_every_planted_mistake_is_named_first(confusion: Any) -> None:
    listed = indistinguishable()
    assert set(confusion.named) == {m.id for m in CATALOGUE}
    wrong = {p: confusion.first(p) or "—" for p in confusion.named
             if confusion.first(p) != p and p not in listed}
    assert not wrong, f"named wrongly (planted → named first): {wrong}"


@pytest.mark.xdist_group("diagnosis-validation-confusion")
def test_listed_pairs_are_really_confused(confusion: Any) -> None:
    """A pair listed as indistinguishable that diagnosis now tells apart must leave the
    list (and a different confusion must be listed as it is)."""
    stale = {p: (named, confusion.first(p) or "—") for p, named in indistinguishable().items()
             if (confusion.first(p) or "—") != named}
    assert not stale, f"docs/diagnosis.md lists (planted: (listed, actual)): {stale}"


# --- the documentation ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def table() -> Iterator[ModuleType]:
    yield _load(REPO / "docs" / "catalogue_table.py", "renderconf_docs_catalogue_table")


def test_docs_catalogue_table_is_the_catalogue(table: ModuleType) -> None:
    text = DOC.read_text(encoding="utf-8")
    assert table.current(text) == table.generated(), \
        "docs/diagnosis.md's catalogue table is out of date: python docs/catalogue_table.py --write"
    ids = re.findall(r"^\| `([a-z0-9-]+)` \|", table.current(text), re.M)
    assert ids == [m.id for m in CATALOGUE]
