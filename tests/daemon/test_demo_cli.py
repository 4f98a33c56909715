"""`camnet demo` end to end: six daemon processes, live status, the result against ground truth, clean exit."""

from __future__ import annotations

import json
import subprocess
import sys


def test_demo_runs_and_reports_against_ground_truth(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "camnet", "demo", "--out", str(out), "--settle", "2",
                        "--timeout", "120"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "all 6 nodes calibrated in the frame of camera 0" in r.stdout
    assert "result against ground truth" in r.stdout and "translation RMSE" in r.stdout
    assert "did not exit cleanly" not in r.stdout
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["format"] == "camnet.calibration/1" and sorted(cal["cameras"]) == [str(i) for i in range(6)]
    for i in range(6):
        assert json.loads((out / f"state{i}" / "state.json").read_text())["format"] == "camnet.daemon_state/3"
