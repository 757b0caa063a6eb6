"""Loading cases: malformed files are refused with file, key and what was expected (through
the loader and through the CLI, exit 2, no traceback); the library and case selection."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from renderconf.cli import cli
from renderconf.errors import UsageError
from renderconf.model.case import STAGES, CaseError, load_case
from renderconf.model.library import (
    LibraryError,
    case_files,
    find_cases,
    find_entries,
    library_root,
    load_library,
)

BASE = """\
[case]
id = "test.loader.base"
title = "A valid case to break"
stage = "rasterization"
why = "The starting point of every malformed case below."
checks = ["coverage"]

[output]
width = 8
height = 8

[[mesh]]
positions = [[-0.5, -0.5, 0.0, 1.0], [0.5, -0.5, 0.0, 1.0], [0.0, 0.5, 0.0, 1.0]]
"""

LIT = """
[camera]
type = "perspective"
fovy_deg = 60.0
near = 0.1
far = 10.0
eye = [0.0, 0.0, 3.0]
"""


def _replace(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


# (name, file text, the key the message must name, a piece of what was expected)
BAD_CASES: list[tuple[str, str, str, str]] = [
    ("bad_toml", BASE + "\n[shading]\nmodel = = 'phong'\n", "", "not valid TOML"),
    ("unknown_key", _replace('title = "A', 'colour = "red"\ntitle = "A'), "case.colour",
     "unknown key"),
    ("unknown_table", BASE + "\n[lights]\ntype = 'point'\n", "lights", "unknown key"),
    ("missing_required", _replace('why = "The starting point of every malformed case '
                                  'below."\n', ""), "case.why", "required key is missing"),
    ("missing_output", _replace("[output]\nwidth = 8\nheight = 8\n", ""), "output",
     "required key is missing"),
    ("position_with_two_numbers", _replace("[0.0, 0.5, 0.0, 1.0]", "[0.0, 0.5]"),
     "mesh[0].positions[2]", "at least 3 items"),
    ("wrong_type", _replace("width = 8", 'width = "eight"'), "output.width",
     "expected a valid integer (got 'eight')"),
    ("wrong_type_bool", BASE + "\n[state.depth]\ntest = 'yes please'\n",
     "mesh[0].state.depth.test", "expected a valid boolean (got 'yes please')"),
    ("unknown_light_type", BASE + LIT + "\n[[light]]\ntype = 'area'\n"
     "direction = [0.0, 0.0, -1.0]\n", "light[0].type", "'directional', 'point' or 'spot'"),
    ("index_out_of_range", BASE + "indices = [[0, 1, 3]]\n", "mesh[0].indices[0]",
     "expected indices in 0..2, got 3"),
    ("zero_size_output", _replace("width = 8", "width = 0"), "output.width",
     "greater than or equal to 1"),
    ("unknown_material", BASE + 'material = "gold"\n', "mesh[0].material",
     "expected a name in [materials]"),
    ("lit_with_clip_camera",
     _replace("[[mesh]]", '[shading]\nmodel = "phong"\n\n[[mesh]]')
     + "normals = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]\n",
     "shading.model", "needs a camera of type perspective"),
    ("unknown_stage", _replace('stage = "rasterization"', 'stage = "lighting"'),
     "case.stage", "'transform'"),
]


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


def test_the_base_case_is_valid(tmp_path: Path) -> None:
    path = tmp_path / "base.toml"
    path.write_text(BASE)
    assert load_case(path).id == "test.loader.base"


@pytest.mark.parametrize(("name", "text", "key", "expected"), BAD_CASES,
                         ids=[b[0] for b in BAD_CASES])
def test_loader_refuses_malformed_case(tmp_path: Path, name: str, text: str, key: str,
                                      expected: str) -> None:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    with pytest.raises(CaseError) as info:
        load_case(path)
    lines = info.value.describe().splitlines()
    assert lines, "a CaseError must say something"
    assert all(line.startswith(f"{path}: ") for line in lines)
    hits = [line for line in lines if (key == "" or f": {key}" in line) and expected in line]
    assert hits, f"no line names key {key!r} with {expected!r}: {lines}"


@pytest.mark.parametrize(("name", "text", "key", "expected"), BAD_CASES,
                         ids=[b[0] for b in BAD_CASES])
@pytest.mark.parametrize("command", [["show"], ["list"],
                                     ["render", "-o", "OUT/frame.npy"]])
def test_cli_refuses_malformed_case_with_exit_2(tmp_path: Path, runner: CliRunner,
                                                command: list[str], name: str, text: str,
                                                key: str, expected: str) -> None:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    args = [a.replace("OUT", str(tmp_path)) for a in command] + [str(path)]
    result = runner.invoke(cli, args)
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    assert result.stdout == ""
    assert str(path) in result.stderr
    assert key in result.stderr and expected in result.stderr
    assert not (tmp_path / "frame.npy").exists()


# --- the library -------------------------------------------------------------------------


def test_library_loads_and_ids_are_unique() -> None:
    cases = load_library()
    assert cases, "the library is empty"
    ids = [c.id for c in cases]
    assert ids == sorted(set(ids))
    assert all(c.stage in STAGES for c in cases)
    assert len(case_files()) == len(cases)


def test_library_files_are_grouped_by_stage_folder() -> None:
    root = Path(str(library_root()))
    for file in case_files():
        assert Path(str(file)).parent.parent == root


def _write(root: Path, rel: str, case_id: str, stage: str = "rasterization",
           tags: str = "[]") -> Path:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    text = BASE.replace("test.loader.base", case_id).replace(
        'stage = "rasterization"', f'stage = "{stage}"\ntags = {tags}')
    path.write_text(text)
    return path


@pytest.fixture()
def lib(tmp_path: Path) -> Path:
    root = tmp_path / "lib"
    _write(root, "rasterization/a.toml", "raster.edge.left", tags='["fill-rule"]')
    _write(root, "rasterization/b.toml", "raster.edge.right", tags='["fill-rule", "x"]')
    _write(root, "rasterization/c.toml", "raster.line.diagonal")
    _write(root, "color/d.toml", "color.srgb.half", stage="color")
    (root / "__pycache__").mkdir()
    (root / "notes.toml").write_text("not a case, and not in a stage folder")
    return root


def test_find_by_id_glob_and_path(lib: Path, tmp_path: Path) -> None:
    assert [c.id for c in find_cases(["raster.edge.right"], root=lib)] == ["raster.edge.right"]
    assert [c.id for c in find_cases(["raster.edge.*"], root=lib)] == [
        "raster.edge.left", "raster.edge.right"]
    assert [c.id for c in find_cases(["*.diagonal", "color.*"], root=lib)] == [
        "raster.line.diagonal", "color.srgb.half"]
    outside = _write(tmp_path / "elsewhere", "mine.toml", "mine.own.case")
    assert [c.id for c in find_cases([str(outside)], root=lib)] == ["mine.own.case"]
    assert len(find_cases([], root=lib)) == 4


def test_find_names_each_case_once_in_order(lib: Path) -> None:
    ids = [c.id for c in find_cases(["raster.edge.right", "raster.*"], root=lib)]
    assert ids == ["raster.edge.right", "raster.edge.left", "raster.line.diagonal"]


def test_filters_by_stage_and_tag(lib: Path) -> None:
    assert [c.id for c in find_cases(stage="color", root=lib)] == ["color.srgb.half"]
    assert [c.id for c in find_cases(tag="fill-rule", root=lib)] == [
        "raster.edge.left", "raster.edge.right"]
    assert [c.id for c in find_cases(["raster.*"], stage="rasterization", tag="x",
                                     root=lib)] == ["raster.edge.right"]
    assert find_cases(["color.*"], stage="rasterization", root=lib) == []


def test_unknown_id_suggests_close_matches(lib: Path) -> None:
    with pytest.raises(UsageError, match=re.escape("unknown case 'raster.edge.lef'")) as info:
        find_cases(["raster.edge.lef"], root=lib)
    assert "raster.edge.left" in str(info.value)
    assert "color.srgb.half" not in str(info.value)


def test_glob_matching_nothing(lib: Path) -> None:
    with pytest.raises(UsageError, match=re.escape("no case id matches 'shading.*'")):
        find_cases(["shading.*"], root=lib)


def test_a_path_that_does_not_exist(lib: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no such case file"):
        find_cases([str(tmp_path / "nope.toml")], root=lib)


def test_a_path_does_not_load_the_library(tmp_path: Path) -> None:
    """Rendering one's own case file works even when the library has a broken file."""
    broken = tmp_path / "broken"
    (broken / "rasterization").mkdir(parents=True)
    (broken / "rasterization" / "bad.toml").write_text("[case\n")
    mine = _write(tmp_path, "mine.toml", "mine.own.case")
    assert [c.id for c in find_cases([str(mine)], root=broken)] == ["mine.own.case"]
    with pytest.raises(LibraryError, match="not valid TOML"):
        find_cases(["mine.*"], root=broken)


def test_duplicate_ids_name_both_files(lib: Path) -> None:
    dup = _write(lib, "color/again.toml", "raster.edge.left", stage="color")
    with pytest.raises(LibraryError) as info:
        load_library(lib)
    message = str(info.value)
    assert str(dup) in message and str(lib / "rasterization" / "a.toml") in message
    assert "raster.edge.left" in message and "case.id" in message


def test_every_broken_library_file_is_reported(lib: Path) -> None:
    (lib / "color" / "x.toml").write_text(BASE.replace("width = 8", "width = -1"))
    (lib / "color" / "y.toml").write_text(BASE + "bogus = 1\n")
    with pytest.raises(LibraryError) as info:
        load_library(lib)
    assert [Path(e.file).name for e in info.value.errors] == ["x.toml", "y.toml"]


def test_entries_know_their_file(lib: Path) -> None:
    entry = find_entries(["color.srgb.half"], root=lib)[0]
    assert entry.source == str(lib / "color" / "d.toml")
