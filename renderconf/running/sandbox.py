"""Running an untrusted program in a box that holds only what a renderer needs.

docs/security.md states the threat model; this module is its mechanism. A **box** is:

the file system
    the system's programs and libraries read-only (:data:`SYSTEM_PATHS`), with renderconf's
    own installation masked where it lies among them (:func:`grader_paths`); the program's
    own files read-only (its folder, the program, the prefix it is installed in); its job
    directory writable; a private ``/tmp`` and ``/dev/shm``. Nothing else of the host: no
    ``/home``, ``/root``, ``/run``, ``/var``, ``/sys``, host ``/tmp`` or ``/var/tmp``, so no
    host Unix socket and none of renderconf's checkout, virtual environment, reports,
    reference arrays, hidden cases or other submissions.
the namespaces
    bubblewrap's new user, network (nothing in it: no TCP, no abstract Unix sockets), PID,
    IPC, UTS and cgroup namespaces; no capabilities; no nested user namespaces; killed with
    its parent.
the user
    when renderconf runs as root, a user id of the box's own (:func:`fresh_uid`), owning no
    file anywhere: root-only files (``/etc/shadow``, a ``0600`` token) cannot be read.
the limits, on the whole process tree
    a cgroup (v2, else v1) holds every process the program starts: memory and process count
    are limited for them together; the job directory, ``/tmp`` and ``/dev/shm`` share one
    size-limited tmpfs (``output_mb``); CPU time (``RLIMIT_CPU``) and wall time as always.

Where the kernel refuses a mechanism, :func:`isolation` falls back and says so: ``unshare``
(no network, the file system not isolated) or ``none`` for the box; the caller's own uid;
per-process ``RLIMIT_AS`` and ``RLIMIT_NPROC`` instead of a cgroup; ``RLIMIT_FSIZE`` per
file instead of a tmpfs. Its ``description`` is what ``doctor``, the report and the score
sheet show.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import functools
import os
import re
import resource
import secrets
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

SAFE_PATH = "/usr/local/bin:/usr/bin:/bin"
TAIL_CHARS = 4000
#: What every box shows of the host, read-only: programs, libraries, interpreters, /etc.
SYSTEM_PATHS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32", "/etc")
#: The user ids boxes run as when renderconf is root: a fresh one per box, in a range no
#: file on a normal system is owned by.
UID_BASE, UID_SPAN = 2_000_000_000, 1 << 24
#: Names of what a box leaves on the host (its job tmpfs, its cgroup), with the PID of the
#: process that made it, so that what a killed process left can be found and removed.
BOX_PREFIX = "renderconf-box-"
#: Processes a box needs besides the program's own: bubblewrap's launcher and its init.
BWRAP_PROCS = 2


@dataclass(frozen=True)
class Limits:
    wall_s: float = 10.0
    cpu_s: float | None = None  # default: wall_s
    memory_mb: int = 1024
    output_mb: int = 64
    processes: int = 64

    @property
    def cpu_seconds(self) -> float:
        """The CPU-time limit: ``cpu_s``, or the wall time when it is not given."""
        return self.cpu_s if self.cpu_s is not None else self.wall_s


@dataclass(frozen=True)
class Isolation:
    """What this machine allows, probed once (:func:`isolation`)."""

    kind: str  # the box: bwrap | unshare | none
    description: str  # every mechanism in use, the weaker ones named as such
    own_uid: bool  # the program runs as a user id of its own (renderconf is root)
    tree: str  # cgroup2 | cgroup1 | rlimit: how memory and processes are limited
    disk: str  # tmpfs | rlimit: how the files it writes are limited


@dataclass
class Completed:
    """How a sandboxed program ended."""

    returncode: int | None  # None: killed at the wall-time limit
    timed_out: bool
    seconds: float
    stdout: str  # the last TAIL_CHARS characters
    stderr: str
    #: the process tree ran out of its memory (the cgroup's OOM killer acted)
    out_of_memory: bool = False
    #: a fork or clone was refused at the process limit
    process_limit_hit: bool = False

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


# --------------------------------------------------------------------------------------
# What a box must never show: renderconf's own installation
# --------------------------------------------------------------------------------------

@functools.cache
def grader_paths() -> tuple[Path, ...]:
    """Everything of renderconf's own installation: its packages (the reference, the judge,
    the cases, the report templates), its distribution's files (an installed
    ``renderconf`` script, its metadata, an editable install's finder), the virtual
    environment it runs in, and the git checkout it is developed in (``.git`` holds the
    code too). A box masks those among its visible folders and never binds them."""
    import importlib.metadata
    import importlib.util

    found: set[Path] = set()
    for name in ("renderconf", "renderconf.reference_impl", "renderconf.adapters",
                 "renderconf.cases", "renderconf.reports"):
        with contextlib.suppress(ImportError, ValueError):
            spec = importlib.util.find_spec(name)  # where it is, without running it
            for folder in (spec.submodule_search_locations or []) if spec else []:
                found.add(Path(folder).resolve())
    with contextlib.suppress(importlib.metadata.PackageNotFoundError):
        dist = importlib.metadata.distribution("renderconf")
        for f in dist.files or ():
            path = Path(str(dist.locate_file(f))).resolve()
            meta = [p for p in path.parents if p.name.endswith((".dist-info", ".egg-info"))]
            found.add(meta[0] if meta else path)
    if sys.prefix != sys.base_prefix:
        found.add(Path(sys.prefix).resolve())
    package = Path(__file__).resolve().parents[1]  # renderconf/, above running/
    if (package.parent / ".git").exists():
        found.add(package.parent / ".git")
    return tuple(_outermost(p for p in found if p.exists()))


def _within(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or lies under it, by their names: ``folder in
    path.parents``, on the strings of absolute paths (pathlib's form was most of the
    Python work of starting a box)."""
    p, f = str(path), str(folder)
    if not (p.startswith("/") and f.startswith("/")):
        return path == folder or folder in path.parents
    return p == f or p.startswith(f if f.endswith("/") else f + "/")


def _outermost(paths: Iterable[Path]) -> list[Path]:
    """``paths`` less those inside another of them (a folder stands for what it holds),
    outer first."""
    kept: list[Path] = []
    for p in sorted(set(paths), key=lambda p: len(p.parts)):
        if not any(_within(p, k) for k in kept):
            kept.append(p)
    return kept


def overlaps_grader(path: Path) -> Path | None:
    """The part of renderconf's installation that ``path`` is in or holds, if any."""
    for p in (Path(os.path.abspath(path)), Path(path).resolve()):
        for g in grader_paths():
            if _within(p, g) or _within(g, p):
                return g
    return None


def in_system(path: Path) -> bool:
    """Whether ``path`` lies in a folder every box shows (:data:`SYSTEM_PATHS`): the entry
    itself, a link not followed (where it points is another question)."""
    where = Path(os.path.realpath(Path(path).parent)) / Path(path).name
    named = Path(os.path.abspath(path))
    return any(_within(p, s) for s in _system_roots() for p in (where, named))


@functools.cache
def _system_roots() -> tuple[Path, ...]:
    """Each of :data:`SYSTEM_PATHS` there is, as named and where it leads: worked out once
    a process, like :func:`grader_paths` (the system folders do not move while it runs)."""
    return tuple(r for s in SYSTEM_PATHS if os.path.lexists(s)
                 for r in (Path(s), Path(os.path.realpath(s))))


def visibility_problem(path: Path) -> str | None:
    """Why ``path`` (one of a program's own files) could not be seen in a box, or None.
    A box of its own user reads it as anyone may: the file readable by others (a folder
    also searchable); and its folders searchable by others, unless renderconf can stage
    it (:func:`_stage`: a bind mount where the box can reach it)."""
    g = overlaps_grader(path)
    if g is not None:
        return (f"{path} is part of renderconf's own installation ({g}), which a renderer "
                "may not see or run")
    if not _root_boxes():
        return None
    named = Path(os.path.abspath(path))
    chain = [named] if _can_stage() else [*reversed(named.parents), named]
    for p in chain:
        try:
            mode = os.stat(p).st_mode
        except OSError:
            return None  # a missing file is reported by its user
        if p != named:
            need = stat.S_IXOTH
        else:
            need = stat.S_IROTH | (stat.S_IXOTH if stat.S_ISDIR(mode) else 0)
        if mode & need != need:
            return (f"{path} cannot be read by the box's unprivileged user ({p} is mode "
                    f"{stat.S_IMODE(mode):04o}): make it readable by others, or run "
                    "renderconf as an ordinary user")
    return None


def _reachable(path: Path) -> bool:
    """Whether others may search every folder on the way to ``path``."""
    return all(os.stat(p).st_mode & stat.S_IXOTH
               for p in Path(os.path.abspath(path)).parents)


def _can_stage() -> bool:
    """Staging binds into a bubblewrap box; without one, the program sees the host's
    folders as they are."""
    iso = isolation()
    return _root_boxes() and iso.disk == "tmpfs" and iso.kind == "bwrap"


# --------------------------------------------------------------------------------------
# The user a box runs as
# --------------------------------------------------------------------------------------

def fresh_uid() -> int:
    """A user id for one box (when renderconf is root): random in the box range, so that
    boxes running at once do not share one (nor a per-user process count)."""
    return UID_BASE + secrets.randbelow(UID_SPAN)


def _chown_tree(root: Path, uid: int) -> None:
    for dirpath, dirnames, filenames in os.walk(root):
        for name in [*dirnames, *filenames]:
            os.lchown(os.path.join(dirpath, name), uid, uid)
    os.lchown(root, uid, uid)


def seal(folder: Path) -> None:
    """Make what a box wrote in ``folder`` (a build) the grader's again and read-only to
    every later box: owned by this user, readable and searchable by all, writable by none
    but the owner; set-id bits cleared. Every entry is reached through the descriptor of
    its folder and opened without following a link, so a link put where a file was cannot
    turn this on a file outside."""
    me = os.geteuid()
    for _, dirnames, filenames, dir_fd in os.fwalk(folder, follow_symlinks=False):
        for name in [*dirnames, *filenames]:
            _seal_entry(name, dir_fd, me)
    top = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        _seal_fd(top, me)
    finally:
        os.close(top)


def _seal_entry(name: str, dir_fd: int, me: int) -> None:
    st = os.lstat(name, dir_fd=dir_fd)
    if stat.S_ISLNK(st.st_mode):
        if me == 0:
            os.chown(name, 0, 0, dir_fd=dir_fd, follow_symlinks=False)
        return
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        os.unlink(name, dir_fd=dir_fd)  # a FIFO, a socket, a device: no part of a build
        return
    fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK, dir_fd=dir_fd)
    try:
        _seal_fd(fd, me)
    finally:
        os.close(fd)


def _seal_fd(fd: int, me: int) -> None:
    st = os.fstat(fd)
    if me == 0:
        os.fchown(fd, 0, 0)
    mode = stat.S_IMODE(st.st_mode) & 0o755 | 0o444
    if stat.S_ISDIR(st.st_mode) or st.st_mode & 0o111:
        mode |= 0o111
    os.fchmod(fd, mode)


# --------------------------------------------------------------------------------------
# Control groups: memory and processes of the whole tree
# --------------------------------------------------------------------------------------

#: Per version: the files that limit memory (in order of writing), processes, list the
#: members, and say that the OOM killer acted or a fork was refused.
_CGROUP_FILES = {
    "cgroup2": {"memory": ("memory.max", "memory.swap.max"), "pids": "pids.max",
                "procs": "cgroup.procs", "oom": "memory.events", "pids_events": "pids.events"},
    "cgroup1": {"memory": ("memory.limit_in_bytes", "memory.memsw.limit_in_bytes"),
                "pids": "pids.max", "procs": "cgroup.procs", "oom": "memory.oom_control",
                "pids_events": "pids.events"},
}


def _own_cgroups() -> dict[str, str]:
    """This process's cgroup path per controller (``""`` the v2 hierarchy's)."""
    paths: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/cgroup").read_text().splitlines():
            _, controllers, path = line.split(":", 2)
            for c in controllers.split(",") if controllers else [""]:
                paths[c] = path
    return paths


def _cgroup_mounts() -> dict[str, Path]:
    """Where each hierarchy is mounted: ``""`` for cgroup2, a v1 controller's name else."""
    mounts: dict[str, Path] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/mountinfo").read_text().splitlines():
            left, _, right = line.partition(" - ")
            fields, tail = left.split(), right.split()
            if len(fields) < 5 or not tail:
                continue
            if tail[0] == "cgroup2":
                mounts.setdefault("", Path(fields[4]))
            elif tail[0] == "cgroup" and len(tail) >= 3:
                for opt in tail[2].split(","):
                    if opt in ("memory", "pids"):
                        mounts.setdefault(opt, Path(fields[4]))
    return mounts


def _cgroup_parents() -> tuple[str, dict[str, Path]] | None:
    """Where boxes' cgroups can be made: (version, {controller: parent folder}), or None."""
    own, mounts = _own_cgroups(), _cgroup_mounts()
    if "" in mounts and "" in own:
        parent = mounts[""] / own[""].lstrip("/")
        controllers = set(_read(parent / "cgroup.controllers").split())
        if {"memory", "pids"} <= controllers:
            return "cgroup2", {"memory": parent, "pids": parent}
    if {"memory", "pids"} <= mounts.keys() and {"memory", "pids"} <= own.keys():
        return "cgroup1", {c: mounts[c] / own[c].lstrip("/") for c in ("memory", "pids")}
    return None


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ""


class Cgroup:
    """One box's cgroup (cgroup2: one folder; cgroup1: one per controller): made before the
    program starts, joined by it between fork and exec, killed and removed after."""

    def __init__(self, version: str, parents: Mapping[str, Path], name: str) -> None:
        """The cgroup ``name`` under ``parents`` (one per controller), made or not."""
        self.version = version
        self.files = _CGROUP_FILES[version]
        self.dirs = list(dict.fromkeys(parents[c] / name for c in ("memory", "pids")))
        self.memory_dir, self.pids_dir = parents["memory"] / name, parents["pids"] / name

    @classmethod
    def create(cls, version: str, parents: Mapping[str, Path], memory_mb: int,
               processes: int) -> Cgroup:
        """A new cgroup for a box of this process, limited to ``memory_mb`` and
        ``processes``."""
        cg = cls(version, parents, f"{BOX_PREFIX}{os.getpid()}-{secrets.token_hex(4)}")
        for d in cg.dirs:
            d.mkdir()
        try:
            if version == "cgroup2":
                _enable_v2(parents["memory"])
            limit = str(memory_mb * 1024 * 1024)
            first, swap = cg.files["memory"]
            (cg.memory_dir / first).write_text(limit)
            if (cg.memory_dir / swap).exists():
                (cg.memory_dir / swap).write_text("0" if version == "cgroup2" else limit)
            (cg.pids_dir / cg.files["pids"]).write_text(str(processes))
        except OSError:
            cg.remove()
            raise
        return cg

    def join(self) -> None:
        """Move the calling process in (run between fork and exec, before the user id is
        given up): whatever it starts is then counted too."""
        me = str(os.getpid())
        for d in self.dirs:
            with open(d / self.files["procs"], "w") as fh:
                fh.write(me)

    def out_of_memory(self) -> bool:
        text = _read(self.memory_dir / self.files["oom"])
        found = re.search(r"^oom_kill (\d+)", text, re.MULTILINE)
        return bool(found and int(found.group(1)) > 0)

    def process_limit_hit(self) -> bool:
        found = re.search(r"^max (\d+)", _read(self.pids_dir / self.files["pids_events"]),
                          re.MULTILINE)
        return bool(found and int(found.group(1)) > 0)

    def members(self) -> list[int]:
        return [int(p) for d in self.dirs
                for p in _read(d / self.files["procs"]).split() if p.isdigit()]

    def kill(self, wait_s: float = 30.0) -> None:
        """SIGKILL every member until none is left (a fork racing the kill is caught on
        the next round; the process limit bounds how many there can be)."""
        kill_file = self.memory_dir / "cgroup.kill"
        if self.version == "cgroup2" and kill_file.exists():
            with contextlib.suppress(OSError):
                kill_file.write_text("1")
        deadline = time.monotonic() + wait_s
        while (left := self.members()) and time.monotonic() < deadline:
            for pid in left:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.01)

    def remove(self) -> None:
        self.kill()
        for d in self.dirs:
            for _ in range(100):  # a killed member leaves its cgroup a moment later
                try:
                    d.rmdir()
                    break
                except FileNotFoundError:
                    break
                except OSError:
                    time.sleep(0.01)


def _process_cap(limits: Limits) -> int:
    """The processes a box may hold: the program's ``processes`` (itself included) and
    what the box itself runs."""
    return limits.processes + (BWRAP_PROCS if isolation().kind == "bwrap" else 0)


def _enable_v2(parent: Path) -> None:
    """cgroup2 offers a controller to a child only when the parent enables it."""
    enabled = set(_read(parent / "cgroup.subtree_control").split())
    if not {"memory", "pids"} <= enabled:
        (parent / "cgroup.subtree_control").write_text("+memory +pids")


def _probe_cgroups() -> tuple[str, dict[str, Path]] | None:
    """The cgroup version boxes can use here: a child can be made, limited and removed."""
    found = _cgroup_parents()
    if found is None:
        return None
    try:
        Cgroup.create(found[0], found[1], Limits().memory_mb, Limits().processes).remove()
    except OSError:
        return None
    return found


# --------------------------------------------------------------------------------------
# Job directories: one size-limited tmpfs for the job, /tmp and /dev/shm
# --------------------------------------------------------------------------------------

_libc = ctypes.CDLL(None, use_errno=True)
MS_NOSUID, MS_NODEV, MS_BIND, MS_REC, MNT_DETACH = 2, 4, 4096, 16384, 2


def _mount_tmpfs(target: Path, size_bytes: int) -> None:
    options = f"size={size_bytes},mode=0711,nr_inodes=65536".encode()
    if _libc.mount(b"tmpfs", bytes(target), b"tmpfs", MS_NOSUID | MS_NODEV, options) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"mount tmpfs on {target}: {os.strerror(err)}")


def _umount(target: Path) -> None:
    _libc.umount2(bytes(target), MNT_DETACH)


@dataclass(frozen=True)
class JobDir:
    """A box's writable places on the host: ``path`` (its job directory, at the same path
    inside), ``tmp`` and ``shm`` (its ``/tmp`` and ``/dev/shm``; None: bubblewrap makes
    them), and the user id that owns them (None: the caller's)."""

    root: Path
    path: Path
    tmp: Path | None
    shm: Path | None
    uid: int | None
    mounted: bool


@functools.cache
def box_base() -> Path:
    """The folder job directories go in: ``renderconf-boxes-UID`` in ``/tmp`` when boxes
    run as users of their own (mode 0711: they must reach their folders, and only this
    user may make anything there), in the caller's temporary folder else (0700). One that
    is not this user's own — a link, someone else's, writable by others — is not used: a
    fresh one is made instead (and not swept by other processes)."""
    root = _root_boxes() and os.path.isdir("/tmp")
    parent = Path("/tmp") if root else Path(tempfile.gettempdir())
    mode = 0o711 if root else 0o700
    base = parent / f"renderconf-boxes-{os.geteuid()}"
    with contextlib.suppress(FileExistsError):
        base.mkdir(mode=mode)
    st = os.lstat(base)
    if not (stat.S_ISDIR(st.st_mode) and st.st_uid == os.geteuid()
            and not st.st_mode & 0o022):
        base = Path(tempfile.mkdtemp(prefix=f"renderconf-boxes-{os.geteuid()}-", dir=parent))
    os.chmod(base, mode)
    return base


def _root_boxes() -> bool:
    return os.geteuid() == 0 and isolation().own_uid


#: The job directories this process has made, by path (run() looks its box up there).
_JOBS: dict[Path, JobDir] = {}


@contextlib.contextmanager
def job_dir(limits: Limits, copy_of: Path | None = None) -> Iterator[Path]:
    """A fresh job directory for one box (or several, one after another), removed after:
    when renderconf is root, a tmpfs of ``limits.output_mb`` holding the job directory,
    the box's ``/tmp`` and ``/dev/shm`` (all it can write, together), owned by a fresh
    user id; else a plain folder (``RLIMIT_FSIZE`` limits each file). ``copy_of``: a folder
    whose content is copied in first (a submission, to be built)."""
    sweep()
    root = Path(tempfile.mkdtemp(prefix=f"{BOX_PREFIX}{os.getpid()}-", dir=box_base()))
    mounted = False
    try:
        uid = None
        if _root_boxes():
            os.chmod(root, 0o711)
            if isolation().disk == "tmpfs":
                _mount_tmpfs(root, limits.output_mb * 1024 * 1024)
                mounted = True
            uid = fresh_uid()
        job = root / "job"
        if copy_of is not None:
            try:
                shutil.copytree(copy_of, job, symlinks=True, ignore=_special_files)
            except RecursionError:
                raise OSError(errno.ELOOP, f"{copy_of}: folders nested too deep to copy "
                                           f"(over {sys.getrecursionlimit()} levels)"
                              ) from None
        else:
            job.mkdir()
        tmp = shm = None
        if mounted:
            tmp, shm = root / "tmp", root / "shm"
            tmp.mkdir()
            shm.mkdir()
        if uid is not None:
            for d in (job, tmp, shm):
                if d is not None:
                    _chown_tree(d, uid)
            os.chmod(job, 0o700)
        _JOBS[job] = JobDir(root, job, tmp, shm, uid, mounted)
        yield job
    finally:
        _JOBS.pop(root / "job", None)
        _release(root, mounted)


def _special_files(folder: str, names: list[str]) -> list[str]:
    """What a copy leaves out: anything but folders, files and links (a FIFO would block
    the copy, a device has no place in a job)."""
    keep = (stat.S_ISDIR, stat.S_ISREG, stat.S_ISLNK)
    return [n for n in names
            if not any(k(os.lstat(os.path.join(folder, n)).st_mode) for k in keep)]


def _release(root: Path, mounted: bool) -> None:
    """Unmount (lazily, with whatever is mounted below) and remove a box's folder: with
    ``rm``, which walks any depth without recursion and never follows a link."""
    if mounted:
        _umount(root)
        try:  # detached at once: the folder under it is empty, and one rmdir removes it
            os.rmdir(root)
            return
        except OSError:
            pass  # something is in it after all: rm below
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        subprocess.run(["rm", "-rf", "--one-file-system", "--", str(root)],
                       stdin=subprocess.DEVNULL, capture_output=True, timeout=600,
                       check=False)


def _alive(pid: int) -> bool:
    if not 0 < pid < 1 << 22:  # beyond any pid_max: no process of ours made it
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep() -> None:
    """Remove what boxes of processes no longer alive left behind (a worker killed at the
    runner's time limit cannot clean up): their cgroups (members killed) and job folders
    (unmounted)."""
    pattern = re.compile(re.escape(BOX_PREFIX) + r"(\d+)-")
    mounts = {Path(line.split()[4].replace("\\040", " "))
              for line in _read(Path("/proc/self/mountinfo")).splitlines()
              if len(line.split()) > 4}
    with contextlib.suppress(OSError):
        for entry in box_base().iterdir():
            m = pattern.match(entry.name)
            if m and not entry.is_symlink() and not _alive(int(m.group(1))):
                _release(entry, entry in mounts)
    found = _cgroup_parents() if isolation().tree.startswith("cgroup") else None
    if found is None:
        return
    version, parents = found
    for parent in set(parents.values()):
        with contextlib.suppress(OSError):
            for entry in parent.iterdir():
                m = pattern.match(entry.name)
                if m and entry.is_dir() and not _alive(int(m.group(1))):
                    Cgroup(version, parents, entry.name).remove()


# --------------------------------------------------------------------------------------
# Probing what works here
# --------------------------------------------------------------------------------------

def _works(argv: list[str], uid: int | None) -> bool:
    try:
        done = subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True,
                              timeout=60, check=False, cwd="/",
                              preexec_fn=(lambda: _become(uid)) if uid is not None else None)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def _tmpfs_works() -> bool:
    if os.geteuid() != 0:
        return False
    probe = Path(tempfile.mkdtemp(prefix=f"renderconf-probe-{os.getpid()}-", dir="/tmp"))
    try:
        _mount_tmpfs(probe, 1 << 20)
    except OSError:
        shutil.rmtree(probe, ignore_errors=True)
        return False
    _release(probe, True)
    return True


@functools.cache
def isolation() -> Isolation:
    """The strongest isolation that works here, probed once: each box kind by running
    ``true`` in it (as a user of its own when renderconf is root), a cgroup made and
    removed, a tmpfs mounted and unmounted."""
    root = os.geteuid() == 0
    uid = fresh_uid() if root else None
    kind, own_uid = "none", False
    bwrap, unshare = shutil.which("bwrap"), shutil.which("unshare")
    for try_uid in ([uid, None] if root else [None]):
        if bwrap and _works([*_bwrap_base(bwrap), "--", "true"], try_uid):
            kind, own_uid = "bwrap", try_uid is not None
            break
        if unshare and _works([*_unshare_argv(unshare), "true"], try_uid):
            kind, own_uid = "unshare", try_uid is not None
            break
    if kind == "none" and root:
        own_uid = _works(["true"], uid)
    cgroups = _probe_cgroups()
    tree = cgroups[0] if cgroups else "rlimit"
    disk = "tmpfs" if _tmpfs_works() else "rlimit"
    return Isolation(kind, _describe(kind, own_uid, tree, disk), own_uid, tree, disk)


def hides_folders() -> bool:
    """Whether a box hides the grader's folders from its program (the output, the
    reference store): only bubblewrap's does. Under a weaker box a program can read, and
    where it runs as renderconf's user write, whatever renderconf's user can."""
    return isolation().kind == "bwrap"


_BOX_WORDS = {
    "bwrap": "bubblewrap: only system folders (read-only), its own files (read-only) and "
             "its job directory (writable) visible; no network, no host sockets; new PID "
             "namespace; no capabilities",
    "unshare": "weaker: no network (unshare --net), but the file system is not isolated "
               "(bubblewrap is not installed or not allowed here)",
    "none": "weakest: limits and a fresh directory only; the network is reachable "
            "(neither bubblewrap nor unshare works here)",
}


def _describe(kind: str, own_uid: bool, tree: str, disk: str) -> str:
    parts = [_BOX_WORDS[kind]]
    parts.append("runs as an unprivileged user of its own" if own_uid else
                 "weaker: runs as renderconf's own user" + (" (root, no capabilities)"
                                                            if os.geteuid() == 0 else ""))
    parts.append(f"memory and processes limited for the whole process tree ({tree})"
                 if tree != "rlimit" else
                 "weaker: memory limited per process (RLIMIT_AS), processes per user "
                 "(RLIMIT_NPROC); no cgroup can be made here")
    parts.append("its files limited in total (a size-limited tmpfs)" if disk == "tmpfs" else
                 "weaker: its files limited one by one (RLIMIT_FSIZE), not in total")
    return "; ".join(parts)


# --------------------------------------------------------------------------------------
# The box's command line
# --------------------------------------------------------------------------------------

def _bwrap_base(bwrap: str) -> list[str]:
    """The namespaces and the system folders: the part of every box that is the same."""
    return list(_bwrap_base_once(bwrap))


@functools.cache
def _bwrap_base_once(bwrap: str) -> tuple[str, ...]:
    """:func:`_bwrap_base`, worked out once a process like :func:`grader_paths` (the
    system folders and renderconf's installation do not move while it runs): it was the
    largest part of the Python work of starting a box, and a graded submission starts a
    box per case."""
    argv = [bwrap, "--unshare-all", "--unshare-user", "--disable-userns", "--die-with-parent",
            "--new-session", "--cap-drop", "ALL"]
    for p in SYSTEM_PATHS:
        if os.path.islink(p):
            argv += ["--symlink", os.readlink(p), p]
        elif os.path.isdir(p):
            argv += ["--ro-bind", p, p]
    argv += ["--proc", "/proc", "--dev", "/dev"]
    for g in grader_paths():
        if in_system(g):
            argv += ["--tmpfs", str(g)] if g.is_dir() else ["--ro-bind", "/dev/null", str(g)]
    return tuple(argv)


def _link_chain(path: Path) -> list[Path]:
    """``path`` (made absolute), every link it goes through, and where it ends."""
    chain = [Path(os.path.abspath(path))]
    while chain[-1].is_symlink() and len(chain) < 40:
        chain.append(Path(os.path.abspath(chain[-1].parent / os.readlink(chain[-1]))))
    return [*chain, path.resolve()]


def own_paths(readable: Sequence[Path]) -> list[Path]:
    """The program's own files and folders to bind read-only: each as named, every link
    it goes through and where it ends, outer folders standing for what is in them; none
    that is already visible (a system folder), renderconf's own, or out of the box user's
    reach (:func:`visibility_problem`)."""
    return _outermost(p for path in readable if os.path.lexists(path)
                      for p in _link_chain(Path(path))
                      if not in_system(p) and visibility_problem(p) is None)


def _bwrap_argv(bwrap: str, job: JobDir, limits: Limits, hide: Sequence[Path],
                readable: Sequence[Path], environment: Mapping[str, str]) -> list[str]:
    """The whole box: the base, its ``/tmp`` and ``/dev/shm``, then (over them, since a
    program's own files may lie under ``/tmp``) its own files, the hidden folders emptied,
    its job directory, and the program's environment (set inside, so that nothing of it
    reaches bubblewrap: ``LD_PRELOAD`` would run code before the box exists)."""
    argv = _bwrap_base(bwrap)
    size = str(limits.output_mb * 1024 * 1024)
    for inside, host in (("/tmp", job.tmp), ("/dev/shm", job.shm)):
        argv += ["--bind", str(host), inside] if host is not None else \
            ["--size", size, "--tmpfs", inside]
    bound = [Path(p) for p in SYSTEM_PATHS]
    for i, p in enumerate(own_paths(readable)):
        if any(_within(p, Path(h)) for h in hide):
            continue  # a hidden folder stays hidden, whatever the command names
        if p.is_symlink():
            argv += ["--symlink", os.readlink(p), str(p)]
        else:
            source = p if _reachable(p) or not job.mounted else _stage(job, p, i)
            argv += ["--ro-bind", str(source), str(p)]
            bound.append(p)
    for h in hide:
        if Path(h).is_dir() and any(_within(Path(h), b) for b in bound):
            argv += ["--tmpfs", str(h)]
    argv += ["--bind", str(job.path), str(job.path), "--chdir", str(job.path), "--clearenv"]
    for key, value in environment.items():
        argv += ["--setenv", key, value]
    return [*argv, "--"]


def _stage(job: JobDir, path: Path, index: int) -> Path:
    """``path`` bound (by root, on the host) into the job's tmpfs, which the box's user can
    reach, where the folders on its way cannot be searched by others (a renderer under
    ``/root``, a checkout in a private folder). Unmounted with the job's tmpfs."""
    staging = job.root / "own"
    staging.mkdir(mode=0o711, exist_ok=True)
    target = staging / f"{secrets.token_hex(4)}-{index}"
    if path.is_dir():
        target.mkdir()
    else:
        target.touch()
    if _libc.mount(bytes(path), bytes(target), None, MS_BIND | MS_REC, None) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"bind {path} into the box: {os.strerror(err)}")
    return target


def _unshare_argv(unshare: str) -> list[str]:
    """``unshare --net``, in a user namespace of its own where this user is not root."""
    return [unshare, "--map-root-user", "--net"]


#: The environment of the box's launcher (bubblewrap, unshare): its own, never the
#: program's, which is set inside.
LAUNCHER_ENV = {"PATH": SAFE_PATH, "LANG": "C.UTF-8"}


def _wrap(argv: Sequence[str], job: JobDir, limits: Limits, hide: Sequence[Path],
          readable: Sequence[Path], environment: Mapping[str, str]
          ) -> tuple[list[str], dict[str, str]]:
    """The command line that runs ``argv`` in the box, and the launcher's environment."""
    iso = isolation()
    if iso.kind == "bwrap":
        bwrap = shutil.which("bwrap")
        assert bwrap is not None
        return [*_bwrap_argv(bwrap, job, limits, hide, readable, environment), *argv], \
            dict(LAUNCHER_ENV)
    if iso.kind == "unshare":
        unshare, env = shutil.which("unshare"), shutil.which("env", path=SAFE_PATH) or "env"
        assert unshare is not None
        pairs = [f"{k}={v}" for k, v in environment.items()]
        return [*_unshare_argv(unshare), env, "-i", "--", *pairs, *argv], dict(LAUNCHER_ENV)
    return list(argv), dict(environment)


# --------------------------------------------------------------------------------------
# Between fork and exec
# --------------------------------------------------------------------------------------

def _become(uid: int) -> None:
    """Give up root for ``uid`` (and a group of the same number), no supplementary groups;
    the process stays dumpable so that bubblewrap can set up its user namespace."""
    os.setgroups([])
    os.setresgid(uid, uid, uid)
    os.setresuid(uid, uid, uid)
    _libc.prctl(4, 1, 0, 0, 0)  # PR_SET_DUMPABLE


def _user_processes() -> int:
    """How many processes this user runs now (``RLIMIT_NPROC`` counts them all)."""
    me = os.getuid()
    count = 0
    with contextlib.suppress(OSError):
        for entry in os.scandir("/proc"):
            if entry.name.isdigit():
                with contextlib.suppress(OSError):
                    count += entry.stat().st_uid == me
    return count


def _set_limits(limits: Limits, tree: str, nproc: int | None) -> None:
    """The kernel's per-process limits. Under a cgroup memory is the tree's, so the
    address space is not limited per process (a runtime that reserves much still runs)."""
    cpu = max(1, round(limits.cpu_seconds))
    out = limits.output_mb * 1024 * 1024
    # the soft CPU limit sends SIGXCPU (which says why); the hard one, a second later, KILL
    rules = [(resource.RLIMIT_CPU, cpu, cpu + 1), (resource.RLIMIT_FSIZE, out, out),
             (resource.RLIMIT_CORE, 0, 0)]
    if tree == "rlimit":
        mem = limits.memory_mb * 1024 * 1024
        rules.append((resource.RLIMIT_AS, mem, mem))
    if nproc is not None:
        rules.append((resource.RLIMIT_NPROC, nproc, nproc))
    for which, soft, hard in rules:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(which, (soft, hard))


def _child_setup(cgroup: Cgroup | None, limits: Limits, tree: str, uid: int | None,
                 nproc: int | None) -> None:
    if cgroup is not None:
        cgroup.join()
    _set_limits(limits, tree, nproc)
    if uid is not None:
        _become(uid)


# --------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------

def _kill_user(uid: int) -> None:
    """SIGKILL every process of the box's own user (without a cgroup, what left the
    program's session is found so): ``kill -KILL -1`` run as that user."""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        subprocess.run(["kill", "-KILL", "-1"], stdin=subprocess.DEVNULL,
                       capture_output=True, timeout=30, check=False,
                       preexec_fn=lambda: _become(uid))


def _job_for(workdir: Path) -> JobDir:
    job = _JOBS.get(Path(workdir))
    if job is None:
        raise ValueError(f"{workdir}: not a job directory (make it with sandbox.job_dir)")
    return job


def run(argv: Sequence[str], workdir: Path, limits: Limits, *,
        hide: Sequence[Path] = (), readable: Sequence[Path] = (),
        env: Mapping[str, str] | None = None) -> Completed:
    """Run ``argv`` in ``workdir`` (from :func:`job_dir`) in a box with ``limits``.
    ``hide``: folders that must look empty to it where they would be visible;
    ``readable``: its own files and folders (bound read-only, unless renderconf's own).
    Never raises for the program's sake (a program that cannot be started ends with
    status 127 and says why on stderr)."""
    job = _job_for(workdir)
    iso = isolation()
    environment = {"PATH": SAFE_PATH, "HOME": str(workdir), "TMPDIR": str(workdir),
                   "LANG": "C.UTF-8", **(env or {})}
    cgroup: Cgroup | None = None
    if iso.tree != "rlimit":
        found = _cgroup_parents()
        if found is not None:
            with contextlib.suppress(OSError):
                cgroup = Cgroup.create(found[0], found[1], limits.memory_mb,
                                       _process_cap(limits))
    if cgroup is None:  # RLIMIT_NPROC counts the user's processes: a fresh user has none
        base = 0 if job.uid is not None else _user_processes()
        nproc = base + _process_cap(limits)
    else:
        nproc = None
    try:
        command, launcher_env = _wrap(argv, job, limits, hide, readable, environment)
        return _run_boxed(command, job, limits, launcher_env, cgroup, nproc)
    finally:
        if cgroup is not None:
            cgroup.remove()


class _Tail(threading.Thread):
    """Reads a pipe to its end, keeping only the last :data:`TAIL_CHARS` characters: what
    a program prints costs no disk and bounded memory, however much it prints."""

    def __init__(self, pipe: IO[bytes]) -> None:
        super().__init__(daemon=True)
        self.pipe = pipe
        self.kept = bytearray()

    def run(self) -> None:
        keep = 4 * TAIL_CHARS  # a UTF-8 character is at most 4 bytes
        with contextlib.suppress(OSError, ValueError):
            while chunk := self.pipe.read1(1 << 16):
                self.kept += chunk
                del self.kept[:-keep]

    def text(self) -> str:
        self.join(30)  # EOF came when the box was killed; a stray holder is not waited on
        return bytes(self.kept).decode("utf-8", errors="replace")[-TAIL_CHARS:]


class _Overtime:
    """A timer that kills a box's process group once ``seconds`` have passed and the
    process is still running (``fired`` then set): the caller waits on the process
    itself, and learns that it ended the moment it does."""

    def __init__(self, pid: int, seconds: float) -> None:
        self.pid = pid
        self.fired = threading.Event()
        self._timer = threading.Timer(seconds, self._kill)
        self._timer.daemon = True
        self._timer.start()

    def _running(self) -> bool:
        """Whether the process has not ended yet (looked at, not reaped: WNOWAIT)."""
        try:
            return os.waitid(os.P_PID, self.pid,
                             os.WEXITED | os.WNOHANG | os.WNOWAIT) is None
        except ChildProcessError:  # reaped already: it ended
            return False

    def _kill(self) -> None:
        if self._running():
            self.fired.set()
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, signal.SIGKILL)

    def cancel(self) -> None:
        self._timer.cancel()
        self._timer.join()  # a kill under way is finished before the caller reads fired


def _run_boxed(argv: list[str], job: JobDir, limits: Limits, environment: dict[str, str],
               cgroup: Cgroup | None, nproc: int | None) -> Completed:
    tree = isolation().tree if cgroup is not None else "rlimit"
    t0 = time.perf_counter()
    try:
        proc = subprocess.Popen(
            argv, cwd=job.path, env=environment, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
            preexec_fn=lambda: _child_setup(cgroup, limits, tree, job.uid, nproc))
    except OSError as exc:
        return Completed(127, False, 0.0, "", f"cannot start {argv[0]!r}: "
                         f"{exc.strerror or exc}")
    except subprocess.SubprocessError as exc:  # the set-up between fork and exec
        return Completed(127, False, 0.0, "", f"cannot start {argv[0]!r}: {exc}")
    assert proc.stdout is not None and proc.stderr is not None
    out, err = _Tail(proc.stdout), _Tail(proc.stderr)
    out.start()
    err.start()
    over = _Overtime(proc.pid, limits.wall_s)
    try:
        proc.wait()  # blocked in waitpid until it ends or the timer kills it: no polling
    finally:
        over.cancel()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)  # it and whatever it started
        if cgroup is not None:
            cgroup.kill()  # and whatever left its session
        elif job.uid is not None:
            _kill_user(job.uid)
        proc.wait()
    seconds = time.perf_counter() - t0
    stdout, stderr = out.text(), err.text()
    for pipe in (proc.stdout, proc.stderr):
        with contextlib.suppress(OSError):
            pipe.close()
    timed_out = over.fired.is_set()
    return Completed(None if timed_out else proc.returncode, timed_out, seconds,
                     stdout, stderr,
                     out_of_memory=cgroup is not None and cgroup.out_of_memory(),
                     process_limit_hit=cgroup is not None and cgroup.process_limit_hit())
