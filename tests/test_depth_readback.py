"""Job protocol 2 (docs/external.md §7): a program's depth buffer read back and judged, and
depth as a check a target may lack (docs/design.md §4.2).

The program is tests/external_programs/depth.py on a case in which nothing is drawn: the
right colour is the clear colour and the right depth the clear depth (0.5 here) at every
pixel, by construction and independently of the reference that judges it. The jobs a
program receives are checked against the JSON Schemas renderconf/schema/job-1.json and
job-2.json.
"""

from __future__ import annotations

import json
import shlex
import struct
from collections.abc import Callable, Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from casebuild import make_case
from conftest import SYSTEM_PYTHON

from renderconf import adapters
from renderconf.errors import ImageError
from renderconf.imageio import read_untrusted_depth
from renderconf.judge import judge
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case, CaseError
from renderconf.model.frame import Frame
from renderconf.running import runner
from renderconf.running.renderers import load_config
from renderconf.running.results import Result

PROGRAMS = Path(__file__).resolve().parent / "external_programs"
PROGRAM = PROGRAMS / "depth.py"
CLEAR_DEPTH = 0.5
#: what a colour-and-depth program claims (no depth-readback: added where a test claims it)
FEATURES_CLAIMED = ["float-output", "unorm8-output", "clip-space-input", "unlit", "depth-test"]


def schema(version: int) -> dict[str, Any]:
    path = resources.files("renderconf") / "schema" / f"job-{version}.json"
    return json.loads(path.read_text(encoding="utf-8"))


def nothing_drawn(checks: tuple[str, ...], fmt: str = "float32", case_id: str = "x") -> Case:
    """A triangle wholly right of the view volume (x > w): the clear colour and the clear
    depth everywhere."""
    case = make_case({"positions": [[2.0, -0.5, 0, 1], [3.0, -0.5, 0, 1], [2.5, 0.5, 0, 1]],
                      "colors": [[1, 0, 0]] * 3}, width=12, height=8,
                     output={"format": fmt, "clear_color": [0.25, 0.5, 0.75, 1.0],
                             "clear_depth": CLEAR_DEPTH},
                     state={"depth": {"test": True}}, checks=checks)
    return case.model_copy(update={"case": case.case.model_copy(
        update={"id": f"test.depth.{case_id}"})})


def options(mode: str, protocol: int = 2, depth: bool = True) -> dict[str, Any]:
    """The external target's options for ``depth.py MODE``."""
    return {"command": shlex.join([SYSTEM_PYTHON, str(PROGRAM), mode, "{job}"]),
            "base_dir": str(PROGRAMS), "protocol": protocol,
            "capabilities": {"features": FEATURES_CLAIMED + (["depth-readback"] if depth
                                                              else [])}}


def run_one(case: Case, opts: dict[str, Any], out: Path) -> Result:
    run = runner.run([case], runner.RunOptions(targets=["prog"], out=out,
                                               target_options={"prog": opts}))
    (result,) = run.results
    return result


ALL = ("coverage", "color", "depth")


# --- depth read back and judged ------------------------------------------------------------

def test_the_right_depth_passes_with_depth_checked(tmp_path: Path) -> None:
    result = run_one(nothing_drawn(ALL), options("right"), tmp_path)
    assert result.verdict == "pass", result.reason
    assert any(c.name == "depth.outside" and c.passed for c in result.checks)
    assert result.metrics["case"]["checked"] == list(ALL)
    assert "not checked" not in result.reason


@pytest.mark.parametrize("fmt", ["float32", "unorm8"])
def test_a_wrong_depth_fails_the_depth_check_while_the_colour_passes(
        fmt: str, tmp_path: Path) -> None:
    result = run_one(nothing_drawn(ALL, fmt), options("shifted"), tmp_path)
    assert result.verdict == "fail"
    failed = {c.name for c in result.checks if not c.passed}
    assert failed == {"depth.outside"}, result.checks
    assert all(c.passed for c in result.checks if c.name.startswith(("value", "coverage")))
    assert result.reason.startswith("depth: 96 pixels outside")  # 12 × 8, every one
    assert "0.6000 not in" in result.reason


def test_claiming_depth_without_a_depth_file_is_a_clear_error(tmp_path: Path) -> None:
    result = run_one(nothing_drawn(ALL), options("no-depth"), tmp_path)
    assert result.verdict == "error"
    assert result.reason == ("bad output: the program claims depth-readback but wrote no "
                             "depth file depth.pfm (depth PFM)")


def test_a_depth_outside_zero_one_is_bad_output(tmp_path: Path) -> None:
    result = run_one(nothing_drawn(ALL), options("out-of-range"), tmp_path)
    assert result.verdict == "error"
    assert result.reason.startswith("bad output: depth depth.pfm (depth PFM): 96 values not "
                                    "finite or outside [0, 1]; first 1.5 at pixel (x=0, y=0)")


def test_a_depth_file_is_ignored_when_depth_readback_is_not_claimed(tmp_path: Path) -> None:
    """Protocol 2 without the claim: the (wrong) depth file is not read, depth not judged."""
    result = run_one(nothing_drawn(ALL), options("shifted", depth=False), tmp_path)
    assert result.verdict == "pass", result.reason
    assert result.reason == "depth not checked: the target does not read back depth"


# --- the jobs a program receives ----------------------------------------------------------

@pytest.fixture
def jobs(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[dict[str, Any]]]:
    """Every job.json the external adapter hands a program, as the program reads it."""
    from renderconf.adapters import external

    seen: list[dict[str, Any]] = []
    real: Callable[..., Any] = external.sandbox.run

    def spy(argv: list[str], workdir: Path, *args: Any, **kwargs: Any) -> Any:
        seen.append(json.loads((Path(workdir) / "job.json").read_text(encoding="utf-8")))
        return real(argv, workdir, *args, **kwargs)

    monkeypatch.setattr(external.sandbox, "run", spy)
    yield seen


@pytest.mark.parametrize("fmt", ["float32", "unorm8"])
def test_a_version_1_program_gets_version_1_jobs_and_passes(
        fmt: str, jobs: list[dict[str, Any]]) -> None:
    adapter = adapters.create("external:x", options("version-1", protocol=1, depth=False))
    frame = adapter.render(nothing_drawn(ALL, fmt))  # depth.py exits 3 on another version
    assert frame.depth is None
    (job,) = jobs
    jsonschema.validate(job, schema(1))
    assert job["version"] == 1 and "depth" not in job["output"]


@pytest.mark.parametrize(("fmt", "float_format", "depth"), [
    ("float32", "pfm", {"path": "depth.pfm", "file_format": "pfm"}),
    ("unorm8", "pfm", {"path": "depth.pfm", "file_format": "pfm"}),
    ("float32", "exr", {"path": "output.exr", "file_format": "exr-z"}),
])
def test_a_version_2_job_validates_against_job_2(
        fmt: str, float_format: str, depth: dict[str, str],
        jobs: list[dict[str, Any]]) -> None:
    opts = {**options("right"), "float_format": float_format}
    adapter = adapters.create("external:x", opts)
    if float_format == "pfm":
        frame = adapter.render(nothing_drawn(ALL, fmt))
        assert frame.depth is not None
        assert np.array_equal(frame.depth, np.full((8, 12), CLEAR_DEPTH, np.float32))
    else:  # depth.py writes no EXR: it declines, after the job was written
        with pytest.raises(adapters.NotSupported, match="depth in EXR files"):
            adapter.render(nothing_drawn(ALL, fmt))
    (job,) = jobs
    jsonschema.validate(job, schema(2))
    assert job["version"] == 2 and job["output"]["depth"] == depth
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(job, schema(1))


# --- depth as a check a target may lack ---------------------------------------------------

def test_a_target_without_depth_readback_is_judged_on_the_other_checks(
        tmp_path: Path) -> None:
    result = run_one(nothing_drawn(ALL), options("version-1", protocol=1, depth=False),
                     tmp_path)
    assert result.verdict == "pass", result.reason
    assert result.reason == "depth not checked: the target does not read back depth"
    assert not any(c.name.startswith("depth") for c in result.checks)
    assert {c.name.split(".")[0] for c in result.checks} == {"coverage", "value"}
    assert result.metrics["case"]["checked"] == ["coverage", "color"]
    assert result.metrics["case"]["checks"] == list(ALL)


def test_a_depth_only_case_stays_not_supported(tmp_path: Path) -> None:
    result = run_one(nothing_drawn(("depth",)), options("version-1", protocol=1, depth=False),
                     tmp_path)
    assert result.verdict == "not-supported"
    assert result.reason == ("needs depth-readback (job protocol 1 returns colour only, "
                             "no depth)")


def test_any_target_without_depth_readback_skips_the_check_in_the_judge() -> None:
    """The capabilities of a built-in target (no depth-readback) and a frame without depth:
    judged on coverage and colour, not failed for the missing depth buffer."""
    caps = Capabilities(features=frozenset(FEATURES) - {"depth-readback"})
    case = nothing_drawn(ALL)
    assert caps.missing(case) == [] and caps.why_not(case) is None
    assert caps.checks_made(case) == ("coverage", "color")
    from renderconf.running.runner import ReferenceCache

    rgba = np.tile(np.array([0.25, 0.5, 0.75, 1.0], np.float32), (8, 12, 1))
    verdict = judge(case, Frame(color=rgba, encoding="linear"), caps,
                    ReferenceCache().expected(case, caps))
    assert verdict.verdict == "pass", verdict.reason
    assert verdict.reason == "depth not checked: the target does not read back depth"


def test_a_depth_only_case_is_not_supported_on_any_target_without_depth_readback() -> None:
    caps = Capabilities(features=frozenset(FEATURES) - {"depth-readback"})
    case = nothing_drawn(("depth",))
    assert caps.unchecked(case) == {} and caps.missing(case) == ["depth-readback"]
    full = Capabilities(features=frozenset(FEATURES))
    assert full.checks_made(nothing_drawn(ALL)) == ALL and full.missing(case) == []


# --- renderer descriptions ----------------------------------------------------------------

@pytest.mark.parametrize(("table", "expected"), [
    ('protocol = 1\n[renderers.a.capabilities]\nfeatures = ["depth-readback"]\n',
     "r.toml: renderers.a.capabilities.features: depth-readback needs protocol = 2 "
     "(protocol 1 returns colour only)"),
    ('[renderers.a.capabilities]\nfeatures = ["unlit", "depth-readback"]\n',
     "r.toml: renderers.a.capabilities.features: depth-readback needs protocol = 2 "
     "(protocol 1 returns colour only)"),
    ("protocol = 3\n",
     "r.toml: renderers.a.protocol: expected 1 or 2 (the version of the job protocol), got 3"),
])
def test_a_bad_protocol_is_refused_with_the_file_and_key(
        tmp_path: Path, table: str, expected: str) -> None:
    (tmp_path / "r.toml").write_text(f"[renderers.a]\ncommand = 'x'\n{table}")
    with pytest.raises(CaseError) as info:
        load_config(tmp_path / "r.toml")
    assert str(info.value) == f"{tmp_path}/{expected}"


def test_the_default_claims_follow_the_protocol(tmp_path: Path) -> None:
    (tmp_path / "r.toml").write_text("[renderers.one]\ncommand = 'x'\n"
                                     "[renderers.two]\ncommand = 'x'\nprotocol = 2\n")
    config = load_config(tmp_path / "r.toml")
    assert "depth-readback" not in config["one"]["capabilities"]["features"]
    assert "depth-readback" in config["two"]["capabilities"]["features"]


# --- reading depth files ------------------------------------------------------------------

def _pf(width: int, height: int, rows_bottom_up: list[list[float]], kind: bytes = b"Pf"
        ) -> bytes:
    data = b"".join(struct.pack(f"<{len(r)}f", *r) for r in rows_bottom_up)
    return kind + f"\n{width} {height}\n-1.0\n".encode() + data


def test_a_depth_pfm_is_read_with_its_first_stored_row_at_the_bottom(tmp_path: Path) -> None:
    """PFM stores rows bottom to top: the first row in the file is the image's last."""
    path = tmp_path / "depth.pfm"
    path.write_bytes(_pf(2, 3, [[0.0, 0.125], [0.25, 0.375], [0.5, 0.625]]))
    z = read_untrusted_depth(path, width=2, height=3, max_bytes=1 << 20, file_format="pfm")
    assert z.dtype == np.float32 and z.shape == (3, 2)
    assert z.tolist() == [[0.5, 0.625], [0.25, 0.375], [0.0, 0.125]]


@pytest.mark.parametrize(("data", "size", "message"), [
    (_pf(2, 1, [[0.0] * 6], b"PF"), (2, 1), "has 3 channels, expected a one-channel depth"),
    (_pf(2, 1, [[0.0, 0.0]]), (3, 1), "wrong size: expected 3×1"),
    (_pf(2, 2, [[0.0, 0.0]]), (2, 2), "truncated"),
])
def test_a_bad_depth_pfm_is_refused(tmp_path: Path, data: bytes, size: tuple[int, int],
                                    message: str) -> None:
    path = tmp_path / "depth.pfm"
    path.write_bytes(data)
    with pytest.raises(ImageError, match=message):
        read_untrusted_depth(path, width=size[0], height=size[1], max_bytes=1 << 20,
                             file_format="pfm")


def test_the_z_channel_of_an_exr_is_read(tmp_path: Path) -> None:
    exr = pytest.importorskip("OpenEXR")
    rgba = np.zeros((3, 2, 4), np.float32)
    z = np.array([[0.0, 0.125], [0.25, 0.375], [0.5, 1.0]], np.float32)
    path = tmp_path / "output.exr"
    with exr.File({"type": exr.scanlineimage}, {"RGBA": rgba, "Z": z}) as f:
        f.write(str(path))
    got = read_untrusted_depth(path, width=2, height=3, max_bytes=1 << 20, file_format="exr-z")
    assert np.array_equal(got, z)
    with exr.File({"type": exr.scanlineimage}, {"RGBA": rgba}) as f:
        f.write(str(path))
    with pytest.raises(ImageError, match="expected a Z \\(depth\\) channel, found A, B, G, R"):
        read_untrusted_depth(path, width=2, height=3, max_bytes=1 << 20, file_format="exr-z")
