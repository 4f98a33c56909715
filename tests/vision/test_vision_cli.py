"""`camnet capture`, `camnet wand check`, `camnet devices`, `camnet intrinsics import` end to end."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

from camnet.calib.formats import OBSERVATIONS_HEADER, read_observations

CAMNET = [sys.executable, "-m", "camnet"]
URL = "mock://wand?scenario=room12&camera=3&seed=1&t0=10&frames=40&occlusion=0.2"


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*CAMNET, *args], capture_output=True, text=True, timeout=timeout)


def test_capture_records_the_observations_format(tmp_path: Path):
    out = tmp_path / "cam3.csv"
    r = _run("capture", URL, "--record", str(out))
    assert r.returncode == 0, r.stderr
    assert "40 frames" in r.stdout and "camera 3" in r.stdout
    assert out.read_text().splitlines()[0] == ",".join(OBSERVATIONS_HEADER)
    obs = read_observations(out)
    assert set(obs.camera_id) == {"3"}
    assert 25 <= len(obs) <= 40
    assert all(math.isclose(t, 10 + k / 30, abs_tol=1e-6) or t > 10 for k, t in enumerate(obs.timestamp))
    one_led = [i for i in range(len(obs)) if math.isnan(obs.uv1[i, 0]) != math.isnan(obs.uv2[i, 0])]
    assert one_led  # occluded LEDs leave their two cells empty


def test_wand_check_reports_and_writes_snapshots(tmp_path: Path):
    snaps = tmp_path / "snaps"
    r = _run("wand", "check", URL.replace("frames=40", "frames=30"), "--frames", "30", "--snapshots", str(snaps),
             "--every", "10")
    assert r.returncode == 0, r.stderr
    for word in ("detection: both LEDs", "LED1: diameter", "peak", "clipped", "against the mock's truth"):
        assert word in r.stdout
    pngs = sorted(snaps.glob("*.png"))
    assert len(pngs) >= 3
    import cv2

    img = cv2.imread(str(pngs[0]))
    assert img is not None and img.shape == (720, 1280, 3)


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path):
    r = _run("capture", "mock://wand?camera=3&fsp=10", "--record", str(tmp_path / "x.csv"))
    assert r.returncode == 2
    assert "unknown option 'fsp'" in r.stderr and "Traceback" not in r.stderr
    r = _run("wand", "check", "mock://wand?frames=2", "--led1", "purple-ish")
    assert r.returncode == 2 and "unknown colour 'purple-ish'" in r.stderr
    r = _run("intrinsics", "import", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "file not found" in r.stderr


def test_devices_lists_sections_and_help_has_examples():
    r = _run("devices", "--no-depthai")
    assert r.returncode == 0, r.stderr
    assert "Cameras:" in r.stdout and "Serial ports" in r.stdout
    for cmd in (["capture"], ["wand", "check"], ["intrinsics", "calibrate"], ["intrinsics", "import"]):
        h = subprocess.run([*CAMNET, *cmd, "--help"], capture_output=True, text=True, timeout=60,
                           env={"TYPER_USE_RICH": "0", "PATH": "/usr/bin:/bin", "COLUMNS": "200"})
        assert h.returncode == 0 and "Example" in h.stdout, h.stdout + h.stderr
