"""V4L2 and DepthAI paths this machine can run: no device, no package, device listing from sysfs.
The with-hardware contract tests are in hil/camera/."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from camnet.drivers.camera import open_camera
from camnet.drivers.camera.v4l2 import detect_v4l2

from camnet.errors import DeviceError, InputError, MissingPackageError

PY = sys.executable


def test_v4l2_missing_device_is_a_device_error():
    missing = next(f"/dev/video{i}" for i in range(90, 200) if not os.path.exists(f"/dev/video{i}"))
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=f"no V4L2 device {missing}"):
        open_camera(f"v4l2://{missing}?width=640&height=480")
    assert time.monotonic() - t0 < 2.0


def test_v4l2_listing_reads_product_names_and_skips_metadata_nodes(tmp_path: Path):
    for node, name, index in (("video0", "HD Pro Webcam C920", "0"), ("video1", "HD Pro Webcam C920", "1"),
                              ("video2", "USB2.0 PC CAMERA", "0")):
        d = tmp_path / node
        d.mkdir()
        (d / "name").write_text(name + "\n")
        (d / "index").write_text(index + "\n")
    found = list(detect_v4l2(tmp_path))
    assert [(f.url, f.name) for f in found] == [("v4l2:///dev/video0", "HD Pro Webcam C920"),
                                                ("v4l2:///dev/video2", "USB2.0 PC CAMERA")]
    assert list(detect_v4l2(tmp_path / "absent")) == []


def test_depthai_without_the_package_names_it():
    code = ("import sys; sys.modules['depthai'] = None\n"
            "from camnet.drivers.camera import open_camera, detect_devices\n"
            "from camnet.errors import MissingPackageError\n"
            "try:\n    open_camera('depthai://')\n"
            "except MissingPackageError as e:\n    print('MISSING', e)\n"
            "print('NOTES', detect_devices()[1])\n")
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "MISSING the depthai:// camera driver needs the Python package 'depthai'" in r.stdout
    assert "DepthAI not searched" in r.stdout
    assert issubclass(MissingPackageError, ImportError)


def test_depthai_without_a_device_fails_fast_and_says_so():
    pytest.importorskip("depthai")  # the package is a declared optional dependency (camnet[depthai])
    code = ("import time; t=time.monotonic()\n"
            "from camnet.drivers.camera import open_camera\n"
            "from camnet.errors import DeviceError\n"
            "try:\n    open_camera('depthai://?fps=30')\n"
            "except DeviceError as e:\n    print('NODEVICE', e, round(time.monotonic()-t, 1))\n")
    env = dict(os.environ, DEPTHAI_SEARCH_TIMEOUT="1000", DEPTHAI_LEVEL="error")
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stderr  # and no segfault at exit
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("NODEVICE"))
    assert "no DepthAI device found" in line
    assert float(line.split()[-1]) < 8.0  # not the ~11 s default device search


def test_file_missing_and_not_a_video(tmp_path: Path):
    with pytest.raises(InputError, match="video file not found"):
        open_camera(f"file://{tmp_path}/nope.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video at all" * 10)
    with pytest.raises(DeviceError, match="cannot open"):
        open_camera(f"file://{junk}")
