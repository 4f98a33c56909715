"""`v4l2://` — a USB/CSI camera through OpenCV's V4L2 backend, with manual exposure and gain.

An LED wand wants a short, fixed exposure: `exposure=` (microseconds) switches auto exposure off
(V4L2 "manual mode") and sets exposure_absolute, which V4L2 counts in 100 µs units. `gain=` sets the gain
in the driver's own units. Timestamps: OpenCV reports the V4L2 buffer timestamp (the kernel's
CLOCK_MONOTONIC at capture) as CAP_PROP_POS_MSEC; when a driver gives none, the time read() returned
on time.monotonic_ns() is used. Lost frames are counted from gaps in those timestamps.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

from camnet.drivers.camera.base import CameraSource, DeviceInfo, Frame
from camnet.drivers.camera.url import V4l2Settings

from camnet.errors import CaptureTimeoutError, DeviceError

SYSFS = Path("/sys/class/video4linux")


def detect_v4l2(sysfs: Path = SYSFS) -> Iterator[DeviceInfo]:
    """Capture nodes with their product names (metadata nodes, index ≠ 0, are skipped)."""
    if not sysfs.is_dir():
        return
    for node in sorted(sysfs.glob("video*"), key=lambda p: int(p.name[5:]) if p.name[5:].isdigit() else 0):
        try:
            name = (node / "name").read_text().strip()
        except OSError:
            continue
        index = (node / "index").read_text().strip() if (node / "index").exists() else "0"
        if index != "0":
            continue
        yield DeviceInfo(f"v4l2:///dev/{node.name}", name or node.name, "v4l2", f"/dev/{node.name}")


class V4l2Camera(CameraSource):
    def __init__(self, settings: V4l2Settings, url: str = "") -> None:
        super().__init__()
        import cv2

        self.settings = s = settings
        self.url = url
        if not os.path.exists(s.device):
            known = ", ".join(d.details for d in detect_v4l2()) or "none"
            raise DeviceError(f"no V4L2 device {s.device} (video devices on this machine: {known})")
        cap = cv2.VideoCapture(s.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise DeviceError(f"OpenCV's V4L2 backend cannot open {s.device} (busy, or not a capture device?)")
        self._cap = cap
        if s.fourcc:
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*s.fourcc))
        if s.width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, s.width)
        if s.height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, s.height)
        if s.fps:
            cap.set(cv2.CAP_PROP_FPS, s.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, s.buffers)
        if s.exposure is not None:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2_EXPOSURE_MANUAL
            cap.set(cv2.CAP_PROP_EXPOSURE, s.exposure / 100.0)  # exposure_absolute in 100 µs
        if s.gain is not None:
            cap.set(cv2.CAP_PROP_GAIN, s.gain)
        self._w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self._h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self._fps = float(cap.get(cv2.CAP_PROP_FPS) or s.fps or 30.0)
        self.applied = {"width": self._w, "height": self._h, "fps": self._fps,
                        "exposure_us": cap.get(cv2.CAP_PROP_EXPOSURE) * 100.0, "gain": cap.get(cv2.CAP_PROP_GAIN)}
        self._seq = 0
        self._last_t_ns: int | None = None
        self._timeout_s: float | None = None

    @property
    def resolution(self) -> tuple[int, int]:
        return (self._w, self._h)

    @property
    def nominal_fps(self) -> float:
        return self._fps

    def read(self, timeout_s: float = 2.0) -> Frame | None:
        import cv2

        if timeout_s != self._timeout_s:  # OpenCV's V4L2 select() timeout (default 10 s)
            self._cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, float(timeout_s) * 1000.0)
            self._timeout_s = timeout_s
        t0 = time.monotonic()
        ok, img = self._cap.read()
        t_read_ns = time.monotonic_ns()
        if not ok:
            raise CaptureTimeoutError(f"{self.settings.device}: no frame within {time.monotonic() - t0:.1f} s "
                                      f"(expected {self._w}x{self._h} at {self._fps:g} fps)")
        pos_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        t_ns = int(pos_ms * 1e6) if pos_ms and pos_ms > 0 else t_read_ns
        if self._last_t_ns is not None and self._fps > 0:
            gap = (t_ns - self._last_t_ns) * 1e-9 * self._fps
            if gap > 1.5:  # a timestamp gap of n periods is n - 1 lost frames
                self._seq += int(round(gap)) - 1
        self._last_t_ns = t_ns
        seq = self._seq
        self._seq += 1
        self._account(seq)
        return Frame(img, t_ns, seq, clock="monotonic")

    def close(self) -> None:
        if not self._closed:
            self._cap.release()
        super().close()
