"""`depthai://` — an OAK camera through the DepthAI 3 API (imported only when used).

Without the package: MissingPackageError naming it. Without a device: DeviceError, after one quick device
listing (not the ~11 s default search; DEPTHAI_SEARCH_TIMEOUT defaults to 1000 ms here). Timestamps are the
frame's `getTimestamp()`, DepthAI's host-synced steady clock (the same base as time.monotonic()); lost frames
are gaps in `getSequenceNum()`. The pipeline is stopped and waited for on close (avoids the exit segfault).
"""

from __future__ import annotations

import os

from camnet.drivers.camera.base import CameraSource, DeviceInfo, Frame
from camnet.drivers.camera.url import DepthaiSettings

from camnet.errors import CaptureTimeoutError, DeviceError, MissingPackageError


def _import_depthai():
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    os.environ.setdefault("DEPTHAI_SEARCH_TIMEOUT", "1000")
    try:
        import depthai
    except ImportError:
        raise MissingPackageError("depthai", "the depthai:// camera driver") from None
    return depthai


def _device_id(info) -> str:
    for attr in ("getDeviceId", "getMxId"):
        f = getattr(info, attr, None)
        if f is not None:
            return str(f())
    return str(getattr(info, "deviceId", "") or getattr(info, "name", ""))


def detect_depthai() -> tuple[list[DeviceInfo], str | None]:
    try:
        dai = _import_depthai()
    except MissingPackageError as e:
        return [], f"DepthAI not searched: {e}"
    out = []
    for info in dai.Device.getAllAvailableDevices():
        did = _device_id(info)
        out.append(DeviceInfo(f"depthai://{did}", f"OAK / DepthAI {getattr(info, 'name', '')}".strip(), "depthai",
                              f"state {getattr(info, 'state', '?')}, protocol {getattr(info, 'protocol', '?')}"))
    return out, None


class DepthaiCamera(CameraSource):
    def __init__(self, settings: DepthaiSettings, url: str = "") -> None:
        super().__init__()
        dai = _import_depthai()
        self.settings = s = settings
        self.url = url
        available = dai.Device.getAllAvailableDevices()
        ids = [_device_id(i) for i in available]
        if not available:
            raise DeviceError("no DepthAI device found (searched USB and the network; is the OAK plugged in, "
                              "and is /dev/bus/usb visible in this container?)")
        if s.device_id and s.device_id not in ids:
            raise DeviceError(f"no DepthAI device {s.device_id!r}; found: {', '.join(ids)}")
        socket = getattr(dai.CameraBoardSocket, s.socket, None)
        if socket is None:
            raise DeviceError(f"this depthai has no board socket {s.socket!r}")
        device = dai.Device(dai.DeviceInfo(s.device_id)) if s.device_id else dai.Device()
        self._pipeline = dai.Pipeline(device)
        cam = self._pipeline.create(dai.node.Camera).build(socket)
        out = cam.requestOutput(tuple(s.resolution), dai.ImgFrame.Type.BGR888i, fps=s.fps)
        self._queue = out.createOutputQueue(maxSize=4, blocking=False)
        if s.exposure is not None:  # a short fixed exposure for the LEDs, set before the pipeline starts
            cam.initialControl.setManualExposure(int(s.exposure), int(s.iso or 400))
        self._pipeline.start()

    @property
    def resolution(self) -> tuple[int, int]:
        return tuple(self.settings.resolution)

    @property
    def nominal_fps(self) -> float:
        return self.settings.fps

    def read(self, timeout_s: float = 2.0) -> Frame | None:
        import datetime

        msg = self._queue.get(datetime.timedelta(seconds=timeout_s))  # None when nothing came in time
        if msg is None:
            raise CaptureTimeoutError(f"{self.url}: no frame within {timeout_s} s")
        seq = int(msg.getSequenceNum())
        t_ns = int(msg.getTimestamp().total_seconds() * 1e9)
        self._account(seq)
        return Frame(msg.getCvFrame(), t_ns, seq, clock="monotonic",
                     meta={"exposure_us": msg.getExposureTime().total_seconds() * 1e6})

    def close(self) -> None:
        if not self._closed:
            self._pipeline.stop()
            self._pipeline.wait()
        super().close()
