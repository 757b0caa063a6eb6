"""A malformed case file is refused with every independent problem at once, one line per
problem (``FILE: key: what was expected``), in the order the keys come in the file
(docs/cases.md, "Errors"): problems of the schema, of the checks across tables, of a model
file and of ``requires`` all come from one load, and through the CLI (exit 2, no
traceback); several malformed files are all listed, each with all its problems.

The expected lines are the wording docs/cases.md gives for each check; each is a
problem of its own key, found by reading the file text below."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from renderconf.cli import cli
from renderconf.model.case import CaseError, load_case
from renderconf.model.library import LibraryError, find_cases, load_library

HEAD = """\
[case]
id = "test.errors.many"
title = "Many problems"
stage = "shading"
why = "Every problem of the file in one load."
checks = ["color"]
requires = ["warp-drive"]

[output]
width = 8
height = 8
"""
CAMERA = """
[camera]
type = "perspective"
fovy_deg = 60.0
near = 0.1
far = 10.0
eye = [0.0, 0.0, 3.0]
zoom = 2.0
"""
SHADING = """
[shading]
model = "phong"
"""
MESHES = """
[[mesh]]
positions = [[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]]
normals = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
name = 3

[[mesh]]
generator = { type = "file", path = "missing.obj" }

[[mesh]]
positions = [[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]]
material = "gold"
"""
LIGHT = """
[[light]]
type = "directional"
"""
#: each problem of HEAD + CAMERA + SHADING + MESHES + LIGHT, by the table it is in: the
#: schema (an unknown key, a wrong type), a model file, ``requires``, and the checks across
#: tables (an unknown material name; a lit model without normals) and of one light
PROBLEMS = {
    "case": "case.requires: expected capability names from the vocabulary (docs/cases.md), "
            "got 'warp-drive'",
    "camera": "camera.zoom: unknown key (not part of the case format; see docs/cases.md)",
    "mesh0": "mesh[0].name: expected a valid string (got 3)",
    "mesh1": "mesh[1].generator.path: expected an existing model file, got '{folder}/"
             "missing.obj' (no such file)",
    "mesh2": "mesh[2].material: expected a name in [materials] (none defined), got 'gold'",
    "normals": "mesh[2].normals: expected per-vertex normals for shading.model 'phong'",
    "light": "light[0].direction: expected a direction for a directional light",
}
IN_ORDER = ["case", "camera", "mesh0", "mesh1", "mesh2", "normals", "light"]


def _lines(path: Path, names: list[str]) -> list[str]:
    return [f"{path}: " + PROBLEMS[n].format(folder=path.parent) for n in names]


def _problems(path: Path) -> list[str]:
    with pytest.raises(CaseError) as info:
        load_case(path)
    return info.value.describe().splitlines()


def test_every_independent_problem_comes_from_one_load(tmp_path: Path) -> None:
    path = tmp_path / "many.toml"
    path.write_text(HEAD + CAMERA + SHADING + MESHES + LIGHT)
    assert _problems(path) == _lines(path, IN_ORDER)


def test_problems_come_in_the_order_of_the_file(tmp_path: Path) -> None:
    """The same tables, the light first and the camera last: the lines follow the file, not
    the order the model declares its tables in."""
    path = tmp_path / "reordered.toml"
    path.write_text(HEAD + LIGHT + SHADING + MESHES + CAMERA)
    assert _problems(path) == _lines(path, ["case", "light", "mesh0", "mesh1", "mesh2",
                                            "normals", "camera"])


def test_a_check_across_tables_skips_what_could_not_be_read(tmp_path: Path) -> None:
    """An unknown shading model cannot be checked for normals (that depends on it), but the
    material name, which does not, is still checked."""
    path = tmp_path / "unread.toml"
    path.write_text(HEAD + CAMERA + SHADING.replace('"phong"', '"phongg"') + MESHES)
    lines = _problems(path)
    assert _lines(path, ["mesh2"])[0] in lines
    assert not [line for line in lines if "normals" in line]
    assert [line for line in lines if ": shading.model: " in line]


BASE = HEAD.replace('requires = ["warp-drive"]\n', "").replace('"shading"', '"rasterization"')
ONE_LIGHT = """
[camera]
type = "orthographic"
left = 1.0
right = 1.0
bottom = -1.0
top = 1.0
near = 2.0
far = 2.0

[shading]
model = "gl-fixed-function"

[[mesh]]
positions = [[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]]
normals = [[0.0, 0.0, 1.0]]
colors = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
indices = [[0, 1], [0, 1, 5]]

[[mesh]]
generator = { type = "grid" }
colors = [[1.0, 0.0, 0.0]]
normals = [[0.0, 0.0, 1.0]]
primitive = "lines"

[[light]]
type = "directional"
position = [0.0, 0.0, 1.0]
spot_exponent = 2.0
spot_cutoff_deg = 30.0
"""


def test_every_problem_of_one_table_is_listed(tmp_path: Path) -> None:
    """A check of one table (a camera's box, a mesh's attributes, a light's geometry) lists
    all it finds, not its first."""
    path = tmp_path / "tables.toml"
    path.write_text(BASE + ONE_LIGHT)
    assert _problems(path) == [f"{path}: {line}" for line in [
        "camera.right: expected left != right",
        "camera.far: expected near != far",
        "mesh[0].normals: expected one entry per position (3), got 1",
        "mesh[0].colors: expected one entry per position (3), got 2",
        "mesh[0].indices[0]: expected 3 vertex indices for triangles, got 2",
        "mesh[0].indices[1]: expected indices in 0..2, got 5",
        "mesh[1]: expected no 'colors' with a generator (it makes them)",
        "mesh[1]: expected no 'normals' with a generator (it makes them)",
        "mesh[1]: expected primitive 'triangles' with a generator",
        "light[0].position: expected no position for a directional light (it is at "
        "infinity; give its direction)",
        "light[0].spot_exponent: expected no spot_exponent for a directional light (it "
        "would be ignored)",
        "light[0].spot_cutoff_deg: expected no spot_cutoff_deg for a directional light (it "
        "would be ignored)",
        "light[0].direction: expected a direction for a directional light",  # not in the file
    ]]


@pytest.mark.parametrize("command", [["show"], ["list"],
                                     ["run", "--targets", "reference", "-o", "OUT"]])
def test_the_cli_prints_every_problem_and_exits_2(tmp_path: Path, command: list[str]) -> None:
    path = tmp_path / "many.toml"
    path.write_text(HEAD + CAMERA + SHADING + MESHES + LIGHT)
    args = [a.replace("OUT", str(tmp_path / "out")) for a in command] + [str(path)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    assert result.stderr.splitlines() == _lines(path, IN_ORDER)


def _library(root: Path) -> list[Path]:
    files = [root / "shading" / "a.toml", root / "shading" / "b.toml"]
    files[0].parent.mkdir(parents=True)
    for i, file in enumerate(files):
        file.write_text((HEAD + CAMERA + SHADING + MESHES + LIGHT)
                        .replace("test.errors.many", f"test.errors.many{i}"))
    return files


def test_a_library_of_many_bad_files_lists_each_file_s_problems(tmp_path: Path) -> None:
    files = _library(tmp_path / "lib")
    with pytest.raises(LibraryError) as info:
        load_library(tmp_path / "lib")
    assert str(info.value).splitlines() == [line for f in files for line in _lines(f, IN_ORDER)]


def test_bad_files_given_by_path_are_all_listed(tmp_path: Path) -> None:
    files = _library(tmp_path / "lib")
    with pytest.raises(LibraryError) as info:
        find_cases([str(f) for f in files], root=tmp_path / "empty")
    assert str(info.value).splitlines() == [line for f in files for line in _lines(f, IN_ORDER)]
    result = CliRunner().invoke(cli, ["list", *map(str, files)])
    assert result.exit_code == 2, result.output
    assert result.stderr.splitlines() == [line for f in files for line in _lines(f, IN_ORDER)]
