"""The shared file formats (docs/formats.md): round trips and one test per class of bad input.

Every bad-input test asserts the error is an InputError (a CamnetError) whose message names the file,
the line (or key) and the problem.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from camnet.calib import formats
from camnet.calib.formats import (
    Calibration,
    CameraPose,
    Observations,
    group_frames,
    read_calibration,
    read_ground_truth,
    read_intrinsics,
    read_observations,
    write_calibration,
    write_ground_truth,
    write_intrinsics,
    write_observations,
)
from camnet.errors import CamnetError, InputError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera

HEADER = "camera_id,timestamp,u1,v1,u2,v2\n"


def _write(tmp_path, name: str, text: str):
    p = tmp_path / name
    p.write_text(text)
    return p


def _error(fn, path) -> str:
    with pytest.raises(InputError) as ei:
        fn(path)
    assert isinstance(ei.value, CamnetError) and isinstance(ei.value, ValueError)
    return str(ei.value)


# --------------------------------------------------------------------------------------------------
# Observations
# --------------------------------------------------------------------------------------------------
def _sample_observations() -> Observations:
    nan = math.nan
    return Observations(
        camera_id=np.array(["2", "10", "2", "cam_a", "10"], dtype=object),
        timestamp=np.array([0.0, 0.0, 0.1, 0.1, 0.2]),
        uv1=np.array([[10.25, 20.5], [nan, nan], [-0.5, 479.5], [1000.1234, 3.0], [5.0, 6.0]]),
        uv2=np.array([[30.0, 40.0], [100.0, 200.0], [nan, nan], [7.0, 8.0], [nan, nan]]),
    )


def test_observations_round_trip_keeps_missing_leds_missing(tmp_path):
    obs = _sample_observations()
    p = tmp_path / "obs.csv"
    write_observations(p, obs)
    text = p.read_text()
    assert text.startswith(HEADER)
    assert "10,0.000000,,,100.0000,200.0000\n" in text  # a missing LED is two empty cells
    back = read_observations(p)
    ref = obs.sorted_by_time()
    assert len(back) == len(obs) == 5
    assert list(back.camera_id) == list(ref.camera_id)
    np.testing.assert_array_equal(back.timestamp, ref.timestamp)
    for a, b in ((back.uv1, ref.uv1), (back.uv2, ref.uv2)):
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(a[~np.isnan(a)], b[~np.isnan(b)], atol=5e-5)  # written with 4 decimals
    assert list(back.line) == [2, 3, 4, 5, 6]
    assert back.camera_ids == ["2", "10", "cam_a"]  # integers numerically, before strings


def test_observations_reader_accepts_reordered_columns_and_blank_lines(tmp_path):
    p = _write(tmp_path, "o.csv", "timestamp,camera_id,u2,v2,u1,v1\n\n0.5,3,1,2,,\n")
    obs = read_observations(p)
    assert list(obs.camera_id) == ["3"]
    assert np.isnan(obs.uv1).all()
    np.testing.assert_array_equal(obs.uv2, [[1.0, 2.0]])
    assert list(obs.line) == [3]


def test_obs_missing_file(tmp_path):
    p = tmp_path / "nope.csv"
    msg = _error(read_observations, p)
    assert str(p) in msg and "not found" in msg


def test_obs_empty_file(tmp_path):
    p = _write(tmp_path, "empty.csv", "")
    msg = _error(read_observations, p)
    assert f"{p}:1" in msg and "empty" in msg and "camera_id,timestamp,u1,v1,u2,v2" in msg


def test_obs_header_only(tmp_path):
    p = _write(tmp_path, "h.csv", HEADER)
    msg = _error(read_observations, p)
    assert str(p) in msg and "no observation rows" in msg


def test_obs_missing_column_in_header(tmp_path):
    p = _write(tmp_path, "m.csv", "camera_id,timestamp,u1,v1,u2\n1,0.0,1,2,3\n")
    msg = _error(read_observations, p)
    assert f"{p}:1" in msg and "missing column" in msg and "v2" in msg


def test_obs_non_numeric_value(tmp_path):
    p = _write(tmp_path, "n.csv", HEADER + "1,0.0,1,2,3,4\n1,0.1,1,abc,3,4\n")
    msg = _error(read_observations, p)
    assert f"{p}:3" in msg and "'v1'" in msg and "not a number" in msg and "abc" in msg


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "NaN"])
def test_obs_non_finite_value(tmp_path, bad):
    p = _write(tmp_path, "f.csv", HEADER + f"1,0.0,1,2,{bad},4\n")
    msg = _error(read_observations, p)
    assert f"{p}:2" in msg and "'u2'" in msg and "not finite" in msg


def test_obs_non_finite_timestamp(tmp_path):
    p = _write(tmp_path, "t.csv", HEADER + "1,inf,1,2,3,4\n")
    msg = _error(read_observations, p)
    assert f"{p}:2" in msg and "'timestamp'" in msg and "not finite" in msg


def test_obs_empty_timestamp(tmp_path):
    p = _write(tmp_path, "t.csv", HEADER + "1,,1,2,3,4\n")
    msg = _error(read_observations, p)
    assert f"{p}:2" in msg and "'timestamp'" in msg and "empty" in msg


def test_obs_half_an_led(tmp_path):
    p = _write(tmp_path, "half.csv", HEADER + "1,0.0,1,2,3,4\n1,0.1,,,3,\n")
    msg = _error(read_observations, p)
    assert f"{p}:3" in msg and "u2,v2" in msg and "one coordinate but not the other" in msg


def test_obs_row_with_neither_led(tmp_path):
    p = _write(tmp_path, "none.csv", HEADER + "1,0.0,,,,\n")
    msg = _error(read_observations, p)
    assert f"{p}:2" in msg and "neither LED" in msg


@pytest.mark.parametrize("row", ["1,0.0,1,2,3\n", "1,0.0,1,2,3,4,5\n"])
def test_obs_wrong_column_count(tmp_path, row):
    # too many cells is an error as too few are: the values would not line up with the header
    p = _write(tmp_path, "cols.csv", HEADER + "1,0.0,1,2,3,4\n" + row)
    msg = _error(read_observations, p)
    assert f"{p}:3" in msg and "expected 6 columns" in msg and f"found {row.count(',') + 1}" in msg


def test_obs_line_numbers_count_physical_lines(tmp_path):
    # a quoted cell spanning two lines must not shift the line numbers of later rows
    p = _write(tmp_path, "q.csv", HEADER + '"a\nb",0.0,1,2,3,4\n\n1,0.1,x,2,3,4\n')
    msg = _error(read_observations, p)
    assert f"{p}:5" in msg and "'u1'" in msg


def test_obs_empty_camera_id(tmp_path):
    p = _write(tmp_path, "id.csv", HEADER + " ,0.0,1,2,3,4\n")
    msg = _error(read_observations, p)
    assert f"{p}:2" in msg and "camera_id" in msg


def test_obs_not_text(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    msg = _error(read_observations, p)
    assert str(p) in msg and "UTF-8" in msg


def test_obs_writer_refuses_ids_that_break_the_csv(tmp_path):
    obs = Observations(np.array(["a,b"], dtype=object), np.array([0.0]), np.array([[1.0, 2.0]]),
                       np.array([[3.0, 4.0]]))
    with pytest.raises(InputError, match="camera id"):
        write_observations(tmp_path / "x.csv", obs)
    assert not (tmp_path / "x.csv").exists()


def test_group_frames_tolerance():
    ts = np.array([0.0, 0.0004, 0.1, 0.1009, 0.2, 0.2011, 0.3])
    np.testing.assert_array_equal(group_frames(ts, 1e-3), [0, 0, 1, 1, 2, 3, 4])
    # the comparison is strict: a gap equal to the tolerance still joins (diff > tol starts a new frame)
    np.testing.assert_array_equal(group_frames(np.array([0.0, 0.5, 1.5]), 0.5), [0, 0, 1])
    # unsorted input: indices follow the rows, frames follow time
    np.testing.assert_array_equal(group_frames(np.array([0.2, 0.0, 0.1001, 0.1]), 1e-3), [2, 0, 1, 1])
    # rows join the previous row, so a slow drift chains into one frame: documented behaviour
    np.testing.assert_array_equal(group_frames(np.array([0.0, 0.0008, 0.0016, 0.0024]), 1e-3), [0, 0, 0, 0])
    assert len(group_frames(np.array([]), 1e-3)) == 0
    np.testing.assert_array_equal(group_frames([0.0, 0.5, 0.0001], 1e-3), [0, 1, 0])  # a plain list too
    # zero tolerance: only identical timestamps share a frame
    np.testing.assert_array_equal(group_frames(np.array([1.0, 1.0, 1.0 + 1e-12]), 0.0), [0, 0, 1])


# --------------------------------------------------------------------------------------------------
# Intrinsics
# --------------------------------------------------------------------------------------------------
def _cams() -> dict[str, PinholeCamera]:
    return {
        "10": PinholeCamera(1920, 1080, 1150.5, 1151.25, 959.5, 539.5, (-0.21, 0.05, 1e-4, -3e-4, 0.001)),
        "2": PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5),
    }


def test_intrinsics_round_trip(tmp_path):
    p = tmp_path / "intr.json"
    write_intrinsics(p, _cams())
    data = json.loads(p.read_text())
    assert list(data["cameras"]) == ["2", "10"]
    assert data["cameras"]["10"]["dist"] == [-0.21, 0.05, 1e-4, -3e-4, 0.001]
    back = read_intrinsics(p)
    assert back == _cams()  # frozen dataclasses compare by value; floats are written with repr precision


def _intr(tmp_path, entry) -> str:
    p = _write(tmp_path, "intr.json", json.dumps({"cameras": {"7": entry}}))
    return p


_GOOD = {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 239.5,
         "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}


def test_intrinsics_missing_file(tmp_path):
    p = tmp_path / "no.json"
    msg = _error(read_intrinsics, p)
    assert str(p) in msg and "not found" in msg


def test_intrinsics_not_json_reports_the_line(tmp_path):
    p = _write(tmp_path, "bad.json", '{\n "cameras": {\n  "1": {"width": 640,,}\n }\n}\n')
    msg = _error(read_intrinsics, p)
    assert f"{p}:3" in msg and "not valid JSON" in msg


def test_intrinsics_wrong_top_level(tmp_path):
    p = _write(tmp_path, "top.json", json.dumps({"cams": {}}))
    msg = _error(read_intrinsics, p)
    assert str(p) in msg and '"cameras"' in msg


def test_intrinsics_no_cameras(tmp_path):
    p = _write(tmp_path, "none.json", json.dumps({"cameras": {}}))
    msg = _error(read_intrinsics, p)
    assert str(p) in msg and "empty" in msg


@pytest.mark.parametrize("key", ["width", "height", "fx", "fy", "cx", "cy"])
def test_intrinsics_missing_key(tmp_path, key):
    entry = {k: v for k, v in _GOOD.items() if k != key}
    p = _intr(tmp_path, entry)
    msg = _error(read_intrinsics, p)
    assert str(p) in msg and "cameras.7" in msg and f"missing key '{key}'" in msg


def test_intrinsics_negative_focal_length(tmp_path):
    p = _intr(tmp_path, {**_GOOD, "fy": -500.0})
    msg = _error(read_intrinsics, p)
    assert str(p) in msg and "cameras.7" in msg and "'fy' must be > 0" in msg and "-500" in msg


@pytest.mark.parametrize("value", ["500", None, True, float("nan")])
def test_intrinsics_non_numeric(tmp_path, value):
    p = _intr(tmp_path, {**_GOOD, "fx": value})
    msg = _error(read_intrinsics, p)
    assert "cameras.7" in msg and "'fx' must be a number" in msg


def test_intrinsics_fractional_width(tmp_path):
    p = _intr(tmp_path, {**_GOOD, "width": 640.5})
    msg = _error(read_intrinsics, p)
    assert "cameras.7" in msg and "'width'" in msg and "whole number" in msg


@pytest.mark.parametrize("dist", [[0.1, 0.2, 0.3], "0.1,0.2", [0.1, "x", 0, 0, 0], [0.1, True, 0, 0, 0],
                                  [float("nan"), 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0, 0]])
def test_intrinsics_bad_dist_list(tmp_path, dist):
    p = _intr(tmp_path, {**_GOOD, "dist": dist})
    msg = _error(read_intrinsics, p)
    assert "cameras.7" in msg and "'dist' must be a list of 5" in msg


def test_intrinsics_dist_may_be_four_long_or_absent(tmp_path):
    p = _intr(tmp_path, {**_GOOD, "dist": [-0.1, 0.01, 0.0, 0.0]})
    assert read_intrinsics(p)["7"].dist == (-0.1, 0.01, 0.0, 0.0, 0.0)
    p = _intr(tmp_path, {k: v for k, v in _GOOD.items() if k != "dist"})
    assert read_intrinsics(p)["7"].dist == (0.0,) * 5


# --------------------------------------------------------------------------------------------------
# Calibration and ground truth
# --------------------------------------------------------------------------------------------------
def _calib() -> Calibration:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6))
    cov = A @ A.T * 1e-4
    return Calibration(
        reference_camera="2",
        wand_length_m=1.0,
        cameras={
            "2": CameraPose(np.eye(3), np.zeros(3), np.zeros((6, 6))),
            "10": CameraPose(so3.exp(np.array([0.1, -2.0, 0.3])), np.array([1.5, -2.25, 3.0]), cov,
                             {"rms_px": 0.41, "neighbours": ["2"]}),
            "cam_b": CameraPose(so3.exp(np.array([3.0, 0.1, 0.0])), np.array([0.0, 1.0, 0.0])),
        },
        uncalibrated={"11": "no shared frames with a calibrated camera"},
        summary={"rms_px": 0.5, "cameras_calibrated": 3},
    )


def test_calibration_round_trip(tmp_path):
    p = tmp_path / "calib.json"
    c = _calib()
    write_calibration(p, c)
    data = json.loads(p.read_text())
    assert data["format"] == "camnet.calibration/1"
    assert "covariance_convention" in data
    assert list(data["cameras"]) == ["2", "10", "cam_b"]
    assert "covariance" not in data["cameras"]["cam_b"]
    assert data["cameras"]["10"]["rms_px"] == 0.41  # extra per-camera keys sit next to the pose
    back = read_calibration(p)
    assert back.reference_camera == "2" and back.wand_length_m == 1.0
    assert back.uncalibrated == c.uncalibrated and back.summary == c.summary
    assert set(back.cameras) == set(c.cameras)
    for cid, pose in c.cameras.items():
        b = back.cameras[cid]
        np.testing.assert_array_equal(b.R_world_camera, pose.R_world_camera)
        np.testing.assert_array_equal(b.t_world_camera, pose.t_world_camera)
        np.testing.assert_array_equal(b.T_world_camera[:3, 3], pose.t_world_camera)
        if pose.covariance is None:
            assert b.covariance is None
        else:
            np.testing.assert_array_equal(b.covariance, pose.covariance)
        assert b.extra == pose.extra


def test_ground_truth_round_trip_with_injected(tmp_path):
    p = tmp_path / "gt.json"
    cams = {"1": (so3.exp(np.array([0.2, 0.0, -1.0])), np.array([0.0, 0.5, 2.5])),
            "0": (np.eye(3), np.array([1.0, 2.0, 3.0]))}
    injected = {"dropped_leds": 3, "reflections": [["1", 0.1, 2]], "swaps": [["0", 0.2]]}
    write_ground_truth(p, cameras=cams, wand_length_m=0.5, scenario={"name": "t", "seed": 4},
                       extra={"injected": injected})
    data = json.loads(p.read_text())
    assert data["format"] == "camnet.ground_truth/1" and data["reference_camera"] == "0"
    assert data["injected"] == injected and data["scenario"] == {"name": "t", "seed": 4}
    gt = read_ground_truth(p)
    assert gt.reference_camera == "0" and gt.wand_length_m == 0.5
    for cid, (R, t) in cams.items():
        np.testing.assert_array_equal(gt.cameras[cid].R_world_camera, R)
        np.testing.assert_array_equal(gt.cameras[cid].t_world_camera, t)
        assert gt.cameras[cid].covariance is None


def _calib_file(tmp_path, cam_entry, **top):
    data = {"format": "camnet.calibration/1", "reference_camera": "1", "wand_length_m": 1.0,
            "cameras": {"1": cam_entry}, **top}
    return _write(tmp_path, "c.json", json.dumps(data))


_POSE = {"R_world_camera": np.eye(3).tolist(), "t_world_camera": [0.0, 0.0, 0.0]}


def test_calibration_not_a_rotation(tmp_path):
    p = _calib_file(tmp_path, {**_POSE, "R_world_camera": [[1, 0, 0], [0, 1, 0], [0, 0.5, 1]]})
    msg = _error(read_calibration, p)
    assert str(p) in msg and "cameras.1" in msg and "not a rotation matrix" in msg


def test_calibration_reflection_is_not_a_rotation(tmp_path):
    p = _calib_file(tmp_path, {**_POSE, "R_world_camera": np.diag([1.0, 1.0, -1.0]).tolist()})
    msg = _error(read_calibration, p)
    assert "cameras.1" in msg and "not a rotation matrix" in msg and "det -1" in msg


def test_calibration_nan_rotation_is_rejected(tmp_path):
    # NaN compares False with every tolerance: this passed the rotation check before
    nan_R = [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]]
    p = _calib_file(tmp_path, {**_POSE, "R_world_camera": nan_R})
    msg = _error(read_calibration, p)
    assert "cameras.1" in msg and "non-finite" in msg


def test_calibration_wrong_shapes_and_keys(tmp_path):
    p = _calib_file(tmp_path, {**_POSE, "t_world_camera": [0.0, 0.0]})
    assert "must be 3x3 and t_world_camera 3" in _error(read_calibration, p)
    p = _calib_file(tmp_path, {"R_world_camera": np.eye(3).tolist()})
    assert "missing key 't_world_camera'" in _error(read_calibration, p)
    p = _calib_file(tmp_path, {**_POSE, "covariance": np.eye(3).tolist()})
    assert "covariance must be 6x6" in _error(read_calibration, p)
    asym = np.eye(6)
    asym[0, 1] = 0.5
    p = _calib_file(tmp_path, {**_POSE, "covariance": asym.tolist()})
    assert "symmetric" in _error(read_calibration, p)
    p = _calib_file(tmp_path, {**_POSE}, format="something/2")
    msg = _error(read_calibration, p)
    assert "unknown format" in msg and "camnet.calibration/1" in msg
    p = _calib_file(tmp_path, {**_POSE}, wand_length_m="one metre")
    assert "'wand_length_m' must be a number" in _error(read_calibration, p)


def test_calibration_not_json(tmp_path):
    p = _write(tmp_path, "c.json", '{"format": "camnet.calibration/1",\n\n "cameras": }')
    msg = _error(read_calibration, p)
    assert f"{p}:3" in msg and "not valid JSON" in msg


def test_atomic_write_leaves_no_partial_file(tmp_path):
    p = tmp_path / "calib.json"
    write_calibration(p, _calib())
    before = p.read_text()
    bad = _calib()
    bad.summary = {"x": object()}  # not JSON serialisable: the write fails half way
    with pytest.raises(TypeError):
        write_calibration(p, bad)
    assert p.read_text() == before
    assert [q.name for q in tmp_path.iterdir()] == ["calib.json"]


def test_camera_sort_key():
    assert formats.sorted_ids(["10", "2", "b", "a", 3]) == ["2", "3", "10", "a", "b"]
