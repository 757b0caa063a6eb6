"""The external target with real programs (tests/external_programs/behave.py): one that
follows the protocol, and one per way of misbehaving — hang, crash, segfault, wrong size,
garbage, nothing, NaN, negative values, unbounded allocation, the network, writing outside
its directory, reading a hidden file, leftover children. Each gets its verdict in one run,
and the run goes on.

Every case here draws only outside the view volume, so the right image is the clear colour:
``behave.py clear`` is correct by construction (it writes the job's clear colour, encoded as
the job says), independently of the reference that judges it.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import socket
import sys
import tempfile
import threading
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from casebuild import make_case
from conftest import SYSTEM_PYTHON

from renderconf import adapters
from renderconf.model.case import Case, CaseError
from renderconf.model.library import load_library
from renderconf.model.precision import Precision
from renderconf.model.scene import resolve, scene_to_job
from renderconf.running import runner
from renderconf.running.renderers import load_config, parse_renderer
from renderconf.running.results import Run
from renderconf.running.sandbox import isolation

#: the module's tests on one xdist worker: its module-scoped ``misbehaving_run`` (a run of
#: its own) is made once, not once per worker that draws one of them
pytestmark = pytest.mark.xdist_group("external")

PROGRAM = Path(__file__).resolve().parent / "external_programs" / "behave.py"
SCHEMA = resources.files("renderconf") / "schema" / "job-1.json"
CLEAR = (0.25, 0.5, 0.75, 1.0)


def command(mode: str, *args: str) -> str:
    return shlex.join([SYSTEM_PYTHON, str(PROGRAM), mode, "{job}", *args])


def outside_case(fmt: str = "float32", encoding: str = "linear", case_id: str = "x") -> Case:
    """A triangle wholly right of the view volume (x > w): only the clear colour shows."""
    case = make_case({"positions": [[2.0, -0.5, 0, 1], [3.0, -0.5, 0, 1], [2.5, 0.5, 0, 1]],
                      "colors": [[1, 0, 0]] * 3}, width=12, height=8,
                     output={"format": fmt, "encoding": encoding, "clear_color": list(CLEAR)},
                     checks=("coverage", "color"))
    return case.model_copy(update={"case": case.case.model_copy(
        update={"id": f"test.external.{case_id}"})})


@pytest.fixture(scope="module")
def listener() -> Iterator[tuple[str, list[bool]]]:
    """A TCP server on this machine's loopback; records whether anyone connected."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    hits: list[bool] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            hits.append(True)
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"127.0.0.1:{server.getsockname()[1]}", hits
    stop.set()
    thread.join(2)
    server.close()


@pytest.fixture(scope="module")
def outside_dir() -> Iterator[Path]:
    """A folder outside /tmp (the sandbox's /tmp is private), holding a 'hidden' file; all
    readable by others, so that only the sandbox keeps a program from them."""
    with tempfile.TemporaryDirectory(dir="/var/tmp", prefix="renderconf-test-") as d:
        Path(d).chmod(0o755)
        hidden = Path(d) / "hidden"
        hidden.mkdir(mode=0o755)
        (hidden / "secret_case.toml").write_text("id = 'secret'\n")
        yield Path(d)


MODES = ["clear", "hang", "crash", "segfault", "wrong-size", "garbage", "nothing", "nan",
         "negative", "hog", "spin", "bigfile", "not-supported", "network", "escape", "peek",
         "env", "straggler"]
#: Limits that slowness alone cannot reach (a loaded machine must give the same verdicts):
#: a minute of wall time for all, but those that test a limit of their own — the hang its
#: 2 s (it sleeps for ever), the spin its CPU second (with all the wall time it needs).
WALL_S = 60.0
LIMITS = {"hang": {"wall_s": 2.0}, "spin": {"wall_s": 300.0, "cpu_s": 1.0},
          "bigfile": {"output_mb": 1}, "hog": {"wall_s": 300.0}}


@pytest.fixture(scope="module")
def misbehaving_run(tmp_path_factory: pytest.TempPathFactory,
                    listener: tuple[str, list[bool]], outside_dir: Path,
                    ) -> tuple[Run, dict[str, dict[str, Any]]]:
    """One run: every mode as a target of its own on a float and an 8-bit case."""
    out = tmp_path_factory.mktemp("external-run")
    extra = {"network": [listener[0]], "escape": [str(outside_dir / "escaped.txt")],
             "peek": [str(outside_dir / "hidden" / "secret_case.toml")]}
    limits = {"wall_s": WALL_S, "memory_mb": 512}
    options = {f"ext-{m}": {"command": command(m, *extra.get(m, [])),
                            "limits": {**limits, **LIMITS.get(m, {})},
                            "hide": [str(outside_dir / "hidden"), str(out)]}
               for m in MODES}
    os.environ["RENDERCONF_SECRET_TOKEN"] = "do-not-leak"
    try:
        cases = [outside_case("float32", "linear", "float"),
                 outside_case("unorm8", "srgb", "unorm8")]
        the_run = runner.run(cases, runner.RunOptions(
            targets=list(options), out=out, target_options=options, timeout_s=600))
    finally:
        del os.environ["RENDERCONF_SECRET_TOKEN"]
    results: dict[str, dict[str, Any]] = {}
    for r in the_run.results:
        results.setdefault(r.target.removeprefix("ext-"), {})[r.case_id.rsplit(".", 1)[1]] = r
    return the_run, results


def test_every_target_has_a_result_for_every_case(misbehaving_run: tuple) -> None:
    the_run, results = misbehaving_run
    assert sorted(results) == sorted(MODES)
    assert all(sorted(v) == ["float", "unorm8"] for v in results.values())
    assert len(the_run.results) == 2 * len(MODES)


def test_a_correct_program_passes_float_pfm_and_8bit_png(misbehaving_run: tuple) -> None:
    for kind, r in misbehaving_run[1]["clear"].items():
        assert r.verdict == "pass", (kind, r.reason, r.log)


@pytest.mark.parametrize(("mode", "starts"), [
    ("hang", "timeout: the program ran past its wall-time limit of 2 s"),
    ("crash", "crash: the program exited with status 3"),
    ("segfault", "crash: the program was killed by SIGSEGV"),
    ("spin", "crash: the program was killed by SIGXCPU: its CPU-time limit"),
    # one file past the limit: RLIMIT_FSIZE, or the job's tmpfs full (its files in all)
    ("bigfile", re.compile(r"crash: the program exited with status 1 \((a file|its files) "
                           r"past its output-size limit of 1 MiB")),
    ("wrong-size", "wrong size: expected 12×8 (width×height), got 13×8"),
    ("garbage", "bad output: "),
    ("nothing", "no output: the program exited 0 without writing output."),
    ("straggler", "no output: "),
    ("nan", "colour has 288 NaN values"),
    ("negative", "bad output: negative colour values"),
])
def test_each_misbehaviour_is_an_error_naming_it(misbehaving_run: tuple, mode: str,
                                                 starts: str | re.Pattern[str]) -> None:
    # NaN and negative values exist in float output only (PNG holds 0..255)
    kinds = ["float"] if mode in ("nan", "negative") else ["float", "unorm8"]
    for kind in kinds:
        r = misbehaving_run[1][mode][kind]
        assert r.verdict == "error", (mode, kind, r.verdict, r.reason)
        assert (starts.match(r.reason) if isinstance(starts, re.Pattern)
                else r.reason.startswith(starts)), (mode, kind, r.reason)


def test_nan_is_named_as_nan(misbehaving_run: tuple) -> None:
    r = misbehaving_run[1]["nan"]["float"]
    assert "NaN" in r.reason


def test_a_crash_keeps_the_stderr_tail(misbehaving_run: tuple) -> None:
    for r in misbehaving_run[1]["crash"].values():
        assert "edge function overflow" in r.log
    assert "dereference NULL" in misbehaving_run[1]["segfault"]["float"].log


def test_unbounded_allocation_is_stopped_by_the_memory_limit(misbehaving_run: tuple) -> None:
    """The cgroup's OOM killer (SIGKILL) where the process tree is limited, else the
    address-space limit (Python's MemoryError)."""
    for r in misbehaving_run[1]["hog"].values():
        assert r.verdict == "error"
        assert r.reason.startswith("crash: "), r.reason
        if isolation().tree == "rlimit":
            assert "out of memory: its limit is 512 MiB)" in r.reason, r.reason
            assert "MemoryError" in r.log
        else:
            assert r.reason == ("crash: the program was killed by SIGKILL: out of memory, or "
                                "past a limit (out of memory: its limit is 512 MiB for all its "
                                "processes together)"), r.reason


def test_exit_77_is_not_supported_with_the_programs_reason(misbehaving_run: tuple) -> None:
    for r in misbehaving_run[1]["not-supported"].values():
        assert r.verdict == "not-supported"
        assert r.reason == "this renderer has no spotlights"


def test_the_environment_is_scrubbed(misbehaving_run: tuple) -> None:
    for r in misbehaving_run[1]["env"].values():
        assert r.verdict == "pass", (r.reason, r.log)


needs_netns = pytest.mark.skipif(isolation().kind == "none",
                                 reason="no network namespace here: " + isolation().description)
needs_bwrap = pytest.mark.skipif(isolation().kind != "bwrap",
                                 reason="file-system isolation needs bubblewrap: "
                                        + isolation().description)


@needs_netns
def test_the_network_cannot_be_reached(misbehaving_run: tuple,
                                       listener: tuple[str, list[bool]]) -> None:
    for r in misbehaving_run[1]["network"].values():
        assert r.verdict == "pass", (r.reason, r.log)
    assert listener[1] == [], "a sandboxed program connected to this machine's loopback"


@needs_bwrap
def test_writing_outside_its_directory_fails(misbehaving_run: tuple, outside_dir: Path
                                             ) -> None:
    for r in misbehaving_run[1]["escape"].values():
        assert r.verdict == "pass", (r.reason, r.log)
    assert not (outside_dir / "escaped.txt").exists()


@needs_bwrap
def test_hidden_paths_cannot_be_read(misbehaving_run: tuple) -> None:
    for r in misbehaving_run[1]["peek"].values():
        assert r.verdict == "pass", (r.reason, r.log)


@pytest.fixture
def installed_in_tmp() -> Iterator[Path]:
    """A renderer installed under /tmp, where the sandbox's private /tmp would hide it:
    ``env/bin/python`` a link to the Python behind this one (as a venv's links to the
    system's), ``env/bin/python-chain`` a link to ``other/bin/python``, itself a link to
    it (a venv made from a venv), ``env/bin/render`` a script
    that runs ``env/lib/behave.py`` through it, and a copy of behave.py in ``scripts/``."""
    root = Path(tempfile.mkdtemp(prefix="renderconf-installed-", dir="/tmp"))
    root.chmod(0o755)
    try:
        (root / "env" / "bin").mkdir(parents=True)
        (root / "env" / "lib").mkdir()
        (root / "scripts").mkdir()
        (root / "other" / "bin").mkdir(parents=True)
        for link in (root / "env" / "bin" / "python", root / "other" / "bin" / "python"):
            link.symlink_to(os.path.realpath(SYSTEM_PYTHON))
        (root / "env" / "bin" / "python-chain").symlink_to(root / "other" / "bin" / "python")
        shutil.copy(PROGRAM, root / "env" / "lib" / "behave.py")
        shutil.copy(PROGRAM, root / "scripts" / "behave.py")
        render = root / "env" / "bin" / "render"
        render.write_text('#!/bin/sh\nhere="$(dirname "$0")"\n'
                          'exec "$here/python" "$here/../lib/behave.py" clear "$1"\n')
        render.chmod(0o755)
        yield root
    finally:
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.parametrize("how", ["prefix", "arguments"])
def test_a_renderer_installed_under_tmp_sees_its_own_files(installed_in_tmp: Path,
                                                           how: str) -> None:
    """Its files are kept visible, read-only: the prefix of a program in ``PREFIX/bin``;
    the program as named and each link it goes through; files named in its arguments."""
    env = installed_in_tmp / "env"
    cmd = (f"{env / 'bin' / 'render'} {{job}}" if how == "prefix" else
           f"{env / 'bin' / 'python-chain'} {installed_in_tmp / 'scripts' / 'behave.py'} "
           "clear {job}")
    adapter = adapters.create("installed", {"command": cmd, "base_dir": Path("/")})
    frame = adapter.render(outside_case())
    assert np.allclose(frame.color[0, 0], CLEAR)


def test_the_peek_program_does_see_the_file_without_the_hide_list(
        tmp_path: Path, outside_dir: Path) -> None:
    """The peek test above is not vacuous: unhidden, the same program finds the file."""
    secret = outside_dir / "hidden" / "secret_case.toml"
    adapter = adapters.create("peek", {"command": command("peek", str(secret))})
    with pytest.raises(adapters.RenderError, match="crash: the program exited with status 6"):
        adapter.render(outside_case())


def test_the_isolation_in_use_is_reported(misbehaving_run: tuple) -> None:
    info = misbehaving_run[1]["clear"]["float"].target_info
    assert info["isolation"].startswith(isolation().kind)
    assert f"wall {WALL_S:g} s" in info["limits"] and "memory 512 MiB" in info["limits"]


# --- the job and its schema ------------------------------------------------------------


def test_every_library_case_gives_a_job_valid_against_the_shipped_schema() -> None:
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for case in load_library():
        job = json.loads(json.dumps(scene_to_job(resolve(case))))
        errors = [f"{e.json_path}: {e.message}" for e in validator.iter_errors(job)]
        assert not errors, (case.id, errors[:3])


@pytest.mark.parametrize("damage", [
    lambda j: j.pop("draws"),
    lambda j: j["output"].update(file_format="bmp"),
    lambda j: j["draws"][0]["positions"][0].pop(),
    lambda j: j["camera"].update(projection=[[1, 0, 0, 0]] * 3),
    lambda j: j.update(version=2),
    lambda j: j["lights"].append({"type": "area"}),
])
def test_the_schema_refuses_damaged_jobs(damage: Any) -> None:
    case = next(c for c in load_library() if c.light)
    job = json.loads(json.dumps(scene_to_job(resolve(case))))
    damage(job)
    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA.read_text()))
    assert list(validator.iter_errors(job))


def test_the_job_holds_the_matrices_that_map_vertices_to_the_window() -> None:
    """clip = P·V·M·x from the job alone lands where the case's camera says: the eye's
    target point projects to the centre of the view volume."""
    case = next(c for c in load_library() if c.camera.type == "perspective")
    job = scene_to_job(resolve(case))
    p, v = np.array(job["camera"]["projection"]), np.array(job["camera"]["view"])
    target = np.array([*job["camera"]["parameters"]["target"], 1.0])
    clip = p @ v @ target
    assert abs(clip[0] / clip[3]) < 1e-12 and abs(clip[1] / clip[3]) < 1e-12
    assert job["output"]["path"] == "output.pfm" and job["version"] == 1


# --- renderer descriptions -------------------------------------------------------------


def test_a_config_file_names_renderers_with_claims_and_limits(tmp_path: Path) -> None:
    (tmp_path / "r.toml").write_text(f"""
[renderers.mine]
command = {json.dumps(command("clear"))}
[renderers.mine.capabilities]
features = ["float-output", "clip-space-input", "unlit"]
subpixel_bits = 4
[renderers.mine.limits]
wall_s = 3
""")
    options = load_config(tmp_path / "r.toml")["mine"]
    adapter = adapters.create("mine", options)
    caps = adapter.capabilities
    assert caps.features == {"float-output", "clip-space-input", "unlit"}
    assert caps.precision.subpixel_bits == 4 and adapter.limits.wall_s == 3
    assert caps.why_not(outside_case("unorm8", "srgb")) == (
        "needs srgb-encoding (the renderer does not claim it), unorm8-output (the renderer "
        "does not claim it)")
    assert adapter.render(outside_case()).color.shape == (8, 12, 4)


@pytest.mark.parametrize(("text", "key", "expected"), [
    ("[renderers.a]\ncomand = 'x'\n", "renderers.a.comand", "unknown key"),
    ("[renderers.a]\n", "renderers.a.command", "required key is missing"),
    ("[renderers.a]\ncommand = 'x'\n[renderers.a.capabilities]\nfeatures = ['warp-drive']\n",
     "renderers.a.capabilities.features", "unknown feature(s) 'warp-drive'"),
    ("[renderers.a]\ncommand = 'x'\n[renderers.a.capabilities]\ntie_rule = 'up'\n",
     "renderers.a.capabilities.tie_rule", "expected one of left-bottom"),
    ("[renderers.a]\ncommand = 'x'\n[renderers.a.limits]\nwall_s = -1\n",
     "renderers.a.limits.wall_s", "greater than 0"),
    ("[renderers.'a b']\ncommand = 'x'\n", "renderers.a b", "expected a name"),
    # a union's branches are one problem at the key the file has, not pydantic's tags
    ("[renderers.a]\ncommand = 'x'\n[renderers.a.capabilities]\nsubpixel_bits = 'x'\n",
     "renderers.a.capabilities.subpixel_bits", "a valid integer"),
    ("[renderer.a]\ncommand = 'x'\n", "renderer", "unknown key"),
])
def test_a_bad_config_names_file_key_and_what_was_expected(tmp_path: Path, text: str,
                                                            key: str, expected: str) -> None:
    (tmp_path / "r.toml").write_text(text)
    with pytest.raises(CaseError) as err:
        load_config(tmp_path / "r.toml")
    problems = dict(err.value.problems)
    assert key in problems, problems
    assert expected in problems[key]
    assert err.value.file == str(tmp_path / "r.toml")


def test_relative_commands_resolve_against_the_base_dir(renderer_dir: Path) -> None:
    (renderer_dir / "prog.py").write_text(PROGRAM.read_text())
    options = parse_renderer({"command": f"{SYSTEM_PYTHON} prog.py clear {{job}}"},
                             base_dir=renderer_dir)
    adapter = adapters.create("rel", options)
    assert adapter.available()[0]
    frame = adapter.render(outside_case())
    assert np.allclose(frame.color[0, 0], CLEAR)


def test_a_missing_program_is_unavailable_with_the_reason(tmp_path: Path) -> None:
    adapter = adapters.create("external:./no-such-renderer {job}", {"base_dir": tmp_path})
    ok, why = adapter.available()
    assert not ok and "no-such-renderer" in why


# --- the command line ------------------------------------------------------------------

OUTSIDE_TOML = """
[case]
id = "test.external.cli"
title = "A triangle wholly outside the view volume"
stage = "culling"
why = "Only the clear colour shows."
checks = ["coverage", "color"]

[output]
width = 12
height = 8
clear_color = [0.25, 0.5, 0.75, 1.0]

[camera]
type = "clip"

[[mesh]]
positions = [[2.0, -0.5, 0, 1], [3.0, -0.5, 0, 1], [2.5, 0.5, 0, 1]]
colors = [[1, 0, 0], [1, 0, 0], [1, 0, 0]]
"""


def cli(*args: str, cwd: Path) -> Any:
    import subprocess

    return subprocess.run([sys.executable, "-m", "renderconf", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, check=False)


def test_run_with_an_external_command_and_a_named_renderer(tmp_path: Path) -> None:
    (tmp_path / "case.toml").write_text(OUTSIDE_TOML)
    (tmp_path / "renderconf.toml").write_text(
        f"[renderers.crashy]\ncommand = {json.dumps(command('crash'))}\n")
    done = cli("run", "case.toml", "--targets", f"external:{command('clear')},crashy",
               "-o", "out", cwd=tmp_path)
    assert done.returncode == 1, done.stderr  # crashy errors
    assert "Traceback" not in done.stderr
    results = {r["target"]: r for r in json.loads(
        (tmp_path / "out" / "results.json").read_text())["results"]}
    assert results[f"external:{command('clear')}"]["verdict"] == "pass"
    assert results["crashy"]["verdict"] == "error"
    assert results["crashy"]["reason"] == "crash: the program exited with status 3"


def test_a_bad_renderer_file_exits_2_naming_file_and_key(tmp_path: Path) -> None:
    (tmp_path / "case.toml").write_text(OUTSIDE_TOML)
    (tmp_path / "r.toml").write_text("[renderers.x]\ncommand = 'a'\nlimit = {}\n")
    done = cli("run", "case.toml", "--config", "r.toml", "-o", "out", cwd=tmp_path)
    assert done.returncode == 2
    assert "r.toml: renderers.x.limit: unknown key" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_renderer_may_not_take_a_built_in_name(tmp_path: Path) -> None:
    (tmp_path / "case.toml").write_text(OUTSIDE_TOML)
    (tmp_path / "r.toml").write_text("[renderers.moderngl]\ncommand = 'a'\n")
    done = cli("render", "case.toml", "--config", "r.toml", "-o", "x.npy", cwd=tmp_path)
    assert done.returncode == 2
    assert "renderers.moderngl: the name of a built-in target" in done.stderr


def test_a_pfm_renderer_does_not_claim_alpha_by_default_and_may_not_claim_it() -> None:
    bare = adapters.create(f"external:{command('clear')}")
    assert "alpha-output" not in bare.capabilities.features
    assert "stencil" in bare.capabilities.features  # everything else is claimed
    exr = adapters.create("e", {"command": command("clear"), "float_format": "exr"})
    assert "alpha-output" in exr.capabilities.features
    with pytest.raises(CaseError, match="alpha-output needs float_format = 'exr'"):
        parse_renderer({"command": "x", "capabilities": {"features": ["alpha-output"]}})


def test_a_renderer_file_may_claim_no_tie_rule_and_no_snapping() -> None:
    """``tie_rule = "unknown"`` and ``subpixel_bits = "float"`` are the precision of a
    rasterizer that declares neither (docs/external.md)."""
    caps = {"subpixel_bits": "float", "tie_rule": "unknown"}
    target = adapters.create("u", {"command": command("clear"), "capabilities": caps})
    assert target.capabilities.precision == Precision(None, None)
    snapped = adapters.create("s", {"command": command("clear"),
                                    "capabilities": {"subpixel_bits": 4}})
    assert snapped.capabilities.precision == Precision(4, "left-bottom")


def test_a_worker_killed_at_the_runners_timeout_leaves_no_temporary_files(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The program may run 600 s, the runner waits 3: it kills the worker, whose scratch
    folder goes with it, and whose box (its job folder, mounted or not, and its cgroup)
    is swept away as soon as the worker is gone."""
    from renderconf.running import sandbox
    scratch_parent = tmp_path / "tmp"
    scratch_parent.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch_parent))
    monkeypatch.setattr(tempfile, "tempdir", None)
    before = set(sandbox.box_base().glob(f"{sandbox.BOX_PREFIX}*"))
    options = {"slow": {"command": command("hang"), "limits": {"wall_s": 600}}}
    the_run = runner.run([outside_case()], runner.RunOptions(
        targets=["slow"], out=tmp_path / "out", target_options=options, timeout_s=3))
    (result,) = the_run.results
    assert result.verdict == "error" and result.reason.startswith("timeout: no frame after 3")
    assert list(scratch_parent.iterdir()) == []
    # boxes of processes no longer alive: none left, as folders or as mounts (other tests
    # running beside this one may hold boxes of their own)
    def dead(name: str) -> bool:
        return not Path(f"/proc/{name.split('-')[2]}").exists()

    left = set(sandbox.box_base().glob(f"{sandbox.BOX_PREFIX}*")) - before
    assert [p for p in left if dead(p.name)] == []
    mounts = re.findall(rf"{sandbox.box_base()}/({re.escape(sandbox.BOX_PREFIX)}\d+-\S+)",
                        Path("/proc/self/mountinfo").read_text())
    assert [m for m in mounts if dead(m)] == []


# --- the weaker isolation levels, where bubblewrap (or unshare) cannot run ---------------

@pytest.fixture
def without(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """Pretend some programs are not installed; the isolation is probed afresh."""
    import shutil

    from renderconf.running import sandbox
    real = shutil.which

    def hide(*names: str) -> Any:
        monkeypatch.setattr(sandbox.shutil, "which",
                            lambda n, *a, **k: None if n in names else real(n, *a, **k))
        sandbox.isolation.cache_clear()
        return sandbox.isolation()

    yield hide
    sandbox.isolation.cache_clear()


def reachable_command(folder: Path, mode: str, *args: str) -> str:
    """``command``, with behave.py copied into ``folder``: without bubblewrap nothing binds
    a program into the box, and its user reaches only what others may (the checkout may
    lie in a private folder)."""
    shutil.copy(PROGRAM, folder / "behave.py")
    return shlex.join([SYSTEM_PYTHON, str(folder / "behave.py"), mode, "{job}", *args])


def test_without_bubblewrap_unshare_still_cuts_the_network(
        without: Any, listener: tuple[str, list[bool]], renderer_dir: Path) -> None:
    iso = without("bwrap")
    if iso.kind != "unshare":
        pytest.skip(f"unshare --net does not work here: {iso.description}")
    assert iso.description.startswith("weaker")
    adapter = adapters.create("n", {"command": reachable_command(renderer_dir, "network",
                                                                 listener[0])})
    frame = adapter.render(outside_case())  # it writes its image only when it cannot connect
    assert np.allclose(frame.color[0, 0], CLEAR)
    assert listener[1] == []
    assert adapter.info()["isolation"].startswith("unshare (weaker")


def test_without_either_the_program_still_runs_with_its_limits(without: Any,
                                                               renderer_dir: Path) -> None:
    iso = without("bwrap", "unshare")
    assert iso.kind == "none" and "network is reachable" in iso.description
    adapter = adapters.create("c", {"command": reachable_command(renderer_dir, "clear")})
    assert np.allclose(adapter.render(outside_case()).color[0, 0], CLEAR)
    hog = adapters.create("h", {"command": reachable_command(renderer_dir, "hog"),
                                "limits": {"memory_mb": 256, "wall_s": 300}})
    with pytest.raises(adapters.RenderError, match="out of memory: its limit is 256 MiB"):
        hog.render(outside_case())


def test_docs_list_every_feature_a_renderer_can_claim() -> None:
    from renderconf.model.features import FEATURES

    docs = (Path(__file__).resolve().parents[1] / "docs" / "external.md").read_text()
    table = docs.split("They are:\n\n", 1)[1].split("\n\n", 1)[0]
    listed = set(re.findall(r"^\| `([a-z0-9-]+)` \|", table, re.MULTILINE))
    assert listed == set(FEATURES)
