"""Fixtures for the PTZ tests: emulators and drivers that are always closed, with a thread/fd leak check."""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import pytest
from camnet.drivers.ptz.emulator import ViscaCameraModel, ViscaEmulator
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


class _PtyResponder:
    """A raw pty whose far end is a thread answering each packet (``answer(packet, now_s) -> bytes``) and calling
    ``tick(now_s) -> bytes`` between packets. Packets end at FF, as VISCA frames them."""

    def __init__(self, answer, tick=lambda now_s: b"", *, frame: bool = True) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self._master, self._slave = master, slave
        self.port = os.ttyname(slave)
        self._answer, self._tick, self._frame = answer, tick, frame
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"pty-responder-{self.port}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.005)
            out = bytearray(self._tick(time.monotonic()))
            if ready:
                data = os.read(self._master, 4096)
                if not self._frame:
                    out += self._answer(data, time.monotonic())
                for b in data if self._frame else b"":
                    buf.append(b)
                    if b == 0xFF:
                        out += self._answer(bytes(buf), time.monotonic())
                        buf.clear()
            if out:
                os.write(self._master, bytes(out))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        os.close(self._master)
        os.close(self._slave)


@pytest.fixture
def echo_adapter(no_leaks):
    """A serial line with no camera whose adapter echoes every byte it is sent (a loopback plug, or an RS-485
    adapter that hears itself); yields its pty path."""
    line = _PtyResponder(lambda data, now_s: data, frame=False)
    yield line.port
    line.close()


@pytest.fixture
def make_chain(no_leaks):
    """make_chain(*models, time_scale=20) -> pty path of a VISCA daisy chain of emulated cameras.

    The chain is a one-direction ring (visca.md §3.2): AddressSet and the IF_Clear broadcast pass through every
    camera in turn (each takes the next address), a packet for camera x is answered by camera x alone."""
    lines: list[_PtyResponder] = []

    def make(*models: str, time_scale: float = 20.0) -> str:
        t0 = time.monotonic()
        cams = [ViscaCameraModel(load_profile(m), address=i + 1) for i, m in enumerate(models)]

        def answer(packet: bytes, now_s: float) -> bytes:
            t = (now_s - t0) * time_scale
            if packet[0] != 0x88:
                return b"".join(r for cam in cams for _, r in cam.handle(packet, t))
            for cam in cams:  # a broadcast: each camera's reply is the next camera's input
                packet = b"".join(r for _, r in cam.handle(packet, t))
            return packet

        def tick(now_s: float) -> bytes:
            t = (now_s - t0) * time_scale
            return b"".join(r for cam in cams for _, r in cam.advance(t))

        lines.append(_PtyResponder(answer, tick))
        return lines[-1].port

    yield make
    for line in lines:
        line.close()
