"""`file://` — frames from a video file (or an image sequence pattern such as frame_%04d.png) via OpenCV.

Timestamps are on the "media" clock: the container's presentation time of each frame (CAP_PROP_POS_MSEC),
or frame index / fps where the container has none. `loop=1` restarts at the end (timestamps keep rising,
sequence numbers keep counting); `realtime=1` paces frames at the frame rate like a live camera.
"""

from __future__ import annotations

import os
import time

from camnet.drivers.camera.base import CameraSource, Frame
from camnet.drivers.camera.url import FileSettings

from camnet.errors import DeviceError, InputError


class FileCamera(CameraSource):
    def __init__(self, settings: FileSettings, url: str = "") -> None:
        super().__init__()
        import cv2

        self.settings = settings
        self.url = url
        path = settings.path
        is_pattern = "%" in os.path.basename(path)
        if not is_pattern and not os.path.isfile(path):
            raise InputError("video file not found", where=path)
        api = cv2.CAP_IMAGES if is_pattern else cv2.CAP_ANY
        self._cap = cv2.VideoCapture(path, api)
        if not self._cap.isOpened():
            raise DeviceError(f"OpenCV cannot open {path!r} as a video (backends: FFmpeg, images); is it a "
                              f"video file or an image pattern like frame_%04d.png?")
        fps = settings.fps or self._cap.get(cv2.CAP_PROP_FPS)
        self._fps = float(fps) if fps and fps > 0 else 30.0
        self._w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self._h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self._index = 0  # frames delivered (across loops)
        self._loop_offset_ns = 0
        self._last_t_ns = 0
        self._wall_start: float | None = None

    @property
    def resolution(self) -> tuple[int, int]:
        return (self._w, self._h)

    @property
    def nominal_fps(self) -> float:
        return self._fps

    def read(self, timeout_s: float = 2.0) -> Frame | None:
        import cv2

        ok, img = self._cap.read()
        if not ok:
            if not self.settings.loop or self._index == 0:
                return None
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self._loop_offset_ns = self._last_t_ns + int(1e9 / self._fps)
            ok, img = self._cap.read()
            if not ok:
                return None
        pos_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        local_index = int(self._cap.get(cv2.CAP_PROP_POS_FRAMES)) - 1
        if self.settings.fps or not pos_ms or pos_ms < 0:
            t_ns = int(round(max(local_index, 0) * 1e9 / self._fps))
        else:
            t_ns = int(round(pos_ms * 1e6))
        t_ns += self._loop_offset_ns
        self._last_t_ns = t_ns
        if self.settings.realtime:
            now = time.monotonic()
            if self._wall_start is None:
                self._wall_start = now - t_ns * 1e-9
            time.sleep(max(0.0, self._wall_start + t_ns * 1e-9 - now))
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        seq = self._index
        self._index += 1
        self._account(seq)
        return Frame(img, t_ns, seq, clock="media")

    def close(self) -> None:
        if not self._closed:
            self._cap.release()
        super().close()
