"""Camera URLs → typed settings; bad URLs are InputErrors that restate the grammar."""

from __future__ import annotations

import pytest
from camnet.drivers.camera.url import (
    GRAMMAR,
    DepthaiSettings,
    FileSettings,
    MockBoardSettings,
    MockWandSettings,
    V4l2Settings,
    parse_camera_url,
)

from camnet.errors import InputError


def test_v4l2_options_are_typed():
    s = parse_camera_url("v4l2:///dev/video2?width=1280&height=720&fps=60&fourcc=MJPG&exposure=2000&gain=4")
    assert s == V4l2Settings("/dev/video2", 1280, 720, 60.0, "MJPG", 2000.0, 4.0)
    assert parse_camera_url("v4l2://3").device == "/dev/video3"
    assert parse_camera_url("v4l2:///dev/video0?exposure=auto").exposure is None


def test_depthai_file_mock():
    assert parse_camera_url("depthai://").device_id == ""
    d = parse_camera_url("depthai://18443010D1?socket=CAM_B&resolution=1920x1080&exposure=1500&iso=800")
    assert d == DepthaiSettings("18443010D1", "CAM_B", 30.0, (1920, 1080), 1500.0, 800)
    f = parse_camera_url("file:///data/my%20clip.mp4?loop=1&realtime=yes")
    assert f == FileSettings("/data/my clip.mp4", True, True, None)
    assert parse_camera_url("file:///data/frame_%04d.png").path == "/data/frame_%04d.png"  # image sequence
    m = parse_camera_url("mock://wand?scenario=cube50&camera=3&seed=1&fps=10&same_colour_lights=2")
    assert isinstance(m, MockWandSettings)
    assert (m.scenario, m.camera, m.seed, m.fps, m.same_colour_lights) == ("cube50", "3", 1, 10.0, 2)
    assert isinstance(parse_camera_url("mock://board?pattern=charuco&cols=8"), MockBoardSettings)


@pytest.mark.parametrize(("url", "fragment"), [
    ("rtsp://cam/stream", "unknown camera scheme 'rtsp'"),
    ("v4l2:///dev/video0?widht=640", "unknown option 'widht'"),
    ("v4l2:///dev/video0?width=wide", "option width='wide'"),
    ("v4l2:///dev/video0?fourcc=MJPEG", "fourcc must be 4 characters"),
    ("depthai://?socket=LEFT", "socket must be a board socket name"),
    ("depthai://?resolution=1280", "WIDTHxHEIGHT"),
    ("file://", "a path is required"),
    ("file:///a.mp4?loop=maybe", "expected 0/1"),
    ("mock://wand?occlusion=1.5", "occlusion must be in [0, 1)"),
    ("mock://wand?width=640", "give both width and height"),
    ("mock://teapot", "unknown mock source 'teapot'"),
    ("mock://targets?camera=3", "camera must be 0, 1 or 2"),
    ("mock://targets?walk=run", "walk must be waypoint or wandering"),
    ("mock://targets?fps=0", "fps must be > 0"),
    ("/dev/video0", "expected a camera URL"),
])
def test_bad_urls_name_the_problem_and_restate_the_grammar(url, fragment):
    with pytest.raises(InputError) as e:
        parse_camera_url(url)
    msg = str(e.value)
    assert fragment in msg
    if "unknown" in fragment or "expected a camera URL" in fragment:
        assert GRAMMAR.splitlines()[0].strip() in msg
