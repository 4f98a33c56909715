"""The VISCA driver: a PTZ head on any pyserial URL (``/dev/ttyUSB0``, ``/dev/pts/N``, ``socket://h:p``,
``spy://``).

One background reader thread parses replies and routes them: the ACK or error that answers the command in
flight, Completions to the move that holds their socket (ACK/Completion of two sockets interleave), inquiry
answers to the inquiry in flight. Requests are serialised by a lock and each waits for its ACK/error/answer
before the next is sent (Sony: otherwise sockets cannot be matched to commands), but a move's Completion is
awaited outside the lock, so ``stop()``, inquiries and other commands go out while a move is pending. Only
idempotent commands are retried after a timeout or a garbled reply; "buffer full" is retried for any command
(the camera did not accept it). The API speaks degrees, deg/s, field of view and focal length; the profile
converts to VISCA units.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

from camnet.drivers.ptz import codec
from camnet.drivers.ptz.codec import (
    ERR_BUFFER_FULL,
    ERR_CANCELLED,
    ERR_NO_SOCKET,
    PtzError,
    PtzProtocolError,
    PtzTimeoutError,
    Reply,
    ReplyKind,
    VersionInfo,
)
from camnet.drivers.ptz.profiles import PtzProfile, all_profiles, load_profile, version_fit

from camnet.errors import DeviceError, InputError

log = logging.getLogger(__name__)


@dataclass
class Move:
    """A command that holds a camera socket until its Completion. ``wait()`` blocks until it ends."""

    name: str
    axes: frozenset[str]
    timeout_s: float
    socket: int | None = None
    t_sent_s: float = 0.0
    t_ack_s: float | None = None
    t_done_s: float | None = None
    interrupted: bool = False  # a stop/cancel/override was sent while it was pending
    error: PtzError | None = None
    _done: threading.Event = field(default_factory=threading.Event, repr=False)

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def _finish(self, error: PtzError | None = None) -> None:
        self.error = error
        self.t_done_s = time.monotonic()
        self._done.set()

    def wait(self, timeout_s: float | None = None) -> Move:
        """Wait for the Completion; raise PtzTimeoutError, or the PtzError the camera sent for its socket."""
        t = self.timeout_s if timeout_s is None else timeout_s
        if not self._done.wait(t):
            raise PtzTimeoutError(
                f"{self.name}: no Completion on socket {self.socket} within {t:.2f} s", socket=self.socket
            )
        if self.error is not None:
            raise self.error
        return self

    @property
    def duration_s(self) -> float | None:
        return None if self.t_done_s is None else self.t_done_s - self.t_sent_s


@dataclass(frozen=True)
class PanTilt:
    pan_deg: float
    tilt_deg: float
    pan_units: int
    tilt_units: int


@dataclass(frozen=True)
class ZoomState:
    units: int
    magnification: float
    hfov_deg: float
    focal_px: float


@dataclass(frozen=True)
class ProfileCheck:
    """Whether the camera's answers fit the driver's profile (:meth:`ViscaPtz.check_profile`)."""

    camera: str  # "camera 1 on /dev/ttyUSB0"
    profile: str
    version: VersionInfo
    problems: tuple[str, ...]  # how the camera's answers contradict the profile; empty: no contradiction
    fitting: tuple[str, ...]  # profiles that fit every answer
    unknown_ids: str | None  # "no profile known for vendor .. model ..", or None when a source ties the ids

    @property
    def fits(self) -> bool:
        return not self.problems

    def mismatch(self, subject: str | None = None) -> str:
        """One sentence: the contradiction and the profiles that fit (for a warning or an error)."""
        if self.fitting:
            fit = f"profiles that fit its answers: {', '.join(self.fitting)} (--model {self.fitting[0]})"
        else:
            fit = "no profile in configs/ptz/ fits its answers"
        return f"{subject or self.camera} does not fit profile {self.profile}: {'; '.join(self.problems)}; {fit}"


@dataclass
class _Request:
    packet: bytes
    kind: str  # command | inquiry | cancel | address_set | if_clear_broadcast | if_clear
    move: Move | None = None
    cancel_socket: int | None = None
    reply: Reply | None = None
    event: threading.Event = field(default_factory=threading.Event)
    unanswered: list[Reply] = field(default_factory=list)  # what arrived while it waited and did not answer it


@dataclass
class DriverStats:
    sent: int = 0
    retries: int = 0
    timeouts: int = 0
    garbled: int = 0
    garbage_bytes: int = 0
    buffer_full: int = 0
    stray: int = 0
    network_changes: int = 0


class ViscaPtz:
    """A VISCA PTZ head. ``ViscaPtz("/dev/ttyUSB0", "evi-d70")`` or with a loaded PtzProfile.

    ``command_spacing_s`` / ``inquiry_spacing_s`` default to the profile's (minimum time between two sends);
    ``ack_timeout_s`` defaults to the profile's plus the wire time of the packet and its reply at ``baud``.
    """

    def __init__(
        self,
        url: str,
        profile: PtzProfile | str,
        *,
        address: int = 1,
        baud: int | None = None,
        ack_timeout_s: float | None = None,
        retries: int = 2,
        command_spacing_s: float | None = None,
        inquiry_spacing_s: float | None = None,
        buffer_full_timeout_s: float = 5.0,
    ) -> None:
        import serial  # heavy-ish import kept lazy; pyserial is a core dependency

        if "camnet.drivers.ptz" not in serial.protocol_handler_packages:
            # viscaip:// (protocol_viscaip.py) and viscaemu:// (protocol_viscaemu.py)
            serial.protocol_handler_packages.append("camnet.drivers.ptz")

        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.address = address
        self.baud = self.profile.baud if baud is None else baud
        self.retries = retries
        self.command_spacing_s = self.profile.command_spacing_s if command_spacing_s is None else command_spacing_s
        self.inquiry_spacing_s = self.profile.inquiry_spacing_s if inquiry_spacing_s is None else inquiry_spacing_s
        self._ack_timeout_base_s = self.profile.ack_timeout_s if ack_timeout_s is None else ack_timeout_s
        self.buffer_full_timeout_s = buffer_full_timeout_s
        self.url = url
        try:
            self._ser = serial.serial_for_url(
                url,
                baudrate=self.baud,
                bytesize=8,
                parity="N",
                stopbits=1,
                timeout=0.02,
                write_timeout=2.0,
                xonxoff=False,
                rtscts=False,
            )
        except (serial.SerialException, ValueError, OSError) as e:
            raise DeviceError(
                f"cannot open VISCA port '{url}': {e} (expected a device path such as "
                f"/dev/ttyUSB0 or a pyserial URL such as socket://host:port)"
            ) from None
        self.stats = DriverStats()
        self._parser = codec.ReplyParser()
        self._tx_lock = threading.RLock()
        self._state = threading.Lock()
        self._inflight: _Request | None = None
        self._pending: dict[int, Move] = {}
        self._socket_freed = threading.Condition(self._state)
        self._last_send_s = 0.0
        self._closed = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name=f"visca-reader-{url}", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._reader.join(timeout=2.0)
        self._ser.close()
        self._ser = None  # drop it: pyserial's spy:// keeps its log file open until the port object is freed
        with self._state:
            for m in self._pending.values():
                m._finish(PtzError(f"{m.name}: port closed while the move was pending"))
            self._pending.clear()

    def __enter__(self) -> ViscaPtz:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ reader side
    def _read_loop(self) -> None:
        while not self._closed.is_set():
            try:
                n = self._ser.in_waiting
                data = self._ser.read(n if n > 0 else 1)
            except Exception as e:  # port vanished (USB unplugged, socket closed): fail what waits
                if not self._closed.is_set():
                    log.warning("VISCA port %s failed: %s", self.url, e)
                    self._fail_all(DeviceError(f"VISCA port '{self.url}' failed: {e}"))
                return
            if data:
                for r in self._parser.feed(data):
                    self._dispatch(r)

    def _fail_all(self, err: Exception) -> None:
        with self._state:
            for m in self._pending.values():
                m._finish(PtzError(str(err)))
            self._pending.clear()
            if self._inflight is not None:
                self._inflight.event.set()

    def _dispatch(self, r: Reply) -> None:
        with self._state:
            req = self._inflight if self._inflight is not None and not self._inflight.event.is_set() else None
            k = r.kind
            if k is ReplyKind.GARBAGE:
                self.stats.garbage_bytes += len(r.raw)
                self._stray(req, r, count=False)
                return
            if k is ReplyKind.NETWORK_CHANGE:
                self.stats.network_changes += 1
                return
            if r.address is not None and r.address != self.address:
                self._stray(req, r)
                return
            if k is ReplyKind.ACK:
                if req is not None and req.kind == "command" and req.move is not None:
                    req.move.socket, req.move.t_ack_s = r.socket, time.monotonic()
                    self._pending[r.socket] = req.move
                    self._answer(req, r)
                else:
                    self._stray(req, r)
                return
            if k is ReplyKind.COMPLETION and r.socket != 0:
                move = self._pending.pop(r.socket, None)
                if move is not None:
                    move._finish()
                    self._socket_freed.notify_all()
                elif req is not None and req.kind == "command" and req.move is not None:
                    # "Completion without ACK" (Cisco-like firmware): accepted and done at once
                    req.move.socket = r.socket
                    req.move._finish()
                    self._answer(req, r)
                else:
                    self._stray(req, r)
                return
            if k is ReplyKind.COMPLETION:  # socket 0: inquiry answer, IF_Clear(x) or a device-setting command
                if req is not None and req.kind in ("inquiry", "if_clear"):
                    self._answer(req, r)
                elif req is not None and req.kind == "command" and req.move is not None and not r.data:
                    req.move._finish()
                    self._answer(req, r)
                else:
                    self._stray(req, r)
                return
            if k is ReplyKind.ERROR:
                y = r.socket
                if (
                    req is not None
                    and req.kind == "cancel"
                    and y == req.cancel_socket
                    and r.error_code in (ERR_CANCELLED, ERR_NO_SOCKET)
                ):
                    move = self._pending.pop(y, None)
                    if move is not None:
                        move.interrupted = True
                        move._finish(self._error_for(r, move.name))
                        self._socket_freed.notify_all()
                    self._answer(req, r)
                elif y != 0 and y in self._pending:
                    # an occupied socket cannot hold the command in flight: this error ends the pending move
                    move = self._pending.pop(y)
                    move._finish(self._error_for(r, move.name))
                    self._socket_freed.notify_all()
                elif req is not None:
                    self._answer(req, r)
                else:
                    self._stray(req, r)
                return
            if req is not None and (
                (k is ReplyKind.ADDRESS_SET and req.kind == "address_set")
                or (k is ReplyKind.IF_CLEAR and req.kind == "if_clear_broadcast")
            ):
                self._answer(req, r)
            else:
                self._stray(req, r)

    def _stray(self, req: _Request | None, r: Reply, *, count: bool = True) -> None:
        """A reply (or garbage) that answers nothing: counted, and kept for the error of the request in flight."""
        if count:
            self.stats.stray += 1
        if req is not None:
            req.unanswered.append(r)

    @staticmethod
    def _answer(req: _Request, r: Reply) -> None:
        req.reply = r
        req.event.set()

    def _error_for(self, r: Reply, what: str) -> PtzError:
        return PtzError(
            f"{what}: camera {self.address} replied {r.error_name} (VISCA error {r.error_code:#04x}, "
            f"socket {r.socket}) [{r.raw.hex(' ')}] on {self.url}",
            code=r.error_code,
            socket=r.socket,
        )

    # ------------------------------------------------------------------ request side
    def _wire_s(self, nbytes: int) -> float:
        return nbytes * 10.0 / self.baud if self.baud else 0.0

    def _attempt(self, req: _Request, reply_bytes: int) -> Reply | None:
        """Send once and wait for the immediate reply (ACK / error / answer). Caller holds the tx lock."""
        spacing = self.inquiry_spacing_s if req.kind == "inquiry" else self.command_spacing_s
        delay = self._last_send_s + spacing - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        with self._state:
            if self._closed.is_set():
                raise DeviceError(f"VISCA port '{self.url}' is closed")
            self._inflight = req
        self._last_send_s = time.monotonic()
        if req.move is not None:
            req.move.t_sent_s = self._last_send_s
        try:
            self._ser.write(req.packet)
        except Exception as e:
            with self._state:
                self._inflight = None
            raise DeviceError(f"cannot write to VISCA port '{self.url}': {e}") from None
        self.stats.sent += 1
        timeout = self._ack_timeout_base_s + self._wire_s(len(req.packet) + reply_bytes)
        got = req.event.wait(timeout)
        with self._state:
            self._inflight = None
            return req.reply if got else None

    def _request(
        self,
        packet: bytes,
        kind: str,
        *,
        what: str,
        idempotent: bool,
        reply_bytes: int = 3,
        move: Move | None = None,
        cancel_socket: int | None = None,
        decode=None,
        buffer_full_timeout_s: float | None = None,
    ):
        """Send a request; retry idempotent ones after timeouts/garbled replies, any one after buffer full."""
        attempts_left = self.retries if idempotent else 0
        bf_deadline = time.monotonic() + (
            self.buffer_full_timeout_s if buffer_full_timeout_s is None else buffer_full_timeout_s
        )
        unanswered: list[Reply] = []  # over all attempts
        while True:
            req = _Request(packet, kind, move=move, cancel_socket=cancel_socket)
            with self._tx_lock:
                r = self._attempt(req, reply_bytes)
                unanswered += req.unanswered
                if r is None:
                    self.stats.timeouts += 1
                    if attempts_left > 0:
                        attempts_left -= 1
                        self.stats.retries += 1
                        # let a late or partial reply drain so it is not taken for the retry's answer
                        time.sleep(self._wire_s(16) + 0.01)
                        continue
                    raise PtzTimeoutError(self._no_reply_message(what, packet, unanswered))
                if r.kind is ReplyKind.ERROR and r.error_code == ERR_BUFFER_FULL and kind == "command":
                    self.stats.buffer_full += 1
                    err = self._error_for(r, what)
                elif r.kind is ReplyKind.ERROR and kind != "cancel":
                    raise self._error_for(r, what)
                else:
                    if decode is None:
                        return r
                    try:
                        return decode(r)
                    except PtzProtocolError as e:
                        self.stats.garbled += 1
                        if attempts_left > 0:
                            attempts_left -= 1
                            self.stats.retries += 1
                            continue
                        raise PtzProtocolError(f"{what}: {e} on {self.url}") from None
            # buffer full: wait outside the lock for a socket to free up, then resend
            if time.monotonic() > bf_deadline:
                raise err
            with self._state:
                self._socket_freed.wait(timeout=0.05)

    def _no_reply_message(self, what: str, packet: bytes, unanswered: list[Reply]) -> str:
        """'No reply', and what did arrive instead: garbage, replies to nothing, an unfinished packet."""
        head = f"{what}: no reply from camera {self.address} on {self.url} (sent {packet.hex(' ')})"
        seen: dict[bytes, list] = {}  # raw bytes -> [description, times], in order of arrival
        for r in unanswered:
            if r.kind is ReplyKind.GARBAGE:
                desc = "not a VISCA reply"
            elif r.address is not None and r.address != self.address:
                desc = f"{r.kind.value} from camera {r.address}"
            else:
                desc = f"{r.kind.value}, not an answer to this request"
            seen.setdefault(r.raw, [desc, 0])[1] += 1
        pending = self._parser.pending
        if pending:
            seen.setdefault(pending, ["incomplete: no FF", 0])[1] += 1
        if not seen:
            return f"{head}; nothing arrived"
        if packet in seen:
            n = seen[packet][1]
            return (
                f"{head}; received {packet.hex(' ')}{f' ({n} times)' if n > 1 else ''}: echo, no camera on the "
                f"line (a loopback, or an adapter that echoes what it sends)"
            )
        shown = [
            f"{raw.hex(' ')} ({desc}{f', {n} times' if n > 1 else ''})" for raw, (desc, n) in list(seen.items())[:4]
        ]
        more = f" and {len(seen) - 4} more" if len(seen) > 4 else ""
        return f"{head}; received {', '.join(shown)}{more}"

    def _command(
        self,
        packet: bytes,
        what: str,
        *,
        axes: frozenset[str] = frozenset(),
        idempotent: bool = True,
        timeout_s: float = 2.0,
        buffer_full_timeout_s: float | None = None,
    ) -> Move:
        move = Move(what, axes, timeout_s)
        # a command on the same axes overrides a pending move (whose Completion then comes before our ACK):
        # mark those moves first, and unmark them if the camera does not take this command
        with self._state:
            superseded = [m for m in self._pending.values() if m.axes & axes and not m.interrupted]
            for m in superseded:
                m.interrupted = True
        try:
            self._request(
                packet,
                "command",
                what=what,
                idempotent=idempotent,
                move=move,
                buffer_full_timeout_s=buffer_full_timeout_s,
            )
        except PtzError:
            for m in superseded:
                m.interrupted = False
            raise
        return move

    def _inquiry(self, packet: bytes, what: str, decode, answer_bytes: int):
        def dec(r: Reply):
            if r.kind is not ReplyKind.COMPLETION or r.socket != 0:
                raise PtzProtocolError(f"expected an inquiry answer (y0 50 ... FF), got {r}")
            return decode(r.data)

        return self._request(packet, "inquiry", what=what, idempotent=True, reply_bytes=answer_bytes, decode=dec)

    # ------------------------------------------------------------------ interface / system
    def address_set(self) -> int:
        """Broadcast AddressSet: the cameras of the chain take addresses 1, 2, ... in wiring order. Returns their
        number. The driver keeps its ``address``; PtzError if no camera answered (the command came back as
        sent: an echo) or the chain has no camera at that address."""
        sent = codec.address_set()
        r = self._request(sent, "address_set", what="AddressSet", idempotent=True, reply_bytes=4)
        if r.raw == sent:  # a camera would have answered 88 30 0w FF with w = its address + 1
            raise PtzError(
                f"AddressSet on {self.url}: the reply is the command itself [{r.raw.hex(' ')}]: echo, no camera on "
                f"the line (a loopback, or an adapter that echoes what it sends)"
            )
        n = r.data[0] - 1  # w = last address + 1
        if not 1 <= n <= 7:
            raise PtzProtocolError(
                f"AddressSet on {self.url}: reply [{r.raw.hex(' ')}] counts {n} cameras (expected 88 30 0w ff, "
                f"w = 2..8 for 1..7 cameras)"
            )
        if self.address > n:
            raise PtzError(
                f"no camera {self.address} on {self.url}: AddressSet found {n} camera{'s' if n > 1 else ''} "
                f"(reply [{r.raw.hex(' ')}]), at address{'es 1..' if n > 1 else ' '}{n}"
            )
        return n

    def if_clear(self, broadcast: bool = True) -> None:
        """IF_Clear: empties both sockets and stops motion; pending moves end with an error."""
        if broadcast:
            self._request(codec.if_clear(None), "if_clear_broadcast", what="IF_Clear", idempotent=True, reply_bytes=5)
        else:
            self._request(codec.if_clear(self.address), "if_clear", what="IF_Clear", idempotent=True)
        with self._state:
            for m in self._pending.values():
                m.interrupted = True
                m._finish(PtzError(f"{m.name}: cleared by IF_Clear", socket=m.socket))
            self._pending.clear()

    def boot(self) -> VersionInfo:
        """The usual controller start-up: AddressSet, IF_Clear (broadcast), version inquiry."""
        self.address_set()
        self.if_clear(broadcast=True)
        return self.version()

    def version(self) -> VersionInfo:
        return self._inquiry(codec.version_inquiry(self.address), "CAM_VersionInq", codec.decode_version_answer, 10)

    def check_profile(self) -> ProfileCheck:
        """Compare the camera with the profile: the version inquiry's vendor/model ids (those a source gives,
        profiles.VENDOR_NAMES), and the pan nibble count of its Pan-tiltPosInq answer (8 or 9 data bytes)."""
        p = self.profile
        v = self.version()
        data = self._inquiry(codec.pan_tilt_position_inquiry(self.address), "Pan-tiltPosInq", bytes, 12)
        nibbles = len(data) - 4 if len(data) in (8, 9) and all(b <= 0x0F for b in data) else None
        profiles = all_profiles(p)
        fit = version_fit(p, v.vendor_id, v.model_id, profiles)
        problems = [fit.conflict] if fit.conflict else []
        if nibbles is None:
            problems.append(f"its Pan-tiltPosInq answer [{data.hex(' ')}] is neither the 4- nor the 5-nibble form")
        elif nibbles != p.pan_nibbles:
            problems.append(
                f"its Pan-tiltPosInq answer has {nibbles}-nibble pan [{data.hex(' ')}], an {p.name} answers "
                f"{p.pan_nibbles}-nibble"
            )
        fitting = tuple(
            q.name
            for q in profiles
            if (nibbles is None or q.pan_nibbles == nibbles)
            and version_fit(q, v.vendor_id, v.model_id, profiles).conflict is None
        )
        return ProfileCheck(f"camera {self.address} on {self.url}", p.name, v, tuple(problems), fitting, fit.unknown)

    def _profiled_move(self, pkt: bytes, what: str, *, idempotent: bool, timeout_s: float) -> Move:
        """A pan-tilt move the profile encoded (position and speed bytes); a syntax error says whether the camera
        fits the profile (`_explain_refusal`)."""
        try:
            return self._command(pkt, what, axes=frozenset({"pan", "tilt"}), idempotent=idempotent,
                                 timeout_s=timeout_s)
        except PtzError as e:
            raise self._explain_refusal(e) from None

    def _explain_refusal(self, e: PtzError) -> PtzError:
        """A syntax error to a command the profile encodes (position, speed bytes): say whether the camera fits
        the profile, and which profile does."""
        if e.code != codec.ERR_SYNTAX:
            return e
        try:
            check = self.check_profile()
        except PtzError:
            return e  # the camera does not answer the inquiries either: the syntax error is all there is
        if not check.fits:
            return PtzError(f"{e}: {check.mismatch('the camera')}", code=e.code, socket=e.socket)
        if check.unknown_ids:
            return PtzError(
                f"{e}; profile {check.profile} (--model) is not confirmed by the camera: {check.unknown_ids}",
                code=e.code,
                socket=e.socket,
            )
        return e

    def power(self, on: bool, *, wait: bool = True) -> Move:
        m = self._command(codec.power(self.address, on), f"CAM_Power {'On' if on else 'Off'}", timeout_s=15.0)
        return m.wait() if wait else m

    def power_on(self) -> bool:
        v = self._inquiry(
            codec.power_inquiry(self.address),
            "CAM_PowerInq",
            lambda d: codec.decode_one_byte_answer(d, "power", (0x02, 0x03)),
            4,
        )
        return v == 0x02

    def cancel(self, socket: int) -> bool:
        """Cancel the command in ``socket``; True if one was cancelled, False if the socket was empty."""
        r = self._request(
            codec.cancel(self.address, socket),
            "cancel",
            what=f"Cancel socket {socket}",
            idempotent=False,
            reply_bytes=4,
            cancel_socket=socket,
        )
        if r.kind is ReplyKind.ERROR and r.error_code in (ERR_CANCELLED, ERR_NO_SOCKET):
            return r.error_code == ERR_CANCELLED
        raise (
            self._error_for(r, f"Cancel socket {socket}")
            if r.kind is ReplyKind.ERROR
            else PtzProtocolError(f"Cancel socket {socket}: unexpected reply {r}")
        )

    def send_raw(self, packet: bytes, *, idempotent: bool = False) -> Reply:
        """Send any packet as a command and return its immediate reply (ACK, Completion or answer); an error
        reply raises PtzError. For diagnostics and for commands this driver does not wrap."""
        kind = "inquiry" if len(packet) > 1 and packet[1] == 0x09 else "command"
        move = None if kind == "inquiry" else Move(f"raw {packet.hex(' ')}", frozenset(), 5.0)
        return self._request(
            bytes(packet),
            kind,
            what=f"raw {packet.hex(' ')}",
            idempotent=idempotent,
            reply_bytes=16,
            move=move,
            buffer_full_timeout_s=0.0,
        )

    def pending_moves(self) -> dict[int, Move]:
        with self._state:
            return dict(self._pending)

    # ------------------------------------------------------------------ pan / tilt
    def _check_angles(self, pan_deg: float, tilt_deg: float) -> None:
        p = self.profile
        if not p.pan.min_deg - 1e-6 <= pan_deg <= p.pan.max_deg + 1e-6:
            raise InputError(
                f"pan {pan_deg} deg outside {p.pan.min_deg:.2f}..{p.pan.max_deg:.2f} deg of {p.name}",
                where="--pan-deg",
            )
        if not p.tilt.min_deg - 1e-6 <= tilt_deg <= p.tilt.max_deg + 1e-6:
            raise InputError(
                f"tilt {tilt_deg} deg outside {p.tilt.min_deg:.2f}..{p.tilt.max_deg:.2f} deg of {p.name}",
                where="--tilt-deg",
            )

    def _speed_bytes(self, pan_speed_deg_s: float | None, tilt_speed_deg_s: float | None) -> tuple[int, int]:
        vv = self.profile.pan.byte_for_speed(pan_speed_deg_s)
        ww = self.profile.tilt.byte_for_speed(tilt_speed_deg_s)
        return vv, (vv if self.profile.single_speed else ww)

    def _move_timeout(self, dpan_deg: float, dtilt_deg: float, vv: int, ww: int) -> float:
        return 1.5 * self.profile.move_time_s(dpan_deg, dtilt_deg, vv, ww) + 2.0

    def position(self) -> PanTilt:
        """Pan-tiltPosInq: the current (possibly moving) position."""
        p = self.profile
        n = p.pan_nibbles
        pu, tu = self._inquiry(
            codec.pan_tilt_position_inquiry(self.address),
            "Pan-tiltPosInq",
            lambda d: codec.decode_pan_tilt_answer(d, n),
            3 + n + 4,
        )
        return PanTilt(p.pan.deg_from_units(pu), p.tilt.deg_from_units(tu), pu, tu)

    def goto(
        self,
        pan_deg: float,
        tilt_deg: float,
        *,
        pan_speed_deg_s: float | None = None,
        tilt_speed_deg_s: float | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> Move:
        """AbsolutePosition to (pan_deg, tilt_deg); +pan = right, +tilt = up. Speeds default to the max."""
        self._check_angles(pan_deg, tilt_deg)
        p = self.profile
        vv, ww = self._speed_bytes(pan_speed_deg_s, tilt_speed_deg_s)
        pu = min(max(p.pan.units_from_deg(pan_deg), p.pan.min_units), p.pan.max_units)  # rounding at the ends
        tu = min(max(p.tilt.units_from_deg(tilt_deg), p.tilt.min_units), p.tilt.max_units)
        pkt = codec.pan_tilt_absolute(
            self.address,
            pu,
            tu,
            vv,
            ww,
            pan_nibbles=p.pan_nibbles,
            single_speed=p.single_speed,
            max_pan_speed=p.pan.speed_max,
            max_tilt_speed=p.tilt.speed_max,
        )
        t = (
            timeout_s
            if timeout_s is not None
            else self._move_timeout(p.pan.max_deg - p.pan.min_deg, p.tilt.max_deg - p.tilt.min_deg, vv, ww)
        )
        m = self._profiled_move(pkt, f"AbsolutePosition pan {pan_deg:g} tilt {tilt_deg:g}", idempotent=True,
                                timeout_s=t)
        return m.wait() if wait else m

    def move_by(
        self,
        dpan_deg: float,
        dtilt_deg: float,
        *,
        pan_speed_deg_s: float | None = None,
        tilt_speed_deg_s: float | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> Move:
        """RelativePosition by (dpan_deg, dtilt_deg). Never retried: a duplicate would move twice."""
        p = self.profile
        vv, ww = self._speed_bytes(pan_speed_deg_s, tilt_speed_deg_s)
        pkt = codec.pan_tilt_relative(
            self.address,
            p.pan.units_from_deg(dpan_deg),
            p.tilt.units_from_deg(dtilt_deg),
            vv,
            ww,
            pan_nibbles=p.pan_nibbles,
            single_speed=p.single_speed,
            max_pan_speed=p.pan.speed_max,
            max_tilt_speed=p.tilt.speed_max,
        )
        t = timeout_s if timeout_s is not None else self._move_timeout(dpan_deg, dtilt_deg, vv, ww)
        m = self._profiled_move(pkt, f"RelativePosition pan {dpan_deg:+g} tilt {dtilt_deg:+g}", idempotent=False,
                                timeout_s=t)
        return m.wait() if wait else m

    def drive(self, pan_deg_s: float, tilt_deg_s: float) -> Move:
        """Continuous drive at signed speeds (+ = right / up, 0 = hold that axis); stops at travel limits."""
        p = self.profile
        pan_dir = (
            codec.PAN_STOP if pan_deg_s == 0 else (codec.PAN_RIGHT if pan_deg_s * p.pan.sign > 0 else codec.PAN_LEFT)
        )
        tilt_dir = codec.TILT_STOP if tilt_deg_s == 0 else (codec.TILT_UP if tilt_deg_s > 0 else codec.TILT_DOWN)
        vv = p.pan.byte_for_speed(abs(pan_deg_s)) if pan_deg_s else p.pan.speed_min
        ww = p.tilt.byte_for_speed(abs(tilt_deg_s)) if tilt_deg_s else p.tilt.speed_min
        pkt = codec.pan_tilt_drive(
            self.address,
            pan_dir,
            tilt_dir,
            vv,
            ww,
            max_pan_speed=p.pan.speed_max,
            max_tilt_speed=p.tilt.speed_max,
        )
        return self._command(
            pkt,
            f"Pan-tiltDrive {pan_deg_s:+g} {tilt_deg_s:+g} deg/s",
            axes=frozenset({"pan", "tilt"}),
            idempotent=True,
        )

    def stop(self) -> Move:
        """Stop pan and tilt now, even with a move pending. If both sockets are busy (buffer full), cancel the
        socket holding the pan-tilt move, then send the stop."""
        p = self.profile
        pkt = codec.pan_tilt_stop(
            self.address,
            p.pan.speed_min,
            p.tilt.speed_min,
            max_pan_speed=p.pan.speed_max,
            max_tilt_speed=p.tilt.speed_max,
        )
        with self._state:
            for m in self._pending.values():
                if m.axes & {"pan", "tilt"}:
                    m.interrupted = True
        try:
            return self._command(
                pkt,
                "Pan-tiltDrive Stop",
                axes=frozenset({"pan", "tilt"}),
                idempotent=True,
                buffer_full_timeout_s=0.0,
            )
        except PtzError as e:
            if e.code != ERR_BUFFER_FULL:
                raise
        with self._state:
            # the pan-tilt move's socket; if the driver does not know it (a lost ACK), try both: cancelling
            # an empty socket only answers "no socket"
            sockets = [s for s, m in self._pending.items() if m.axes & {"pan", "tilt"}] or [1, 2]
        for s in sockets:
            self.cancel(s)
        return self._command(pkt, "Pan-tiltDrive Stop", axes=frozenset({"pan", "tilt"}), idempotent=True)

    def home(self, *, wait: bool = True, timeout_s: float | None = None) -> Move:
        p = self.profile
        t = (
            timeout_s
            if timeout_s is not None
            else self._move_timeout(p.pan.max_deg, p.tilt.max_deg, p.pan.speed_max, p.tilt.speed_max)
        )
        m = self._command(codec.pan_tilt_home(self.address), "Home", axes=frozenset({"pan", "tilt"}), timeout_s=t)
        return m.wait() if wait else m

    def reset(self, *, wait: bool = True, timeout_s: float | None = None) -> Move:
        """Pan-tilt Reset (re-initialise: to the ends and back home). Not retried."""
        p = self.profile
        t = (
            timeout_s
            if timeout_s is not None
            else 2
            * self._move_timeout(
                p.pan.max_deg - p.pan.min_deg,
                p.tilt.max_deg - p.tilt.min_deg,
                p.pan.speed_max,
                p.tilt.speed_max,
            )
        )
        m = self._command(
            codec.pan_tilt_reset(self.address),
            "Pan-tilt Reset",
            axes=frozenset({"pan", "tilt"}),
            idempotent=False,
            timeout_s=t,
        )
        return m.wait() if wait else m

    # ------------------------------------------------------------------ zoom / focus
    def zoom_units(self) -> int:
        return self._inquiry(
            codec.zoom_position_inquiry(self.address),
            "CAM_ZoomPosInq",
            lambda d: codec.decode_unsigned4_answer(d, "zoom position"),
            7,
        )

    def zoom(self, image_width_px: int | None = None) -> ZoomState:
        """Zoom position, its magnification, horizontal FOV and focal length (pixels, at image_width_px)."""
        z, u = self.profile.zoom, self.zoom_units()
        return ZoomState(u, z.magnification(u), z.hfov_deg(u), z.focal_px(u, image_width_px))

    def zoom_to(
        self,
        *,
        units: int | None = None,
        hfov_deg: float | None = None,
        focal_px: float | None = None,
        image_width_px: int | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> Move:
        """Zoom Direct to raw units, a horizontal field of view, or a focal length in pixels (give one)."""
        z = self.profile.zoom
        given = [v is not None for v in (units, hfov_deg, focal_px)]
        if sum(given) != 1:
            raise InputError("give exactly one of units, hfov_deg, focal_px", where="--zoom/--hfov-deg")
        if hfov_deg is not None:
            units = z.units_for_hfov(hfov_deg)
        elif focal_px is not None:
            units = z.units_for_focal_px(focal_px, image_width_px)
        if not z.min_units <= units <= z.max_units:
            raise InputError(
                f"zoom {units} outside {z.min_units}..{z.max_units} units of {self.profile.name}",
                where="--zoom",
            )
        t = timeout_s if timeout_s is not None else 1.5 * z.wide_to_tele_s[1] * (z.max_units / z.max_optical_units) + 2
        m = self._command(
            codec.zoom_direct(self.address, units),
            f"Zoom Direct {units:#06x}",
            axes=frozenset({"zoom"}),
            timeout_s=t,
        )
        return m.wait() if wait else m

    def zoom_drive(self, direction: int, speed: int | None = None) -> Move:
        """+1 tele, -1 wide, 0 stop; speed 0 (slow) .. 7 (fast) or None for the standard speed."""
        a = self.address
        pkt = (
            codec.zoom_stop(a)
            if direction == 0
            else codec.zoom_tele(a, speed)
            if direction > 0
            else codec.zoom_wide(a, speed)
        )
        return self._command(
            pkt,
            f"Zoom {'Stop' if direction == 0 else 'Tele' if direction > 0 else 'Wide'}",
            axes=frozenset({"zoom"}),
        )

    def focus_mode_auto(self) -> bool:
        v = self._inquiry(
            codec.focus_mode_inquiry(self.address),
            "CAM_FocusModeInq",
            lambda d: codec.decode_one_byte_answer(d, "focus mode", (0x02, 0x03)),
            4,
        )
        return v == 0x02

    def set_focus_auto(self, on: bool) -> Move:
        pkt = codec.focus_auto(self.address) if on else codec.focus_manual(self.address)
        return self._command(pkt, f"Focus {'Auto' if on else 'Manual'}")

    def focus_units(self) -> int:
        return self._inquiry(
            codec.focus_position_inquiry(self.address),
            "CAM_FocusPosInq",
            lambda d: codec.decode_unsigned4_answer(d, "focus position"),
            7,
        )

    def focus_to(self, units: int, *, wait: bool = True) -> Move:
        """Focus Direct (manual focus only: in auto focus the camera answers 'not executable')."""
        m = self._command(
            codec.focus_direct(self.address, units),
            f"Focus Direct {units:#06x}",
            axes=frozenset({"focus"}),
            timeout_s=5.0,
        )
        return m.wait() if wait else m

    def focus_drive(self, direction: int, speed: int | None = None) -> Move:
        a = self.address
        pkt = (
            codec.focus_stop(a)
            if direction == 0
            else codec.focus_far(a, speed)
            if direction > 0
            else codec.focus_near(a, speed)
        )
        return self._command(pkt, "Focus drive", axes=frozenset({"focus"}))

    def max_speed_bytes(self) -> tuple[int, int]:
        def dec(d: bytes) -> tuple[int, int]:
            if len(d) != 2:
                raise PtzProtocolError(f"max speed answer: expected 2 bytes, got {d.hex(' ')}")
            return d[0], d[1]

        return self._inquiry(codec.pan_tilt_max_speed_inquiry(self.address), "Pan-tiltMaxSpeedInq", dec, 5)


def open_ptz(url: str, model: str = "evi-d70", **kw) -> ViscaPtz:
    """Open a head by port URL and profile name (configs/ptz/<model>.toml)."""
    return ViscaPtz(url, load_profile(model), **kw)
