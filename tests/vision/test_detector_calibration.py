"""The calibration from the detector's observations on the physical mock (a room with lamps, a screen, a window,
indicators of the wand's colours, blinking equipment lights, glints and an exit sign) against the solve on the same
frames' exact observations (true projections + the scenario's 0.7 px noise): tests/bench/bench_detector_calibration.py
on a small case, three room12 cameras and 60 frames (6 clips of 10). Tolerances: every camera calibrated, the
translation and rotation RMSE (reference camera's frame) at most 1.2 × the exact solve's (issue 22's goal;
measured here 0.27 × / 0.19 ×, on all twelve cameras in docs/detector.md), at most 1 % of the detector's LED
reports wrong (farther than 2 px from the truth; measured 0.8 %)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from camnet.vision.detector import DetectorConfig, WandDetector

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_detector_calibration.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_detector_calibration", _BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_detector_observations_calibrate_within_the_exact_solve():
    b = _bench()
    frames = b.frame_indices(120.0, 30.0, 6, 10)
    rows = b.run_case("room12", 1, "wand", ("red", "green"), frames, {"det": (DetectorConfig, WandDetector)},
                      cameras=["0", "3", "6"])
    exact = next(r for r in rows if r["source"] == "exact")
    det = next(r for r in rows if r["source"] == "det")
    assert exact["cameras"] == det["cameras"] == 3, rows
    assert det["t_mm"] <= 1.2 * exact["t_mm"], rows
    assert det["r_deg"] <= 1.2 * exact["r_deg"], rows
    assert det["wrong"] <= 0.01 * det["reports"], rows
    assert det["reports"] >= 100, rows
