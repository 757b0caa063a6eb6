"""Strict input: case and renderer files are taken as written (no coercion), with finite
numbers only, a model matrix the normals can use, bounded ids and nesting, and text from
them never reaching the terminal raw."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import test_loader
from click.testing import CliRunner
from oracle import expected_of

from renderconf import cli as cli_module
from renderconf.cli import cli
from renderconf.diagnosis.model import Finding
from renderconf.model.case import ID_MAX_LENGTH, CaseError, load_case
from renderconf.model.library import LibraryError, load_library
from renderconf.reference_impl import transform
from renderconf.running.renderers import load_config
from renderconf.running.results import Result, Run
from renderconf.text import json_text, printable

#: test_loader's valid case, with colours to break
BASE = test_loader.BASE.replace("test.loader.base", "test.strict.base") + \
    "colors = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n"

#: A lit case: a perspective camera, Phong shading, a point light, normals on the mesh.
LIT = """\
[case]
id = "test.strict.lit"
title = "A lit triangle"
stage = "shading"
why = "Lighting needs normals, and normals need the inverse of the model matrix."
checks = ["color"]

[output]
width = 8
height = 8
""" + test_loader.LIT + """
[shading]
model = "phong"

[[light]]
type = "point"
position = [0.0, 0.0, 2.0]

[[mesh]]
positions = [[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]]
normals = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
"""

#: Flattens z: singular, but it leaves a triangle in the plane z = 0 where it is.
FLATTEN_Z = "model = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]\n"
#: Invertible in exact arithmetic, but its inverse (1/1e-310) overflows to infinity.
TINY_X = "model = [[1e-310, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


# (name, file text, the key the message must name, a piece of what was expected)
REFUSED: list[tuple[str, str, str, str]] = [
    ("width_as_string", _edit(BASE, "width = 8", 'width = "16"'), "output.width",
     "expected a valid integer (got '16')"),
    ("width_as_bool", _edit(BASE, "width = 8", "width = true"), "output.width",
     "expected a valid integer (got True)"),
    ("width_as_float", _edit(BASE, "width = 8", "width = 8.0"), "output.width",
     "expected a valid integer (got 8.0)"),
    ("bool_as_integer", BASE + "\n[mesh.state.depth]\ntest = 1\n", "mesh[0].state.depth.test",
     "expected a valid boolean (got 1)"),
    ("number_as_string", _edit(BASE, "height = 8", 'height = 8\ngamma = "2.2"'),
     "output.gamma", "expected a valid number (got '2.2')"),
    ("nan_position", _edit(BASE, "[0.0, 0.5, 0.0, 1.0]", "[0.0, nan, 0.0, 1.0]"),
     "mesh[0].positions[2][1]", "expected a finite number (got nan)"),
    ("inf_colour", _edit(BASE, "[0.0, 0.0, 1.0]]", "[0.0, 0.0, inf]]"),
     "mesh[0].colors[2][2]", "expected a finite number (got inf)"),
    ("nan_model_matrix",
     BASE + "model = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, nan, 0], [0, 0, 0, 1]]\n",
     "mesh[0].model[2][2]", "expected a finite number (got nan)"),
    ("inf_gamma", _edit(BASE, "height = 8", "height = 8\nencoding = 'gamma'\ngamma = inf"),
     "output.gamma", "expected a finite number (got inf)"),
    ("nan_gamma", _edit(BASE, "height = 8", "height = 8\nencoding = 'gamma'\ngamma = nan"),
     "output.gamma", "expected a finite number (got nan)"),
    ("nan_clear_color", _edit(BASE, "height = 8", "height = 8\nclear_color = [0, 0, nan]"),
     "output.clear_color[2]", "expected a finite number (got nan)"),
    ("inf_tolerance", BASE + "\n[tolerance]\ncolor_abs = inf\nreason = 'why not'\n",
     "tolerance.color_abs", "expected a finite number (got inf)"),
    ("nan_tolerance", BASE + "\n[tolerance]\nposition_px = nan\nreason = 'why not'\n",
     "tolerance.position_px", "expected a finite number (got nan)"),
    ("inf_light_position", _edit(LIT, "position = [0.0, 0.0, 2.0]",
                                 "position = [0.0, -inf, 2.0]"),
     "light[0].position[1]", "expected a finite number (got -inf)"),
    ("nan_light_attenuation", _edit(LIT, "position = [0.0, 0.0, 2.0]",
                                    "position = [0.0, 0.0, 2.0]\nattenuation = [1, nan, 0]"),
     "light[0].attenuation[1]", "expected a finite number (got nan)"),
    ("inf_camera_far", _edit(LIT, "far = 10.0", "far = inf"), "camera.far",
     "expected a finite number (got inf)"),
    ("singular_model_lit", LIT + FLATTEN_Z, "mesh[0].model",
     "expected an invertible matrix (normals use the inverse transpose of its upper 3×3)"),
    ("overflowing_inverse_lit", LIT + TINY_X, "mesh[0].model",
     "expected an invertible matrix"),
    ("singular_model_unlit_with_normals",
     BASE + "normals = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]\n" + FLATTEN_Z,
     "mesh[0].model", "expected an invertible matrix"),
    ("singular_view_matrix",
     _edit(BASE, "[[mesh]]", "[camera]\ntype = 'matrices'\nprojection = [[1, 0, 0, 0], "
           "[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\nview = [[1, 0, 0, 0], [0, 1, 0, 0], "
           "[0, 0, 1, 0], [0, 0, 0, 0]]\n\n[[mesh]]"),
     "camera.view", "expected an invertible matrix"),
    ("id_of_400_characters",
     _edit(BASE, '"test.strict.base"', '"test.' + "x" * 395 + '"'), "case.id",
     f"expected at most {ID_MAX_LENGTH} characters, got 400"),
    ("nested_3000_deep", BASE + f"deep = {_nested(3000)}\n", "",
     "not valid TOML: nesting too deep"),
]


@pytest.mark.parametrize(("name", "text", "key", "expected"), REFUSED,
                         ids=[r[0] for r in REFUSED])
def test_the_loader_refuses_with_file_key_and_expectation(tmp_path: Path, name: str, text: str,
                                                         key: str, expected: str) -> None:
    path = _write(tmp_path, text, f"{name}.toml")
    with pytest.raises(CaseError) as info:
        load_case(path)
    wanted = f"{path}: {key}: {expected}" if key else f"{path}: {expected}"
    lines = info.value.describe().splitlines()
    assert any(line.startswith(wanted) for line in lines), lines


@pytest.mark.parametrize(("name", "text", "key", "expected"), REFUSED,
                         ids=[r[0] for r in REFUSED])
def test_the_cli_refuses_with_exit_2(tmp_path: Path, name: str, text: str, key: str,
                                     expected: str) -> None:
    path = _write(tmp_path, text, f"{name}.toml")
    result = CliRunner().invoke(cli, ["list", str(path)])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    assert f"{path}: " in result.stderr and expected in result.stderr


def test_deep_nesting_through_the_command_line_is_exit_2_without_a_traceback(
        tmp_path: Path) -> None:
    """A real process: the recursion error must not escape tomllib as a traceback."""
    path = _write(tmp_path, BASE + f"deep = {_nested(3000)}\n")
    for command in (["list", str(path)], ["show", str(path)]):
        proc = subprocess.run([sys.executable, "-m", "renderconf", *command],
                              capture_output=True, text=True, timeout=120, check=False)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr + proc.stdout
        assert proc.stdout == ""
        assert proc.stderr.strip() == f"{path}: not valid TOML: nesting too deep"


def test_a_deep_library_file_is_one_of_its_errors(tmp_path: Path) -> None:
    (tmp_path / "rasterization").mkdir()
    _write(tmp_path / "rasterization", BASE + f"deep = {_nested(3000)}\n", "deep.toml")
    with pytest.raises(LibraryError, match="nesting too deep"):
        load_library(tmp_path)


# --- what stays accepted ------------------------------------------------------------------


def test_integers_are_numbers_and_lists_are_tuples(tmp_path: Path) -> None:
    """TOML writes ``2`` for 2.0 and has no tuples: both are how case files are written."""
    text = _edit(BASE, "height = 8", "height = 8\nencoding = 'gamma'\ngamma = 2\n"
                                     "clear_color = [0, 0, 1]")
    text = text.replace("[-0.5, -0.5, 0.0, 1.0]", "[-1, -1, 0, 1]")
    case = load_case(_write(tmp_path, text))
    assert case.output.gamma == 2.0 and isinstance(case.output.gamma, float)
    assert case.output.clear_color == (0.0, 0.0, 1.0, 1.0)
    assert case.mesh[0].positions is not None
    assert case.mesh[0].positions[0] == (-1.0, -1.0, 0.0, 1.0)


def test_an_id_of_the_longest_length_is_accepted(tmp_path: Path) -> None:
    long_id = "test." + "x" * (ID_MAX_LENGTH - 5)
    assert len(long_id) == ID_MAX_LENGTH
    case = load_case(_write(tmp_path, _edit(BASE, "test.strict.base", long_id)))
    assert case.id == long_id


def test_the_reference_needs_the_inverse_exactly_where_the_loader_asks_for_it() -> None:
    """The refused matrices are those the reference's normal matrix cannot use: singular
    ones raise, the tiny one inverts to infinity (and would make every normal NaN)."""
    flatten = np.diag([1.0, 1.0, 0.0, 1.0])
    with pytest.raises(np.linalg.LinAlgError):
        transform.normal_matrix(flatten)
    tiny = np.diag([1e-310, 1.0, 1.0, 1.0])
    assert not np.isfinite(transform.normal_matrix(tiny)).all()


def test_a_singular_model_without_normals_is_accepted_and_renders(tmp_path: Path) -> None:
    """Without normals nothing inverts the model matrix: flattening z leaves a triangle in
    the plane z = 0 exactly where the identity draws it."""
    flat = load_case(_write(tmp_path, BASE + FLATTEN_Z, "flat.toml"))
    plain = load_case(_write(tmp_path, BASE, "plain.toml"))
    flat_color, plain_color = expected_of(flat).color, expected_of(plain).color
    assert np.isfinite(flat_color).all()
    assert (plain_color[..., 0] > 0).sum() > 4  # the triangle covers pixels
    np.testing.assert_array_equal(flat_color, plain_color)


def test_an_invertible_model_with_lighting_is_accepted(tmp_path: Path) -> None:
    scaled = "model = [[2, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]\n"
    case = load_case(_write(tmp_path, LIT + scaled))
    assert np.isfinite(expected_of(case).color).all()


# --- renderer files ---------------------------------------------------------------------


RENDERER = "[renderers.a]\ncommand = 'prog {job}'\n"


RENDERER_REFUSED: list[tuple[str, str, str, str]] = [
    ("wall_as_string", RENDERER + "[renderers.a.limits]\nwall_s = '10'\n",
     "renderers.a.limits.wall_s",
     "expected a valid number (got '10')"),
    ("memory_as_float", RENDERER + "[renderers.a.limits]\nmemory_mb = 1024.0\n",
     "renderers.a.limits.memory_mb",
     "expected a valid integer (got 1024.0)"),
    ("output_as_bool", RENDERER + "[renderers.a.limits]\noutput_mb = true\n",
     "renderers.a.limits.output_mb",
     "expected a valid integer (got True)"),
    ("nan_wall", RENDERER + "[renderers.a.limits]\nwall_s = nan\n", "renderers.a.limits.wall_s",
     "expected a finite number (got nan)"),
    ("inf_cpu", RENDERER + "[renderers.a.limits]\ncpu_s = inf\n", "renderers.a.limits.cpu_s",
     "expected a finite number (got inf)"),
    ("informative_as_integer", RENDERER + "[renderers.a.capabilities]\ninformative = 1\n",
     "renderers.a.capabilities.informative", "expected a valid boolean (got 1)"),
    ("subpixel_bits_as_bool",
     RENDERER + "[renderers.a.capabilities]\nsubpixel_bits = true\n",
     "renderers.a.capabilities.subpixel_bits", "expected a valid integer (got True)"),
]


@pytest.mark.parametrize(("name", "text", "key", "expected"), RENDERER_REFUSED,
                         ids=[r[0] for r in RENDERER_REFUSED])
def test_a_renderer_file_is_taken_as_written(tmp_path: Path, name: str, text: str, key: str,
                                             expected: str) -> None:
    path = _write(tmp_path, text, "renderers.toml")
    with pytest.raises(CaseError) as info:
        load_config(path)
    problems = dict(info.value.problems)
    assert key in problems, problems
    assert expected in problems[key]
    assert info.value.file == str(path)


def test_a_renderer_file_with_integer_seconds_is_accepted(tmp_path: Path) -> None:
    path = _write(tmp_path, RENDERER + "[renderers.a.limits]\nwall_s = 5\ncpu_s = 4\n",
                  "renderers.toml")
    limits = load_config(path)["a"]["limits"]
    assert (limits["wall_s"], limits["cpu_s"]) == (5.0, 4.0)


def test_a_deeply_nested_renderer_file_is_a_clean_error(tmp_path: Path) -> None:
    path = _write(tmp_path, RENDERER + f"deep = {_nested(3000)}\n", "renderers.toml")
    with pytest.raises(CaseError, match="nesting too deep") as info:
        load_config(path)
    assert info.value.file == str(path)


# --- control characters on the terminal -------------------------------------------------

#: A clear-screen, a window-title change, a CSI as one C1 character, and rich markup.
HOSTILE_TITLE = r"Nice \u001b[2J\u001b]0;owned\u0007 \u009b31m [red]x[/] [/] title"


def test_printable_escapes_every_control_character_but_newline_and_tab() -> None:
    controls = [chr(c) for c in (*range(0x00, 0x20), 0x7F, *range(0x80, 0xA0))]
    for c in controls:
        if c in "\n\t":
            assert printable(c) == c
        else:
            assert printable(c) == f"\\x{ord(c):02x}"
    assert printable("ΔE ≤ 2, é, 中") == "ΔE ≤ 2, é, 中"
    assert printable("[red]x[/]") == "[red]x[/]"
    assert printable("[red]x[/]", markup=True) == r"\[red]x\[/]"


def test_json_text_escapes_controls_and_keeps_the_data() -> None:
    data = {"title": "a\x1bb\x9bc\x7fd ΔE"}
    text = json_text(data)
    assert not any(0x7F <= ord(c) <= 0x9F or (ord(c) < 0x20 and c != "\n") for c in text)
    assert "ΔE" in text
    assert json.loads(text) == data


def test_list_prints_a_hostile_title_escaped(tmp_path: Path) -> None:
    path = _write(tmp_path, _edit(BASE, 'title = "A valid case to break"',
                                  f'title = "{HOSTILE_TITLE}"'))
    assert "\x1b[2J" in load_case(path).case.title  # the file really holds the ESC
    result = CliRunner().invoke(cli, ["list", str(path)], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "\x1b" not in result.stdout and "\x9b" not in result.stdout
    assert "\x07" not in result.stdout
    assert r"\x1b[2J" in result.stdout and r"\x9b31m" in result.stdout
    assert "[red]x[/] [/]" in result.stdout  # shown as written, not read as markup


@pytest.mark.parametrize("command", [["list", "--json"], ["show"]])
def test_json_output_holds_the_title_escaped(tmp_path: Path, command: list[str]) -> None:
    path = _write(tmp_path, _edit(BASE, 'title = "A valid case to break"',
                                  f'title = "{HOSTILE_TITLE}"'))
    result = CliRunner().invoke(cli, [*command, str(path)])
    assert result.exit_code == 0, result.output
    assert "\x1b" not in result.stdout and "\x9b" not in result.stdout
    data = json.loads(result.stdout)
    title = data[0]["title"] if isinstance(data, list) else data["case"]["title"]
    assert title == load_case(path).case.title


def test_an_error_naming_a_hostile_file_name_is_escaped(tmp_path: Path) -> None:
    missing = tmp_path / "\x1b[2Jgone.toml"
    result = CliRunner().invoke(cli, ["show", str(missing)])
    assert result.exit_code == 2
    assert "\x1b" not in result.stderr
    assert r"\x1b[2Jgone.toml: no such case file" in result.stderr


def test_the_run_summary_escapes_reasons_and_target_names(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A failing program's stderr becomes the reason a run prints."""
    reason = "crashed: \x1b[1A\x1b[2Kpass \x9b1A [bold]done[/]"
    result = Result(case_id="test.strict.base", target="evil[red]", stage="rasterization",
                    title="t", verdict="error", reason=reason)

    finding = Finding(target="evil[red]", mistake="y-flip", title="flips \x1b[2J[bold]up[/]",
                      explanation="", fix="", reads="", explains=["test.strict.base"],
                      contradicts=[], confidence=1.0)
    cli_module._run_summary(Run({}, [result], [finding.as_dict()]), ["evil[red]"], tmp_path)
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x9b" not in out
    assert r"crashed: \x1b[1A\x1b[2Kpass \x9b1A [bold]done[/]" in out
    assert "evil[red]" in out
    assert r"flips \x1b[2J[bold]up[/]" in out
