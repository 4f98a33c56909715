"""The one camera interface every driver implements.

A `CameraSource` is opened by URL (see `camnet.drivers.camera.open_camera`), used as a context manager, and
yields `Frame`s: a BGR image, a capture timestamp on a named clock, and a sequence number. Drivers count the
frames they know were lost (sequence gaps or timestamp gaps) in `dropped`.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Clocks a Frame's t_capture_ns can be on (Frame.clock):
#   "monotonic"  CLOCK_MONOTONIC of this machine (V4L2 buffer stamps, DepthAI host-synced stamps),
#                shared by every camera on one machine
#   "media"      position in a video file (file://), from the container's timestamps
#   "scenario"   simulated time of a scenario (mock://), shared by every mock camera of that scenario
CLOCKS = ("monotonic", "media", "scenario")


@dataclass
class Frame:
    image: np.ndarray  # (H, W, 3) uint8, BGR
    t_capture_ns: int  # capture time (middle of the exposure where the driver knows it), on `clock`
    seq: int  # sequence number from the source (0-based; gaps mean lost frames)
    clock: str = "monotonic"
    truth: Any = None  # mock:// only: the true LED projections (drivers.camera.mock.LedTruth)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def t_capture_s(self) -> float:
        return self.t_capture_ns * 1e-9

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        return int(self.image.shape[0])


@dataclass(frozen=True)
class DeviceInfo:
    """A camera a driver found: `url` opens it, `name` is what a person recognises (the product name)."""

    url: str
    name: str
    backend: str  # "v4l2" | "depthai"
    details: str = ""


class CameraSource(abc.ABC):
    """Base class of every camera driver.

    `read()` returns the next Frame, or None at the end of a finite stream (file:// without loop, mock://
    with frames=N). It raises CaptureTimeoutError when a live source gives nothing within `timeout_s`.
    """

    url: str = ""

    def __init__(self) -> None:
        self.frames_read = 0
        self.dropped = 0
        self._closed = False
        self._last_seq: int | None = None

    # -- the interface ------------------------------------------------------------------------
    @abc.abstractmethod
    def read(self, timeout_s: float = 2.0) -> Frame | None: ...

    def close(self) -> None:
        self._closed = True

    @property
    def resolution(self) -> tuple[int, int] | None:
        """(width, height) when known before the first frame."""
        return None

    @property
    def nominal_fps(self) -> float | None:
        return None

    # -- shared helpers -----------------------------------------------------------------------
    def _account(self, seq: int) -> None:
        # a jump in the source's own sequence numbers is frames lost between sensor and us
        if self._last_seq is not None and seq > self._last_seq + 1:
            self.dropped += seq - self._last_seq - 1
        self._last_seq = seq
        self.frames_read += 1

    def __enter__(self) -> CameraSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        while True:
            f = self.read()
            if f is None:
                return
            yield f
