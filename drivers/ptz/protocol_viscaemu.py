"""pyserial URL handler ``viscaemu://<model>[?baud=9600&time_scale=1&latency_s=0.002]``: a simulated head.

Opening the URL starts a private :class:`ViscaEmulator` of that profile on a pty and opens the pty as the port;
closing the port stops the emulator. So a daemon or test configured with a PTZ port URL runs the real VISCA
driver against an emulated camera with no other change (DESIGN.md: "a simulated head can register its own
pyserial URL handler"). Registered with the viscaip:// handler by ``camnet.drivers.ptz.visca_serial``.
"""

from __future__ import annotations

import urllib.parse

import serial
from serial.serialutil import SerialException


class Serial(serial.Serial):
    """A pty-backed port whose other end is an emulator started (and stopped) with the port."""

    _emulator = None

    def open(self) -> None:
        from camnet.drivers.ptz.emulator import ViscaEmulator
        from camnet.drivers.ptz.profiles import load_profile

        from camnet.errors import CamnetError

        url = self._port
        parts = urllib.parse.urlsplit(url)
        model = parts.netloc or parts.path.strip("/")
        opts = {"baud": None, "time_scale": 1.0, "latency_s": None}
        for key, values in urllib.parse.parse_qs(parts.query, True).items():
            if key not in opts:
                raise SerialException(f"viscaemu:// option {key!r} unknown (expected baud, time_scale, latency_s)")
            try:
                opts[key] = float(values[0]) if key != "baud" else int(values[0])
            except ValueError:
                raise SerialException(f"viscaemu:// option {key}={values[0]!r} is not a number") from None
        try:
            emu = ViscaEmulator(
                load_profile(model),
                baud=opts["baud"],
                time_scale=opts["time_scale"],
                processing_latency_s=opts["latency_s"],
            ).start()
        except CamnetError as e:
            raise SerialException(f"viscaemu://{model}: {e}") from None
        self._emulator = emu
        self._port = self.portstr = emu.port  # the posix Serial opens `portstr`
        try:
            super().open()
        except Exception:
            emu.close()
            self._emulator = None
            raise
        finally:
            self._port = self.portstr = url

    @property
    def emulator(self):
        """The emulator behind this port (for tests: state(), inject_fault())."""
        return self._emulator

    def close(self) -> None:
        super().close()
        if self._emulator is not None:
            self._emulator.close()
            self._emulator = None
