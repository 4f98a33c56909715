"""`calibrate solve --initial`: a previous calibration (any format, world frame and unit) starts the solve where it
still fits the observations, and the result is the normal solve's; cameras that moved are placed from their pairs;
a previous calibration that fits nothing falls back to the normal initialisation, with notes saying which."""

from __future__ import annotations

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
from camnet.calib.interop import write_anipose_toml
from camnet.calib.solve import SolveOptions, solve
from camnet.errors import InputError
from camnet.geometry import se3, so3
from camnet.world.scenarios import build_scenario

# With the pixel noise given (SolveOptions.sigma_px) both starts reach one optimum: 1e-8 m apart on this scenario.
POSITION_TOL_M = 1e-6
ROTATION_TOL_DEG = 1e-5
# With σ estimated, the solve fixes σ̂ in the adjustment's first iterations, so each start point gets a slightly
# different one (0.6974 and 0.6969 px here), hence a slightly different Huber threshold and optimum: up to 7.5 % of
# a camera's 1σ (0.8 mm of 10 mm) here. Asserted: within 15 % of every camera's 1σ, position and rotation.
SIGMA_FRACTION = 0.15
SIGMA_PX = 0.7  # the scenario's pixel noise


@pytest.fixture(scope="module")
def room():
    sc = build_scenario("room12", seed=1, overrides={"wand.duration_s": 3.0})
    obs, _ = sc.observations()
    return sc, obs, solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions())


@pytest.fixture(scope="module")
def room_known_noise(room):
    sc, obs, _ = room
    return sc, obs, solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(sigma_px=SIGMA_PX))


def _previous(sc, *, rotation_rad=0.02, position_m=0.05, moved=(), scale=1.0, seed=0) -> Calibration:
    """The scenario's poses (its own world frame, z up, not camnet's) perturbed per axis, some cameras moved."""
    rng = np.random.default_rng(seed)
    cams = {}
    for cid, T in sc.T_world_cam.items():
        R = so3.exp(rng.normal(size=3) * rotation_rad) @ T[:3, :3]
        t = T[:3, 3] + rng.normal(size=3) * position_m
        if cid in moved:
            R, t = so3.exp(rng.normal(size=3)) @ R, t + rng.normal(size=3)
        cams[cid] = CameraPose(R, t * scale)
    return Calibration("0", float("nan"), cams)


def _assert_same_solution(cal: Calibration, base: Calibration, *, sigma_estimated: bool) -> None:
    assert sorted(cal.cameras) == sorted(base.cameras) and cal.reference_camera == base.reference_camera
    for cid, pose in base.cameras.items():
        dt_m, dr_rad = se3.distance(pose.T_world_camera, cal.cameras[cid].T_world_camera)
        if sigma_estimated:  # the reference's σ is 0 and so is its difference
            assert dt_m <= SIGMA_FRACTION * pose.extra["sigma_position_m"] + 1e-12, cid
            assert np.degrees(dr_rad) <= SIGMA_FRACTION * pose.extra["sigma_rotation_deg"] + 1e-10, cid
        else:
            assert dt_m < POSITION_TOL_M and np.degrees(dr_rad) < ROTATION_TOL_DEG, cid


def test_initial_from_an_anipose_file_in_millimetres_gives_the_normal_solution(room, tmp_path, cli):
    sc, obs, base = room
    prev = _previous(sc, scale=1000.0)  # anipose in the board's unit: mm
    write_anipose_toml(prev, sc.intrinsics, tmp_path / "previous.toml")
    write_observations(tmp_path / "obs.csv", obs)
    # no --intrinsics: the TOML carries them
    code, out, err = cli(["calibrate", "solve", "--observations", str(tmp_path / "obs.csv"), "--initial",
                          str(tmp_path / "previous.toml"), "--wand-length", str(sc.wand_length_m), "-o",
                          str(tmp_path / "c.json"), "-q"])
    assert code == 0, err
    assert "note: initial: 12 camera(s) start from" in out and "lengths scaled ×0.000" in out  # mm to m
    assert "intrinsics of camera(s) 0, 1," in out
    _assert_same_solution(read_calibration(tmp_path / "c.json"), base.calibration, sigma_estimated=True)


def test_moved_cameras_are_placed_from_their_pairs(room_known_noise):
    sc, obs, base = room_known_noise
    res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(sigma_px=SIGMA_PX),
                initial=_previous(sc, moved=("3", "7"), seed=1), initial_source="previous.json")
    notes = " | ".join(res.notes)
    assert "10 camera(s) start from previous.json" in notes, notes
    assert "camera(s) 3 (" in notes and ", 7 (" in notes and "initialised from the pairs" in notes, notes
    _assert_same_solution(res.calibration, base.calibration, sigma_estimated=False)


def test_a_previous_calibration_that_fits_nothing_falls_back(room):
    sc, obs, base = room
    res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(),
                initial=_previous(sc, rotation_rad=1.0, position_m=2.0), initial_source="old.toml")
    assert any("disagree with the observations" in n and "normal initialisation" in n for n in res.notes), res.notes
    for cid, pose in base.calibration.cameras.items():  # the normal path exactly
        np.testing.assert_array_equal(res.calibration.cameras[cid].T_world_camera, pose.T_world_camera)


def test_unmatched_previous_calibrations_and_a_bad_gate(room):
    sc, obs, _ = room
    prev = _previous(sc)
    renamed = Calibration("cam_0", 0.5, {f"cam_{c}": p for c, p in prev.cameras.items()})
    with pytest.raises(InputError, match=r"p\.toml: none of its cameras \(cam_0, cam_1, .*matched by id"):
        solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(), initial=renamed, initial_source="p.toml")
    with pytest.raises(InputError, match="--initial-gate-deg"):
        solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(initial_gate_deg=0.0), initial=prev)


def test_a_camnet_initial_file_needs_intrinsics_and_two_of_its_cameras_are_too_few(room, tmp_path, cli):
    sc, obs, base = room
    prev = _previous(sc)
    write_calibration(tmp_path / "prev.json", Calibration("0", 0.5, {"4": prev.cameras["4"], "5": prev.cameras["5"],
                                                                     "99": prev.cameras["0"]}))
    write_observations(tmp_path / "obs.csv", obs)
    write_intrinsics(tmp_path / "intr.json", sc.intrinsics)
    argv = ["calibrate", "solve", "--observations", str(tmp_path / "obs.csv"), "--initial", str(tmp_path / "prev.json"),
            "--wand-length", str(sc.wand_length_m), "-o", str(tmp_path / "c.json"), "-q"]
    code, _, err = cli(argv)
    assert code == 2 and "--intrinsics" in err and "carries none" in err and "Traceback" not in err
    # with them, it solves: normally, as two cameras are too few to check each against the others
    code, out, _ = cli([*argv, "--intrinsics", str(tmp_path / "intr.json")])
    assert code == 0 and "intrinsics of camera(s)" not in out
    assert "note: initial: camera(s) 99 of" in out and "have no observations" in out
    assert "only camera(s) 4, 5 of" in out and "normal initialisation" in out
    got = read_calibration(tmp_path / "c.json")
    for cid, pose in base.calibration.cameras.items():
        # the same solve, from observations rounded to 1e-4 px in the CSV
        np.testing.assert_allclose(got.cameras[cid].t_world_camera, pose.t_world_camera, atol=1e-5)
