"""Contract tests for real cameras (V4L2 webcams, OAK/DepthAI). Skipped when no such hardware is attached.

Run (see hil/camera/README.md):
    .venv/bin/pytest hil/camera -v                                # every camera `camnet devices` finds
    CAMNET_HIL_CAMERAS="v4l2:///dev/video2?width=1280&height=720&fps=30" .venv/bin/pytest hil/camera -v
    CAMNET_HIL_WAND=1 ...                                         # also: a lit wand is in view
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

os.environ.setdefault("DEPTHAI_SEARCH_TIMEOUT", "3000")
os.environ.setdefault("DEPTHAI_LEVEL", "error")

import itertools

from camnet.drivers.camera import detect_devices, open_camera


def _urls() -> list[str]:
    env = os.environ.get("CAMNET_HIL_CAMERAS")
    if env:
        return [u.strip() for u in env.split(",") if u.strip()]
    try:
        cams, _ = detect_devices()
    except Exception:  # the listing itself is under test elsewhere; here it only finds hardware
        return []
    return [c.url for c in cams]


URLS = _urls()
pytestmark = [pytest.mark.hil, pytest.mark.skipif(not URLS, reason="no camera attached (set CAMNET_HIL_CAMERAS)")]


@pytest.mark.parametrize("url", URLS or ["none"])
def test_frames_have_images_increasing_stamps_and_sequence(url):
    with open_camera(url) as cam:
        frames = [cam.read(timeout_s=5.0) for _ in range(40)]
        dropped = cam.dropped
    assert all(f is not None for f in frames)
    shapes = {f.image.shape for f in frames}
    assert len(shapes) == 1 and next(iter(shapes))[2] == 3
    assert all(f.image.dtype == np.uint8 for f in frames)
    seqs = [f.seq for f in frames]
    assert all(b > a for a, b in itertools.pairwise(seqs))
    assert dropped == sum(b - a - 1 for a, b in itertools.pairwise(seqs))
    stamps = np.array([f.t_capture_ns for f in frames])
    assert np.all(np.diff(stamps) > 0)
    assert all(f.clock == "monotonic" for f in frames)
    # monotonic stamps are near "now" on this machine's monotonic clock (DepthAI syncs its clock to the host)
    assert abs(time.monotonic_ns() - int(stamps[-1])) < 2e9


@pytest.mark.parametrize("url", URLS or ["none"])
def test_frame_period_matches_the_nominal_rate(url):
    with open_camera(url) as cam:
        fps = cam.nominal_fps
        frames = [cam.read(timeout_s=5.0) for _ in range(60)]
    period = np.median(np.diff([f.t_capture_ns for f in frames[10:]])) * 1e-9
    assert fps and abs(period * fps - 1.0) < 0.3, (period, fps)


@pytest.mark.parametrize("url", [u for u in URLS if u.startswith("v4l2:")] or ["none"])
def test_v4l2_manual_exposure_changes_brightness(url):
    sep = "&" if "?" in url else "?"
    means = []
    for exposure_us in (300, 20000):
        with open_camera(f"{url}{sep}exposure={exposure_us}") as cam:
            for _ in range(10):  # let the sensor settle on the new exposure
                f = cam.read(timeout_s=5.0)
            means.append(float(f.image.mean()))
    assert means[1] > means[0] + 5, means


@pytest.mark.parametrize("url", URLS or ["none"])
def test_close_is_idempotent_and_reopen_works(url):
    cam = open_camera(url)
    cam.read(timeout_s=5.0)
    cam.close()
    cam.close()
    with open_camera(url) as again:
        assert again.read(timeout_s=5.0) is not None


@pytest.mark.skipif(os.environ.get("CAMNET_HIL_WAND") != "1", reason="set CAMNET_HIL_WAND=1 with a lit wand in view")
@pytest.mark.parametrize("url", URLS or ["none"])
def test_wand_in_view_is_detected(url):
    from camnet.vision.detector import WandDetector

    det = WandDetector()
    with open_camera(url) as cam:
        statuses = [det.detect(cam.read(timeout_s=5.0).image).status for _ in range(100)]
    assert statuses.count("both") > 50, statuses
