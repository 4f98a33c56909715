"""Free-running cameras (docs/calibrate.md "Free-running cameras"; docs/scenarios.md [clocks]): the scenario's own
clocks, the interpolation of a track, clock offsets recovered by the central solve against the simulator's truth, the
refusal when a camera's offset is not determined, and the shared-clock solve left as it is. tiny8 with
25/30/60 Hz cameras, offsets U(0, 0.5 s) and random phases."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.calib import clocks
from camnet.calib.score import score
from camnet.calib.solve import SolveOptions, format_report, solve
from camnet.errors import ConfigError, InputError
from camnet.world.scenarios import build_scenario

FREE = {"clocks.rates_hz": [25.0, 30.0, 60.0], "clocks.offset_s": [0.0, 0.5], "clocks.phase": "random"}


@pytest.fixture(scope="module")
def free():
    sc = build_scenario("tiny8", seed=0, overrides={**FREE, "wand.duration_s": 30.0})
    obs, _ = sc.observations()
    return sc, obs


def test_scenario_clocks_stamp_each_camera_on_its_own():
    over = {**FREE, "wand.duration_s": 4.0}
    sc = build_scenario("tiny8", seed=0, overrides=over)
    zero = build_scenario("tiny8", seed=0, overrides={**over, "clocks.offset_s": [0.0, 0.0]})
    obs, _ = sc.observations()
    obs0, _ = zero.observations()
    assert {c.rate_hz for c in sc.clocks.values()} <= {25.0, 30.0, 60.0}
    for cid in sc.camera_ids:
        clk = sc.clocks[cid]
        assert 0.0 <= clk.offset_s <= 0.5 and 0.0 <= clk.phase_s < 1.0 / clk.rate_hz
        # the same cameras, rates, phases, wand and noise: only the stamps move, by the camera's offset
        assert zero.clocks[cid].rate_hz == clk.rate_hz and zero.clocks[cid].phase_s == clk.phase_s
        sel, sel0 = obs.camera_id == cid, obs0.camera_id == cid
        np.testing.assert_allclose(obs.timestamp[sel] - clk.offset_s, obs0.timestamp[sel0], atol=1e-12)
        np.testing.assert_array_equal(obs.uv1[sel], obs0.uv1[sel0])
        t = np.sort(obs0.timestamp[sel0])
        k = (t - clk.phase_s) * clk.rate_hz  # frames at phase + k / rate of the true clock
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    again, _ = build_scenario("tiny8", seed=0, overrides=over).observations()
    np.testing.assert_array_equal(again.timestamp, obs.timestamp)
    # without [clocks] the cameras share the scenario's clock and none is drawn
    assert build_scenario("tiny8", seed=0).clocks == {}
    with pytest.raises(ConfigError, match=r"clocks\.phase"):
        build_scenario("tiny8", seed=0, overrides={"clocks.phase": "late"})
    with pytest.raises(ConfigError, match="rates_hz"):
        build_scenario("tiny8", seed=0, overrides={"clocks.rates_hz": [0.0]})


def test_interpolation_between_frames_and_not_across_gaps():
    t = np.array([0.0, 0.04, 0.08, 0.20, 0.24])  # 25 Hz, frames 3 and 4 missing
    uv = np.zeros((5, 2, 2))
    uv[:, 0, 0] = 100.0 + 50.0 * t  # u of LED 1 moves at 50 px/s
    uv[:, 1] = np.nan
    uv[1, 1] = (7.0, 8.0)  # LED 2 seen once
    tr = clocks.Track(t, uv, uv, 0.04)
    q = np.array([0.02, 0.04, 0.10, 0.22, 0.30])
    val, vel = clocks.interpolate(tr, uv, q, max_gap_periods=2.5)
    np.testing.assert_allclose(val[[0, 1, 3], 0, 0], 100.0 + 50.0 * q[[0, 1, 3]])
    np.testing.assert_allclose(vel[[0, 3], 0, 0], 50.0)
    assert np.isnan(val[2]).all() and np.isnan(val[4]).all()  # a 120 ms gap (3 periods); past the end
    assert np.isnan(val[0, 1]).all() and tuple(val[1, 1]) == (7.0, 8.0)  # on the frame that has it


@pytest.mark.slow  # ~20 s on an idle 2-core machine: coarse search, two solves and their refinement
def test_clock_offsets_recovered(free):
    sc, obs = free
    res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(seed=0, clock_rounds=2))
    assert any("do not group" in n for n in res.notes)
    ref = res.calibration.reference_camera
    assert sorted(res.clocks) == sc.camera_ids
    for cid, v in res.clocks.items():
        true = sc.clocks[cid].offset_s - sc.clocks[ref].offset_s
        # 30 s of wand in an 8 m cube at 25-60 Hz, σ 0.5 px, two solves: each offset within 3 ms and within 4σ
        err = abs(v["offset_s"] - true)
        assert err < 3e-3 and (cid == ref or err < 4 * v["sigma_offset_s"]), (cid, v, true)
        assert v["rate_hz"] == pytest.approx(sc.clocks[cid].rate_hz, rel=1e-6)
        assert res.calibration.cameras[cid].extra["clock"] == v
    # the poses: within 1.5× of the solve given the true offsets (the same resampling, the clocks known)
    true_offsets = {c: sc.clocks[c].offset_s for c in sc.camera_ids}
    known = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(seed=0, clock_offsets_s=true_offsets))
    truth = build_scenario("tiny8", seed=0)
    from camnet.calib.formats import Calibration, CameraPose

    gt = Calibration("0", sc.wand_length_m, {c: CameraPose(T[:3, :3], T[:3, 3]) for c, T in truth.T_world_cam.items()})
    s_est, s_known = score(gt, res.calibration), score(gt, known.calibration)
    assert s_est["translation_rmse_m"] < 1.5 * s_known["translation_rmse_m"] + 1e-3
    assert s_est["rotation_rmse_deg"] < 1.5 * s_known["rotation_rmse_deg"] + 0.01
    assert "clock offsets" in format_report(res)


def test_refused_when_a_camera_shares_too_little(free):
    sc, obs = free
    # camera 3 keeps its first 0.3 s of rows: too little overlap with anyone to fix its offset
    c3 = obs.camera_id == "3"
    t3 = obs.timestamp[c3]
    keep = ~c3 | (obs.timestamp < t3.min() + 0.3)
    with pytest.raises(InputError, match=r"camera 3: its clock offset is not determined"):
        solve(obs.subset(keep), sc.intrinsics, sc.wand_length_m, SolveOptions(seed=0))


def test_shared_clock_path_unchanged():
    sc = build_scenario("tiny8", seed=1, overrides={"wand.duration_s": 8.0})
    obs, _ = sc.observations()
    auto = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(seed=1))
    shared = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(seed=1, clock_offsets="shared"))
    assert auto.clocks is None and not any("clock" in n for n in auto.notes)
    for cid, pose in shared.calibration.cameras.items():
        np.testing.assert_array_equal(auto.calibration.cameras[cid].T_world_camera, pose.T_world_camera)
        np.testing.assert_array_equal(auto.calibration.cameras[cid].covariance, pose.covariance)


def test_cli_flags_and_ground_truth_clocks(tmp_path, cli):
    import json

    code, _out, err = cli(["sim", "scenario", "tiny8", "--seed", "0", "--duration-s", "2", "--out", str(tmp_path)])
    assert code == 0, err
    assert "clocks" not in json.loads((tmp_path / "ground_truth.json").read_text())
    from camnet.sim.run_scenario import run_scenario

    msg = run_scenario("tiny8", seed=0, out_dir=tmp_path / "free", overrides={**FREE, "wand.duration_s": 2.0})
    assert "free-running cameras at" in msg and "clocks in ground_truth.json" in msg
    gt = json.loads((tmp_path / "free" / "ground_truth.json").read_text())
    sc = build_scenario("tiny8", seed=0, overrides={**FREE, "wand.duration_s": 2.0})
    assert gt["clocks"] == {c: clk.as_dict() for c, clk in sc.clocks.items()}
    code, _out, err = cli(["calibrate", "solve", "--observations", str(tmp_path / "observations.csv"),
                          "--intrinsics", str(tmp_path / "intrinsics.json"), "--wand-length", "0.8",
                          "--estimate-clock-offsets", "--shared-clock", "-q"])
    assert code == 2 and "contradict" in err
