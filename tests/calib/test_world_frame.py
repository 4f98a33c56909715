"""The world frame a user chooses (camnet/calib/world_frame.py, `camnet calibrate frame`): each method against the
synthetic floor (z = 0 of the scenario's world, camnet/sim/floor.py) through a real solve, the frame through the
file and an export, and the refusals.

Tolerances: room12 (cameras 2.6–2.9 m up, 0.7 px noise) triangulates a still point from 10 frames to ~1 mm; a
0.5 m arm or wand then fixes the floor's tilt and the axis to ~0.1°, the origin and height to ~1–2 mm, and the
8-s calibration adds ~1.5 mm of its own (its camera fit RMS). The bounds are 4–5× those: 0.5°, 5 mm, 10 mm.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from camnet.calib.formats import (
    Calibration,
    CameraPose,
    read_calibration,
    write_calibration,
    write_intrinsics,
    write_observations,
)
from camnet.calib.solve import fit_wand, solve
from camnet.calib.world_frame import (
    apply_world_frame,
    frame_from_floor,
    frame_from_lowest_wand,
    frame_from_marked_points,
    frame_from_wand_on_floor,
    led_covariances,
    triangulate_static,
)
from camnet.errors import InputError
from camnet.geometry import se3, so3
from camnet.sim import floor
from camnet.world.scenarios import build_scenario

TILT_DEG, AXIS_DEG, HEIGHT_MM, ORIGIN_MM = 0.5, 0.5, 5.0, 10.0


@pytest.fixture(scope="module")
def world():
    sc = build_scenario("room12", 3, {"wand.duration_s": 8.0})
    obs, _ = sc.observations()
    rng = np.random.default_rng([3, 24])
    touch, _ = floor.floor_touch_captures(sc, rng)
    session = floor.concat([obs, touch])
    cal = solve(session, sc.intrinsics, sc.wand_length_m).calibration
    T_frame_world = floor.true_frame(sc, rng)
    return sc, obs, session, cal, T_frame_world, rng


def _within(err: dict) -> None:
    assert err["floor_tilt_deg"] < TILT_DEG, err
    assert abs(err["height_mm"]) < HEIGHT_MM, err
    assert err["axis_deg"] < AXIS_DEG, err
    assert err["origin_mm"] < ORIGIN_MM, err


def _static(obs_list, sc, cal):
    return [(triangulate_static(o, sc.intrinsics, cal, 1).position, triangulate_static(o, sc.intrinsics, cal, 2)
             .position) for o in obs_list]


def test_wand_on_floor_against_truth(world):
    sc, _, _, cal, T_fw, rng = world
    caps, _ = floor.wand_on_floor_captures(sc, T_fw, rng, placements=3)
    fr = frame_from_wand_on_floor(_static(caps, sc, cal), cal)
    _within(floor.frame_errors(apply_world_frame(cal, fr), sc, T_fw))
    assert fr.figures["floor_rms_m"] < 0.003 and fr.figures["placements"] == 3


def test_wand_on_floor_led_height(world):
    """LEDs 3 cm above the floor (a wand lying on it): without --led-height-m the floor is 3 cm high."""
    sc, _, _, cal, T_fw, rng = world
    caps, _ = floor.wand_on_floor_captures(sc, T_fw, rng, placements=2, led_height_m=0.03)
    pl = _static(caps, sc, cal)
    right = floor.frame_errors(apply_world_frame(cal, frame_from_wand_on_floor(pl, cal, led_height_m=0.03)), sc,
                               T_fw)
    _within(right)
    wrong = floor.frame_errors(apply_world_frame(cal, frame_from_wand_on_floor(pl, cal)), sc, T_fw)
    assert abs(wrong["height_mm"] - 30.0) < HEIGHT_MM, wrong


def test_marked_points_against_truth(world):
    sc, _, _, cal, T_fw, rng = world
    caps, _ = floor.marked_point_captures(sc, T_fw, rng)
    pts = [triangulate_static(o, sc.intrinsics, cal, 1) for o in caps]
    assert all(len(p.cameras) >= 2 and p.rms_px < 2.0 for p in pts)
    fr = frame_from_marked_points(*(p.position for p in pts), cal)
    _within(floor.frame_errors(apply_world_frame(cal, fr), sc, T_fw))
    assert not fr.notes  # the cameras are above the marks' plane


def test_lowest_wand_against_truth(world):
    sc, _, session, cal, _, _ = world
    fit = fit_wand(session, sc.intrinsics, cal)
    fr = frame_from_lowest_wand(fit.led_world_m, led_covariances(fit, cal, sc.intrinsics), cal)
    err = floor.frame_errors(apply_world_frame(cal, fr), sc, floor.camera_frame(sc, cal.reference_camera))
    _within(err)
    assert fr.figures["places"] == 8 and fr.figures["floor_positions"] == 80  # 8 spots × 10 frames on the floor
    assert fr.figures["floor_rms_sigma"] < 1.0


def test_lowest_wand_refuses_a_session_that_never_touched_the_floor(world):
    sc, obs, _, cal, _, _ = world
    fit = fit_wand(obs, sc.intrinsics, cal)
    with pytest.raises(InputError, match=r"do not form a floor: .* in 0 place\(s\)"):
        frame_from_lowest_wand(fit.led_world_m, led_covariances(fit, cal, sc.intrinsics), cal)


def test_lowest_wand_refuses_places_along_one_line(world):
    """Touches at spots on one line of the floor: the plane turns freely about it."""
    sc, obs, _, cal, _, _ = world
    rng = np.random.default_rng(11)
    parts = [obs]
    lo, hi = floor.floor_area(sc)
    for i, f in enumerate(np.linspace(0.3, 0.7, 4)):
        p = np.array([*(lo + f * (hi - lo)), 0.0])
        p2 = np.repeat(p[None], 10, 0)
        p1 = p2 + sc.wand_length_m * floor.UP
        parts.append(floor._rows(sc, p1, p2, 500.0 + 10 * i + np.arange(10) / 30.0, rng))
    session = floor.concat(parts)
    fit = fit_wand(session, sc.intrinsics, cal)
    with pytest.raises(InputError, match="lie along one line"):
        frame_from_lowest_wand(fit.led_world_m, led_covariances(fit, cal, sc.intrinsics), cal)


def test_lowest_wand_refuses_cameras_without_a_common_up(world):
    sc, _, session, cal, _, _ = world
    rng = np.random.default_rng(5)
    rolled = {c: CameraPose(p.R_world_camera @ so3.exp(np.array([0.0, 0.0, rng.uniform(0, 2 * math.pi)])),
                            p.t_world_camera) for c, p in cal.cameras.items()}
    bad = Calibration(cal.reference_camera, cal.wand_length_m, rolled)
    fit = fit_wand(session, sc.intrinsics, cal)
    with pytest.raises(InputError, match="do not agree on which way is up"):
        frame_from_lowest_wand(fit.led_world_m, led_covariances(fit, cal, sc.intrinsics), bad)


def test_refusals(world):
    sc, _, _, cal, T_fw, rng = world
    caps, _ = floor.wand_on_floor_captures(sc, T_fw, rng, placements=2)
    pl = _static(caps, sc, cal)
    with pytest.raises(InputError, match="two or more"):
        frame_from_wand_on_floor(pl[:1], cal)
    a, b = pl[0]
    with pytest.raises(InputError, match="along one line"):  # the second placement continues the first's line
        frame_from_wand_on_floor([(a, b), (b, 2 * b - a)], cal)
    with pytest.raises(InputError, match="not this wand"):
        frame_from_wand_on_floor([(a, a + 2 * (b - a)), pl[1]], cal)
    o, x = a, b
    with pytest.raises(InputError, match="collinear"):
        frame_from_marked_points(o, x, o + 0.5 * (x - o) + [0.0, 0.0, 0.001], cal)
    with pytest.raises(InputError, match="coincide"):
        frame_from_marked_points(o, o, x, cal)
    one = caps[0].subset(caps[0].camera_id == caps[0].camera_id[0])
    with pytest.raises(InputError, match="seen by 1 calibrated camera"):
        triangulate_static(one, sc.intrinsics, cal, 1, source="one.csv")


def test_frame_from_floor_and_apply():
    """A known frame: floor z = 1 of calib, origin (2, 3, 1), x along calib's y; covariances rotate with it."""
    T = frame_from_floor(np.array([0, 0, 2.0]), np.array([5.0, 5.0, 1.0]), np.array([2.0, 3.0, 7.0]),
                         np.array([0.0, 1.0, 0.3]))
    assert np.allclose(se3.transform_points(T, np.array([[2.0, 3.0, 1.0], [2.0, 4.0, 1.0], [2.0, 3.0, 2.0]])),
                       [[0, 0, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    cov = np.diag([1e-6, 4e-6, 9e-6, 1e-8, 2e-8, 3e-8])
    cal = Calibration("0", 1.0, {"0": CameraPose(np.eye(3), np.zeros(3), np.zeros((6, 6))),
                                 "1": CameraPose(np.eye(3), np.array([1.0, 0, 0]), cov)})
    from camnet.calib.world_frame import WorldFrame

    out = apply_world_frame(cal, WorldFrame(T, "marked_points", "test"))
    assert np.allclose(out.cameras["1"].T_world_camera, T @ cal.cameras["1"].T_world_camera)
    c1 = out.cameras["1"].covariance
    assert np.allclose(np.diag(c1)[:3], [4e-6, 1e-6, 9e-6]) and np.isclose(np.trace(c1[3:, 3:]), 6e-8)
    again = apply_world_frame(out, WorldFrame(se3.inverse(T), "marked_points", "back"))
    assert np.allclose(again.world_frame["T_world_calib"], np.eye(4), atol=1e-12)  # the transforms compose


def test_world_frame_round_trips_and_bad_block_refused(tmp_path):
    T = frame_from_floor(np.array([0, 0, 1.0]), np.zeros(3), np.zeros(3), np.array([1.0, 1.0, 0.0]))
    cal = Calibration("0", 1.0, {"0": CameraPose(T[:3, :3], T[:3, 3])}, None, None,
                      {"method": "marked_points", "T_world_calib": T.tolist()})
    write_calibration(tmp_path / "c.json", cal)
    assert np.allclose(read_calibration(tmp_path / "c.json").world_frame["T_world_calib"], T)
    data = json.loads((tmp_path / "c.json").read_text())
    data["world_frame"]["T_world_calib"][0][0] = 2.0
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"world_frame: T_world_calib.*not a rotation"):
        read_calibration(tmp_path / "bad.json")


def test_cli_frame_then_export(world, tmp_path, cli):
    """`calibrate frame` writes the calibration in the floor's frame; `calibrate export --from` carries it into
    the anipose TOML, and `export --world-frame` applies the same frame to the solve's own file."""
    import tomllib

    sc, _, _, cal, T_fw, rng = world
    write_calibration(tmp_path / "calib.json", cal)
    write_intrinsics(tmp_path / "intr.json", sc.intrinsics)
    caps, _ = floor.wand_on_floor_captures(sc, T_fw, rng, placements=2)
    args = []
    for i, o in enumerate(caps):
        write_observations(tmp_path / f"floor{i}.csv", o)
        args += ["--wand-on-floor", str(tmp_path / f"floor{i}.csv")]
    code, out, err = cli(["calibrate", "frame", str(tmp_path / "calib.json"), "--intrinsics",
                          str(tmp_path / "intr.json"), *args, "-o", str(tmp_path / "world.json")])
    assert code == 0, err
    assert "world frame (wand_on_floor)" in out
    framed = read_calibration(tmp_path / "world.json")
    assert framed.world_frame["method"] == "wand_on_floor" and framed.world_frame["calib_frame"] == "camera 0"
    _within(floor.frame_errors(framed, sc, T_fw))
    code, _, err = cli(["calibrate", "export", "--from", str(tmp_path / "world.json"), "--intrinsics",
                        str(tmp_path / "intr.json"), "-f", "anipose", "-o", str(tmp_path / "c.toml")])
    assert code == 0, err
    doc = tomllib.loads((tmp_path / "c.toml").read_text())
    for table in (v for k, v in doc.items() if k != "metadata"):
        p = framed.cameras[table["name"]]
        assert np.allclose(so3.exp(np.array(table["rotation"])), p.R_world_camera.T, atol=1e-9)
        assert np.allclose(table["translation"], -p.R_world_camera.T @ p.t_world_camera, atol=1e-9)
    assert "floor" in doc["metadata"]["camnet_world_frame"]
    import cv2

    code, _, err = cli(["calibrate", "export", "--from", str(tmp_path / "world.json"), "--intrinsics",
                        str(tmp_path / "intr.json"), "-f", "opencv", "-o", str(tmp_path / "c.yaml")])
    assert code == 0, err
    fs = cv2.FileStorage(str(tmp_path / "c.yaml"), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("T_world_calib").mat(), framed.world_frame["T_world_calib"])
    assert np.allclose(fs.getNode("camera_3").getNode("t_world_camera").mat().ravel(),
                       framed.cameras["3"].t_world_camera)
    fs.release()
    code, _, err = cli(["calibrate", "export", "--from", str(tmp_path / "calib.json"), "--world-frame",
                        str(tmp_path / "world.json"), "-o", str(tmp_path / "again.json")])
    assert code == 0, err
    again = read_calibration(tmp_path / "again.json")
    for c, p in framed.cameras.items():
        assert np.allclose(again.cameras[c].T_world_camera, p.T_world_camera, atol=1e-12)
    code, _, err = cli(["calibrate", "export", "--from", str(tmp_path / "world.json"), "--world-frame",
                        str(tmp_path / "world.json"), "-o", str(tmp_path / "twice.json")])
    assert code == 2 and "already in a chosen world frame" in err


def test_cli_refuses_two_methods_and_a_point_one_camera_saw(world, tmp_path, cli):
    sc, _, _, cal, T_fw, rng = world
    write_calibration(tmp_path / "calib.json", cal)
    write_intrinsics(tmp_path / "intr.json", sc.intrinsics)
    caps, _ = floor.marked_point_captures(sc, T_fw, rng)
    for name, o in zip(("o", "x", "p"), caps, strict=True):
        write_observations(tmp_path / f"{name}.csv", o)
    base = ["calibrate", "frame", str(tmp_path / "calib.json"), "--intrinsics", str(tmp_path / "intr.json"),
            "-o", str(tmp_path / "w.json")]
    code, _, err = cli([*base, "--origin", str(tmp_path / "o.csv"), "--lowest-wand", str(tmp_path / "o.csv")])
    assert code == 2 and "exactly one way" in err
    code, _, err = cli([*base, "--origin", str(tmp_path / "o.csv"), "--x-point", str(tmp_path / "x.csv")])
    assert code == 2 and "all three" in err
    first = caps[2].camera_id[0]
    write_observations(tmp_path / "p1.csv", caps[2].subset(caps[2].camera_id == first))
    code, _, err = cli([*base, "--origin", str(tmp_path / "o.csv"), "--x-point", str(tmp_path / "x.csv"),
                        "--plane-point", str(tmp_path / "p1.csv")])
    assert code == 2 and f"{tmp_path / 'p1.csv'}: LED 1 is seen by 1 calibrated camera(s) ({first};" in err
    assert not (tmp_path / "w.json").exists()


def test_cli_lowest_wand(world, tmp_path, cli):
    sc, _, session, cal, _, _ = world
    write_calibration(tmp_path / "calib.json", cal)
    write_intrinsics(tmp_path / "intr.json", sc.intrinsics)
    write_observations(tmp_path / "session.csv", session)
    code, out, err = cli(["calibrate", "frame", str(tmp_path / "calib.json"), "--intrinsics",
                          str(tmp_path / "intr.json"), "--lowest-wand", str(tmp_path / "session.csv"), "-o",
                          str(tmp_path / "w.json")])
    assert code == 0, err
    assert "world frame (lowest_wand)" in out and "places 8" in out
    framed = read_calibration(tmp_path / "w.json")
    _within(floor.frame_errors(framed, sc, floor.camera_frame(sc, cal.reference_camera)))


def test_network_export_in_the_world_frame(world):
    """The live network's poses (status replies, in the reference camera's frame) moved by the frame a central
    solve's `calibrate frame` set: the framed poses of that solve."""
    from camnet.calib.world_frame import reframe
    from camnet.export import calibration_from_status

    sc, _, _, cal, T_fw, rng = world
    caps, _ = floor.wand_on_floor_captures(sc, T_fw, rng, placements=2)
    framed = apply_world_frame(cal, frame_from_wand_on_floor(_static(caps, sc, cal), cal))
    nodes = {}
    for cid, p in cal.cameras.items():
        k = sc.intrinsics[cid]
        nodes[int(cid)] = {"intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx,
                                          "cy": k.cy, "dist": list(k.dist)},
                           "pose": {"reference": 0, "R_world_camera": p.R_world_camera.tolist(),
                                    "t_world_camera": p.t_world_camera.tolist(),
                                    "covariance": np.asarray(p.covariance).tolist(), "hops": 1},
                           "wand_length_m": cal.wand_length_m}
    live, _ = calibration_from_status({"network": "lab", "nodes": nodes})
    moved = reframe(live, framed.world_frame, source="network lab")
    for cid, p in framed.cameras.items():
        assert np.allclose(moved.cameras[cid].T_world_camera, p.T_world_camera, atol=1e-12)
        assert np.allclose(moved.cameras[cid].covariance, p.covariance, atol=1e-15)
    other = Calibration("3", cal.wand_length_m, {c: p for c, p in live.cameras.items()})
    with pytest.raises(InputError, match="set in the frame of camera 0, this calibration is in the frame of camera 3"):
        reframe(other, framed.world_frame, source="network lab")
