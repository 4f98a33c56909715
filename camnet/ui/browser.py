"""Debian's Chromium, headless, driven by selenium through Debian's chromedriver: what the page's browser test, its
benchmark and the screenshot script open the page in (docs/ui.md, "Tests"). Nothing is downloaded: both binaries
are the system's (apt-get install chromium chromium-driver; scripts/browser.sh), and selenium is told where they
are, so its own driver manager never runs."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from camnet.errors import CamnetError

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
# headless on a machine without a GPU or a network: software WebGL for plotly's 3-D scene, and nothing that
# reaches out (QUIC, background networking, component updates, sync, first-run pages)
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--disable-dev-shm-usage", "--hide-scrollbars")


class BrowserMissingError(CamnetError, FileNotFoundError):
    pass


class HeadlessChromium:
    """A headless Chromium session (selenium's `driver`) with a fresh profile directory; `close()` quits it and
    removes the profile. Use as a context manager."""

    def __init__(self, width_px: int = 1400, height_px: int = 1800) -> None:
        missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
        if missing:
            raise BrowserMissingError(f"the browser test needs Debian's chromium and chromium-driver: "
                                      f"{', '.join(missing)} not found (bash scripts/browser.sh, or apt-get install "
                                      "-y chromium chromium-driver)")
        try:
            from selenium import webdriver
            from selenium.webdriver.chrome.service import Service
        except ModuleNotFoundError:
            raise BrowserMissingError("the browser test needs selenium (camnet's dev requirements: "
                                      "bash scripts/setup.sh)") from None
        self.profile = tempfile.mkdtemp(prefix="camnet-chromium-")
        opts = webdriver.ChromeOptions()
        opts.binary_location = str(CHROMIUM)
        for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={self.profile}", f"--window-size={width_px},{height_px}"):
            opts.add_argument(flag)
        try:
            self.driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
        except Exception:
            shutil.rmtree(self.profile, ignore_errors=True)
            raise
        self.driver.set_script_timeout(30)

    def js(self, script: str, *args):
        return self.driver.execute_script(script, *args)

    def close(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> HeadlessChromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
