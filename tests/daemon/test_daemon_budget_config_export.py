"""Pure parts of the daemon: the radio-power budget's decisions, node config validation (errors name the key),
the shared clock, coverage guidance, and the export formats read back by OpenCV and parsed as COLMAP text."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from camnet.budget import Budget, BudgetConfig
from camnet.calib.formats import read_calibration
from camnet.daemon import Coverage, SharedClock, align_mock_url, daemon_config_from_dict, load_daemon_config
from camnet.errors import ConfigError
from camnet.export import calibration_from_status, write_export
from camnet.geometry import so3


# -- budget ---------------------------------------------------------------------------------------------
def test_hourly_budget_throttles_before_exceeding_and_refills():
    b = Budget(BudgetConfig(energy_j_per_hour=3.6, burst_s=10.0, reserve_fraction=0.25), t_s=0.0)
    assert b.capacity_j == pytest.approx(0.01)  # 1 mJ/s × 10 s
    spent, published, t = 0.0, 0, 0.0
    cost = 0.001
    for k in range(200):  # 20 s of a node that would like to send 10 messages per second of 1 mJ
        t = k * 0.1
        b.update(t, spent)
        if b.may_publish(cost):
            spent += cost
            published += 1
        assert spent <= b.allowed_j(t) + 1e-12
    assert b.throttled > 0
    # over 20 s at 1 mJ/s plus a 10 mJ bucket, at most 30 messages; it keeps publishing at about the rate
    assert 15 <= published <= 30
    st = b.status(t)
    assert st["within"] and st["limiting"] and st["remaining_j"] <= b.capacity_j


def test_receivers_go_off_below_the_reserve_and_on_again_above_twice_it():
    b = Budget(BudgetConfig(energy_j_per_hour=3.6, burst_s=10.0, reserve_fraction=0.25), t_s=0.0)
    b.update(0.1, 0.008)  # an expensive reception: 8 of 10 mJ
    assert not b.receivers_on() and b.headroom() == pytest.approx(0.2, abs=1e-3)  # the brains see 20 % left
    b.update(3.0, 0.008)  # +2.9 mJ refilled: 4.9 mJ ≥ 2 × 2.5? no
    assert not b.receivers_on()
    b.update(3.2, 0.008)
    assert b.receivers_on() and b.receivers_off_s > 3.0


def test_total_budget_and_bad_budget_keys():
    b = Budget(BudgetConfig(energy_j_total=1.0), t_s=0.0, spent_j=0.5)
    b.update(10.0, 0.9)
    assert b.tokens_j == pytest.approx(0.1) and not b.may_publish(0.01)
    with pytest.raises(ConfigError, match=r"budget\.energy_j_per_hour"):
        BudgetConfig(energy_j_per_hour=-1)
    with pytest.raises(ConfigError, match="not both"):
        BudgetConfig(energy_j_per_hour=1, energy_j_total=1)
    assert Budget(BudgetConfig(), 0.0).may_publish(1e9)  # no budget: never in the way


# -- config ---------------------------------------------------------------------------------------------
def test_example_config_loads(tmp_path):
    from pathlib import Path

    cfg = load_daemon_config(Path(__file__).resolve().parents[2] / "configs" / "node.example.toml")
    assert cfg.node_id == 3 and cfg.neighbours == (2, 4) and cfg.budget.energy_j_per_hour == 2.0
    trk = load_daemon_config(Path(__file__).resolve().parents[2] / "configs" / "track.example.toml")
    assert trk.brains == ("track",) and trk.tracking.head == "viscaemu://evi-d70" and trk.tracking.plan_s == 0.5


@pytest.mark.parametrize(("raw", "match"), [
    ({"node": {"camera": "mock://wand"}}, "missing required key node.id"),
    ({"node": {"id": 1, "camera": "x", "colour": 1}}, "unknown key node.colour"),
    ({"node": {"id": "one", "camera": "x"}}, "node.id must be int"),
    ({"node": {"id": 1, "camera": "x"}, "zenoh": {"listen": "tcp/1.2.3.4:1"}}, "zenoh.listen must be a list"),
    ({"node": {"id": 1, "camera": "x", "neighbours": [1, 2]}}, "must not list the node itself"),
    ({"node": {"id": 1, "camera": "x", "approach": "p2p"}}, r"node\.approach: it is the calibration brain.s"),
    ({"node": {"id": 1, "camera": "x"}, "calibration": {"approach": "magic"}}, "approach must be one of"),
    ({"node": {"id": 1, "camera": "x"}, "calibration": {"factors": {"epoch": 3}}}, "unknown node parameter"),
    ({"node": {"id": 1, "camera": "x"}, "budget": {"watts": 1}}, "unknown key budget.watts"),
    ({"node": {"id": 1, "camera": "x"}, "node_params": {"min_frames": 1}}, r"\[node_params\]: the calibration brain"),
    ({"node": {"id": 1, "camera": "x"}, "nodes": {}}, r"unknown section \[nodes\]"),
    ({"node": {"id": 1, "camera": "x", "network": "a/b"}}, "network name"),
    ({"node": {"id": 1, "camera": "x", "brains": ["calib", "magic"]}}, "node.brains must list some of"),
    ({"node": {"id": 1, "camera": "x"}, "tracking": {"head": "viscaemu://evi-d70"}}, "does not list .track."),
    ({"node": {"id": 1, "camera": "x", "brains": ["track"]}}, "tracking.steer = true needs tracking.head"),
    ({"node": {"id": 1, "camera": "x", "brains": ["track"]}, "tracking": {"steer": False, "plan_s": 2.0}},
     "tracking.plan_s out of range"),
    ({"node": {"id": 1, "camera": "x", "brains": ["track"]}, "tracking": {"zoom": 3}}, "unknown key tracking.zoom"),
    ({"node": {"id": 1, "camera": "x", "brains": ["track"]}, "tracking": {"steer": "yes"}},
     "tracking.steer must be bool"),
    ({"node": {"id": 1, "camera": "x", "brains": ["track"]}, "tracking": {"steer": False, "detect": "faces"}},
     r"tracking.detect out of range: 'faces' \(one of markers, people\)"),
])
def test_bad_config_names_the_key(raw, match):
    with pytest.raises(ConfigError, match=match):
        daemon_config_from_dict(raw, "node.toml")


def test_daemon_cli_bad_config_is_one_line_error(tmp_path):
    import subprocess
    import sys

    p = tmp_path / "node.toml"
    p.write_text('[node]\nid = 1\ncamera = "mock://wand"\n[radio]\nrange = 3\n')
    r = subprocess.run([sys.executable, "-m", "camnet", "daemon", "--config", str(p)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "unknown key radio.range" in r.stderr and "Traceback" not in r.stderr


# -- clock and coverage -----------------------------------------------------------------------------------
def test_shared_clock_and_mock_alignment():
    c = SharedClock(epoch_unix_s=0.0, frame_slot_s=0.1)
    assert c.capture_s(1_234_000_000, "scenario") == pytest.approx(1.2)
    url = align_mock_url("mock://wand?scenario=ring6&camera=0&fps=10", SharedClock(epoch_unix_s=1e9 * 0))
    assert "realtime=1" in url and "t0=" in url
    t0 = float(url.split("t0=")[1].split("&")[0])
    assert abs(t0 * 10 - round(t0 * 10)) < 1e-6  # on the frame grid: every daemon's frames share instants
    with pytest.raises(ConfigError, match="media"):
        c.capture_s(0, "media")
    # a mock PTZ camera is paced on the shared clock, and its walks must not be over already
    url = align_mock_url("mock://targets?camera=1&fps=2", SharedClock(epoch_unix_s=time.time() - 100.0))
    assert "epoch=" in url and 100.0 <= float(url.split("t0=")[1].split("&")[0]) < 102.0
    with pytest.raises(ConfigError, match="past the end of mock://targets"):
        align_mock_url("mock://targets?camera=1", SharedClock(epoch_unix_s=0.0))


def test_tracking_cameras_come_from_the_room_or_a_file(tmp_path):
    from camnet.daemon_track import CAMERAS_FORMAT, load_cameras
    from camnet.world.rooms import ucr3_ptz_models

    room = load_cameras("ucr3", "evi-d70", 640, 480)
    assert sorted(room) == [0, 1, 2] and room[1].profile.name == "evi-d70"
    np.testing.assert_allclose(room[2].T_world_base, ucr3_ptz_models(float, 640, 480)[2].T_world_base)
    f = tmp_path / "cams.json"
    f.write_text(json.dumps({"format": CAMERAS_FORMAT, "cameras": {
        "7": {"T_world_base": np.eye(4).tolist(), "width_px": 1280, "height_px": 720, "profile": "brc-h700"}}}))
    cams = load_cameras(str(f), "evi-d70", 640, 480)
    assert list(cams) == [7] and cams[7].width_px == 1280 and cams[7].profile.name == "brc-h700"
    f.write_text(json.dumps({"format": CAMERAS_FORMAT, "cameras": {"7": {"T_world_base": np.ones((4, 4)).tolist(),
                                                                        "width_px": 1, "height_px": 1}}}))
    with pytest.raises(ConfigError, match="rigid transform"):
        load_cameras(str(f), "evi-d70", 640, 480)
    f.write_text(json.dumps({"cameras": {}}))
    with pytest.raises(ConfigError, match=r"not a camnet\.ptz_cameras/1 file"):
        load_cameras(str(f), "evi-d70", 640, 480)
    with pytest.raises(ConfigError, match="no such file"):
        load_cameras(str(tmp_path / "none.json"), "evi-d70", 640, 480)


def test_coverage_names_empty_regions():
    cov = Coverage(640, 480)
    cov.add(np.array([[10.0, 10.0], [630.0, 10.0]]))
    assert cov.fraction == pytest.approx(2 / 48)
    assert "centre" in cov.empty_cells() and "bottom-left" in cov.empty_cells()


def test_pose_age_counts_from_the_last_change_of_the_published_pose():
    from camnet.status import PoseAge

    age, T = PoseAge(), np.eye(4)
    assert age.update(None, None, 5.0) is None  # no pose: no age
    assert age.update(0, T, 10.0) == 0.0
    assert age.update(0, T.copy(), 25.0) == 15.0  # the same pose, published again
    T2 = T.copy()
    T2[0, 3] = 1e-9
    assert age.update(0, T2, 30.0) == 0.0  # any change restarts it
    assert age.update(3, T2, 31.0) == 0.0  # so does a change of reference
    assert age.update(None, None, 32.0) is None and age.update(3, T2, 40.0) == 0.0  # lost, then back


# -- export -----------------------------------------------------------------------------------------------
def _status_snapshot():
    rng = np.random.default_rng(0)
    nodes = {}
    for i in range(3):
        R = so3.exp(rng.normal(size=3) * 0.3)
        t = rng.normal(size=3)
        if i == 0:
            R, t = np.eye(3), np.zeros(3)
        nodes[i] = {"node": i, "wand_length_m": 0.6,
                    "intrinsics": {"width": 640, "height": 480, "fx": 500.0, "fy": 501.0, "cx": 320.0, "cy": 240.0,
                                   "dist": [0.01, -0.02, 0.0, 0.0, 0.0 if i else 0.003]},
                    "pose": {"reference": 0, "R_world_camera": R.tolist(), "t_world_camera": t.tolist(),
                             "covariance": (np.eye(6) * 1e-6 * (i > 0)).tolist(), "hops": i}}
    nodes[3] = dict(nodes[1], node=3, pose=None)
    return {"network": "unit", "nodes": nodes, "silent": [], "errors": []}


def test_export_json_opencv_colmap(tmp_path):
    import cv2

    snap = _status_snapshot()
    cal, intr = calibration_from_status(snap)
    assert sorted(cal.cameras) == ["0", "1", "2"] and cal.uncalibrated == {"3": "not calibrated"}
    write_export(cal, intr, "json", tmp_path / "c.json")
    back = read_calibration(tmp_path / "c.json")
    np.testing.assert_allclose(back.cameras["2"].t_world_camera, snap["nodes"][2]["pose"]["t_world_camera"])
    write_export(cal, intr, "opencv", tmp_path / "c.yaml")
    fs = cv2.FileStorage(str(tmp_path / "c.yaml"), cv2.FILE_STORAGE_READ)
    node = fs.getNode("camera_2")
    R_wc = np.asarray(snap["nodes"][2]["pose"]["R_world_camera"])
    t_wc = np.asarray(snap["nodes"][2]["pose"]["t_world_camera"])
    np.testing.assert_allclose(node.getNode("R_camera_world").mat(), R_wc.T, atol=1e-12)
    np.testing.assert_allclose(node.getNode("t_camera_world").mat().ravel(), -R_wc.T @ t_wc, atol=1e-12)
    assert node.getNode("camera_matrix").mat()[0, 0] == 500.0
    fs.release()
    paths = write_export(cal, intr, "colmap", tmp_path / "colmap")
    cams = [ln.split() for ln in paths[0].read_text().splitlines() if not ln.startswith("#")]
    imgs = [ln.split() for ln in paths[1].read_text().splitlines() if ln and not ln.startswith("#")]
    assert [c[1] for c in cams] == ["FULL_OPENCV", "OPENCV", "OPENCV"]
    qw, qx, qy, qz, tx, ty, tz = (float(v) for v in imgs[2][1:8])
    from scipy.spatial.transform import Rotation

    R_cw = Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
    np.testing.assert_allclose(R_cw, R_wc.T, atol=1e-9)
    np.testing.assert_allclose([tx, ty, tz], -R_wc.T @ t_wc, atol=1e-9)
    with pytest.raises(ConfigError.__mro__[1], match="--format"):
        write_export(cal, intr, "ply", tmp_path / "x")


def test_export_with_nothing_calibrated_is_an_error():
    from camnet.errors import CalibrationError

    snap = _status_snapshot()
    for s in snap["nodes"].values():
        s["pose"] = None
    with pytest.raises(CalibrationError, match="no node"):
        calibration_from_status(snap)


def test_status_without_an_endpoint_says_how_to_connect():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "camnet", "calibrate", "status", "--network", "lab"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--connect" in r.stderr and "Traceback" not in r.stderr


def test_a_tracking_only_node_is_listed_by_track_status_and_left_out_of_the_calibration_view():
    from rich.console import Console

    from camnet.status import guidance, render_table, render_track_tables

    track = {"cycle": 7, "reached": {"pan_deg": 10.0, "tilt_deg": -5.0, "focal_px": 719.0},
             "commanded": {"pan_deg": 10.5, "tilt_deg": -5.0, "focal_px": 719.0}, "serving": "imaging",
             "imaging": 65536, "in_view": {"65536": 250.0}, "token": {"seq": 12, "next": 1}, "head_errors": 0,
             "targets": {"65536": {"x_m": 3.0, "y_m": 4.0, "vx_m_s": 1.0, "vy_m_s": 0.0, "sd_m": 0.2}}}
    snap = {"network": "lab", "silent": [], "nodes": {"0": {"brains": ["track"], "coverage": None, "pairs": {},
                                                         "pairs_lacking": [], "end_of_stream": False,
                                                         "tracking": track, "last_error": None}}}
    assert guidance(snap) == []
    console = Console(width=160, record=True)
    console.print(render_table(snap))
    assert "imaging" not in console.export_text()
    for t in render_track_tables(snap):
        console.print(t)
    text = console.export_text()
    assert "imaging 0x10000" in text and "+10.0 -5.0, 719" in text and "#12 next 1" in text and "0.20" in text


def test_a_people_tracking_camera_gives_the_tracker_each_person_s_feet_without_identity(tmp_path):
    """`detect = "people"`: the frame of an image period goes through the HOG detector; the tracker gets the feet
    (the floor point, height 0 in the camera model) and no labels."""
    from camnet.drivers.camera import open_camera

    from camnet.daemon_track import TrackingConfig, TrackingPart

    cam = open_camera("mock://targets?camera=0&targets=4&bodies=true&seed=4&fps=1&frames=6")
    part = TrackingPart(0, TrackingConfig(steer=False, detect="people"), cam, tmp_path)
    assert part.cameras[0].target_height_m == 0.0
    part.open()
    try:
        near = far = 0
        for f in cam:
            ev = part.image(f, f.t_capture_ns * 1e-9, f.t_capture_ns * 1e-9, 0)
            assert ev is not None and ev.labels is None
            seen = ~np.isnan(f.truth.foot_uv[:, 0])
            for uv in ev.uv_px:  # a person's feet: within a quarter of the person's height
                d = np.linalg.norm(f.truth.foot_uv[seen] - uv, axis=1)
                ok = d.min() < 0.25 * f.truth.body_height_px[seen][np.argmin(d)]
                near, far = near + ok, far + (not ok)
        assert near >= 3 and far <= 1, (near, far)
    finally:
        part.close()
    assert (tmp_path / "track.csv").read_text().count("\n") == 7
