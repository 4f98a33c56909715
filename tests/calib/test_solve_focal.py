"""Intrinsics estimated by the central wand solve (docs/calibrate.md "Unknown intrinsics"): focal lengths from a
±20 % start against the simulator's truth, principal point and k1 from noise-free data, the refusals when the data
do not determine them, and the command-line path. Small scenarios (tiny8, a few seconds of room12)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from camnet.calib.formats import read_intrinsics, read_intrinsics_marked
from camnet.calib.solve import SolveOptions, solve
from camnet.errors import CalibrationError, InputError
from camnet.world.scenarios import build_scenario, focal_guesses

ALL_FOCAL = {str(c): ("focal",) for c in range(8)}


@pytest.fixture(scope="module")
def tiny():
    sc = build_scenario("tiny8", seed=0)
    obs, _ = sc.observations()
    return sc, obs


def test_focal_lengths_recovered_from_a_20_percent_start(tiny):
    sc, obs = tiny
    guess = focal_guesses(sc.intrinsics, 0.2, seed=0)
    assert all(abs(abs(guess[c].fx / sc.intrinsics[c].fx - 1) - 0.2) < 1e-12 for c in sc.camera_ids)
    res = solve(obs, guess, sc.wand_length_m, SolveOptions(estimate=ALL_FOCAL))
    assert sorted(res.calibration.cameras) == sc.camera_ids
    for cid in sc.camera_ids:
        true, got = sc.intrinsics[cid], res.intrinsics[cid]
        rep = res.calibration.cameras[cid].extra["intrinsics_estimated"]
        # 40 s of wand in an 8 m cube, σ 0.5 px: each focal length within 1 % and within 4σ of its own covariance
        assert abs(got.fx / true.fx - 1) < 0.01, (cid, got.fx, true.fx)
        assert abs(got.fx - true.fx) < 4 * rep["sigma_fx_px"], (cid, got.fx, true.fx, rep["sigma_fx_px"])
        assert got.fy / got.fx == pytest.approx(guess[cid].fy / guess[cid].fx)  # the aspect ratio is kept
        assert (got.cx, got.cy, got.dist) == (guess[cid].cx, guess[cid].cy, guess[cid].dist)
        assert rep["start"]["fx"] == guess[cid].fx and rep["frames"] >= 30 and rep["cameras_linked"] >= 2


def test_principal_point_and_k1_recovered_on_noise_free_data():
    sc = build_scenario("room12", seed=1, overrides={"wand.duration_s": 6.0})
    obs, _ = sc.observations(with_noise=False)
    est = {c: ("focal", "principal_point", "k1") for c in ("2", "5", "9")}
    start = {c: dataclasses.replace(cam, fx=cam.fx * 1.1, fy=cam.fy * 1.1, cx=cam.cx + 6.0, cy=cam.cy - 4.0,
                                    dist=(0.0, *cam.dist[1:]))
             for c, cam in sc.intrinsics.items() if c in est}
    res = solve(obs, {**sc.intrinsics, **start}, sc.wand_length_m,
                SolveOptions(estimate=est, sigma_px=0.5, min_intrinsics_frames={"focal": 30, "principal_point": 30,
                                                                                  "k1": 30}))
    for cid in est:
        true, got = sc.intrinsics[cid], res.intrinsics[cid]
        # no noise: the adjustment's optimum is the truth, to its convergence tolerance
        assert got.fx == pytest.approx(true.fx, rel=1e-5)
        assert (got.cx, got.cy) == pytest.approx((true.cx, true.cy), abs=0.05)
        assert got.dist[0] == pytest.approx(true.dist[0], abs=1e-4)
    for cid in set(sc.camera_ids) - set(est):
        assert res.intrinsics[cid] == sc.intrinsics[cid]  # the others are held


def test_too_few_frames_refused_with_what_is_needed():
    sc = build_scenario("tiny8", seed=1)  # camera 3 sees both LEDs with another camera in 18 frames
    obs, _ = sc.observations()
    with pytest.raises(InputError, match=r"camera 3: its focal length .* at least 30 frames .* it has 18"):
        solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(estimate={"3": ("focal",)}))


def test_two_cameras_both_unknown_refused(tiny):
    sc, obs = tiny
    keep = np.isin(obs.camera_id, ["1", "7"])
    two = obs.subset(keep)
    with pytest.raises(InputError, match=r"linked only to camera 7, whose focal length is estimated too.*third "
                                         r"camera"):
        solve(two, sc.intrinsics, sc.wand_length_m, SolveOptions(estimate={"1": ("focal",), "7": ("focal",)}))
    # one of the two known: determined, and solved
    start = {**sc.intrinsics, "7": focal_guesses(sc.intrinsics, 0.2, 0)["7"]}
    res = solve(two, start, sc.wand_length_m, SolveOptions(estimate={"7": ("focal",)}))
    got, rep = res.intrinsics["7"].fx, res.per_camera["7"].intrinsics
    assert abs(got / sc.intrinsics["7"].fx - 1) < 0.01 and abs(got - sc.intrinsics["7"].fx) < 4 * rep["sigma_fx_px"]


def test_undetermined_focal_length_refused_after_the_solve(tiny):
    sc, obs = tiny
    # a σ limit no wand recording meets: the solve refuses, naming the cameras and their σ
    with pytest.raises(CalibrationError, match=r"does not determine the focal length of camera\(s\) 0 \(f .* ± "):
        solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(estimate={"0": ("focal",)},
                                                                 max_focal_sigma_rel=1e-6))


def test_intrinsics_entry_marks(tmp_path):
    p = tmp_path / "intr.json"
    p.write_text(json.dumps({"cameras": {
        "0": {"width": 640, "height": 480, "fov_deg": 90.0},
        "1": {"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 319.5, "cy": 239.5,
              "estimate": ["k1", "focal"]},
        "2": {"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 319.5, "cy": 239.5}}}))
    cams, marks = read_intrinsics_marked(p)
    assert cams["0"].fx == pytest.approx(320.0) and (cams["0"].cx, cams["0"].cy) == (319.5, 239.5)
    assert marks == {"0": ("focal",), "1": ("focal", "k1")}
    assert read_intrinsics(p)["1"].fx == 500
    p.write_text(json.dumps({"cameras": {"0": {"width": 640, "height": 480, "fx": 5, "fy": 5, "cx": 1, "cy": 1,
                                               "estimate": ["skew"]}}}))
    with pytest.raises(InputError, match=r"cameras.0: 'estimate' must be a list of 'focal', 'principal_point', 'k1'"):
        read_intrinsics(p)


def test_cli_scenario_guess_solve_and_intrinsics_written(tmp_path: Path, cli):
    d = tmp_path / "t8"
    code, out, err = cli(["sim", "scenario", "tiny8", "--seed", "0", "--focal-error-pct", "20", "--out", str(d)])
    assert code == 0, err
    assert "intrinsics_guess.json (focal lengths ±20 %" in out
    calib = d / "cal.json"
    code, out, err = cli(["calibrate", "solve", "--observations", str(d / "observations.csv"), "--intrinsics",
                          str(d / "intrinsics_guess.json"), "--wand-length", "0.8", "-q", "-o", str(calib)])
    assert code == 0, err
    assert "estimated intrinsics" in out and "cal.intrinsics.json" in out
    true = read_intrinsics(d / "intrinsics.json")
    got = read_intrinsics(d / "cal.intrinsics.json")
    data = json.loads(calib.read_text())
    for cid in true:
        assert abs(got[cid].fx / true[cid].fx - 1) < 0.01  # as in the in-process test: 1 %
        assert data["cameras"][cid]["intrinsics_estimated"]["sigma_fx_px"] > 0
    # the plain intrinsics with --estimate-focal: the same estimate for every camera
    code, out, err = cli(["calibrate", "solve", "--observations", str(d / "observations.csv"), "--intrinsics",
                          str(d / "intrinsics.json"), "--wand-length", "0.8", "-q", "--estimate-focal",
                          "-o", str(tmp_path / "b.json")])
    assert code == 0, err
    assert out.count(" frames, ") == 8
    # refused: exit 2 and the reason, no traceback
    code, out, err = cli(["calibrate", "solve", "--observations", str(d / "observations.csv"), "--wand-length", "0.8",
                          "--estimate-focal", "-q", "-o", str(tmp_path / "c.json")])
    assert code == 2 and "--estimate-focal" in err and "Traceback" not in err


def test_undetermined_camera_left_out_on_request():
    sc = build_scenario("tiny8", seed=1)
    obs, _ = sc.observations()
    guess = focal_guesses(sc.intrinsics, 0.2, seed=1)
    est = {c: ("focal",) for c in sc.camera_ids}
    with pytest.raises(InputError, match=r"camera 3: its focal length .* it has 18"):
        solve(obs, guess, sc.wand_length_m, SolveOptions(estimate=est))
    res = solve(obs, guess, sc.wand_length_m, SolveOptions(estimate=est, leave_out_undetermined=True))
    left = {c: why for c, why in res.calibration.uncalibrated.items() if why.startswith("left out")}
    assert "3" in left and "it has 18" in left["3"]
    for cid in res.calibration.cameras:
        assert abs(res.intrinsics[cid].fx / sc.intrinsics[cid].fx - 1) < 0.01
