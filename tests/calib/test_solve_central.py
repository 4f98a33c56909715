"""The central solve against synthetic ground truth (small scenarios; the full cube50 figures are in
tests/bench/bench_solve.py). Tolerances are stated where they are asserted."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.calib.formats import Calibration, CameraPose, Observations
from camnet.calib.score import score
from camnet.calib.solve import SolveOptions, solve
from camnet.errors import CalibrationError, InputError
from camnet.world.scenarios import build_scenario


def _truth(sc) -> Calibration:
    cams = {cid: CameraPose(T[:3, :3], T[:3, 3]) for cid, T in sc.T_world_cam.items()}
    return Calibration(sc.camera_ids[0], sc.wand_length_m, cams)


@pytest.fixture(scope="module")
def cube_short():
    sc = build_scenario("cube50", seed=0, overrides={"wand.duration_s": 90.0})
    obs, _ = sc.observations()
    res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions())
    return sc, obs, res


@pytest.fixture(scope="module")
def room_outliers():
    sc = build_scenario("room12", seed=3, overrides={"wand.duration_s": 40.0, "realism.reflection_rate": 0.02,
                                                     "realism.swap_rate": 0.005})
    obs, injected = sc.observations()
    res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions())
    return sc, obs, injected, res


def test_cube_every_camera_calibrated_and_consistent(cube_short):
    sc, obs, res = cube_short
    s = score(_truth(sc), res.calibration)
    assert s["reference_camera"] == "0"
    # 90 s instead of 600 s: about sqrt(600/90) ≈ 2.6 times the full run's error is expected; 6 mm × 3 = 18 mm
    seen = set(obs.camera_id)
    assert len(seen) >= 45  # a few cameras may not see the wand at all in 90 s
    assert set(res.calibration.cameras) == seen and not res.calibration.uncalibrated
    assert s["translation_rmse_m"] < 0.018
    assert s["rotation_rmse_deg"] < 0.09
    # covariances describe the errors: mean NEES within 0.5–2× of 6 (the criterion)
    assert 0.5 < s["nees_ratio"] < 2.0
    # σ is estimated from the data (0.5 px in the scenario)
    assert res.sigma_px == pytest.approx(0.5, rel=0.1)


def test_reference_camera_is_the_world_frame(cube_short):
    _, _, res = cube_short
    ref = res.calibration.cameras[res.calibration.reference_camera]
    np.testing.assert_allclose(ref.R_world_camera, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(ref.t_world_camera, 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.covariance, 0.0, atol=1e-15)


def test_room_outliers_rejected_and_inliers_at_noise_level(room_outliers):
    sc, obs, injected, res = room_outliers
    s = score(_truth(sc), res.calibration)
    assert s["cameras_scored"] == 12 and not res.calibration.uncalibrated
    # every injected corruption is flagged as an outlier (status 2) — reflections on the replaced LED, swaps on both
    key = {(c, round(float(t), 6)): i for i, (c, t) in enumerate(zip(obs.camera_id, obs.timestamp, strict=True))}
    missed = []
    for cam, t, led in injected["reflections"]:
        i = key[(cam, t)]
        if res.led_status[i, led - 1] == 1:
            missed.append(("reflection", cam, t, led))
    for cam, t in injected["swaps"]:
        i = key[(cam, t)]
        if (res.led_status[i] == 1).any():
            missed.append(("swap", cam, t))
    n_injected = len(injected["reflections"]) + len(injected["swaps"])
    assert n_injected > 100
    assert not missed, f"{len(missed)} of {n_injected} injected outliers accepted, e.g. {missed[:3]}"
    # clean LEDs wrongly rejected stay near the 0.1 % gate rate (allow 0.5 %)
    corrupted = np.zeros_like(res.led_status, dtype=bool)
    for cam, t, led in injected["reflections"]:
        corrupted[key[(cam, t)], led - 1] = True
    for cam, t in injected["swaps"]:
        corrupted[key[(cam, t)]] = True
    clean = (res.led_status > 0) & ~corrupted
    false_reject = np.sum((res.led_status == 2) & clean) / np.sum(clean)
    assert false_reject < 0.005
    # inlier reprojection at the noise level: σ̂ (dof-corrected) within 10 % of the true 0.7 px
    assert res.sigma_px == pytest.approx(0.7, rel=0.10)
    # 11 NEES values of χ²(6), correlated through the shared reference: their mean/6 has a spread of ~0.3 here, so
    # this small run checks 0.3–3×; the 0.5–2× is asserted on full-length runs in bench_solve.py
    assert 0.3 < s["nees_ratio"] < 3.0
    assert s["translation_rmse_m"] < 0.005


def test_unlinkable_camera_reported_others_solved():
    sc = build_scenario("room12", seed=1, overrides={"wand.duration_s": 15.0})
    obs, _ = sc.observations()
    # a camera whose few sightings share no frame with anyone: timestamps between the frames
    lonely = Observations(np.array(["99"] * 3, dtype=object), np.array([0.0151, 0.0152, 0.0153]),
                          np.array([[10.0, 10.0]] * 3), np.array([[20.0, 20.0]] * 3))
    both = Observations(np.concatenate([obs.camera_id, lonely.camera_id]),
                        np.concatenate([obs.timestamp, lonely.timestamp]),
                        np.concatenate([obs.uv1, lonely.uv1]), np.concatenate([obs.uv2, lonely.uv2]))
    intr = dict(sc.intrinsics)
    intr["99"] = sc.intrinsics["0"]
    res = solve(both, intr, sc.wand_length_m, SolveOptions(sync_tolerance_s=1e-5))
    assert "99" in res.calibration.uncalibrated
    assert "frames with both LEDs" in res.calibration.uncalibrated["99"]
    assert len(res.calibration.cameras) == 12


def test_camera_absent_from_intrinsics_names_file_and_line():
    sc = build_scenario("room12", seed=1, overrides={"wand.duration_s": 2.0})
    obs, _ = sc.observations()
    obs.line = np.arange(2, len(obs) + 2)
    intr = {k: v for k, v in sc.intrinsics.items() if k != "5"}
    with pytest.raises(InputError) as e:
        solve(obs, intr, sc.wand_length_m, source="obs.csv")
    first = int(obs.line[np.flatnonzero(obs.camera_id == "5")[0]])
    assert f"obs.csv:{first}" in str(e.value) and "5" in str(e.value) and "intrinsics" in str(e.value)


@pytest.mark.parametrize("length", [0.0, -0.5, float("nan")])
def test_wand_length_must_be_positive(length):
    sc = build_scenario("room12", seed=1, overrides={"wand.duration_s": 2.0})
    obs, _ = sc.observations()
    with pytest.raises(InputError, match="wand length"):
        solve(obs, sc.intrinsics, length)


def test_nothing_linkable_is_a_clear_error():
    sc = build_scenario("room12", seed=1, overrides={"wand.duration_s": 2.0})
    obs, _ = sc.observations()
    one = obs.subset(obs.camera_id == "0")
    with pytest.raises(CalibrationError, match="no two cameras"):
        solve(one, sc.intrinsics, sc.wand_length_m)


@pytest.mark.slow
def test_a_reference_seen_in_few_frames_does_not_hold_the_network_in_a_wrong_frame():
    """cube50-waypoints seed 1: camera 0 (the reference) sees the wand in 50 frames of 6000. Held fixed at a pose
    from one weak pair, it left the network consistent but turned 86° and rejected its own sightings; the
    adjustment holds the best-linked camera instead and gives the result in camera 0's frame. Tolerances: the
    shape (fitted) within 2× the full cube50 solve's 6 mm / 0.03°; camera 0's sightings used; the errors in its
    frame, dominated by camera 0's own pose, consistent with the reported covariances (NEES ratio 0.3-3)."""
    sc = build_scenario("cube50-waypoints", seed=1)
    obs, _ = sc.observations()
    res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions())
    s = score(_truth(sc), res.calibration)
    assert res.calibration.reference_camera == "0" and len(res.calibration.cameras) == 50
    assert s["fitted_translation_rmse_m"] < 0.012 and s["fitted_rotation_rmse_deg"] < 0.06
    cam0 = res.per_camera["0"]
    assert cam0.outliers_rejected < 0.1 * cam0.observations_used
    assert 0.3 < s["nees_ratio"] < 3.0
