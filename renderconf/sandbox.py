"""Running an untrusted program: a fresh directory, a scrubbed environment, limits, no network.

The strongest isolation this machine allows is chosen once per process (:func:`isolation`):

``bwrap``
    bubblewrap: the whole file system read-only, a private ``/tmp``, only the job's
    directory writable, the run's outputs and hidden cases replaced by empty directories,
    new network (no interfaces but a down loopback), PID, IPC and UTS namespaces, every
    capability dropped, killed with its parent.
``unshare``
    util-linux ``unshare --net``: no network; the file system is *not* isolated (the
    program can read and write what this user can) — reported as weaker.
``none``
    only the limits and the fresh directory; the network is reachable — reported as such.

Whatever the isolation, the program gets limits through ``setrlimit`` (address space, CPU
time, the size of any file it writes, no core files), its own session (so that a timeout
kills it and everything it started), and an environment of ``PATH``, ``HOME`` (its
directory), ``LANG`` and ``TMPDIR`` plus what the caller passes.
"""

from __future__ import annotations

import contextlib
import functools
import os
import resource
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

SAFE_PATH = "/usr/local/bin:/usr/bin:/bin"
TAIL_CHARS = 4000


@dataclass(frozen=True)
class Limits:
    wall_s: float = 10.0
    cpu_s: float | None = None  # default: wall_s
    memory_mb: int = 1024
    output_mb: int = 64

    @property
    def cpu_seconds(self) -> float:
        """The CPU-time limit: ``cpu_s``, or the wall time when it is not given."""
        return self.cpu_s if self.cpu_s is not None else self.wall_s


@dataclass(frozen=True)
class Isolation:
    kind: str  # bwrap | unshare | none
    description: str


@dataclass
class Completed:
    """How a sandboxed program ended."""

    returncode: int | None  # None: killed at the wall-time limit
    timed_out: bool
    seconds: float
    stdout: str  # the last TAIL_CHARS characters
    stderr: str

    @property
    def signal(self) -> str | None:
        """The signal that ended it (``SIGSEGV``), if one did: a negative status from the
        kernel, or 128 + the signal's number as bubblewrap (like a shell) reports it."""
        code = self.returncode
        if code is None or 0 <= code <= 128:
            return None
        number = -code if code < 0 else code - 128
        try:
            return signal.Signals(number).name
        except ValueError:
            return None if code > 0 else f"signal {number}"


def _works(argv: list[str]) -> bool:
    try:
        done = subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True,
                              timeout=30, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@functools.cache
def isolation() -> Isolation:
    """The strongest isolation that works here, probed by running ``true`` in it."""
    bwrap = shutil.which("bwrap")
    if bwrap and _works([*_bwrap_argv(bwrap, Path("/"), ()), "true"]):
        return Isolation("bwrap", "bubblewrap: read-only file system, only the job's "
                                  "directory writable, hidden paths emptied, no network, "
                                  "new PID namespace, no capabilities")
    unshare = shutil.which("unshare")
    if unshare and _works([*_unshare_argv(unshare), "true"]):
        return Isolation("unshare", "weaker: no network (unshare --net), but the file "
                                    "system is not isolated (bubblewrap is not installed "
                                    "or not allowed here)")
    return Isolation("none", "weakest: limits and a fresh directory only; the network is "
                             "reachable (neither bubblewrap nor unshare works here)")


def _bwrap_argv(bwrap: str, workdir: Path, hide: Sequence[Path],
                readable: Sequence[Path] = ()) -> list[str]:
    argv = [bwrap, "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc",
            "--tmpfs", "/tmp"]
    for path in _own_paths(readable):
        argv += ["--ro-bind", str(path), str(path)]
    for path in hide:
        if path.is_dir():
            argv += ["--tmpfs", str(path)]
    argv += ["--bind", str(workdir), str(workdir), "--chdir", str(workdir),
             "--unshare-all", "--die-with-parent", "--new-session", "--cap-drop", "ALL"]
    if os.geteuid() != 0:
        argv.insert(1, "--unshare-user")
    return [*argv, "--"]


def _link_chain(path: Path) -> list[Path]:
    """``path`` (made absolute), every link it goes through, and where it ends."""
    chain = [Path(os.path.abspath(path))]
    while chain[-1].is_symlink() and len(chain) < 40:
        chain.append(Path(os.path.abspath(chain[-1].parent / os.readlink(chain[-1]))))
    return [*chain, path.resolve()]


def _own_paths(readable: Sequence[Path]) -> list[str]:
    """The program's own files and folders that the private ``/tmp`` would hide, to be
    bound back read-only: each under ``/tmp`` as named and each link it goes through (a
    venv's ``bin/python`` is a link, perhaps to another venv's), a folder standing for
    what is in it. The rest of the file system is visible anyway (bound read-only whole)."""
    tmp = Path("/tmp")
    found = sorted({p for path in readable if path.exists() for p in _link_chain(path)
                    if tmp in p.parents}, key=lambda p: len(p.parts))
    kept: list[Path] = []
    for p in found:
        if not any(k == p or k in p.parents for k in kept):
            kept.append(p)
    return [str(p) for p in kept]


def _unshare_argv(unshare: str) -> list[str]:
    """``unshare --net``, in a user namespace of its own where this user is not root."""
    return [unshare, "--net"] if os.geteuid() == 0 else [unshare, "--map-root-user", "--net"]


def _wrap(argv: Sequence[str], workdir: Path, hide: Sequence[Path],
          readable: Sequence[Path]) -> list[str]:
    iso = isolation()
    if iso.kind == "bwrap":
        bwrap = shutil.which("bwrap")
        assert bwrap is not None
        return [*_bwrap_argv(bwrap, workdir, hide, readable), *argv]
    if iso.kind == "unshare":
        unshare = shutil.which("unshare")
        assert unshare is not None
        return [*_unshare_argv(unshare), *argv]
    return list(argv)


def _set_limits(limits: Limits) -> None:
    """Runs in the child between fork and exec."""
    mem = limits.memory_mb * 1024 * 1024
    cpu = max(1, round(limits.cpu_seconds))
    out = limits.output_mb * 1024 * 1024
    # the soft CPU limit sends SIGXCPU (which says why); the hard one, a second later, KILL
    for which, soft, hard in ((resource.RLIMIT_AS, mem, mem), (resource.RLIMIT_CPU, cpu, cpu + 1),
                              (resource.RLIMIT_FSIZE, out, out), (resource.RLIMIT_CORE, 0, 0)):
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(which, (soft, hard))


def _tail(path: Path) -> str:
    try:
        size = path.stat().st_size
        with path.open("rb") as fh:
            fh.seek(max(0, size - TAIL_CHARS))
            return fh.read().decode("utf-8", errors="replace")
    except OSError:
        return ""


def run(argv: Sequence[str], workdir: Path, limits: Limits, *,
        hide: Sequence[Path] = (), readable: Sequence[Path] = (),
        env: Mapping[str, str] | None = None) -> Completed:
    """Run ``argv`` in ``workdir`` under the isolation of :func:`isolation` and ``limits``.
    ``hide``: folders that must look empty to it; ``readable``: its own files and folders
    (kept visible, read-only, wherever they are). Never raises for the program's sake (a
    program that cannot be started ends with status 127 and says why on stderr)."""
    environment = {"PATH": SAFE_PATH, "HOME": str(workdir), "TMPDIR": str(workdir),
                   "LANG": "C.UTF-8", **(env or {})}
    with tempfile.TemporaryDirectory(prefix="renderconf-io-") as io_dir:
        out_path, err_path = Path(io_dir) / "stdout", Path(io_dir) / "stderr"
        t0 = time.perf_counter()
        with out_path.open("wb") as out, err_path.open("wb") as err:
            try:
                proc = subprocess.Popen(_wrap(argv, workdir, hide, readable), cwd=workdir,
                                        env=environment, stdin=subprocess.DEVNULL,
                                        stdout=out, stderr=err, start_new_session=True,
                                        preexec_fn=lambda: _set_limits(limits))
            except OSError as exc:
                return Completed(127, False, 0.0, "", f"cannot start {argv[0]!r}: "
                                 f"{exc.strerror or exc}")
            timed_out = False
            try:
                proc.wait(timeout=limits.wall_s)
            except subprocess.TimeoutExpired:
                timed_out = True
            finally:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(proc.pid, signal.SIGKILL)  # it and whatever it started
                proc.wait()
        seconds = time.perf_counter() - t0
        return Completed(None if timed_out else proc.returncode, timed_out, seconds,
                         _tail(out_path), _tail(err_path))
