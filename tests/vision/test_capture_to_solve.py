"""The whole wired-setup path on mock cameras: rendered frames → detector → `capture --append` → the central
solve. Tolerance: camera centres within 5 mm of the truth (in the reference camera's frame) from 5 s of
wand motion seen by three 1280×720 cameras at 3–7 m (the solve alone reaches ~0.3 mm with 15 s)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from camnet.calib.formats import read_calibration, read_observations, write_intrinsics
from camnet.calib.solve import SolveOptions, run_solve
from camnet.vision.colours import parse_colour
from camnet.vision.commands import LoopOptions, run_capture
from camnet.vision.detector import DetectorConfig
from camnet.world.scenarios import build_scenario


def test_captured_observations_calibrate_the_cameras(tmp_path: Path):
    cams = ["0", "3", "6"]
    obs_path = tmp_path / "obs.csv"
    cfg = DetectorConfig(led1=parse_colour("red"), led2=parse_colour("green"))
    for c in cams:
        run_capture(f"mock://wand?scenario=room12&camera={c}&seed=1&t0=5&frames=150&lights=12", obs_path, cfg,
                    loop=LoopOptions(), append=True)
    obs = read_observations(obs_path)
    assert set(obs.camera_id) == set(cams)
    sc = build_scenario("room12", 1)
    intr = tmp_path / "intrinsics.json"
    write_intrinsics(intr, {c: sc.intrinsics[c] for c in cams})
    out = tmp_path / "calib.json"
    run_solve(obs_path, intr, sc.wand_length_m, out, SolveOptions(progress=False))
    cal = read_calibration(out)
    T_ref_inv = np.linalg.inv(sc.T_world_cam["0"])
    for c in cams:
        t_true = (T_ref_inv @ sc.T_world_cam[c])[:3, 3]
        t_est = cal.cameras[c].t_world_camera
        assert np.linalg.norm(t_est - t_true) < 0.005, (c, t_est, t_true)
