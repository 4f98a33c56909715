"""The daemon's devices when they fail (docs/daemon.md, "Faults"): the clocks it reads, the camera on its own thread
reopened with a bounded backoff when it stalls or disappears, and the retry schedule both the camera and the PTZ
head use. Glue only: what a device does is its driver's (camnet.drivers), what the brains do is theirs; this keeps
the link alive and says in status what state it is in.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable

from camnet.errors import CaptureTimeoutError, DeviceError

log = logging.getLogger("camnet.daemon")

# a camera link's states (status `camera_link.state`)
OPENING = "opening"  # opened, no frame yet
STREAMING = "streaming"  # a frame within the stall time
STALLED = "stalled"  # open, but reads time out or fail; reopened once no frame came for `stall_s`
RECONNECTING = "reconnecting"  # closed; reopened on the backoff's schedule
ENDED = "ended"  # a finite stream's end (a mock's end_s): not reopened


def open_log(path, header: str):
    """An append-only CSV log kept open for the daemon's life (line-buffered), with `header` when it is new. A
    process killed inside a write leaves a partial last row: it is cut off here, so the next row starts on a line
    of its own and every row of the file parses (the cut row's data was never whole)."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.exists() and p.stat().st_size > 0:
        with open(p, "rb+") as f:
            size = f.seek(0, os.SEEK_END)
            # the last newline, read backwards a block at a time (a months-long log is not read whole)
            end, keep = size, 0
            while end > 0:
                start = max(0, end - 65536)
                f.seek(start)
                block = f.read(end - start)
                if end == size and block.endswith(b"\n"):
                    keep = size
                    break
                i = block.rfind(b"\n")
                if i >= 0:
                    keep = start + i + 1
                    break
                end = start
            if keep < size:
                log.warning("%s: dropping a partial last row (%d bytes) a killed process left", p, size - keep)
                f.truncate(keep)
                f.flush()
                os.fsync(f.fileno())
    new = not p.exists() or p.stat().st_size == 0
    f = open(p, "a", buffering=1)  # noqa: SIM115 - the caller keeps it open
    if new:
        f.write(header)
    return f


class TimeSource:
    """The two clocks a daemon reads: the wall clock (CLOCK_REALTIME, Unix seconds), which NTP may step, and
    CLOCK_MONOTONIC (seconds), which only slews. A test gives the daemon its own (one whose wall clock jumps)."""

    def wall_s(self) -> float:
        return time.time()

    def monotonic_s(self) -> float:
        return time.monotonic()


class Backoff:
    """Delays between attempts: `min_s`, doubling, at most `max_s`; `reset()` after a success."""

    def __init__(self, min_s: float, max_s: float) -> None:
        self.min_s, self.max_s = float(min_s), float(max_s)
        self.attempts = 0  # failed attempts since the last success

    def next_s(self) -> float:
        d = min(self.max_s, self.min_s * 2.0 ** self.attempts)
        self.attempts += 1
        return d

    def reset(self) -> None:
        self.attempts = 0


class CameraLink:
    """The camera on its own thread: a read blocks until the next frame (half a second at 2 frames/s), and the
    brains' timers must not wait for it. At most two frames wait, so a slow loop slows the reads as a direct read
    would.

    A read that raises `DeviceError` (the device is gone) closes the camera; reads that time out or fail otherwise
    leave it open until no frame has come for `stall_s`, then close it. A closed camera is reopened by URL after
    the backoff's delay (0.5 s, doubling, at most `reconnect_max_s`), forever; the first frame resets the backoff.
    `get()` hands the loop ("frame", f), ("error", e), ("end", None) or ("none", None); `status()` the link's
    state. `on_open(camera)` runs on this thread for every reopened camera before its first read."""

    def __init__(self, url: str, camera, opener: Callable[[str], object], *, stall_s: float, backoff: Backoff,
                 clocks: TimeSource, on_open: Callable[[object], None] | None = None) -> None:
        self.url = url
        self.camera = camera
        self._opener = opener
        self._on_open = on_open
        self.stall_s = float(stall_s)
        self.backoff = backoff
        self._clocks = clocks
        self._lock = threading.Lock()
        self.state = OPENING
        self.reconnects = 0  # reopened after a failure
        self.open_failures = 0
        self.last_error: str | None = None
        self._t_last_frame: float | None = None
        self._t_opened = clocks.monotonic_s()
        self._t_retry: float | None = None
        self._q: queue.Queue = queue.Queue(maxsize=2)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camnet-camera", daemon=True)
        self._thread.start()

    # -- the thread -----------------------------------------------------------------------------
    def _put(self, item: tuple) -> None:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.2)
                return
            except queue.Full:
                continue

    def _set(self, state: str, error: str | None = None) -> None:
        with self._lock:
            self.state = state
            if error is not None:
                self.last_error = error

    def _drop(self, why: str) -> None:
        """Close the camera; it is reopened after the backoff."""
        cam, self.camera = self.camera, None
        try:
            cam.close()
        except Exception as e:  # a vanished device may fail to close: it is gone either way
            log.debug("camera close after failure: %s", e)
        self._set(RECONNECTING, why)
        self._t_retry = self._clocks.monotonic_s() + self.backoff.next_s()
        log.warning("camera %s closed (%s); reopening with backoff", self.url, why)

    def _reopen(self) -> None:
        wait = self._t_retry - self._clocks.monotonic_s()
        if wait > 0 and self._stop.wait(min(wait, 0.2)):
            return
        if self._clocks.monotonic_s() < self._t_retry:
            return
        try:
            cam = self._opener(self.url)
            if self._on_open is not None:
                self._on_open(cam)
        except Exception as e:
            with self._lock:
                self.open_failures += 1
                self.last_error = f"reopen failed: {e}"
            self._t_retry = self._clocks.monotonic_s() + self.backoff.next_s()
            self._put(("error", f"camera reopen failed: {e}"))
            return
        with self._lock:
            self.camera, self.state, self.reconnects = cam, OPENING, self.reconnects + 1
            self._t_opened, self._t_retry = self._clocks.monotonic_s(), None
        log.info("camera %s reopened (reconnect %d)", self.url, self.reconnects)

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.camera is None:
                self._reopen()
                continue
            try:
                frame = self.camera.read(timeout_s=min(1.0, self.stall_s))
            except DeviceError as e:  # the device is gone (unplugged, its node removed)
                self._put(("error", f"camera: {e}"))
                self._drop(str(e))
                continue
            except Exception as e:  # a timeout, a driver's error or bug: reported; reopened once it lasts
                self._put(("error", f"camera: {e}"))
                now = self._clocks.monotonic_s()
                since = self._t_opened if self._t_last_frame is None else max(self._t_last_frame, self._t_opened)
                if now - since >= self.stall_s:
                    self._drop(f"no frame for {now - since:.1f} s: {e}")
                else:
                    self._set(STALLED, str(e))
                    if not isinstance(e, CaptureTimeoutError):
                        self._stop.wait(0.2)  # a read that fails at once must not spin
                continue
            if frame is None:
                self._set(ENDED)
                self._put(("end", None))
                return
            with self._lock:
                self.state, self._t_last_frame = STREAMING, self._clocks.monotonic_s()
            self.backoff.reset()
            self._put(("frame", frame))

    # -- the loop's side --------------------------------------------------------------------------
    def get(self, timeout_s: float) -> tuple[str, object]:
        """("frame", frame), ("end", None), ("error", text), or ("none", None) after timeout_s."""
        try:
            return self._q.get(timeout=timeout_s)
        except queue.Empty:
            return ("none", None)

    def status(self) -> dict:
        """Status `camera_link`: state, reconnects, failed reopens, last error, seconds since the last frame
        (`null` before one) and until the next reopen (`null` unless reconnecting)."""
        now = self._clocks.monotonic_s()
        with self._lock:
            return {"state": self.state, "reconnects": self.reconnects, "open_failures": self.open_failures,
                    "last_error": self.last_error,
                    "frame_age_s": None if self._t_last_frame is None else now - self._t_last_frame,
                    "retry_in_s": None if self._t_retry is None else max(0.0, self._t_retry - now)}

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)
