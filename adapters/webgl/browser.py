"""One headless Chromium and one page for the ``webgl`` target, through Playwright's sync API.

The browser runs with ANGLE on SwiftShader (the flags of :data:`FLAGS`), a private profile
folder (and XDG cache and runtime folders, where unset) removed at :meth:`Browser.close`,
and no network: the page (``page.html`` and
``page.js`` of this package) is loaded with ``page.set_content``. Every call is one
``page.evaluate`` with JSON in and out.
"""

from __future__ import annotations

import importlib.resources
import os
import shutil
import tempfile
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

    def __init__(self) -> None:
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
        """``RC[name](arg)`` in the page; the JSON value it returns."""
        return self._page.evaluate(f"(arg) => window.RC.{name}(arg)", arg)

    def close(self) -> None:
        """Close the page, the browser and Playwright; remove the profile folder."""
        try:
            if self._context is not None:
                self._context.close()
            if self._playwright is not None:
                self._playwright.stop()
        finally:
            self._context = self._playwright = None
            shutil.rmtree(self._folder, ignore_errors=True)
