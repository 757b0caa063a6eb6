"""The long-lived Blender worker as seen from the suite: one process of the Blender
environment's Python running adapters/blender/worker.py, one request at a time.

Requests go as JSON lines to its stdin; answers come back as JSON lines on a pipe of their
own (Blender prints its log on stdout and stderr, kept in a file for error reports). A
worker that dies or runs past the timeout is killed and a :class:`RenderError` carries the
tail of Blender's log; the next request starts a fresh worker.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import IO, Any

from renderconf.adapters import RenderError

#: The environment variable naming the Blender environment (default: .venv-blender in the
#: repository root, which ``make setup`` builds).
ENV_VARIABLE = "RENDERCONF_BLENDER_ENV"
#: the worker script, run by the Blender environment's Python
WORKER = Path(__file__).with_name("worker.py")
#: how much of Blender's log an error carries
LOG_TAIL = 4000
#: How long one render may take (s): below the runner's default limit per case (120 s),
#: which adapters are not told, so that a render past it is stopped here, with Blender's
#: log, rather than by the runner killing the whole worker.
RENDER_TIMEOUT_S = 100.0
#: How long the worker may take to answer its first request (s): importing bpy, and
#: EEVEE's shader compilation on its first render, may take minutes on llvmpipe.
STARTUP_TIMEOUT_S = 300.0


def blender_env() -> Path:
    """The Blender environment: $RENDERCONF_BLENDER_ENV, else ``.venv-blender`` beside the
    suite's sources."""
    named = os.environ.get(ENV_VARIABLE)
    return Path(named) if named else Path(__file__).resolve().parents[2] / ".venv-blender"


def blender_python() -> Path:
    """The Python of the Blender environment."""
    folder = "Scripts" if sys.platform == "win32" else "bin"
    return blender_env() / folder / "python"


class Worker:
    """One Blender worker process, started on the first request and again after a crash
    or a timeout. ``timeout_s`` bounds each request unless the request names its own
    (the first ones, with their start-up allowance)."""

    def __init__(self, timeout_s: float = RENDER_TIMEOUT_S) -> None:
        self.timeout_s = float(timeout_s)
        self._proc: subprocess.Popen[str] | None = None
        self._replies: IO[str] | None = None
        self._folder: Path | None = None
        self._log: Path | None = None

    @property
    def folder(self) -> Path:
        """The worker's private folder (its caches, its runtime directory, its outputs)."""
        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="renderconf-blender-"))
        return self._folder

    def _environment(self) -> dict[str, str]:
        """The suite's environment with private XDG cache and runtime folders (Blender and
        Mesa write there, never to $HOME); an XDG_CACHE_HOME already set (the Makefile's)
        is kept, so that EEVEE's compiled shaders outlive the worker."""
        env = dict(os.environ)
        runtime = self.folder / "runtime"
        runtime.mkdir(mode=0o700, exist_ok=True)
        env["XDG_RUNTIME_DIR"] = str(runtime)
        env.setdefault("XDG_CACHE_HOME", str(self.folder / "cache"))
        env.pop("PYTHONPATH", None)  # the suite's packages are not Blender's
        return env

    def start(self) -> None:
        """Start the worker unless it runs."""
        if self._proc is not None and self._proc.poll() is None:
            return
        python = blender_python()
        if not python.exists():
            raise RenderError(f"crash: no Blender environment at {blender_env()} "
                              "(make setup builds it)")
        read_end, write_end = os.pipe()
        self._log = self.folder / "blender.log"
        with open(self._log, "w") as log:
            self._proc = subprocess.Popen(
                [str(python), str(WORKER), str(write_end), str(os.getpid())],
                stdin=subprocess.PIPE,
                stdout=log, stderr=subprocess.STDOUT, pass_fds=(write_end,), text=True,
                env=self._environment(), cwd=self.folder)
        os.close(write_end)
        self._replies = os.fdopen(read_end, "r")

    def log_tail(self) -> str:
        """The end of Blender's log."""
        if self._log is None or not self._log.exists():
            return ""
        return self._log.read_text(errors="replace")[-LOG_TAIL:]

    def request(self, message: dict[str, Any], timeout_s: float | None = None
                ) -> dict[str, Any]:
        """Send one request and wait for its answer, ``timeout_s`` at most (default the
        worker's); a dead worker or one past the timeout is stopped and reported as
        :class:`RenderError` (``crash: ...``, ``timeout: ...``) with Blender's log. An
        answer ``ok: false`` is a RenderError too."""
        limit = self.timeout_s if timeout_s is None else float(timeout_s)
        self.start()
        assert self._proc is not None and self._proc.stdin is not None
        assert self._replies is not None
        try:
            self._proc.stdin.write(json.dumps(message) + "\n")
            self._proc.stdin.flush()
        except BrokenPipeError:
            raise self._failed("crash: the Blender worker exited") from None
        ready, _, _ = select.select([self._replies], [], [], limit)
        line = self._replies.readline() if ready else None
        if line is None:
            raise self._failed(f"timeout: Blender gave no answer in {limit:g} s",
                               kill=True)
        if not line:
            raise self._failed(f"crash: the Blender worker exited "
                               f"(status {self._proc.wait()})")
        answer: dict[str, Any] = json.loads(line)
        if not answer.get("ok"):
            raise RenderError(f"crash: Blender failed: {answer.get('error')}", self.log_tail())
        return answer

    def _failed(self, message: str, kill: bool = False) -> RenderError:
        """Stop the worker (killed when ``kill``); the error with its log."""
        log = self.log_tail()
        self.stop(kill)
        return RenderError(message, log)

    def stop(self, kill: bool = False) -> None:
        """Stop the worker process (it starts again on the next request): its stdin closed
        (it ends), or killed when ``kill`` or when it has not ended 10 s later."""
        if self._proc is not None:
            if kill:
                self._proc.kill()
            if self._proc.stdin is not None:
                with contextlib.suppress(OSError):  # the worker is gone: nothing to flush
                    self._proc.stdin.close()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._proc = None
        if self._replies is not None:
            self._replies.close()
            self._replies = None

    def close(self) -> None:
        """Stop the worker and remove its folder."""
        self.stop()
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
            self._folder = None
