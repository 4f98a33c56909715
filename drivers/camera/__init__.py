"""Camera sources chosen by URL (v4l2://, depthai://, file://, mock://), imported lazily.

    from camnet.drivers.camera import open_camera
    with open_camera("mock://wand?scenario=room12&camera=0&seed=1") as cam:
        for frame in cam:            # Frame(image BGR uint8, t_capture_ns, seq, clock, truth)
            ...

`detect_devices()` lists the cameras this machine has (V4L2 nodes, DepthAI devices). The grammar of every
scheme is in `camnet.drivers.camera.url` (and docs/drivers.md).
"""

from __future__ import annotations

from camnet.drivers.camera.base import CameraSource, DeviceInfo, Frame
from camnet.drivers.camera.url import GRAMMAR, parse_camera_url

__all__ = ["GRAMMAR", "CameraSource", "DeviceInfo", "Frame", "detect_devices", "open_camera", "parse_camera_url"]


def open_camera(url: str) -> CameraSource:
    """Open a camera by URL. Raises InputError (bad URL), DeviceError (no such device) or
    MissingPackageError (e.g. depthai not installed)."""
    from camnet.drivers.camera import url as u

    s = parse_camera_url(url)
    if isinstance(s, u.V4l2Settings):
        from camnet.drivers.camera.v4l2 import V4l2Camera

        return V4l2Camera(s, url)
    if isinstance(s, u.DepthaiSettings):
        from camnet.drivers.camera.depthai_cam import DepthaiCamera

        return DepthaiCamera(s, url)
    if isinstance(s, u.FileSettings):
        from camnet.drivers.camera.file import FileCamera

        return FileCamera(s, url)
    if isinstance(s, u.MockWandSettings):
        from camnet.drivers.camera.mock import MockWandCamera

        return MockWandCamera(s, url)
    if isinstance(s, u.MockTargetsSettings):
        from camnet.drivers.camera.mock_targets import MockTargetCamera

        return MockTargetCamera(s, url)
    if isinstance(s, u.MockSceneSettings):
        from camnet.drivers.camera.mock_scene import MockSceneCamera

        return MockSceneCamera(s, url)
    from camnet.drivers.camera.mock import MockBoardCamera

    return MockBoardCamera(s, url)


def detect_devices(*, depthai: bool = True) -> tuple[list[DeviceInfo], list[str]]:
    """Cameras found on this machine, and notes on what could not be searched (e.g. depthai missing)."""
    from camnet.drivers.camera.v4l2 import detect_v4l2

    found = list(detect_v4l2())
    notes: list[str] = []
    if depthai:
        from camnet.drivers.camera.depthai_cam import detect_depthai

        devs, note = detect_depthai()
        found += devs
        if note:
            notes.append(note)
    return found, notes
