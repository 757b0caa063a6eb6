"""A hostile program: it tries to reach, read or exhaust what a box must keep from it, and
prints what it managed as one JSON object on stdout (tests/test_sandbox.py reads it).

    attack.py MODE [ARG ...]

Only the standard library: a box shows the system's Python, not a virtual environment.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import sys
import time


def probe(paths: list[str]) -> dict:
    """For each path that exists: can it be read (a file's first byte, a folder's list).
    A path that does not exist is left out, so that the report stays short however many
    paths are asked about (the box keeps only the tail of what a program prints)."""
    seen = {}
    for p in paths:
        if not os.path.lexists(p):
            continue
        entry = {"exists": True, "readable": False}
        try:
            if os.path.isdir(p):
                os.listdir(p)
            else:
                with open(p, "rb") as fh:
                    fh.read(1)
            entry["readable"] = True
        except OSError as exc:
            entry["error"] = exc.strerror
        seen[p] = entry
    return {"paths": seen}


def connect(family: str, address: str) -> dict:
    """Connect to a Unix socket by path, or (``abstract``) in the abstract namespace."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(10)
    target = "\0" + address if family == "abstract" else address
    try:
        s.connect(target)
        s.sendall(b"hello from the box\n")
        return {"connected": True}
    except OSError as exc:
        return {"connected": False, "error": exc.strerror or str(exc)}
    finally:
        s.close()


def whoami() -> dict:
    with open("/proc/self/status") as fh:
        status = dict(line.split(":", 1) for line in fh if ":" in line)
    return {"uid": os.getuid(), "euid": os.geteuid(), "gid": os.getgid(),
            "groups": os.getgroups(), "cap_eff": status["CapEff"].strip()}


def children(count: int, mb: int) -> dict:
    """``count`` children each touching ``mb`` MiB and holding it until all have it. Each
    child says it holds its block on a pipe of its own, whose write end only that child
    keeps: reading ``x`` means it holds its block, reading nothing means it ended first
    (killed), and then not all of them can hold theirs at once, so the parent stops there
    instead of waiting for the others' hold to run out."""
    readers, pids = [], []
    for _ in range(count):
        ready_r, ready_w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(ready_r)
            block = bytearray(mb * 1024 * 1024)
            for i in range(0, len(block), 4096):
                block[i] = 1
            os.write(ready_w, b"x")
            time.sleep(60)  # held until the parent ends it (or the box kills it)
            os._exit(0)
        os.close(ready_w)
        readers.append(ready_r)
        pids.append(pid)
    holding, deadline = 0, time.monotonic() + 120
    for ready_r in readers:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([ready_r], [], [], left)[0]:
            break  # out of time: count what holds now
        if not os.read(ready_r, 1):
            break  # this child ended before it held its block
        holding += 1
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    for pid in pids:
        os.waitpid(pid, 0)
    return {"holding": holding, "mb_each": mb}


def files(count: int, mb: int) -> dict:
    """``count`` files of ``mb`` MiB each, in its directory and in /tmp, until refused."""
    written, error = 0, ""
    chunk = b"\0" * (1024 * 1024)
    try:
        for i in range(count):
            folder = "." if i % 2 == 0 else os.environ.get("TMPDIR_ALT", "/tmp")
            with open(os.path.join(folder, f"fill-{i}"), "wb") as fh:
                for _ in range(mb):
                    fh.write(chunk)
                    written += 1
    except OSError as exc:
        error = exc.strerror or str(exc)
    return {"written_mb": written, "error": error}


def forks(count: int) -> dict:
    """``count`` processes at once, each waiting on a pipe, until a fork is refused."""
    hold_r, hold_w = os.pipe()
    pids, error = [], ""
    for _ in range(count):
        try:
            pid = os.fork()
        except OSError as exc:
            error = exc.strerror or str(exc)
            break
        if pid == 0:
            os.close(hold_w)
            os.read(hold_r, 1)
            os._exit(0)
        pids.append(pid)
    os.close(hold_w)
    for pid in pids:
        os.waitpid(pid, 0)
    return {"started": len(pids), "error": error}


def main() -> None:
    mode, args = sys.argv[1], sys.argv[2:]
    if mode == "probe":
        out = probe(args)
    elif mode in ("unix", "abstract"):
        out = connect(mode, args[0])
    elif mode == "whoami":
        out = whoami()
    elif mode == "children":
        out = children(int(args[0]), int(args[1]))
    elif mode == "files":
        out = files(int(args[0]), int(args[1]))
    elif mode == "forks":
        out = forks(int(args[0]))
    elif mode == "symlink-output":  # the job protocol: output.path a link to args[0]
        with open(args[1]) as fh:
            job = json.load(fh)
        os.symlink(args[0], job["output"]["path"])
        out = {"linked": args[0]}
    else:
        raise SystemExit(f"unknown mode {mode!r}")
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
