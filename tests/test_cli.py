"""The command line: list, show, render, errors; in-process (CliRunner) and as a real
process. Malformed case files through the CLI are in test_loader.py."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from importlib.resources import files
from pathlib import Path
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np
import pytest
from click.testing import CliRunner, Result
from oracle import expected_of

from renderconf import cli as cli_module
from renderconf.cli import cli
from renderconf.imageio import read_image
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.library import load_library

LIBRARY_CASE = "raster.fill_rule.shared_diagonal"
PIPELINE = Path(str(files("renderconf.reference_impl"))) / "pipeline.py"
needs_pipeline = pytest.mark.skipif(not PIPELINE.exists(),
                                    reason="reference_impl/pipeline.py is not written yet")

PERSPECTIVE_CASE = """\
[case]
id = "test.cli.perspective"
title = "A perspective camera whose matrices are computed by hand in the test"
stage = "transform"
why = "show must give the explicit P, V, M of gluPerspective and gluLookAt."
checks = ["coverage"]

[output]
width = 64
height = 32

[camera]
type = "perspective"
fovy_deg = 60.0
near = 0.5
far = 20.0
eye = [1.0, 2.0, 5.0]
target = [1.0, 2.0, 0.0]
up = [0.0, 1.0, 0.0]

[[mesh]]
positions = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]]
colors = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
model = [[2.0, 0.0, 0.0, 0.5], [0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 2.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
"""


def invoke(*args: str) -> Result:
    return CliRunner().invoke(cli, list(args))


def _write_case(tmp_path: Path, text: str = PERSPECTIVE_CASE, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _no_traceback(result: Result) -> None:
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        repr(result.exception)


# --- help, list --------------------------------------------------------------------------


def test_help_explains_the_tool() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    assert "conformance suite for renderers" in result.output
    for command in ("list", "render", "show"):
        assert command in result.output


def test_list_table_shows_library_cases() -> None:
    result = invoke("list")
    assert result.exit_code == 0, result.output
    assert LIBRARY_CASE in result.output
    assert "rasterization" in result.output
    assert f"{len(load_library())} case" in result.output


def test_list_fits_80_columns() -> None:
    """At 80 columns every line fits and each case takes two lines (id and stage, then
    its title), plus the caption; at 200 the full table keeps the checks column."""
    result = CliRunner().invoke(cli, ["list"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    n = len(load_library())
    assert max(len(line) for line in lines) <= 80
    assert len(lines) == 2 * n + 1
    ids = [line.split()[0] for line in lines[0:-1:2]]
    assert ids == [c.id for c in load_library()]
    wide = CliRunner().invoke(cli, ["list"], env={"COLUMNS": "200"})
    assert "checks" in wide.stdout.splitlines()[1]
    assert len(wide.stdout.splitlines()) < 2 * n


def test_list_quiet_gives_the_ids() -> None:
    result = invoke("list", "-q", "raster.fill_rule.*")
    assert result.exit_code == 0, result.output
    assert result.stdout.split() == [c.id for c in load_library()
                                     if c.id.startswith("raster.fill_rule.")]


@pytest.mark.parametrize("command", sorted(cli.commands))
def test_every_command_takes_quiet_and_verbose(command: str) -> None:
    result = invoke(command, "--help")
    assert result.exit_code == 0, result.output
    assert "-q, --quiet" in result.stdout and "-v, --verbose" in result.stdout
    both = invoke(command, "-q", "-v", "x", "y")
    assert both.exit_code == 2 and "exclude each other" in both.stderr


@pytest.mark.parametrize("command", ["run", "render", "grade", "compare"])
def test_one_spelling_for_the_output(command: str) -> None:
    """-o/--output everywhere; --out still works on grade and compare but is not shown."""
    result = invoke(command, "--help")
    assert "-o, --output" in result.stdout
    assert "--out " not in result.stdout and "--target " not in result.stdout
    if command == "render":
        assert "--targets" in result.stdout


def test_compare_takes_the_old_out_spelling(tmp_path: Path) -> None:
    a = tmp_path / "a.npy"
    np.save(a, np.full((8, 8, 4), 0.5, dtype=np.float32))
    for spelling in ("--out", "--output"):
        maps = tmp_path / spelling.strip("-")
        result = invoke("compare", str(a), str(a), spelling, str(maps))
        assert result.exit_code == 0, result.output
        assert (maps / "diff.png").is_file()


def test_the_live_bar_shows_the_running_items() -> None:
    """On a terminal the bar names the items running now and the counts; the plain lines
    are for logs and are not printed there."""
    from rich.console import Console

    from renderconf.progress import NORMAL, Progress

    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=200, color_system=None)
    with Progress(3, "running", ("pass", "fail"), level=NORMAL, console=console) as shown:
        shown.started("a @ reference")
        shown.started("b @ moderngl")
        assert "now: a @ reference, b @ moderngl" in buf.getvalue()
        shown.finished("a @ reference", "fail")
        tail = buf.getvalue().rsplit("running", 1)[-1]
        assert "1/3" in tail and "fail 1" in tail and "now: b @ moderngl" in tail
        assert "a @ reference" not in tail
    assert "[1/3]" not in buf.getvalue()


def test_list_json_is_the_library() -> None:
    result = invoke("list", "--json")
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert [r["id"] for r in rows] == [c.id for c in load_library()]
    row = next(r for r in rows if r["id"] == LIBRARY_CASE)
    assert row["stage"] == "rasterization"
    assert "coverage" in row["checks"]
    assert Path(row["file"]).is_file()


def test_list_filters() -> None:
    by_stage = json.loads(invoke("list", "--json", "--stage", "rasterization").stdout)
    assert by_stage and all(r["stage"] == "rasterization" for r in by_stage)
    by_tag = json.loads(invoke("list", "--json", "--tag", "fill-rule").stdout)
    assert LIBRARY_CASE in [r["id"] for r in by_tag]
    assert all("fill-rule" in r["tags"] for r in by_tag)
    assert json.loads(invoke("list", "--json", "--tag", "no-such-tag-at-all").stdout) == []
    by_glob = json.loads(invoke("list", "--json", "raster.fill_rule.*").stdout)
    assert LIBRARY_CASE in [r["id"] for r in by_glob]
    assert all(r["id"].startswith("raster.fill_rule.") for r in by_glob)


def test_list_unknown_stage_and_id() -> None:
    result = invoke("list", "--stage", "lighting")
    assert result.exit_code == 2
    result = invoke("list", "raster.fill_rule.shared_diagnal")
    assert result.exit_code == 2
    _no_traceback(result)
    assert "unknown case" in result.stderr and LIBRARY_CASE in result.stderr


# --- show --------------------------------------------------------------------------------


def _glu_perspective(fovy_deg: float, aspect: float, n: float, f: float) -> np.ndarray:
    c = 1.0 / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[c / aspect, 0, 0, 0],
                     [0, c, 0, 0],
                     [0, 0, (f + n) / (n - f), 2 * f * n / (n - f)],
                     [0, 0, -1, 0]])


def test_show_gives_hand_computed_matrices(tmp_path: Path) -> None:
    result = invoke("show", str(_write_case(tmp_path)))
    assert result.exit_code == 0, result.output
    job = json.loads(result.stdout)
    camera = job["camera"]
    # aspect defaults to width / height = 2; cot(30°) = √3
    s3 = math.sqrt(3.0)
    expected_p = np.array([[s3 / 2, 0, 0, 0], [0, s3, 0, 0],
                           [0, 0, -20.5 / 19.5, -20.0 / 19.5], [0, 0, -1, 0]])
    np.testing.assert_allclose(camera["projection"], expected_p, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(camera["projection"], _glu_perspective(60, 2, 0.5, 20),
                               rtol=1e-12, atol=1e-15)
    # looking down −z from (1, 2, 5): the view matrix is a translation by −eye
    expected_v = np.identity(4)
    expected_v[:3, 3] = (-1.0, -2.0, -5.0)
    np.testing.assert_allclose(camera["view"], expected_v, atol=1e-15)
    np.testing.assert_allclose(camera["eye"], (1.0, 2.0, 5.0), atol=1e-15)
    assert camera["parameters"]["fovy_deg"] == 60.0
    draw = job["draws"][0]
    assert draw["model"] == [[2, 0, 0, 0.5], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]
    assert draw["positions"][1] == [1.0, -1.0, 0.0, 1.0]
    assert draw["colors"][2] == [0.0, 0.0, 1.0, 1.0]
    assert draw["indices"] == [[0, 1, 2]]
    assert job["output"]["width"] == 64 and job["output"]["height"] == 32
    assert job["case"]["id"] == "test.cli.perspective"


def test_show_explicit_aspect(tmp_path: Path) -> None:
    text = PERSPECTIVE_CASE.replace("fovy_deg = 60.0", "fovy_deg = 90.0\naspect = 1.25")
    job = json.loads(invoke("show", str(_write_case(tmp_path, text))).stdout)
    np.testing.assert_allclose(job["camera"]["projection"], _glu_perspective(90, 1.25, 0.5, 20),
                               rtol=1e-12, atol=1e-15)
    assert job["camera"]["projection"][0][0] == pytest.approx(0.8)


def test_show_a_library_case_by_id() -> None:
    result = invoke("show", LIBRARY_CASE)
    assert result.exit_code == 0, result.output
    job = json.loads(result.stdout)
    assert job["case"]["id"] == LIBRARY_CASE
    assert job["camera"]["projection"] == np.identity(4).tolist()


def test_show_wants_exactly_one_case() -> None:
    result = invoke("show", "*")
    if len(load_library()) > 1:
        assert result.exit_code == 2
        assert "expected one" in result.stderr
    result = invoke("show", "no.such.case")
    assert result.exit_code == 2
    _no_traceback(result)


# --- render: usage errors (no renderer needed) -----------------------------------------------


@pytest.mark.parametrize(("args", "message"), [
    (["render", LIBRARY_CASE, "--target", "no-such-renderer", "-o", "x.npy"],
     "known targets: reference"),
    (["render", LIBRARY_CASE, "--targets", "reference,reference2", "-o", "x.npy"],
     "--targets"),
    (["render", "-o", "x.npy"], "at least one CASE"),
    (["render", LIBRARY_CASE, "--all", "-o", "out"], "not both"),
    (["render", LIBRARY_CASE, "-o", "x.tiff"], "unknown image format"),
    (["render", LIBRARY_CASE, "-o", "out", "--format", "npy,jpg"], "--format"),
    (["render", LIBRARY_CASE, "-o", "x.png", "--format", "npy"], "disagrees"),
    (["render", "no.such.case", "-o", "x.npy"], "unknown case"),
])
def test_render_usage_errors_exit_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    args: list[str], message: str) -> None:
    monkeypatch.chdir(tmp_path)
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    _no_traceback(result)
    assert message in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_render_several_cases_into_one_file_is_refused(tmp_path: Path) -> None:
    mine = _write_case(tmp_path)
    result = invoke("render", LIBRARY_CASE, str(mine), "-o", str(tmp_path / "one.png"))
    assert result.exit_code == 2
    assert "2 cases" in result.stderr and "folder" in result.stderr


# --- render with a stand-in renderer: the command's own logic ----------------------------


def _stub_color(case: Case) -> np.ndarray:
    h, w = case.output.height, case.output.width
    img = np.zeros((h, w, 4), dtype=np.float32)
    img[..., 0] = np.linspace(0.0, 1.0, w, dtype=np.float32)[None, :]
    img[..., 1] = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None]
    img[..., 2] = 0.3
    img[..., 3] = 1.0
    return img


@pytest.fixture()
def stub(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Replace the reference with a stand-in; returns the ids it was asked for."""
    calls: ClassVar[list[str]] = []

    def render(case: Case) -> Frame:
        calls.append(case.id)
        if "broken" in case.id:
            raise ZeroDivisionError("the stand-in fails here on purpose")
        if "shape" in case.id:
            return Frame(color=np.zeros((2, 2, 4), dtype=np.float32))
        return Frame(color=_stub_color(case))

    def adapter(target: str, options: dict[str, Any]) -> Any:
        return SimpleNamespace(render=render, capabilities=Capabilities(frozenset(FEATURES)))

    monkeypatch.setattr(cli_module, "_adapter", adapter)
    return calls


#: what :class:`NoPhong` cannot express, a library case that needs it, and its target
LACKS = frozenset({"phong", "per-fragment-lighting"})
NEEDS_PHONG = "shade.phong.highlight_sphere"
NO_PHONG = "test_cli:NoPhong"


class NoPhong:
    """A stand-in target (``test_cli:NoPhong``) that declares every feature but Phong's
    per-fragment lighting, as fixed-function GL does (GL 2.1 §2.14.1); :attr:`calls` lists
    the ids it was asked to render."""

    name = "no-phong"
    capabilities = Capabilities(frozenset(FEATURES) - LACKS, reasons={"phong": "only Gouraud here"})
    calls: ClassVar[list[str]] = []

    def available(self) -> tuple[bool, str]:
        return True, "a stand-in"

    def info(self) -> dict[str, str]:
        return {}

    def render(self, case: Case) -> Frame:
        NoPhong.calls.append(case.id)
        return Frame(color=_stub_color(case))

    def close(self) -> None:
        pass


@pytest.fixture()
def lacking() -> list[str]:
    """The ids :class:`NoPhong` renders in this test."""
    NoPhong.calls = []
    return NoPhong.calls


@pytest.mark.parametrize("fmt", ["npy", "pfm", "exr", "png"])
def test_render_one_case_to_one_file(tmp_path: Path, stub: list[str], fmt: str) -> None:
    out = tmp_path / "sub" / f"frame.{fmt}"
    result = invoke("render", str(_write_case(tmp_path)), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert stub == ["test.cli.perspective"]
    assert result.stdout.startswith(f"1 file: {out} (test.cli.perspective, ")
    img = read_image(out)
    want = np.zeros((32, 64, 4), dtype=np.float32)
    want[..., 0] = np.linspace(0.0, 1.0, 64, dtype=np.float32)[None, :]
    want[..., 1] = np.linspace(0.0, 1.0, 32, dtype=np.float32)[:, None]
    want[..., 2] = 0.3
    want[..., 3] = 1.0
    if fmt == "png":
        np.testing.assert_allclose(img, np.floor(255 * want + 0.5) / 255, atol=1e-7)
    else:
        np.testing.assert_array_equal(img, want)


def test_render_many_into_a_folder(tmp_path: Path, stub: list[str]) -> None:
    mine = _write_case(tmp_path)
    out = tmp_path / "out"
    result = invoke("render", LIBRARY_CASE, str(mine), "-o", str(out), "--format", "npy,png")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{i}.{e}" for i in (LIBRARY_CASE, "test.cli.perspective") for e in ("npy", "png"))
    assert "2 cases rendered with reference" in result.stdout
    assert "4 files" in result.stdout and str(out) in result.stdout
    assert "transform" in result.stdout and "rasterization" in result.stdout


def test_render_folder_defaults_to_npy(tmp_path: Path, stub: list[str]) -> None:
    out = tmp_path / "one"
    result = invoke("render", LIBRARY_CASE, "-o", str(out))
    assert result.exit_code == 0, result.output
    assert [p.name for p in out.iterdir()] == [f"{LIBRARY_CASE}.npy"]


def test_render_all(tmp_path: Path, stub: list[str]) -> None:
    out = tmp_path / "all"
    result = invoke("render", "--all", "-o", str(out), "--format", "png")
    assert result.exit_code == 0, result.output
    ids = [c.id for c in load_library()]
    assert stub == ids
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{i}.png" for i in ids)


def test_a_failing_case_does_not_stop_the_others(tmp_path: Path, stub: list[str]) -> None:
    broken = _write_case(tmp_path, PERSPECTIVE_CASE.replace("test.cli.perspective",
                                                            "test.cli.broken"), "b.toml")
    shape = _write_case(tmp_path, PERSPECTIVE_CASE.replace("test.cli.perspective",
                                                           "test.cli.shape"), "s.toml")
    good = _write_case(tmp_path)
    out = tmp_path / "out"
    result = invoke("render", str(broken), str(shape), str(good), "-o", str(out))
    assert result.exit_code == 1
    _no_traceback(result)
    assert "test.cli.broken: ZeroDivisionError: the stand-in fails here on purpose" in \
        result.stderr
    assert "test.cli.shape" in result.stderr and "(32, 64, 4)" in result.stderr
    assert [p.name for p in out.iterdir()] == ["test.cli.perspective.npy"]
    assert "2 cases failed" in result.stdout


# --- render checks capabilities as run does ---------------------------------------------------


def test_render_refuses_what_the_target_cannot_express(tmp_path: Path,
                                                       lacking: list[str]) -> None:
    """Without --force: not-supported with the reason, nothing rendered or written, exit 1
    (nothing was rendered); the one file is reported as a file, never as a folder."""
    out = tmp_path / "x.png"
    result = invoke("render", NEEDS_PHONG, "--targets", NO_PHONG, "-o", str(out))
    assert result.exit_code == 1, result.output
    _no_traceback(result)
    assert lacking == [] and list(tmp_path.iterdir()) == []
    assert f"{NEEDS_PHONG}: not-supported on {NO_PHONG}: needs per-fragment-lighting, " \
           "phong (only Gouraud here)" in result.stderr
    assert f"0 files: {out} was not written (not supported)" in result.stdout
    assert f"{out}{os.sep}" not in result.output


def test_render_force_renders_with_a_warning(tmp_path: Path, lacking: list[str]) -> None:
    out = tmp_path / "x.png"
    result = invoke("render", NEEDS_PHONG, "-t", NO_PHONG, "-o", str(out), "--force")
    assert result.exit_code == 0, result.output
    assert lacking == [NEEDS_PHONG] and out.is_file()
    assert "warning" in result.stderr and "--force" in result.stderr
    assert "per-fragment-lighting" in result.stderr and "phong" in result.stderr
    assert result.stdout.startswith(f"1 file: {out} ({NEEDS_PHONG}, ")


def test_render_a_folder_renders_what_it_can(tmp_path: Path, lacking: list[str]) -> None:
    """One case supported, one not: the one rendered, the other named, exit 0."""
    out = tmp_path / "out"
    result = invoke("render", LIBRARY_CASE, NEEDS_PHONG, "--target", NO_PHONG, "-o",
                    str(out))
    assert result.exit_code == 0, result.output
    assert lacking == [LIBRARY_CASE]
    assert [p.name for p in out.iterdir()] == [f"{LIBRARY_CASE}.npy"]
    assert f"1 case not supported on {NO_PHONG}: {NEEDS_PHONG}" in result.stdout
    assert "1 file (npy) in" in result.stdout
    # a line per case on stderr (not a terminal), with the running counts
    assert "[1/2] rendered" in result.stderr and "(rendered 1)" in result.stderr
    assert "[2/2] not-supported" in result.stderr
    assert "(rendered 1, not-supported 1)" in result.stderr


def test_render_an_adapter_that_refuses_the_case_is_not_supported(tmp_path: Path) -> None:
    """The adapter's own refusal (NotSupported), as ``run`` records it: not a failure."""
    import badtargets

    out = tmp_path / "x.npy"
    result = invoke("render", badtargets.VICTIM, "--targets", "badtargets:Refuse", "-o",
                    str(out))
    assert result.exit_code == 1, result.output
    assert f"not-supported on badtargets:Refuse: {badtargets.NOT_SUPPORTED_REASON}" in \
        result.stderr
    assert "failed" not in result.output
    assert f"0 files: {out} was not written (not supported)" in result.stdout
    assert not out.exists()


@needs_pipeline
def test_render_gl_fixed_function_refuses_phong(tmp_path: Path) -> None:
    """The real target: fixed-function GL has no per-fragment lighting (GL 2.1 §2.14.1)."""
    out = tmp_path / "x.png"
    proc = _run("renderconf", "render", NEEDS_PHONG, "--targets", "gl-fixed-function", "-o",
                str(out))
    if "not available here" in proc.stderr or "cannot be loaded" in proc.stderr:
        pytest.skip(proc.stderr.strip())
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "not-supported on gl-fixed-function: needs per-fragment-lighting" in proc.stderr
    assert not out.exists()


# --- render with the real reference --------------------------------------------------------


@needs_pipeline
@pytest.mark.parametrize("fmt", ["npy", "pfm", "exr", "png"])
def test_render_reference_to_each_format(tmp_path: Path, fmt: str) -> None:

    case = next(c for c in load_library() if c.id == LIBRARY_CASE)
    want = np.asarray(expected_of(case).color, dtype=np.float32)
    out = tmp_path / f"ref.{fmt}"
    result = invoke("render", LIBRARY_CASE, "--target", "reference", "-o", str(out))
    assert result.exit_code == 0, result.output
    img = read_image(out)
    assert img.shape == (case.output.height, case.output.width, 4)
    if fmt == "png":
        np.testing.assert_array_equal(img * 255, np.floor(255 * np.clip(want, 0, 1) + 0.5))
    elif fmt == "pfm":
        np.testing.assert_array_equal(img[..., :3], want[..., :3])
    else:
        np.testing.assert_array_equal(img, want)


@needs_pipeline
def test_render_reference_shared_diagonal_is_flat(tmp_path: Path) -> None:
    """The library's fill-rule case: inside the quad every pixel is 0.25 exactly once."""
    out = tmp_path / "d.npy"
    assert invoke("render", LIBRARY_CASE, "-o", str(out)).exit_code == 0
    img = read_image(out)
    inside = img[2:14, 2:14, :3]  # the square [-0.75, 0.75]² is pixels 2..13 of 16
    np.testing.assert_array_equal(inside, 0.25)
    np.testing.assert_array_equal(img[:2, :, :3], 0.0)


@needs_pipeline
def test_render_reference_whole_library(tmp_path: Path) -> None:
    out = tmp_path / "reference"
    result = invoke("render", "--all", "--format", "npy,png", "-o", str(out))
    assert result.exit_code == 0, result.output
    n = len(load_library())
    assert len(list(out.glob("*.npy"))) == len(list(out.glob("*.png"))) == n


# --- a real process ------------------------------------------------------------------------


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd, check=False)


def test_subprocess_list_json() -> None:
    proc = _run("renderconf", "list", "--json")
    assert proc.returncode == 0, proc.stderr
    assert LIBRARY_CASE in [r["id"] for r in json.loads(proc.stdout)]


def test_subprocess_malformed_case_exit_2_no_traceback(tmp_path: Path) -> None:
    bad = _write_case(tmp_path, PERSPECTIVE_CASE.replace("near = 0.5", "near = [0.5]"),
                      "bad.toml")
    for module in ("renderconf", "renderconf.cli"):
        proc = _run(module, "show", str(bad))
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr + proc.stdout
        assert proc.stdout == ""
        assert f"{bad}: camera.near: " in proc.stderr
        assert "valid number" in proc.stderr


def test_subprocess_show(tmp_path: Path) -> None:
    proc = _run("renderconf", "show", str(_write_case(tmp_path)))
    assert proc.returncode == 0, proc.stderr
    job = json.loads(proc.stdout)
    np.testing.assert_allclose(job["camera"]["projection"], _glu_perspective(60, 2, 0.5, 20),
                               rtol=1e-12, atol=1e-15)


@needs_pipeline
def test_subprocess_render(tmp_path: Path) -> None:
    out = tmp_path / "frame.png"
    proc = _run("renderconf", "render", LIBRARY_CASE, "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert read_image(out).shape == (16, 16, 4)
