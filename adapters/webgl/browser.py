"""One headless Chromium and one page for the ``webgl`` target, through Playwright's sync API.

The browser runs with ANGLE on SwiftShader (the flags of :data:`FLAGS`), a private profile
folder (and XDG cache and runtime folders, where unset) removed at :meth:`Browser.close`,
and no network: the page (``page.html`` and
``page.js`` of this package) is loaded with ``page.set_content``. Every call is one
``page.evaluate`` with JSON in and out, bounded by :data:`CALL_TIMEOUT_S`: Playwright's
``evaluate`` takes no timeout and a shader that loops blocks the page, so a watchdog kills
Chromium's process group (the browser's pid is the one its profile's ``SingletonLock`` link
names) and the call raises :class:`PageError`, as it does when the page crashes.
"""

from __future__ import annotations

import importlib.resources
import os
import shutil
import signal
import tempfile
import threading
from typing import Any

#: where Debian installs Chromium; ``RENDERCONF_CHROMIUM`` names another executable
CHROMIUM = "/usr/bin/chromium"
#: headless, software WebGL 2 (ANGLE on SwiftShader's Vulkan), nothing that reaches out
FLAGS = ("--headless", "--no-sandbox", "--use-angle=swiftshader", "--use-gl=angle",
         "--enable-unsafe-swiftshader", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
         "--disable-dev-shm-usage")
#: the WebGL extensions the target asks for (docs/targets/webgl.md)
EXTENSIONS = ("EXT_color_buffer_float", "EXT_float_blend", "NV_shader_noperspective_interpolation",
              "WEBGL_debug_renderer_info")
#: generous: a busy machine starts Chromium in seconds, not minutes
TIMEOUT_MS = 120_000
#: the longest one page call may take: a case's draws take milliseconds to seconds on
#: SwiftShader, and the runner gives a whole case 120 s
CALL_TIMEOUT_S = 60.0


class PageError(Exception):
    """The page did not answer: it crashed, Chromium exited, or a call outran its bound
    (and Chromium was killed). The browser is unusable after it."""


def executable() -> str:
    """The Chromium to launch: ``RENDERCONF_CHROMIUM`` or :data:`CHROMIUM`."""
    return os.environ.get("RENDERCONF_CHROMIUM", CHROMIUM)


def _page_source() -> str:
    """``page.html`` with ``page.js`` inlined (package data; no file or network access)."""
    here = importlib.resources.files("renderconf.adapters.webgl")
    html = (here / "page.html").read_text()
    script = (here / "page.js").read_text()
    return html.replace("</body>", f"<script>\n{script}\n</script>\n</body>")


class Browser:
    """Chromium with the target's page loaded; :meth:`call` runs ``RC.<name>(arg)``."""

    def __init__(self, call_timeout_s: float = CALL_TIMEOUT_S) -> None:
        self.call_timeout_s = call_timeout_s
        self._timed_out = False
        self._folder = tempfile.mkdtemp(prefix="renderconf-webgl-")
        self._env = self._environment()
        self._playwright: Any = None
        self._context: Any = None
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    def _environment(self) -> dict[str, str]:
        """Chromium's environment: this process's, with ``XDG_CACHE_HOME`` and
        ``XDG_RUNTIME_DIR`` in the private folder where they are unset (this process's own
        environment is left as it is)."""
        env = dict(os.environ)
        for var, sub in (("XDG_CACHE_HOME", "cache"), ("XDG_RUNTIME_DIR", "run")):
            if not env.get(var):
                env[var] = os.path.join(self._folder, sub)
                os.makedirs(env[var], mode=0o700)
        return env

    def _start(self) -> None:
        from playwright.sync_api import sync_playwright

        self._playwright = sync_playwright().start()
        self._context = self._playwright.chromium.launch_persistent_context(
            os.path.join(self._folder, "profile"), executable_path=executable(),
            args=list(FLAGS), headless=True, timeout=TIMEOUT_MS, env=self._env)
        self.version = str(self._context.browser.version if self._context.browser else "")
        self._page = self._context.new_page()
        self._page.set_default_timeout(TIMEOUT_MS)
        self._page.set_content(_page_source())

    def call(self, name: str, arg: Any) -> Any:
        """``RC[name](arg)`` in the page; the JSON value it returns. PageError when the page
        crashed or Chromium exited, or after :attr:`call_timeout_s` (Chromium killed)."""
        from playwright.sync_api import Error

        watchdog = threading.Timer(self.call_timeout_s, self._kill)
        watchdog.start()
        try:
            return self._page.evaluate(f"(arg) => window.RC.{name}(arg)", arg)
        except Error as exc:
            if self._timed_out:
                raise PageError(f"the page did not answer within {self.call_timeout_s:g} s "
                                "(a shader that does not finish?); Chromium was killed") from exc
            if "crash" in str(exc).lower():
                raise PageError(f"the page crashed ({exc.message})") from exc
            raise PageError(f"the browser failed: {exc.message}") from exc
        finally:
            watchdog.cancel()

    def _browser_pid(self) -> int | None:
        """Chromium's browser process: the pid its ``SingletonLock`` link names
        (``HOST-PID``), None where there is none."""
        try:
            target = os.readlink(os.path.join(self._folder, "profile", "SingletonLock"))
            return int(target.rpartition("-")[2])
        except (OSError, ValueError):
            return None

    def _kill(self) -> None:
        """The watchdog: SIGKILL to Chromium's process group (Playwright starts it as a
        group leader; the GPU process running the shader is in it), else to the browser."""
        self._timed_out = True
        pid = self._browser_pid()
        if pid is None:
            return
        try:
            if os.getpgid(pid) == pid:
                os.killpg(pid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGKILL)
        except OSError:
            pass  # already gone

    def close(self) -> None:
        """Close the page, the browser and Playwright (each even when the one before it
        raises); remove the profile folder."""
        try:
            if self._context is not None:
                self._context.close()
        finally:
            try:
                if self._playwright is not None:
                    self._playwright.stop()
            finally:
                self._context = self._playwright = None
                shutil.rmtree(self._folder, ignore_errors=True)
