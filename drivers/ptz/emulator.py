"""A VISCA camera emulator: a pure camera state machine plus a pty / TCP server with serial wire timing.

`ViscaCameraModel` is sans-IO: it takes packets and the (simulated) time and returns reply bytes; it models
two command sockets, buffer full, error replies, and pan/tilt motion with per-speed-byte velocity,
acceleration and travel limits, so a Completion goes out when the move really ends. `ViscaEmulator` runs one
on a pseudo-terminal in raw mode (and optionally raw VISCA on a TCP port) in a single background thread,
releasing received bytes and sending reply bytes at the baud rate (10 bits per byte), since a pty itself
ignores the baud rate.

Behaviours not documented in the sources (visca.md §6) are choices, stated here:

* a new pan-tilt (or zoom) command while a move on that axis holds a socket overrides the move; the overridden
  command gets its Completion at that moment;
* an absolute position outside the travel limits is a syntax error (60 02); relative moves clamp at the
  limits;
* a stop (Pan-tiltDrive 03 03) is accepted whatever its speed bytes, which it clamps to the model's range: the
  manuals in visca.md do not say a model refuses one (BRC-300's refusal of speed 00, obs-ptz #40, is modelled by
  no profile); other drives with a speed byte above the maximum (or 00 on a reject_zero_speed profile) are a
  syntax error;
* continuous drive and stop commands take a socket only for an instant (ACK then Completion), so with both
  sockets held by moves they get "buffer full" — a controller must cancel a socket to stop (the driver does).
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import socket as socketlib
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from camnet.drivers.ptz import codec
from camnet.drivers.ptz.codec import (
    ERR_BUFFER_FULL,
    ERR_CANCELLED,
    ERR_MESSAGE_LENGTH,
    ERR_NO_SOCKET,
    ERR_NOT_EXECUTABLE,
    ERR_SYNTAX,
    MAX_PACKET_BYTES,
    TERMINATOR,
    Command,
    VersionInfo,
    ViscaSyntaxError,
)
from camnet.drivers.ptz.profiles import PtzProfile

from camnet.errors import DeviceError

POWER_ON_S = 2.0  # estimated initialisation time after CAM_Power On (the EVI-D70 manual quotes ~7 s to video)
FOCUS_TRAVEL_S = 1.0  # estimated: full focus travel time for Focus Direct


@dataclass
class _Axis:
    """One motion axis in raw units: trapezoidal velocity to a target, or continuous drive, within limits."""

    lo: float
    hi: float
    accel: float  # units/s^2 (math.inf = instant velocity changes)
    pos: float = 0.0
    vel: float = 0.0
    mode: str = "idle"  # idle | target | drive | stop
    target: float = 0.0
    vmax: float = 0.0
    drive_dir: int = 0
    waypoints: list[tuple[float, float]] = field(default_factory=list)  # (target, vmax) queued after this one

    @property
    def moving(self) -> bool:
        return self.mode != "idle"

    def go(self, target: float, vmax: float) -> None:
        self.mode, self.target, self.vmax = "target", min(max(target, self.lo), self.hi), vmax
        self.waypoints = []

    def drive(self, direction: int, vmax: float) -> None:
        if direction == 0:
            self.stop()
        else:
            self.mode, self.drive_dir, self.vmax, self.waypoints = "drive", direction, vmax, []

    def stop(self) -> None:
        self.waypoints = []
        self.mode = "stop" if self.vel != 0.0 else "idle"

    def step(self, dt: float) -> None:
        if self.mode == "idle":
            return
        a = self.accel
        if self.mode == "target":
            err = self.target - self.pos
            if math.isfinite(a):
                # the fastest speed that still stops on the target braking at `a` in steps of dt (the discrete
                # form of sqrt(2 a err); the continuous one, stepped explicitly, arrives ~dt·10 early)
                v_brake = a * dt * (math.sqrt(2 * abs(err) / (a * dt * dt) + 0.25) - 0.5)
            else:
                v_brake = self.vmax
            v_des = math.copysign(min(self.vmax, v_brake), err)
        elif self.mode == "drive":
            v_des = self.drive_dir * self.vmax
        else:
            v_des = 0.0
        dv = v_des - self.vel
        if math.isfinite(a):
            dv = max(-a * dt, min(a * dt, dv))
        self.vel += dv
        new = self.pos + self.vel * dt
        if self.mode == "target":
            err0, err1 = self.target - self.pos, self.target - new
            if err0 == 0 or err0 * err1 <= 0 or (abs(err1) < 0.25 and abs(self.vel) <= max(a * dt * 2, 1.0)):
                new, self.vel = self.target, 0.0
                if self.waypoints:
                    self.target, self.vmax = self.waypoints.pop(0)
                else:
                    self.mode = "idle"
        elif self.mode == "stop" and self.vel == 0.0:
            self.mode = "idle"
        if new <= self.lo or new >= self.hi:
            new, self.vel = min(max(new, self.lo), self.hi), 0.0
            if self.mode in ("drive", "stop"):
                self.mode = "idle"
        self.pos = new


@dataclass
class _Job:
    name: str
    axes: frozenset[str]  # which axes must go idle for the Completion
    source: Any  # the link that sent it (its replies go back there)
    done_at_s: float | None = None  # for jobs that end at a fixed time (power on)


class ViscaCameraModel:
    """The camera: feed packets with `handle` and the time with `advance`; both return [(source, bytes)]."""

    def __init__(self, profile: PtzProfile, *, address: int = 1, t0_s: float = 0.0) -> None:
        self.profile = profile
        self.address = address
        self.power_on = True
        self.power_ready_s = t0_s
        self.focus_auto = True
        p = profile
        self.axes = {
            "pan": _Axis(p.pan.min_units, p.pan.max_units, p.pan.accel_deg_s2 / p.pan.deg_per_unit),
            "tilt": _Axis(p.tilt.min_units, p.tilt.max_units, p.tilt.accel_deg_s2 / p.tilt.deg_per_unit),
            "zoom": _Axis(p.zoom.min_units, p.zoom.max_units, math.inf),
            "focus": _Axis(p.focus_min_units, p.focus_max_units, math.inf, pos=float(p.focus_min_units)),
        }
        self.sockets: dict[int, _Job | None] = {1: None, 2: None}
        self.now_s = t0_s
        self.counts: dict[str, int] = {}

    # ------------------------------------------------------------------ helpers
    def _h(self) -> int:
        return codec.reply_header(self.address)

    def _err(self, socket: int, code: int) -> bytes:
        self.counts[f"error_{code:02x}"] = self.counts.get(f"error_{code:02x}", 0) + 1
        return codec.error(self.address, socket, code)

    def _free_socket(self) -> int | None:
        return next((s for s in (1, 2) if self.sockets[s] is None), None)

    def _pan_tilt_speeds(self, cmd: Command) -> tuple[float, float]:
        p = self.profile
        vv, ww = cmd.args["pan_speed"], cmd.args["tilt_speed"]
        if cmd.name == "pan_tilt_drive" and cmd.args["pan_dir"] == cmd.args["tilt_dir"] == codec.PAN_STOP:
            # a stop is never refused for its speed bytes (no manual in visca.md says a model does): clamped
            return p.pan.speed_for_byte(vv) / p.pan.deg_per_unit, p.tilt.speed_for_byte(ww) / p.tilt.deg_per_unit
        if p.reject_zero_speed and (vv == 0 or ww == 0):
            raise ViscaSyntaxError("speed byte 00 rejected by this model")
        if vv > p.pan.speed_max or ww > p.tilt.speed_max:
            raise ViscaSyntaxError(f"speed bytes {vv:02x} {ww:02x} above {p.pan.speed_max:02x}/{p.tilt.speed_max:02x}")
        return (
            p.pan.speed_for_byte(vv) / p.pan.deg_per_unit,
            p.tilt.speed_for_byte(ww) / p.tilt.deg_per_unit,
        )

    def _override(self, axes: frozenset[str], out: list[tuple[Any, bytes]]) -> None:
        """A new command on these axes supersedes a move holding a socket: that move completes now."""
        for s, job in self.sockets.items():
            if job is not None and job.axes & axes:
                out.append((job.source, codec.completion(self.address, s)))
                self.sockets[s] = None

    # ------------------------------------------------------------------ inputs
    def handle(self, packet: bytes, now_s: float, source: Any = None) -> list[tuple[Any, bytes]]:
        """Process one packet (ending in FF, or an over-long run) received at ``now_s``."""
        out: list[tuple[Any, bytes]] = []
        out.extend(self.advance(now_s))
        self.counts["packets"] = self.counts.get("packets", 0) + 1
        if len(packet) > MAX_PACKET_BYTES or len(packet) < 3:
            out.append((source, self._err(0, ERR_MESSAGE_LENGTH)))
            return out
        head = packet[0]
        if head != codec.BROADCAST and (head & 0xF8 != 0x80 or (head & 0x07) != self.address):
            return out  # addressed to another camera (or not a controller header): a chain would forward it
        try:
            cmd = codec.decode_command(
                packet, pan_nibbles=self.profile.pan_nibbles, single_speed=self.profile.single_speed
            )
            out.extend(self._execute(cmd, source))
        except ViscaSyntaxError:
            out.append((source, self._err(0, ERR_SYNTAX)))
        return out

    def _execute(self, cmd: Command, src: Any) -> list[tuple[Any, bytes]]:
        p, a, n = self.profile, self.address, cmd.name
        out: list[tuple[Any, bytes]] = []
        if n == "address_set":
            self.address = cmd.args["first"]
            return [(src, bytes([codec.BROADCAST, 0x30, self.address + 1, TERMINATOR]))]
        if n == "if_clear":
            for ax in self.axes.values():
                ax.stop()
            self.sockets = {1: None, 2: None}
            if cmd.address is None:
                return [(src, codec.if_clear(None))]
            return [(src, codec.completion(a, 0))]
        if n == "cancel":
            s = cmd.args["socket"]
            job = self.sockets.get(s)
            if job is None:
                return [(src, self._err(s if s in (1, 2) else 0, ERR_NO_SOCKET))]
            for ax in job.axes:
                self.axes[ax].stop()
            self.sockets[s] = None
            return [(src, self._err(s, ERR_CANCELLED))]
        if cmd.inquiry:
            return [(src, codec.completion(a, 0, self._answer(n)))]
        # --- commands that take a socket
        s = self._free_socket()
        if s is None:
            return [(src, self._err(0, ERR_BUFFER_FULL))]
        if n == "power":
            if not cmd.args["on"]:
                for ax in self.axes.values():
                    ax.stop()
                self.power_on = False
                return [(src, codec.ack(a, s)), (src, codec.completion(a, s))]
            if self.power_on:
                return [(src, codec.ack(a, s)), (src, codec.completion(a, s))]
            self.power_on, self.power_ready_s = True, self.now_s + POWER_ON_S
            self.sockets[s] = _Job(n, frozenset(), src, done_at_s=self.power_ready_s)
            return [(src, codec.ack(a, s))]
        if not self.power_on or self.now_s < self.power_ready_s:
            return [(src, self._err(s, ERR_NOT_EXECUTABLE))]
        pan, tilt, zoom, focus = (self.axes[k] for k in ("pan", "tilt", "zoom", "focus"))
        pt = frozenset({"pan", "tilt"})
        if n == "pan_tilt_drive":
            v_pan, v_tilt = self._pan_tilt_speeds(cmd)
            self._override(pt, out)
            s = self._free_socket()
            # pan 01 = left, 02 = right; tilt 01 = up, 02 = down (camnet's +right/+up, times the unit sign)
            pan.drive({1: -1, 2: 1, 3: 0}[cmd.args["pan_dir"]] * p.pan.sign, v_pan)
            tilt.drive({1: 1, 2: -1, 3: 0}[cmd.args["tilt_dir"]] * p.tilt.sign, v_tilt)
            return [*out, (src, codec.ack(a, s)), (src, codec.completion(a, s))]
        if n in ("pan_tilt_absolute", "pan_tilt_relative"):
            v_pan, v_tilt = self._pan_tilt_speeds(cmd)
            tp, tt = cmd.args["pan_units"], cmd.args["tilt_units"]
            if n == "pan_tilt_relative":
                # relative to the current target (moving) or position, in whole units
                tp += round(pan.target if pan.mode == "target" else pan.pos)
                tt += round(tilt.target if tilt.mode == "target" else tilt.pos)
            elif not (pan.lo <= tp <= pan.hi and tilt.lo <= tt <= tilt.hi):
                return [(src, self._err(0, ERR_SYNTAX))]
            self._override(pt, out)
            s = self._free_socket()
            pan.go(tp, v_pan)
            tilt.go(tt, v_tilt)
            self.sockets[s] = _Job(n, pt, src)
            return [*out, (src, codec.ack(a, s))]
        if n in ("pan_tilt_home", "pan_tilt_reset"):
            self._override(pt, out)
            s = self._free_socket()
            v_pan = p.pan.speed_for_byte(p.pan.speed_max) / p.pan.deg_per_unit
            v_tilt = p.tilt.speed_for_byte(p.tilt.speed_max) / p.tilt.deg_per_unit
            if n == "pan_tilt_reset":  # re-initialise: to the low ends, then back to home
                pan.go(pan.lo, v_pan)
                tilt.go(tilt.lo, v_tilt)
                pan.waypoints, tilt.waypoints = [(0.0, v_pan)], [(0.0, v_tilt)]
            else:
                pan.go(0.0, v_pan)
                tilt.go(0.0, v_tilt)
            self.sockets[s] = _Job(n, pt, src)
            return [*out, (src, codec.ack(a, s))]
        if n in ("zoom_stop", "zoom_drive"):
            self._override(frozenset({"zoom"}), out)
            s = self._free_socket()
            if n == "zoom_stop":
                zoom.stop()
            else:
                zoom.drive(cmd.args["dir"], p.zoom.rate_units_s(cmd.args["speed"]))
            return [*out, (src, codec.ack(a, s)), (src, codec.completion(a, s))]
        if n == "zoom_direct":
            z = cmd.args["units"]
            if not p.zoom.min_units <= z <= p.zoom.max_units:
                return [(src, self._err(0, ERR_SYNTAX))]
            self._override(frozenset({"zoom"}), out)
            s = self._free_socket()
            zoom.go(z, p.zoom.rate_units_s(p.zoom.speed_max))
            self.sockets[s] = _Job(n, frozenset({"zoom"}), src)
            return [*out, (src, codec.ack(a, s))]
        if n == "focus_mode":
            mode = cmd.args["mode"]
            self.focus_auto = (not self.focus_auto) if mode == "toggle" else mode == "auto"
            return [(src, codec.ack(a, s)), (src, codec.completion(a, s))]
        if n in ("focus_stop", "focus_drive", "focus_direct", "focus_infinity", "focus_one_push"):
            if self.focus_auto and n != "focus_one_push":
                return [(src, self._err(s, ERR_NOT_EXECUTABLE))]
            rate = (p.focus_max_units - p.focus_min_units) / FOCUS_TRAVEL_S
            if n == "focus_direct":
                f = cmd.args["units"]
                if not p.focus_min_units <= f <= p.focus_max_units:
                    return [(src, self._err(0, ERR_SYNTAX))]
                self._override(frozenset({"focus"}), out)
                s = self._free_socket()
                focus.go(f, rate)
                self.sockets[s] = _Job(n, frozenset({"focus"}), src)
                return [*out, (src, codec.ack(a, s))]
            if n == "focus_drive":
                focus.drive(cmd.args["dir"], rate / 4)
            elif n == "focus_infinity":
                focus.go(p.focus_min_units, rate)
            else:
                focus.stop()
            return [(src, codec.ack(a, s)), (src, codec.completion(a, s))]
        return [(src, self._err(0, ERR_SYNTAX))]

    def _answer(self, n: str) -> bytes:
        p, ax = self.profile, self.axes
        if n == "version_inq":
            return codec.encode_version_answer(VersionInfo(p.vendor_id, p.model_id, p.rom_version, p.max_socket))
        if n == "power_inq":
            return bytes([0x02 if self.power_on else 0x03])
        if n == "pan_tilt_pos_inq":
            return codec.encode_pan_tilt_answer(round(ax["pan"].pos), round(ax["tilt"].pos), p.pan_nibbles)
        if n == "pan_tilt_max_speed_inq":
            return bytes([p.pan.speed_max, p.tilt.speed_max])
        if n == "zoom_pos_inq":
            return codec.encode_nibbles(round(ax["zoom"].pos), 4, signed=False)
        if n == "focus_pos_inq":
            return codec.encode_nibbles(round(ax["focus"].pos), 4, signed=False)
        if n == "focus_mode_inq":
            return bytes([0x02 if self.focus_auto else 0x03])
        raise ViscaSyntaxError(n)

    def advance(self, now_s: float, max_dt_s: float = 0.001) -> list[tuple[Any, bytes]]:
        """Integrate motion up to ``now_s``; return Completions of jobs whose axes went idle."""
        dt_total = now_s - self.now_s
        if dt_total > 0 and any(ax.moving for ax in self.axes.values()):
            steps = max(1, math.ceil(dt_total / max_dt_s))
            dt = dt_total / steps
            for _ in range(steps):
                for axis in self.axes.values():
                    axis.step(dt)
        self.now_s = max(self.now_s, now_s)
        out = []
        for s, job in self.sockets.items():
            if job is None:
                continue
            done = (
                (self.now_s >= job.done_at_s)
                if job.done_at_s is not None
                else not any(self.axes[k].moving for k in job.axes)
            )
            if done:
                out.append((job.source, codec.completion(self.address, s)))
                self.sockets[s] = None
        return out

    @property
    def busy(self) -> bool:
        return any(ax.moving for ax in self.axes.values()) or any(self.sockets.values())

    def state(self) -> dict[str, Any]:
        p = self.profile
        return {
            "pan_units": self.axes["pan"].pos,
            "tilt_units": self.axes["tilt"].pos,
            "pan_deg": p.pan.deg_from_units(self.axes["pan"].pos),
            "tilt_deg": p.tilt.deg_from_units(self.axes["tilt"].pos),
            "zoom_units": self.axes["zoom"].pos,
            "focus_units": self.axes["focus"].pos,
            "moving": {k: ax.moving for k, ax in self.axes.items()},
            "sockets": {s: (j.name if j else None) for s, j in self.sockets.items()},
            "power_on": self.power_on,
            "address": self.address,
            "counts": dict(self.counts),
        }


# ----------------------------------------------------------------------------------------------------------
# The I/O side: a pty (and a TCP port) served by one thread with wire timing.
# ----------------------------------------------------------------------------------------------------------


@dataclass(eq=False)
class _Link:
    name: str
    fd: int
    byte_time_s: float
    sock: socketlib.socket | None = None
    rx: deque = field(default_factory=deque)  # (available_at_s, byte)
    rx_free_s: float = 0.0
    rx_packet: bytearray = field(default_factory=bytearray)
    rx_overlong: bool = False
    tx: deque = field(default_factory=deque)  # (due_at_s, byte)
    tx_free_s: float = 0.0


class ViscaEmulator:
    """A VISCA camera of a profile on a pty (``.port``) and optionally a TCP port (``.tcp_url``).

    ``baud``: wire timing for the pty (None = the profile's baud, 0 = none). ``time_scale``: the camera's
    clock runs this many times faster than the wall clock (moves finish sooner; wire timing is unchanged).
    Use as a context manager, or call ``start()`` / ``close()``; ``close()`` joins the thread and closes
    every fd.
    """

    def __init__(
        self,
        profile: PtzProfile,
        *,
        address: int = 1,
        baud: int | None = None,
        time_scale: float = 1.0,
        tcp_port: int | None = None,
        tcp_host: str = "127.0.0.1",
        pty: bool = True,
        udp_port: int | None = None,
        processing_latency_s: float | None = None,
        log_limit: int = 10000,
    ) -> None:
        self.profile = profile
        self.baud = profile.baud if baud is None else baud
        self.time_scale = time_scale
        self.latency_s = profile.processing_latency_s if processing_latency_s is None else processing_latency_s
        self._t0 = time.monotonic()
        self.camera = ViscaCameraModel(profile, address=address)
        self._lock = threading.Lock()
        self._links: list[_Link] = []
        self._faults: deque[str] = deque()
        self._line: str | None = None  # a lasting line fault: "silent" or "garbage" (set_line_fault)
        self.log: deque[tuple[float, str, bytes]] = deque(maxlen=log_limit)
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._fds: list[int] = [self._wake_r, self._wake_w]
        self.port: str | None = None
        self._pty_link: _Link | None = None
        self._slave_fd: int | None = None
        self._listen: socketlib.socket | None = None
        self._tcp_link: _Link | None = None
        self.tcp_address: tuple[str, int] | None = None
        self._udp: socketlib.socket | None = None
        self._udp_seen: dict[Any, tuple[int, list[bytes]]] = {}  # peer -> (last sequence number, its replies)
        self.udp_address: tuple[str, int] | None = None
        try:
            if pty:
                master, slave = os.openpty()
                self._fds += [master, slave]
                tty.setraw(slave)  # no ICRNL/IXON/OPOST on the client's side (visca.md §3.5)
                tty.setraw(master)
                os.set_blocking(master, False)
                self.port = os.ttyname(slave)
                self._slave_fd = slave  # held open so clients can come and go without EIO on the master
                bt = 10.0 / self.baud if self.baud else 0.0
                self._pty_link = _Link("pty", master, bt)
                self._links.append(self._pty_link)
            if tcp_port is not None:
                ls = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_STREAM)
                ls.setsockopt(socketlib.SOL_SOCKET, socketlib.SO_REUSEADDR, 1)
                ls.bind((tcp_host, tcp_port))
                ls.listen(1)
                ls.setblocking(False)
                self._listen = ls
                self.tcp_address = ls.getsockname()[:2]
            if udp_port is not None:
                us = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_DGRAM)
                us.bind((tcp_host, udp_port))
                us.setblocking(False)
                self._udp = us
                self.udp_address = us.getsockname()[:2]
        except OSError as e:
            self._close_fds()
            raise DeviceError(f"cannot start the VISCA emulator: {e}") from e
        self._thread = threading.Thread(target=self._run, name=f"visca-emulator-{profile.name}", daemon=True)
        self._started = False

    # ------------------------------------------------------------------ public
    @property
    def tcp_url(self) -> str | None:
        return f"socket://{self.tcp_address[0]}:{self.tcp_address[1]}" if self.tcp_address else None

    @property
    def udp_url(self) -> str | None:
        """Sony VISCA over IP (UDP with the 8-byte header), for the driver's viscaip:// handler."""
        return f"viscaip://{self.udp_address[0]}:{self.udp_address[1]}" if self.udp_address else None

    def start(self) -> ViscaEmulator:
        if not self._started:
            self._started = True
            self._thread.start()
        return self

    def __enter__(self) -> ViscaEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._wake()
        if self._started:
            self._thread.join(timeout=5.0)
        self._close_fds()

    def sim_time_s(self) -> float:
        return (time.monotonic() - self._t0) * self.time_scale

    def state(self) -> dict[str, Any]:
        with self._lock:
            self.camera.advance(self.sim_time_s())
            return self.camera.state()

    def inject_fault(self, kind: str) -> None:
        """Corrupt the next reply packet: 'garble' (a data byte becomes an illegal 0x1F / header byte),
        'truncate' (its last two bytes, FF included, are lost) or 'drop' (lost entirely)."""
        if kind not in ("garble", "truncate", "drop"):
            raise ValueError(f"fault kind must be garble, truncate or drop, got {kind!r}")
        with self._lock:
            self._faults.append(kind)

    def set_line_fault(self, kind: str | None) -> None:
        """A lasting fault of the line until it is set to None: 'silent' (the camera hears but nothing comes
        back, as with a broken RX wire or a head that hung) or 'garbage' (every reply arrives as bytes that are not
        VISCA, as with a wrong baud rate or a noisy line)."""
        if kind not in (None, "silent", "garbage"):
            raise ValueError(f"line fault must be None, silent or garbage, got {kind!r}")
        with self._lock:
            self._line = kind

    def send_network_change(self) -> None:
        """Camera-issued Network Change (z0 38 FF): the controller must redo AddressSet."""
        with self._lock:
            now = time.monotonic()
            for link in self._links:
                self._enqueue(link, bytes([codec.reply_header(self.camera.address), 0x38, TERMINATOR]), now)
        self._wake()

    # ------------------------------------------------------------------ internals
    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def _close_fds(self) -> None:
        for s in (self._listen, self._tcp_link.sock if self._tcp_link else None, self._udp):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self._listen = self._udp = None
        for fd in self._fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._fds = []

    def _enqueue(self, link: _Link, data: bytes, now: float) -> None:
        fault = self._faults.popleft() if self._faults else None
        if fault == "drop" or self._line == "silent":
            return
        if self._line == "garbage":  # no header byte (bit 7 clear): a VISCA parser finds no reply in it
            data = bytes((b * 37 + 11) & 0x7F for b in data[:-1]) + b"\xff"
        if fault == "garble":
            b = bytearray(data)
            b[len(b) // 2 if len(b) > 3 else 1] = 0x1F if len(b) > 3 else 0x71
            data = bytes(b)
        elif fault == "truncate":
            data = data[:-2] if len(data) > 2 else data[:1]
        start = max(link.tx_free_s, now + self.latency_s)
        bt = link.byte_time_s
        for i, byte in enumerate(data):
            link.tx.append((start + (i + 1) * bt, byte))
        link.tx_free_s = start + len(data) * bt
        self.log.append((now - self._t0, f"{link.name}>", data))

    def _deliver(self, replies: list[tuple[Any, bytes]], now: float) -> None:
        for src, data in replies:
            if isinstance(src, _UdpSource):
                self._send_udp(src, data, now)
                continue
            link = src if isinstance(src, _Link) and src in self._links else (self._pty_link or self._tcp_link)
            if link is not None:
                self._enqueue(link, data, now)

    def _on_bytes(self, link: _Link, data: bytes, now: float) -> None:
        for byte in data:
            link.rx_free_s = max(link.rx_free_s, now) + link.byte_time_s
            link.rx.append((link.rx_free_s, byte))

    def _process_rx(self, link: _Link, now: float) -> None:
        while link.rx and link.rx[0][0] <= now:
            _, byte = link.rx.popleft()
            if byte == TERMINATOR:
                pkt = bytes(link.rx_packet) + b"\xff"
                link.rx_packet.clear()
                too_long, link.rx_overlong = link.rx_overlong, False
                self.log.append((now - self._t0, f"{link.name}<", pkt))
                with self._lock:
                    replies = self.camera.handle(
                        b"\x00" * (MAX_PACKET_BYTES + 1) if too_long else pkt, self.sim_time_s(), link
                    )
                    self._deliver(replies, now)
            elif not link.rx_overlong:
                link.rx_packet.append(byte)
                if len(link.rx_packet) >= MAX_PACKET_BYTES:
                    link.rx_overlong = True  # keep discarding until FF, then answer a length error
                    link.rx_packet.clear()

    def _flush_tx(self, link: _Link, now: float) -> None:
        out = bytearray()
        while link.tx and link.tx[0][0] <= now:
            out.append(link.tx.popleft()[1])
        if not out:
            return
        try:
            if link.sock is not None:
                link.sock.sendall(bytes(out))
            else:
                os.write(link.fd, bytes(out))
        except BlockingIOError:
            pass  # nobody reading the pty and its buffer is full: the bytes are lost, as on an open line
        except OSError:
            if link is self._tcp_link:
                self._drop_tcp()

    def _drop_tcp(self) -> None:
        if self._tcp_link is not None:
            with contextlib.suppress(OSError):
                self._tcp_link.sock.close()
            self._links.remove(self._tcp_link)
            self._tcp_link = None

    def _run(self) -> None:
        try:
            self._loop()
        finally:
            self._drop_tcp()

    def _loop(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            for link in list(self._links):
                self._process_rx(link, now)
            with self._lock:
                self._deliver(self.camera.advance(self.sim_time_s()), now)
                busy = self.camera.busy
            for link in list(self._links):
                self._flush_tx(link, now)
            # sleep until the next byte is due, a motion tick (2 ms) or input
            deadlines = [q[0][0] for link in self._links for q in (link.rx, link.tx) if q]
            timeout = 0.1 if not deadlines else max(0.0, min(deadlines) - time.monotonic())
            if busy:
                timeout = min(timeout, 0.002)
            rlist = [self._wake_r] + [link.fd for link in self._links]
            if self._listen is not None:
                rlist.append(self._listen.fileno())
            if self._udp is not None:
                rlist.append(self._udp.fileno())
            try:
                ready, _, _ = select.select(rlist, [], [], timeout)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            for fd in ready:
                if fd == self._wake_r:
                    with contextlib.suppress(OSError):
                        os.read(self._wake_r, 4096)
                elif self._listen is not None and fd == self._listen.fileno():
                    self._accept()
                elif self._udp is not None and fd == self._udp.fileno():
                    self._read_udp(now)
                else:
                    link = next((lk for lk in self._links if lk.fd == fd), None)
                    if link is not None:
                        self._read(link, now)

    def _accept(self) -> None:
        try:
            conn, _ = self._listen.accept()
        except OSError:
            return
        self._drop_tcp()  # one controller at a time; the newest wins
        conn.setblocking(False)
        conn.setsockopt(socketlib.IPPROTO_TCP, socketlib.TCP_NODELAY, 1)
        self._tcp_link = _Link("tcp", conn.fileno(), 0.0, sock=conn)  # VISCA over IP: no baud limit
        self._links.append(self._tcp_link)

    def _read(self, link: _Link, now: float) -> None:
        try:
            data = link.sock.recv(4096) if link.sock is not None else os.read(link.fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            if link is self._tcp_link:
                self._drop_tcp()
            return
        if not data and link is self._tcp_link:
            self._drop_tcp()
            return
        self._on_bytes(link, data, now)

    # ------------------------------------------------------------------ VISCA over IP (UDP)
    def _send_udp(self, src: _UdpSource, data: bytes, now: float) -> None:
        dgram = codec.ip_wrap(codec.IP_TYPE_REPLY, src.seq, data)
        src.replies.append(dgram)
        self.log.append((now - self._t0, "udp>", data))
        with contextlib.suppress(OSError):
            self._udp.sendto(dgram, src.addr)

    def _read_udp(self, now: float) -> None:
        try:
            dgram, addr = self._udp.recvfrom(2048)
        except OSError:
            return
        msg = codec.ip_unwrap(dgram)
        if msg is None:  # abnormality in the message: control ERROR 0F 02
            with contextlib.suppress(OSError):
                self._udp.sendto(codec.ip_wrap(codec.IP_TYPE_CONTROL_REPLY, 0, b"\x0f\x02"), addr)
            return
        ptype, seq, payload = msg
        if ptype == codec.IP_TYPE_CONTROL:
            if payload == b"\x01":  # RESET: the sequence number starts again
                self._udp_seen.pop(addr, None)
                reply = codec.ip_wrap(codec.IP_TYPE_CONTROL_REPLY, seq, b"\x01")
            else:
                reply = codec.ip_wrap(codec.IP_TYPE_CONTROL_REPLY, seq, b"\x0f\x02")
            with contextlib.suppress(OSError):
                self._udp.sendto(reply, addr)
            return
        if ptype not in (codec.IP_TYPE_COMMAND, codec.IP_TYPE_INQUIRY, codec.IP_TYPE_DEVICE_SETTING):
            with contextlib.suppress(OSError):
                self._udp.sendto(codec.ip_wrap(codec.IP_TYPE_CONTROL_REPLY, seq, b"\x0f\x02"), addr)
            return
        last = self._udp_seen.get(addr)
        if last is not None and last[0] == seq:
            # a resend of a message already executed (its reply was lost): answer again, do not execute again
            for d in last[1]:
                with contextlib.suppress(OSError):
                    self._udp.sendto(d, addr)
            self.camera.counts["udp_resends"] = self.camera.counts.get("udp_resends", 0) + 1
            return
        src = _UdpSource(addr, seq)
        self._udp_seen[addr] = (seq, src.replies)
        self.log.append((now - self._t0, "udp<", payload))
        with self._lock:
            self._deliver(self.camera.handle(payload, self.sim_time_s(), src), now)


@dataclass(eq=False)
class _UdpSource:
    addr: Any
    seq: int
    replies: list[bytes] = field(default_factory=list)
