"""A command submission's working copy and its build, in the sandbox (docs/security.md).

The submission's folder is copied into a job directory of the sandbox (the original is
never written), its ``build`` runs there under the same confinement as its renders (no
network, the other submissions and the grader's outputs out of sight, a scrubbed
environment), and what the build left is then sealed read-only for every render.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Sequence
from pathlib import Path

from renderconf.running import sandbox

from .submission import Submission

#: what a build may use besides its time (a compiler needs more than a render)
BUILD_MEMORY_MB = 4096
BUILD_OUTPUT_MB = 1024
DEFAULT_BUILD_TIMEOUT_S = 300.0


def build_limits(timeout_s: float) -> sandbox.Limits:
    """A build's limits: ``timeout_s`` of wall and CPU time, :data:`BUILD_MEMORY_MB` of
    memory, :data:`BUILD_OUTPUT_MB` of files."""
    return sandbox.Limits(wall_s=timeout_s, cpu_s=timeout_s, memory_mb=BUILD_MEMORY_MB,
                          output_mb=BUILD_OUTPUT_MB)


def stage_copy(sub: Submission, stack: contextlib.ExitStack, build_timeout_s: float
               ) -> tuple[Path | None, str]:
    """A command submission's working copy, for its build and its renders: its folder
    copied into a job directory of the sandbox (its files then readable by the box's user
    whatever their modes; the original never written), removed when ``stack`` closes.
    (the copy, "") or (None, why it could not be copied)."""
    try:
        return stack.enter_context(sandbox.job_dir(build_limits(build_timeout_s),
                                                   copy_of=sub.folder)), ""
    except OSError as exc:  # shutil.Error too: a file it could not read, a full copy
        return None, f"cannot copy the submission for grading: {exc}"


def run_build(sub: Submission, folder: Path, log_path: Path, timeout_s: float,
              hide: Sequence[Path] = ()) -> str:
    """Run the submission's ``build`` (``/bin/sh -c BUILD``) in ``folder`` (its copy, from
    :func:`stage_copy`), in the same sandbox as its renders (renderconf.running.sandbox: no
    network, ``hide`` out of sight, a scrubbed environment) with ``timeout_s`` of wall and
    CPU time; "" when it worked, else why not. What it printed (the tails of stdout and
    stderr) goes to ``log_path``."""
    assert sub.build is not None
    done = sandbox.run(["/bin/sh", "-c", sub.build], folder, build_limits(timeout_s),
                       hide=[Path(h) for h in hide])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_path.write_text(f"$ {sub.build}\n{done.stdout}{done.stderr}", encoding="utf-8")
    if done.timed_out:
        return f"build timed out after {timeout_s:g} s (see build.log)"
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:]
        return (f"build failed: {sub.build!r} exited with status {done.returncode}"
                + (f" ({tail[0][:200]})" if tail else "") + " (see build.log)")
    return ""


def sealed(copy: Path) -> str:
    """Make what the build left read-only to every render (sandbox.seal); "" when done,
    else why it could not be (the submission's doing: a tree nested past any depth)."""
    try:
        sandbox.seal(copy)
    except RecursionError:
        return (f"the build left folders nested too deep to read (over "
                f"{sys.getrecursionlimit()} levels)")
    except OSError as exc:
        return f"the build left what cannot be read: {exc}"
    return ""
