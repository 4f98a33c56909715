"""Intrinsics: calibration from mock board views recovers the true camera; imports of OpenCV and ROS files."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from camnet.calib.formats import read_intrinsics
from camnet.errors import InputError
from camnet.vision.commands import run_intrinsics_calibrate, run_intrinsics_import
from camnet.vision.intrinsics import BoardSpec, import_intrinsics


@pytest.mark.parametrize(("pattern", "cols", "rows"), [("chessboard", 9, 6), ("charuco", 8, 6)])
def test_board_calibration_recovers_the_true_intrinsics(tmp_path: Path, pattern, cols, rows):
    # true camera: fx = fy = 600, principal point (322.5, 237.5), k1 -0.12, k2 0.05 (MockBoardCamera)
    url = f"mock://board?pattern={pattern}&cols={cols}&rows={rows}&width=640&height=480&fx=600&views=12&seed=2"
    out = tmp_path / "intr.json"
    msg = run_intrinsics_calibrate(url, BoardSpec(pattern, cols, rows, 0.03), out, camera_id="7", views=12)
    cam = read_intrinsics(out)["7"]
    assert "RMS reprojection" in msg
    assert abs(cam.fx - 600) / 600 < 0.01 and abs(cam.fy - 600) / 600 < 0.01
    assert abs(cam.cx - 322.5) < 3 and abs(cam.cy - 237.5) < 3
    assert abs(cam.dist[0] + 0.12) < 0.02 and abs(cam.dist[1] - 0.05) < 0.05
    assert (cam.width, cam.height) == (640, 480)


def test_too_few_views_is_a_clear_error(tmp_path: Path):
    from camnet.errors import CalibrationError

    url = "mock://board?pattern=chessboard&cols=9&rows=6&width=320&height=240&fx=300&views=3"
    with pytest.raises(CalibrationError, match="need ≥ 4"):
        run_intrinsics_calibrate(url, BoardSpec("chessboard", 9, 6, 0.03), tmp_path / "x.json")
    with pytest.raises(CalibrationError, match="found in 0 distinct views"):
        run_intrinsics_calibrate(url, BoardSpec("chessboard", 7, 5, 0.03), tmp_path / "x.json")


def test_import_opencv_filestorage_and_merge(tmp_path: Path):
    p = tmp_path / "cam.yaml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", np.array([[901.5, 0, 640.25], [0, 902.5, 360.75], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[-0.21, 0.07, 0.001, -0.002, 0.01]]))
    fs.release()
    out = tmp_path / "intrinsics.json"
    out.write_text(json.dumps({"cameras": {"1": {"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320,
                                                  "cy": 240, "dist": [0, 0, 0, 0, 0]}}}))
    run_intrinsics_import(p, out, camera_id="3")
    cams = read_intrinsics(out)
    assert set(cams) == {"1", "3"}
    c = cams["3"]
    assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (1280, 720, 901.5, 902.5, 640.25, 360.75)
    assert np.allclose(c.dist, [-0.21, 0.07, 0.001, -0.002, 0.01])


def test_import_ros_camera_info(tmp_path: Path):
    p = tmp_path / "left.yaml"
    p.write_text("image_width: 640\nimage_height: 480\ncamera_name: left\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                 "  data: [500.5, 0.0, 319.5, 0.0, 501.0, 239.25, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\n"
                 "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0.0, 0.001, 0.0]\n")
    c = import_intrinsics(p)
    assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (640, 480, 500.5, 501.0, 319.5, 239.25)
    assert np.allclose(c.dist, [-0.1, 0.01, 0.0, 0.001, 0.0])


@pytest.mark.parametrize(("text", "fragment"), [
    ("image_width: 640\nimage_height: 480\n", "missing key 'camera_matrix'"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix:\n  data: [1, 0, 0, 0, 1, 0]\n", "9 numbers"),
    ("image_width: 640\nimage_height: 480\ndistortion_model: equidistant\ncamera_matrix:\n"
     "  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_coefficients:\n  data: [0.1, 0, 0, 0]\n",
     "is not OpenCV's"),
    ("camera_matrix:\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n", "give --width and --height"),
    ("{{{ not yaml", "OpenCV can read"),
])
def test_bad_import_files_name_the_file_and_the_key(tmp_path: Path, text, fragment):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        import_intrinsics(p)
    assert fragment in str(e.value) and str(p) in str(e.value)
