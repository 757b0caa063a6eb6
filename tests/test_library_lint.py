"""Lint of the case library: what each case declares agrees with what it contains.

- ``requires`` names only capabilities the case needs: each name is one its content or its
  checks already need (:func:`renderconf.model.capabilities.content_requirements`), so that
  a renderer is never kept from a case by a capability the case does not exercise
  (docs/design.md §3: ``requires`` is for needs the content cannot show; §10.1).
- ``why`` cites where the expected behaviour is specified: the course slides
  (``Course: "<slide title>" — ...``) or the GL specification (``GL 2.1 §3.5.1``, ``OpenGL
  4.6 §14.5.1``); two standards the GL spec does not cover are accepted as well
  (:data:`CITATIONS`).
- ids are unique and a case's ``stage`` is the folder it lies in (``cases/<stage>/``).

Each rule is run on the library and on small libraries built here with one deliberately bad
case, which the rule must name.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from renderconf.model.capabilities import content_requirements
from renderconf.model.library import Entry, LibraryError, load_entries

#: What a ``why`` may cite: the course, the GL specification ("GL 2.1 §…", "OpenGL 4.6 §…"),
#: and, for what GL leaves to other standards, the sRGB standard (the encoding curve) and
#: Mitsuba 3's plugin reference (its spot light, which GL has no model of).
CITATIONS = ("Course:", "GL ", "IEC 61966-2-1", "Mitsuba 3 plugin reference")


def unneeded_requires(entry: Entry) -> list[str]:
    """The names of the case's ``requires`` that neither its content nor its checks need."""
    case = entry.case
    return sorted(set(case.case.requires) - content_requirements(case))


def requires_problems(entries: list[Entry]) -> list[str]:
    """One line per case whose ``requires`` names a capability it does not need."""
    return [f"{e.source}: case.requires: names {', '.join(unneeded_requires(e))}, which "
            f"neither the content nor the checks need; expected only needed capabilities"
            for e in entries if unneeded_requires(e)]


def citation_problems(entries: list[Entry]) -> list[str]:
    """One line per case whose ``why`` cites none of :data:`CITATIONS`."""
    return [f"{e.source}: case.why: cites no source; expected one of "
            f"{', '.join(repr(c) for c in CITATIONS)}"
            for e in entries if not any(c in e.case.case.why for c in CITATIONS)]


def stage_problems(entries: list[Entry]) -> list[str]:
    """One line per case whose ``stage`` is not the name of the folder it lies in."""
    return [f"{e.source}: case.stage: is {e.case.case.stage!r}; expected the folder's name "
            f"{Path(e.source).parent.name!r}"
            for e in entries if Path(e.source).parent.name != e.case.case.stage]


def lint(entries: list[Entry]) -> list[str]:
    """Every problem of every rule."""
    return requires_problems(entries) + citation_problems(entries) + stage_problems(entries)


# --- the library --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def library() -> list[Entry]:
    return load_entries()


def test_library_requires_only_what_the_cases_need(library: list[Entry]) -> None:
    assert requires_problems(library) == []


def test_library_whys_cite_the_course_or_the_spec(library: list[Entry]) -> None:
    assert citation_problems(library) == []


def test_library_stages_match_folders_and_ids_are_unique(library: list[Entry]) -> None:
    assert stage_problems(library) == []
    ids = [e.id for e in library]
    assert len(ids) == len(set(ids))


# --- deliberately bad cases ---------------------------------------------------------------

GOOD_WHY = "One white triangle covers the centre.\\nCourse: Standard Graphics Pipeline."


def write_case(root: Path, folder: str, name: str, *, case_id: str = "raster.lint.good",
               stage: str = "rasterization", why: str = GOOD_WHY,
               requires: tuple[str, ...] = ("clip-space-input",)) -> Path:
    """A minimal valid clip-space case file ``root/folder/name.toml``."""
    path = root / folder / f"{name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    names = ", ".join(f'"{r}"' for r in requires)
    path.write_text(f'''[case]
id = "{case_id}"
title = "lint fixture"
stage = "{stage}"
why = "{why}"
checks = ["coverage"]
requires = [{names}]

[output]
width = 8
height = 8

[[mesh]]
positions = [[-0.5, -0.5, 0.0, 1.0], [0.5, -0.5, 0.0, 1.0], [0.0, 0.5, 0.0, 1.0]]
''', encoding="utf-8")
    return path


def test_a_well_formed_case_passes_every_rule(tmp_path: Path) -> None:
    write_case(tmp_path, "rasterization", "good")
    assert lint(load_entries(tmp_path)) == []


@pytest.mark.parametrize("name", ["additive-blend", "depth-test", "alpha-output"])
def test_a_requires_name_the_content_does_not_need_is_named(tmp_path: Path, name: str) -> None:
    # the triangle neither blends, nor tests depth, nor has an alpha other than 1
    path = write_case(tmp_path, "rasterization", "bad", requires=("clip-space-input", name))
    problems = lint(load_entries(tmp_path))
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: case.requires: names {name},")


def test_depth_readback_is_needed_by_a_depth_check(tmp_path: Path) -> None:
    path = write_case(tmp_path, "rasterization", "depth", requires=("depth-readback",))
    assert unneeded_requires(load_entries(tmp_path)[0]) == ["depth-readback"]
    path.write_text(path.read_text(encoding="utf-8").replace(
        'checks = ["coverage"]', 'checks = ["coverage", "depth"]'), encoding="utf-8")
    assert lint(load_entries(tmp_path)) == []


def test_a_why_without_a_citation_is_named(tmp_path: Path) -> None:
    path = write_case(tmp_path, "rasterization", "bad", why="One white triangle.")
    assert lint(load_entries(tmp_path)) == [
        f"{path}: case.why: cites no source; expected one of "
        f"{', '.join(repr(c) for c in CITATIONS)}"]


def test_a_case_in_the_wrong_folder_is_named(tmp_path: Path) -> None:
    path = write_case(tmp_path, "culling", "bad", stage="rasterization")
    assert lint(load_entries(tmp_path)) == [
        f"{path}: case.stage: is 'rasterization'; expected the folder's name 'culling'"]


def test_a_repeated_id_is_refused_naming_both_files(tmp_path: Path) -> None:
    first = write_case(tmp_path, "rasterization", "first")
    second = write_case(tmp_path, "rasterization", "second")
    with pytest.raises(LibraryError) as err:
        load_entries(tmp_path)
    assert str(first) in str(err.value) and str(second) in str(err.value)
