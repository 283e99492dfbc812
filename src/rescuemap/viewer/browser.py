"""Headless Chromium driven by Playwright: what snapshots, the browser tests and the benchmark share.

Uses Debian's ``chromium`` (found on ``PATH``) with software WebGL (SwiftShader); Playwright downloads
nothing. The browser gets a fresh profile and its own ``HOME`` and XDG folders in a temporary directory, so
it writes nothing into the user's home.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rescuemap.checks import check_int
from rescuemap.errors import ConfigError

__all__ = ["CHROMIUM_FLAGS", "chromium_path", "headless_page", "wait_until_ready"]

#: Flags under which WebGL2 renders in software on a machine without a GPU or display.
CHROMIUM_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--hide-scrollbars",
    "--force-color-profile=srgb",
)


def chromium_path() -> str:
    """Path of the Chromium executable.

    Raises:
        ConfigError: there is none on ``PATH``; the message names the package to install.
    """
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    raise ConfigError("no chromium executable on PATH: install Debian's chromium (apt-get install chromium)")


@contextmanager
def headless_page(width: int = 1280, height: int = 800) -> Iterator[Any]:
    """A Playwright page of ``width`` x ``height`` CSS pixels (device scale 1) in headless Chromium.

    Raises:
        ConfigError: ``width`` or ``height`` is not an integer within [16, 8192], or Playwright or Chromium
            is missing.
    """
    check_int("width", width, 16, 8192)
    check_int("height", height, 16, 8192)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as err:  # pragma: no cover - playwright is installed with the project
        raise ConfigError("the viewer's headless rendering needs the Python package playwright") from err
    exe = chromium_path()
    with tempfile.TemporaryDirectory(prefix="rescuemap-chromium-") as home:
        env: dict[str, str | float | bool] = dict(os.environ)
        for key, sub in (("HOME", ""), ("XDG_CONFIG_HOME", "config"), ("XDG_CACHE_HOME", "cache")):
            path = os.path.join(home, sub)
            os.makedirs(path, exist_ok=True)
            env[key] = path
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=list(CHROMIUM_FLAGS), env=env, headless=True)
            try:
                context = browser.new_context(
                    viewport={"width": width, "height": height}, device_scale_factor=1, accept_downloads=True
                )
                page = context.new_page()
                yield page
                context.close()
            finally:
                browser.close()


def wait_until_ready(page: Any, timeout_s: float = 60.0) -> None:
    """Wait until the viewer page has drawn its first frame.

    Raises:
        ConfigError: the page reported an error instead (its message follows).
    """
    done = "() => document.body && ['1', 'error'].includes(document.body.dataset.ready)"
    page.wait_for_function(done, timeout=timeout_s * 1000)
    error = page.evaluate("() => window.rescuemap && window.rescuemap.error")
    if error:
        raise ConfigError(f"the viewer page failed: {error}")
