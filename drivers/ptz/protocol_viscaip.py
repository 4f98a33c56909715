"""pyserial URL handler ``viscaip://host:port``: Sony VISCA over IP (UDP, 8-byte header) as a serial port.

Registered by ``camnet.drivers.ptz.visca_serial`` (it appends ``camnet.drivers.ptz`` to pyserial's
``protocol_handler_packages``), so ``ViscaPtz("viscaip://192.168.0.100:52381", ...)`` works. Each VISCA packet
written is sent as one datagram: payload type ``01 10`` for inquiries (byte 1 = 09), ``01 00`` for commands,
then the payload length and a 32-bit sequence number. A packet written again before any reply arrived is a
retry and keeps its sequence number (Sony: "on a timeout, resend with the same sequence number", so the camera
does not execute it twice). Replies (``01 11``) are unwrapped into the read stream; other datagrams (a malformed
header, a type the port does not read) are dropped and counted in ``dropped_datagrams``. On open the sequence is
reset with the control command RESET (``02 00``, payload ``01``). Query options: ``reset=0`` skips the reset.
"""

from __future__ import annotations

import contextlib
import select
import socket
import time
import urllib.parse

from camnet.drivers.ptz import codec
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, Timeout

TYPE_COMMAND, TYPE_INQUIRY, TYPE_REPLY = codec.IP_TYPE_COMMAND, codec.IP_TYPE_INQUIRY, codec.IP_TYPE_REPLY
TYPE_CONTROL, TYPE_CONTROL_REPLY = codec.IP_TYPE_CONTROL, codec.IP_TYPE_CONTROL_REPLY
wrap, unwrap = codec.ip_wrap, codec.ip_unwrap


class Serial(SerialBase):
    """VISCA over IP as a pyserial port (UDP; every setting of a serial line is ignored)."""

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        host, port, reset = self.from_url(self.portstr)
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.connect((host, port))
            self._sock.setblocking(False)
        except OSError as e:
            self._sock = None
            raise SerialException(f"could not open viscaip://{host}:{port}: {e}") from None
        self._rx = bytearray()
        self._tx = bytearray()
        self._seq = 0
        self._last_packet: bytes | None = None
        self._replied = True
        self.dropped_datagrams = 0
        self.is_open = True
        if reset:
            self._sock.send(wrap(TYPE_CONTROL, 0, b"\x01"))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                if self._pump(deadline - time.monotonic(), want_control=True):
                    break
            else:
                self.close()
                raise SerialException(f"no VISCA-over-IP reply to RESET from {host}:{port}")
            self._seq = 0

    def from_url(self, url: str) -> tuple[str, int, bool]:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "viscaip" or not parts.hostname or parts.port is None:
            raise SerialException(f"expected viscaip://<host>:<port>[?reset=0|1], got {url!r}")
        reset = True
        for option, values in urllib.parse.parse_qs(parts.query, True).items():
            if option == "reset" and values[0] in ("0", "1"):
                reset = values[0] == "1"
            else:
                raise SerialException(f"viscaip:// option {option}={values[0]!r} unknown (expected reset=0|1)")
        return parts.hostname, parts.port, reset

    def _reconfigure_port(self) -> None:
        pass  # baud rate, parity, ... mean nothing over UDP

    def close(self) -> None:
        if self.is_open:
            if self._sock is not None:
                with contextlib.suppress(OSError):
                    self._sock.close()
                self._sock = None
            self.is_open = False

    def _pump(self, timeout_s: float, want_control: bool = False) -> bool:
        """Receive datagrams for up to timeout_s; True once a reply (or control reply) has arrived."""
        got = False
        end = time.monotonic() + max(0.0, timeout_s)
        while True:
            ready, _, _ = select.select([self._sock], [], [], max(0.0, end - time.monotonic()) if not got else 0)
            if not ready:
                return got
            try:
                d = self._sock.recv(2048)
            except (BlockingIOError, ConnectionRefusedError):
                return got
            msg = unwrap(d)
            if msg is None:  # length field outside 1..16 or not the payload's
                self.dropped_datagrams += 1
                continue
            ptype, _seq, payload = msg
            if ptype == TYPE_REPLY:
                self._rx.extend(payload)
                self._replied = True
                if not want_control:
                    got = True
            elif ptype == TYPE_CONTROL_REPLY and want_control:
                got = True
            else:
                self.dropped_datagrams += 1

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._pump(0.0)
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        timeout = Timeout(self._timeout)
        while len(self._rx) < size and not timeout.expired():
            self._pump(timeout.time_left() if self._timeout is not None else 1.0)
        out, self._rx = bytes(self._rx[:size]), self._rx[size:]
        return out

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._tx.extend(data)
        while b"\xff" in self._tx:
            i = self._tx.index(b"\xff")
            packet, self._tx = bytes(self._tx[: i + 1]), self._tx[i + 1 :]
            if packet == self._last_packet and not self._replied:
                seq = self._seq  # a retry: same sequence number
            else:
                self._seq = (self._seq + 1) & 0xFFFFFFFF
                seq = self._seq
            ptype = TYPE_INQUIRY if len(packet) > 1 and packet[1] == 0x09 else TYPE_COMMAND
            try:
                self._sock.send(wrap(ptype, seq, packet))
            except OSError as e:
                raise SerialException(f"viscaip send failed: {e}") from None
            self._last_packet, self._replied = packet, False
        return len(data)

    def reset_input_buffer(self) -> None:
        if self.is_open:
            self._pump(0.0)
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        if self.is_open:
            self._tx.clear()
