"""`camnet sim scenario` → `camnet calibrate solve` → `camnet calibrate score` end to end, and bad input through
the CLI: exit code 2 and a one-line message naming the file, line and problem, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("room")
    subprocess.run([sys.executable, "-m", "camnet", "sim", "scenario", "room12", "--seed", "2", "--duration-s", "8",
                    "--out", str(d)], check=True, capture_output=True)
    return d


def test_solve_and_score_end_to_end(room, tmp_path, cli):
    calib = tmp_path / "calibration.json"
    code, out, err = cli(["calibrate", "solve", "--observations", str(room / "observations.csv"), "--intrinsics",
                          str(room / "intrinsics.json"), "--wand-length", "0.5", "-o", str(calib), "-q"])
    assert code == 0, err
    assert "wand score" in out and "reference camera 0" in out
    data = json.loads(calib.read_text())
    assert data["format"] == "camnet.calibration/1" and data["reference_camera"] == "0"
    assert len(data["cameras"]) == 12
    assert all(len(c["covariance"]) == 6 for c in data["cameras"].values())
    code, out, err = cli(["calibrate", "score", str(room / "ground_truth.json"), str(calib), "--json",
                          str(tmp_path / "score.json")])
    assert code == 0, err
    s = json.loads((tmp_path / "score.json").read_text())
    assert s["cameras_scored"] == 12 and s["translation_rmse_m"] < 0.01  # 8 s of data: cm-level at worst
    assert "translation RMSE" in out


def _solve(cli, room, obs: Path, intr: Path | None = None, length: str = "0.5"):
    return cli(["calibrate", "solve", "--observations", str(obs), "--intrinsics", str(intr or room / "intrinsics.json"),
                "--wand-length", length, "-o", str(obs.parent / "c.json"), "-q"])


def test_missing_column(room, cli, tmp_path):
    lines = (room / "observations.csv").read_text().splitlines()
    bad = tmp_path / "obs.csv"
    bad.write_text("\n".join([lines[0].replace(",v2", "")] + [r.rsplit(",", 1)[0] for r in lines[1:20]]) + "\n")
    code, _, err = _solve(cli, room, bad)
    assert code == 2 and f"{bad}:1" in err and "v2" in err and "Traceback" not in err


def test_non_numeric_value(room, cli, tmp_path):
    lines = (room / "observations.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = "12,5px".replace(",", "")
    lines[5] = ",".join(cells)
    bad = tmp_path / "obs.csv"
    bad.write_text("\n".join(lines[:30]) + "\n")
    code, _, err = _solve(cli, room, bad)
    assert code == 2 and f"{bad}:6" in err and "u1" in err and "not a number" in err


def test_camera_absent_from_intrinsics(room, cli, tmp_path):
    intr = json.loads((room / "intrinsics.json").read_text())
    del intr["cameras"]["3"]
    p = tmp_path / "intr.json"
    p.write_text(json.dumps(intr))
    code, _, err = _solve(cli, room, room / "observations.csv", p)
    assert code == 2 and "observations.csv:" in err and "3" in err and "intrinsics" in err


@pytest.mark.parametrize("length", ["0", "-1"])
def test_wand_length_not_positive(room, cli, length):
    code, _, err = _solve(cli, room, room / "observations.csv", length=length)
    assert code == 2 and "--wand-length" in err and "> 0" in err


def test_missing_file(room, cli, tmp_path):
    code, _, err = _solve(cli, room, tmp_path / "nope.csv")
    assert code == 2 and "nope.csv" in err and "not found" in err
