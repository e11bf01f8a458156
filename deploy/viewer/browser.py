"""A headless system Chromium driven by Playwright, for screenshots of the viewer.

Playwright's own browser downloads are never used: the browser is the system's
(``SMARTSWARM_CHROMIUM`` if set, else ``chromium``, ``chromium-browser`` or
``google-chrome`` on the PATH; Debian: ``apt-get install chromium``).
"""
from __future__ import annotations

import os
import shutil

CANDIDATES = ("chromium", "chromium-browser", "google-chrome")


class BrowserError(RuntimeError):
    """No usable browser (or Playwright) here; the message says what to install."""


def find_chromium() -> str:
    """Path of the system Chromium; raises :class:`BrowserError`."""
    env = os.environ.get("SMARTSWARM_CHROMIUM")
    if env:
        if not os.access(env, os.X_OK):
            raise BrowserError(f"SMARTSWARM_CHROMIUM: {env!r} is not an executable")
        return env
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    raise BrowserError("no Chromium found (looked for SMARTSWARM_CHROMIUM, "
                       f"{', '.join(CANDIDATES)}); on Debian: apt-get install chromium")


def launch(playwright: object) -> object:
    """A headless browser of ``playwright`` (``sync_playwright()`` started) on the system
    Chromium."""
    return playwright.chromium.launch(  # type: ignore[attr-defined]
        executable_path=find_chromium(), headless=True,
        args=["--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu"])


def screenshot(url: str, out: str, width: int = 1280, height: int = 800,
               timeout: float = 60.0) -> str:
    """Open the viewer at ``url``, wait until it has drawn, save a PNG to ``out``."""
    try:
        from playwright.sync_api import sync_playwright
    except ModuleNotFoundError:
        raise BrowserError("playwright is not installed: pip install 'smartswarm[view]'") from None
    with sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url, timeout=timeout * 1000)
            page.wait_for_function("window.viewer && window.viewer.ready && window.viewer.robotsDrawn > 0",
                                   timeout=timeout * 1000)
            page.screenshot(path=out)
        finally:
            browser.close()
    return out
