"""Fixtures for the PTZ tests: emulators and drivers that are always closed, with a thread/fd leak check."""

from __future__ import annotations

import os
import threading
import time

import pytest
from camnet.drivers.ptz.emulator import ViscaEmulator
from camnet.drivers.ptz.profiles import load_profile
from camnet.drivers.ptz.visca_serial import ViscaPtz


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.fixture
def no_leaks():
    """Fail the test if it leaves threads or file descriptors behind."""
    threads0, fds0 = threading.active_count(), _open_fds()
    yield
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and (threading.active_count() > threads0 or _open_fds() > fds0):
        time.sleep(0.02)
    assert threading.active_count() <= threads0, [t.name for t in threading.enumerate()]
    assert _open_fds() <= fds0, os.listdir("/proc/self/fd")


@pytest.fixture
def make_head(no_leaks):
    """make_head(model, *, baud=0, time_scale=20, driver_kw={}, driver=True, **emulator_kw) -> (emu, driver).

    Defaults favour fast tests (no wire timing, fast motion, no inter-command spacing); timing tests pass
    baud=9600 and time_scale=1 explicitly.
    """
    opened: list = []

    def make(
        model: str = "evi-d70",
        *,
        baud: int = 0,
        time_scale: float = 20.0,
        driver_kw: dict | None = None,
        url: str | None = None,
        driver: bool = True,
        **emu_kw,
    ):
        prof = load_profile(model)
        emu = ViscaEmulator(prof, baud=baud, time_scale=time_scale, **emu_kw).start()
        opened.append(emu)
        if not driver:  # the test brings its own client on the pty
            return emu, None
        kw = {"command_spacing_s": 0.0, "inquiry_spacing_s": 0.0, "baud": baud or 9600}
        kw.update(driver_kw or {})
        drv = ViscaPtz(emu.tcp_url if url == "tcp" else (url or emu.port), prof, **kw)
        opened.append(drv)
        return emu, drv

    yield make
    for obj in reversed(opened):
        obj.close()
