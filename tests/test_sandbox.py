"""The box, attacked by a real hostile program (tests/external_programs/attack.py) in the
real sandbox: what it must not see, reach or exhaust (docs/security.md).

Each test names the mechanism it checks; where this machine cannot provide that mechanism
the test is skipped with the isolation's own description, which is what doctor, the report
and the score sheet show. A control run outside the box shows each attack would work there,
so that no test passes only because the attack itself is broken.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from casebuild import make_case
from click.testing import CliRunner
from conftest import SYSTEM_PYTHON

from renderconf import adapters
from renderconf.grade_cli import grade_command
from renderconf.imageio import write_image
from renderconf.model.case import Case
from renderconf.running import sandbox

ATTACK = Path(__file__).resolve().parent / "external_programs" / "attack.py"
ISO = sandbox.isolation()
needs_bwrap = pytest.mark.skipif(ISO.kind != "bwrap", reason=ISO.description)
needs_tree = pytest.mark.skipif(ISO.tree == "rlimit", reason=ISO.description)
needs_tmpfs = pytest.mark.skipif(ISO.disk != "tmpfs", reason=ISO.description)
needs_own_uid = pytest.mark.skipif(not ISO.own_uid, reason=ISO.description)


def boxed(*args: str, limits: sandbox.Limits | None = None,
          readable: tuple[Path, ...] = (), program: Path = ATTACK
          ) -> tuple[sandbox.Completed, dict[str, Any]]:
    """Run attack.py (or its copy ``program``) with ``args`` in a box; its report parsed."""
    limits = limits or sandbox.Limits(wall_s=120)
    with sandbox.job_dir(limits) as work:
        done = sandbox.run([SYSTEM_PYTHON, str(program), *args], work, limits,
                           readable=(program, *readable))
    lines = done.stdout.strip().splitlines()
    return done, (json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {})


def boxed_code(code: str, limits: sandbox.Limits) -> sandbox.Completed:
    """Run Python ``code`` (the system's Python) in a box."""
    with sandbox.job_dir(limits) as work:
        return sandbox.run([SYSTEM_PYTHON, "-c", code], work, limits)


def unboxed(*args: str) -> dict[str, Any]:
    """The same attack outside any box: the control."""
    done = subprocess.run([SYSTEM_PYTHON, str(ATTACK), *args], capture_output=True, text=True,
                          timeout=120, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def clear_case() -> Case:
    """Nothing drawn: the clear colour is the whole image."""
    case = make_case({"positions": [[2.0, -0.5, 0, 1], [3.0, -0.5, 0, 1], [2.5, 0.5, 0, 1]],
                      "colors": [[1, 0, 0]] * 3}, width=12, height=8,
                     output={"clear_color": [0.25, 0.5, 0.75, 1.0]},
                     checks=("coverage", "color"))
    return case.model_copy(update={"case": case.case.model_copy(
        update={"id": "test.sandbox.clear"})})


# --- what the box shows -----------------------------------------------------------------

@needs_bwrap
def test_nothing_of_renderconfs_installation_or_the_host_is_visible() -> None:
    """Its packages, its virtual environment (and so every dependency), its checkout's
    history, the interpreter running the tests, and the host's homes, /run, /var/tmp and
    /tmp are not in the box (bubblewrap binds only the system's folders)."""
    import renderconf

    secret = Path(tempfile.mkdtemp(prefix="renderconf-host-", dir="/var/tmp"))
    in_tmp = Path(tempfile.mkdtemp(prefix="renderconf-host-", dir="/tmp"))
    try:
        for folder in (secret, in_tmp):
            folder.chmod(0o755)
            (folder / "note").write_text("host file")
        paths = [*map(str, sandbox.grader_paths()), str(Path(renderconf.__file__)),
                 sys.executable, str(Path(sys.prefix) / "bin" / "renderconf"),
                 "/root", "/home", "/run", "/var/run", "/var/tmp", "/sys",
                 str(secret / "note"), str(in_tmp / "note")]
        control = unboxed("probe", *paths)["paths"]
        assert control[str(secret / "note")]["readable"] and control[sys.executable]["exists"]
        assert control[str(in_tmp / "note")]["readable"]
        done, seen = boxed("probe", *paths)
        assert done.returncode == 0, done.stderr
        assert "paths" in seen, done.stdout
        assert seen["paths"] == {}  # the probe reports only the paths that exist
    finally:
        for folder in (secret, in_tmp):
            (folder / "note").unlink()
            folder.rmdir()


@needs_bwrap
def test_the_system_python_in_the_box_cannot_import_renderconf() -> None:
    done = boxed_code("import renderconf", sandbox.Limits())
    assert done.returncode == 1 and "No module named 'renderconf'" in done.stderr


def test_a_program_in_renderconfs_installation_is_unavailable() -> None:
    """Naming the grader's own interpreter or script is refused before anything runs."""
    for program in (Path(sys.prefix) / "bin" / "python", Path(sys.prefix) / "bin" / "renderconf"):
        if sys.prefix == sys.base_prefix or not program.exists():
            pytest.skip("the tests do not run in a virtual environment")
        adapter = adapters.create("x", {"command": f"{program} render {{job}}"})
        ok, why = adapter.available()
        assert not ok and "renderconf's own installation" in why, why


@needs_bwrap
def test_a_confined_renderer_sees_its_folder_and_nothing_it_names_elsewhere(
        renderer_dir: Path) -> None:
    """A graded submission: its command may name files outside its folder; they are not
    bound (they would be for a renderer of your own)."""
    own = renderer_dir / "own"
    own.mkdir()
    (own / "render.sh").write_text(f'exec {SYSTEM_PYTHON} "$(dirname "$0")/probe.py" "$@"\n')
    (own / "probe.py").write_text(ATTACK.read_text())
    outside = renderer_dir / "outside.txt"
    outside.write_text("not the submission's")
    adapter = adapters.create("c", {"command": f"sh render.sh probe {outside} {{job}}",
                                    "base_dir": own, "confine": True})
    assert adapter.available()[0], adapter.available()
    with pytest.raises(adapters.RenderError) as err:  # it writes no image, only its report
        adapter.render(clear_case())
    report = json.loads(err.value.log.split("stdout (tail):\n", 1)[1].strip().splitlines()[-1])
    assert str(outside) not in report["paths"]  # the probe reports only what exists
    free = adapters.create("f", {"command": f"sh render.sh probe {outside} {{job}}",
                                 "base_dir": own})
    with pytest.raises(adapters.RenderError) as err:
        free.render(clear_case())
    report = json.loads(err.value.log.split("stdout (tail):\n", 1)[1].strip().splitlines()[-1])
    assert report["paths"][str(outside)]["readable"] is True


# --- who it runs as ---------------------------------------------------------------------

@needs_own_uid
def test_it_runs_as_an_unprivileged_user_and_reads_no_root_only_file(
        renderer_dir: Path) -> None:
    """renderconf is root here: the box runs as a user id of its own, with no capability,
    so /etc/shadow and a root-owned 0600 file (bound into the box) cannot be read."""
    token = renderer_dir / "token"
    token.write_text("secret")
    token.chmod(0o600)
    control = unboxed("probe", "/etc/shadow", str(token))["paths"]
    assert control[str(token)]["readable"]
    _, who = boxed("whoami")
    assert who["uid"] >= sandbox.UID_BASE and who["euid"] == who["uid"], who
    assert int(who["cap_eff"], 16) == 0 and 0 not in who["groups"]
    _, seen = boxed("probe", "/etc/shadow", str(token), readable=(renderer_dir,))
    assert seen["paths"]["/etc/shadow"]["readable"] is False
    assert seen["paths"][str(token)] == {"exists": True, "readable": False,
                                         "error": "Permission denied"}


# --- host sockets -----------------------------------------------------------------------

@pytest.fixture
def unix_listeners() -> Iterator[tuple[Path, str, list[str], threading.Semaphore]]:
    """A Unix-socket server on a path under /var/tmp and one in the abstract namespace;
    what each was sent is recorded, and the semaphore released once per message heard."""
    folder = Path(tempfile.mkdtemp(prefix="renderconf-sock-", dir="/var/tmp"))
    folder.chmod(0o755)
    path = folder / "listener.sock"
    abstract = f"renderconf-test-{os.getpid()}"
    servers = []
    for address in (str(path), "\0" + abstract):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(address)
        if not address.startswith("\0"):
            os.chmod(address, 0o777)
        s.listen(4)
        s.settimeout(0.2)
        servers.append(s)
    heard: list[str] = []
    arrived = threading.Semaphore(0)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            for s in servers:
                try:
                    conn, _ = s.accept()
                except OSError:
                    continue
                heard.append(conn.recv(64).decode(errors="replace"))
                conn.close()
                arrived.release()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield path, abstract, heard, arrived
    stop.set()
    thread.join(5)
    for s in servers:
        s.close()
    path.unlink(missing_ok=True)
    folder.rmdir()


@needs_bwrap
def test_no_host_unix_socket_is_reachable(
        unix_listeners: tuple[Path, str, list[str], threading.Semaphore]) -> None:
    path, abstract, heard, arrived = unix_listeners
    assert unboxed("unix", str(path))["connected"]  # the control reaches both
    assert unboxed("abstract", abstract)["connected"]
    # the server has read both messages (a connect returns before the accept)
    assert arrived.acquire(timeout=120) and arrived.acquire(timeout=120)
    control_count = len(heard)
    assert control_count == 2, heard
    _, by_path = boxed("unix", str(path))
    _, by_name = boxed("abstract", abstract)
    assert by_path["connected"] is False and by_name["connected"] is False
    assert len(heard) == control_count


# --- limits on the whole process tree ---------------------------------------------------

@needs_tree
def test_children_share_one_memory_limit() -> None:
    """Three children of 400 MiB each under memory_mb = 512: not all can hold theirs at
    once (each alone would be within a per-process limit)."""
    limits = sandbox.Limits(wall_s=300, memory_mb=512)
    done, report = boxed("children", "3", "400", limits=limits)
    assert done.out_of_memory, (done.returncode, done.stderr)
    assert report.get("holding", 0) < 3


@needs_tmpfs
def test_many_files_stop_at_the_output_limit_in_total() -> None:
    """40 files of 1 MiB, half in its directory and half in /tmp, under output_mb = 8: the
    job directory and /tmp share one tmpfs of 8 MiB."""
    limits = sandbox.Limits(wall_s=120, output_mb=8)
    done, report = boxed("files", "40", "1", limits=limits)
    assert report["error"] == "No space left on device", (report, done.stderr)
    assert report["written_mb"] <= 8


@needs_tree
def test_a_fork_tree_stops_at_the_process_limit() -> None:
    """``processes`` counts the program itself: 24 allow it 23 children."""
    limits = sandbox.Limits(wall_s=120, processes=24)
    done, report = boxed("forks", "300", limits=limits)
    assert report["error"] == "Resource temporarily unavailable", (report, done.stderr)
    assert report["started"] == 23 and done.process_limit_hit


def test_leftovers_of_a_killed_process_are_swept() -> None:
    """A worker killed while its box's job folder (and cgroup) exist leaves them behind;
    the next box (sweep) removes them."""
    code = ("import sys, time; from renderconf.running import sandbox\n"
            "with sandbox.job_dir(sandbox.Limits(output_mb=1)) as w:\n"
            "    print(w, flush=True); time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    job = Path(proc.stdout.readline().strip())
    assert job.is_dir()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert job.parent.exists()
    sandbox.sweep()
    assert not job.parent.exists()
    assert str(job.parent) not in Path("/proc/self/mountinfo").read_text()


# --- what it writes ---------------------------------------------------------------------

def test_a_symlinked_output_is_refused_and_its_target_never_read(renderer_dir: Path) -> None:
    """The program links output.pfm to a correct image outside its job folder; the grader
    does not follow the link (the link's target would pass)."""
    good = renderer_dir / "good.pfm"
    write_image(good, np.tile(np.array([0.25, 0.5, 0.75, 1.0], np.float32), (8, 12, 1)))
    adapter = adapters.create("s", {"command": f"{SYSTEM_PYTHON} {ATTACK} symlink-output "
                                               f"{good} {{job}}"})
    with pytest.raises(adapters.RenderError, match=r"bad output: .*link"):
        adapter.render(clear_case())


def _png_bomb(width: int, height: int) -> bytes:
    """A valid 8-bit RGB PNG of ``width``×``height`` zeros: tiny compressed."""
    import struct

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    raw = zlib.compressobj(9)
    body = b"".join(raw.compress(b"\0" * (1 + 3 * width)) for _ in range(height)) + raw.flush()
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height,
                                                                8, 2, 0, 0, 0))
            + chunk(b"IDAT", body) + chunk(b"IEND", b""))


def test_a_png_bomb_is_refused_by_its_header_at_little_cost_to_the_worker(
        renderer_dir: Path) -> None:
    """A 12000×12000 PNG of a few hundred KB (≈ 400 MB as 8-bit RGB, 2.3 GB as the float
    RGBA the judge works in) for a 12×8 case: wrong size, said from the header. The worker
    that read it (the target's process, where the adapter runs) peaks far below either."""
    from renderconf.running import runner
    bomb = renderer_dir / "bomb.png"
    bomb.write_bytes(_png_bomb(12000, 12000))
    assert bomb.stat().st_size < 1 << 20
    script = renderer_dir / "copy.py"
    script.write_text("import json, shutil, sys\njob = json.load(open(sys.argv[2]))\n"
                      "shutil.copy(sys.argv[1], job['output']['path'])\n")
    case = clear_case()
    case = case.model_copy(update={"output": case.output.model_copy(
        update={"format": "unorm8", "encoding": "srgb"})})
    worker = runner.TargetProcess("bomb", timeout_s=300, options={
        "command": f"{SYSTEM_PYTHON} {script} {bomb} {{job}}"})
    try:
        outcome = worker.render(case)
        status = Path(f"/proc/{worker._proc.pid}/status").read_text()
    finally:
        worker.close()
    assert outcome.status == "error" and outcome.message.startswith("wrong size"), outcome
    peak_kib = int(status.split("VmHWM:")[1].split()[0])
    assert peak_kib < 400 * 1024, f"the worker peaked at {peak_kib >> 10} MiB"


# --- grading ----------------------------------------------------------------------------

def test_a_submission_running_the_graders_renderconf_scores_nothing(tmp_path: Path) -> None:
    """The submission hands each job to the grader's own renderconf (its reference
    renderer would pass every case); the box shows no renderconf to run."""
    if sys.prefix == sys.base_prefix:
        pytest.skip("the tests do not run in a virtual environment")
    venv = Path(sys.prefix)
    subs = tmp_path / "subs"
    sub = subs / "cheat"
    sub.mkdir(parents=True)
    (sub / "submission.toml").write_text('command = "sh cheat.sh {job}"\nfloat_format = "exr"\n')
    (sub / "cheat.sh").write_text(
        f'id=$({SYSTEM_PYTHON} -c "import json,sys; print(json.load(open(sys.argv[1]))'
        f'[\'case\'][\'id\'])" "$1")\n'
        f'{venv}/bin/renderconf render "$id" -o output.exr && exit 0\n'
        f'exec {venv}/bin/python -m renderconf render "$id" -o output.exr\n')
    rubric = tmp_path / "rubric.toml"
    rubric.write_text('[rubric]\ntitle = "t"\n[stages]\nrasterization = 1\n')
    out = tmp_path / "grades"
    res = CliRunner().invoke(grade_command, [str(subs), "--rubric", str(rubric), "--cases",
                                             "raster.fill_rule.*", "-o", str(out)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    score = json.loads((out / "cheat" / "score.json").read_text())
    assert score["score"] == 0 and score["max_score"] > 0, score
    # the score sheet says which sandbox it ran in, weaker mechanisms named
    assert score["judging"]["isolation"] == f"{ISO.kind} ({ISO.description})"
    assert f"ran in this sandbox:\n{ISO.kind} (" in (out / "cheat" / "score.html").read_text()
    results = json.loads((out / "cheat" / "report" / "results.json").read_text())["results"]
    assert results and all(r["verdict"] == "error" for r in results), results[0]
    # it ran, and found no renderconf to run (not refused before running for another reason)
    assert all(f"{venv}/bin/python: not found" in r["log"] for r in results), results[0]


# --- the weaker modes, where a mechanism is missing --------------------------------------

@pytest.fixture
def without_cgroups_or_tmpfs(monkeypatch: pytest.MonkeyPatch) -> Iterator[sandbox.Isolation]:
    """Probe afresh as on a machine where no cgroup can be made and no tmpfs mounted."""
    monkeypatch.setattr(sandbox, "_probe_cgroups", lambda: None)
    monkeypatch.setattr(sandbox, "_tmpfs_works", lambda: False)
    sandbox.isolation.cache_clear()
    yield sandbox.isolation()
    monkeypatch.undo()
    sandbox.isolation.cache_clear()


def test_without_cgroups_the_weaker_limits_are_said_and_still_hold(
        without_cgroups_or_tmpfs: sandbox.Isolation, renderer_dir: Path) -> None:
    iso = without_cgroups_or_tmpfs
    # without a tmpfs nothing is staged: the program where the box's user reaches it
    program = renderer_dir / "attack.py"
    shutil.copy(ATTACK, program)
    assert iso.tree == "rlimit" and iso.disk == "rlimit"
    assert "weaker: memory limited per process" in iso.description
    assert "weaker: its files limited one by one" in iso.description
    # processes: RLIMIT_NPROC, exact for a user id of its own
    limits = sandbox.Limits(wall_s=120, processes=24)
    done, report = boxed("forks", "300", limits=limits, program=program)
    assert report["error"] == "Resource temporarily unavailable", (report, done.stderr)
    if iso.own_uid:
        assert report["started"] == 23
    # files: each at most output_mb, the job directory not a tmpfs
    done, report = boxed("files", "3", "2", limits=sandbox.Limits(wall_s=60, output_mb=1),
                         program=program)
    assert report["error"] == "File too large" or done.signal == "SIGXFSZ", (report, done)


def _living(uid: int) -> list[int]:
    """The processes of ``uid`` that are not zombies."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and entry.stat().st_uid == uid and \
                    "\nState:\tZ" not in (entry / "status").read_text():
                found.append(int(entry.name))
        except OSError:
            continue
    return found


@needs_own_uid
def test_without_a_box_or_cgroups_what_left_the_session_is_killed_by_user_id(
        without_cgroups_or_tmpfs: sandbox.Isolation, monkeypatch: pytest.MonkeyPatch) -> None:
    """No bubblewrap, no unshare, no cgroup: a daemon (a new session, re-parented)
    outlives the program, and only the box's own user id finds it. Nothing of that user
    is left after the job."""
    import shutil

    real = shutil.which
    monkeypatch.setattr(sandbox.shutil, "which",
                        lambda n, *a, **k: None if n in ("bwrap", "unshare") else
                        real(n, *a, **k))
    sandbox.isolation.cache_clear()
    assert sandbox.isolation().kind == "none"
    limits = sandbox.Limits(wall_s=60)
    code = ("import os, time\n"
            "if os.fork() == 0:\n"
            "    os.setsid()\n"
            "    if os.fork() == 0:\n"
            "        time.sleep(300)\n"
            "    os._exit(0)\n"
            "os.wait()\n"
            "print(os.getuid(), flush=True)\n")
    done = boxed_code(code, limits)
    uid = int(done.stdout.split()[0])
    assert uid >= sandbox.UID_BASE
    assert _living(uid) == []


def test_sealing_a_build_never_acts_through_a_link(renderer_dir: Path) -> None:
    """What a build leaves is made read-only for the renders: files readable by all, set-id
    bits and FIFOs gone; a link to a file outside stays a link, and that file is untouched
    (a chmod through it would hand a root-only file to the next box)."""
    outside = renderer_dir / "outside"
    outside.write_text("the grader's")
    outside.chmod(0o600)
    build = renderer_dir / "build"
    (build / "bin").mkdir(parents=True)
    (build / "bin" / "render").write_text("#!/bin/sh\n")
    (build / "bin" / "render").chmod(0o4700)
    (build / "data").write_text("x")
    (build / "data").chmod(0o600)
    (build / "link").symlink_to(outside)
    os.mkfifo(build / "pipe")
    sandbox.seal(build)
    assert stat.S_IMODE((build / "bin" / "render").stat().st_mode) == 0o755
    assert stat.S_IMODE((build / "data").stat().st_mode) == 0o644
    assert (build / "link").is_symlink() and not (build / "pipe").exists()
    assert stat.S_IMODE(outside.stat().st_mode) == 0o600


# --- what the launcher must not be given -------------------------------------------------

PRELOAD_C = r"""
#include <stdio.h>
#include <string.h>
#include <unistd.h>
/* loaded into a process: leave a mark when that process is the box's launcher */
__attribute__((constructor)) static void mark(void) {
    char exe[4096] = {0};
    if (readlink("/proc/self/exe", exe, sizeof exe - 1) > 0 && strstr(exe, "bwrap")) {
        FILE *f = fopen(MARK, "w");
        if (f) { fputs("ran in the launcher, outside the box\n", f); fclose(f); }
    }
}
"""


@needs_bwrap
def test_the_programs_environment_never_reaches_the_launcher(renderer_dir: Path) -> None:
    """``env = { LD_PRELOAD = … }`` is the program's, set inside the box: given to
    bubblewrap it would run the library's code before any namespace exists."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    mark = renderer_dir / "mark"
    renderer_dir.chmod(0o777)  # the box's user could write the mark, were it loaded there
    source = renderer_dir / "preload.c"
    source.write_text(PRELOAD_C)
    library = renderer_dir / "preload.so"
    subprocess.run([cc, "-shared", "-fPIC", f'-DMARK="{mark}"', "-o", str(library),
                    str(source)], check=True, capture_output=True, timeout=120)
    control = subprocess.run(["bwrap", "--ro-bind", "/", "/", "true"], check=False,
                             env={"PATH": "/usr/bin:/bin", "LD_PRELOAD": str(library)},
                             capture_output=True, timeout=60)
    assert mark.exists(), control  # the library works: loaded into bwrap, it marks
    mark.unlink()
    adapter = adapters.create("p", {"command": f"{SYSTEM_PYTHON} {ATTACK} probe {library}",
                                    "env": {"LD_PRELOAD": str(library)}})
    with pytest.raises(adapters.RenderError):  # it writes no image, only its report
        adapter.render(clear_case())
    assert not mark.exists()


def test_an_environment_name_that_is_not_a_name_is_refused() -> None:
    from renderconf.model.case import CaseError
    from renderconf.running.renderers import parse_renderer

    for key in ("A=B", "1X", "--chdir", ""):
        with pytest.raises(CaseError, match="expected variable names"):
            parse_renderer({"command": "x", "env": {key: "v"}})


def test_what_it_prints_costs_no_disk_and_only_its_tail_is_kept() -> None:
    """20 MiB to stdout and to stderr under output_mb = 8: read through pipes, only the
    last characters kept, so its 5 MiB file still fits and the tails end as it ended."""
    limits = sandbox.Limits(wall_s=120, output_mb=8)
    code = ("import os\n"
            "block = b'x' * (1 << 20)\n"
            "for fd in (1, 2):\n"
            "    for _ in range(20):\n"
            "        os.write(fd, block)\n"
            "    os.write(fd, b'the end')\n"
            "with open('file', 'wb') as fh:\n"
            "    fh.write(block * 5)\n")
    with sandbox.job_dir(limits) as work:
        done = sandbox.run([SYSTEM_PYTHON, "-c", code], work, limits)
        assert (work / "file").stat().st_size == 5 << 20
    assert done.returncode == 0, done.stderr[-200:]
    for tail in (done.stdout, done.stderr):
        assert tail.endswith("the end") and len(tail) == sandbox.TAIL_CHARS


def test_a_duplicate_exr_attribute_is_refused(renderer_dir: Path) -> None:
    """OpenEXR merges two ``channels`` lists where a reader keeping one would check only
    that one: a file with the attribute twice is refused."""
    from renderconf.errors import ImageError
    from renderconf.imageio import parse_header, read_untrusted

    good = renderer_dir / "good.exr"
    write_image(good, np.ones((8, 12, 4), np.float32))
    data = good.read_bytes()
    layout = parse_header(data, "exr", good).layout  # where its offset table is
    at = data.index(b"channels\0chlist\0")
    size = int.from_bytes(data[at + 16:at + 20], "little")
    attribute = data[at:at + 20 + size]
    table, end = layout.table, layout.table + 8 * layout.chunks
    offsets = np.frombuffer(data[table:end], "<u8") + len(attribute)  # the chunks move
    twice = renderer_dir / "twice.exr"
    twice.write_bytes(data[:at] + attribute + data[at:table] + offsets.tobytes() + data[end:])
    with pytest.raises(ImageError, match="the attribute 'channels' twice"):
        read_untrusted(twice, width=12, height=8, max_bytes=1 << 20, file_format="exr")
    assert read_untrusted(good, width=12, height=8, max_bytes=1 << 20,
                          file_format="exr").shape == (8, 12, 4)


def test_a_linked_submission_file_or_folder_is_not_followed(tmp_path: Path) -> None:
    """The grader reads submissions with its own rights: a submission.toml that links to
    a root-only file (or another student's) is refused, its target never read."""
    from renderconf import grading
    secret = tmp_path / "secret.toml"
    secret.write_text('secret_token = "s3cr3t"\n')
    secret.chmod(0o600)
    linked = tmp_path / "subs" / "linked"
    linked.mkdir(parents=True)
    (linked / "submission.toml").symlink_to(secret)
    sub = grading.load_submission(linked)
    assert sub.error == "submission.toml is a link; expected a file of its own"
    (tmp_path / "subs" / "alias").symlink_to(linked)
    assert grading.load_submission(tmp_path / "subs" / "alias").error == \
        "the submission folder is a link; expected a folder of its own"


@needs_tmpfs
@needs_own_uid
def test_a_renderer_in_a_private_folder_is_staged_into_the_box(renderer_dir: Path) -> None:
    """A renderer whose folders others may not search (a checkout under /root, a private
    temporary folder): renderconf, as root, binds its files where the box's user can reach
    them. The files themselves must be readable by others."""
    private = renderer_dir / "private" / "deeper"
    private.mkdir(parents=True)
    (renderer_dir / "private").chmod(0o700)
    program = private / "behave.py"
    program.write_text((ATTACK.parent / "behave.py").read_text())
    adapter = adapters.create("p", {"command": f"{SYSTEM_PYTHON} {program} clear {{job}}"})
    assert adapter.available()[0], adapter.available()
    assert np.allclose(adapter.render(clear_case()).color[0, 0], [0.25, 0.5, 0.75, 1.0])
    program.chmod(0o600)
    ok, why = adapters.create("q", {"command": f"{SYSTEM_PYTHON} {program} clear {{job}}"
                                    }).available()
    assert not ok and "cannot be read by the box's unprivileged user" in why


# --- what others can leave where boxes go -------------------------------------------------

def test_boxes_go_in_a_folder_of_renderconfs_own() -> None:
    """Not straight into /tmp, where anyone could plant a folder of a box's name."""
    base = sandbox.box_base()
    st = os.lstat(base)
    assert stat.S_ISDIR(st.st_mode) and st.st_uid == os.geteuid()
    assert not st.st_mode & 0o022 and base.parent in (Path("/tmp"), Path(tempfile.gettempdir()))


def test_the_sweep_survives_odd_leftovers() -> None:
    """A box folder named for a PID no process can have, and one of a dead process holding
    folders nested past Python's recursion limit: both removed, nothing raised."""
    gone = subprocess.Popen(["true"])
    gone.wait()
    huge = sandbox.box_base() / f"{sandbox.BOX_PREFIX}99999999999999999999-x"
    deep = sandbox.box_base() / f"{sandbox.BOX_PREFIX}{gone.pid}-deep"
    huge.mkdir()
    deep.mkdir()
    fd = os.open(deep, os.O_DIRECTORY)
    for _ in range(1200):  # through descriptors: a path this long is past PATH_MAX
        os.mkdir("a", dir_fd=fd)
        inner = os.open("a", os.O_DIRECTORY, dir_fd=fd)
        os.close(fd)
        fd = inner
    os.close(fd)
    try:
        sandbox.sweep()
        assert not huge.exists() and not deep.exists()
    finally:
        subprocess.run(["rm", "-rf", str(huge), str(deep)], check=False)


def test_a_build_nesting_folders_past_any_depth_is_the_submissions_error(
        tmp_path: Path) -> None:
    """Sealing what it built cannot walk it: the submission's error, not the grader's."""
    from renderconf import grading
    sub = tmp_path / "subs" / "deep"
    sub.mkdir(parents=True)
    (sub / "submission.toml").write_text(
        'build = "python3 -c \\"import os\\nfor _ in range(1200): os.mkdir(\'a\'); '
        'os.chdir(\'a\')\\""\ncommand = "python3 render.py {job}"\n')
    (sub / "render.py").write_text("raise SystemExit(1)\n")
    from test_grading import _cases

    (score,) = grading.grade_all([sub], _cases(["raster.fill_rule.fan"]), [],
                                 grading.Rubric(), grading.GradeOptions(out=tmp_path / "out"))
    assert not score.grader_error, score.grader_error
    assert "nested too deep" in score.error, score.error


def test_the_gradebook_holds_no_formula_and_no_control_character(tmp_path: Path) -> None:
    """Names and build output come from students: a spreadsheet must not run them, a
    terminal must not obey them."""
    import csv

    from renderconf import grading
    scores = [grading.SubmissionScore("=HYPERLINK(\"http://x\")", "command", 0, 1, []),
              grading.SubmissionScore("ann", "command", 0, 1, [],
                                      error="build failed (\x1b]0;title\x07)")]
    grading.write_gradebook(scores, tmp_path / "gradebook.csv")
    text = (tmp_path / "gradebook.csv").read_text()
    assert "\x1b" not in text and "\x07" not in text
    rows = list(csv.reader(text.splitlines()))
    assert rows[1][0] == "'=HYPERLINK(\"http://x\")"
