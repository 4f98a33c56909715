"""`camnet calibrate plot`: a picture of a solved calibration, from the files alone or with the observations, whose
residual figures are the solve's; bad input is a one-line error (exit code 2), never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from camnet.calib.formats import read_calibration, read_intrinsics, read_observations, write_calibration
from camnet.calib.plot import plot_calibration, run_plot
from camnet.calib.solve import SolveOptions, fit_wand, solve
from camnet.cli import main

MAX_PNG_BYTES = 300_000


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """room12, 4 s of wand (the calibration tests' small world): its files and the solve's result."""
    d = tmp_path_factory.mktemp("room")
    try:
        main(["sim", "scenario", "room12", "--seed", "2", "--duration-s", "4", "--out", str(d)])
    except SystemExit as e:
        assert not e.code
    res = solve(read_observations(d / "observations.csv"), read_intrinsics(d / "intrinsics.json"), 0.5,
                SolveOptions())
    write_calibration(d / "calibration.json", res.calibration)
    return d, res


def _png(path: Path) -> tuple[int, int]:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size < MAX_PNG_BYTES
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        return im.size


def test_plot_with_observations_shows_the_solve_s_residuals(solved, tmp_path, cli):
    d, res = solved
    out = tmp_path / "layout.png"
    code, text, err = cli(["calibrate", "plot", str(d / "calibration.json"), "--observations",
                           str(d / "observations.csv"), "--intrinsics", str(d / "intrinsics.json"), "-o", str(out)])
    assert code == 0, err
    assert _png(out) == (1300, 700)
    assert f"wrote {out} (1300×700 px): 12 camera(s)" in text and "wand LED positions" in text
    # the same figures as the picture's, in numbers: the fitted wand with the poses held reproduces the solve's
    # per-camera RMS (tolerance 0.002 px, ~0.3 %: the file's poses are the solve's to the last digit, the wand
    # is re-fitted to ~1e-8) and its inlier counts exactly
    figs, _ = run_plot(d / "calibration.json", tmp_path / "again.png", d / "observations.csv", d / "intrinsics.json")
    assert figs.residual_source == "observations" and sorted(figs.rms_px) == sorted(res.calibration.cameras)
    for cid, rep in res.per_camera.items():
        assert figs.rms_px[cid] == pytest.approx(rep.reprojection_rms_px, abs=2e-3)
        assert 1.0 < figs.median_px[cid] / figs.rms_px[cid] < 1.4  # √(2 ln 2) = 1.18 for Gaussian noise
    lo, hi = min(figs.rms_px.values()), max(figs.rms_px.values())
    assert f"residual RMS per camera {lo:.3f}–{hi:.3f} px" in text
    fit = fit_wand(read_observations(d / "observations.csv"), read_intrinsics(d / "intrinsics.json"),
                   read_calibration(d / "calibration.json"))
    counts = fit.per_camera()
    for cid, rep in res.per_camera.items():
        assert (counts[cid]["inliers"], counts[cid]["outliers"]) == (rep.observations_used, rep.outliers_rejected)
    assert fit.sigma_px == pytest.approx(res.sigma_px, rel=0.05)
    assert figs.wand_points == np.isfinite(fit.led_world_m[..., 0]).sum()
    # the fitted LEDs are the wand's length apart
    assert np.linalg.norm(fit.led_world_m[:, 0] - fit.led_world_m[:, 1], axis=1) == pytest.approx(0.5)


def test_plot_from_the_file_alone_uses_its_residuals_and_the_dpi(solved, tmp_path, cli):
    d, res = solved
    code, text, err = cli(["calibrate", "plot", str(d / "calibration.json"), "-o", str(tmp_path / "c.png"),
                           "--dpi", "50", "--title", "room12 seed 2"])
    assert code == 0, err
    assert _png(tmp_path / "c.png") == (650, 350) and "from the calibration file" in text
    figs = plot_calibration(res.calibration, tmp_path / "c.svg")
    assert (tmp_path / "c.svg").read_text().lstrip().startswith("<?xml")
    assert figs.residual_source == "calibration" and figs.wand_points == 0
    for cid, pose in res.calibration.cameras.items():
        assert figs.rms_px[cid] == pose.extra["reprojection_rms_px"]
        assert figs.sigma_position_m[cid] == pytest.approx(pose.extra["sigma_position_m"], rel=1e-9, abs=1e-12)
    # the ellipsoids are magnified to show: the largest 2σ semi-axis times the scale is a few % of the scene
    assert figs.ellipsoid_scale in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)


def test_plot_default_output_is_the_calibration_s_name_with_png(solved, tmp_path, cli):
    d, _ = solved
    cal = tmp_path / "lab.json"
    cal.write_text((d / "calibration.json").read_text())
    code, text, err = cli(["calibrate", "plot", str(cal)])
    assert code == 0, err
    assert (tmp_path / "lab.png").is_file() and f"wrote {tmp_path / 'lab.png'}" in text


@pytest.mark.parametrize("case", ["missing", "bad json", "not a rotation", "observations without intrinsics",
                                  "suffix", "camera ids"])
def test_plot_bad_input_is_one_line_exit_2(solved, tmp_path, case, cli):
    d, _ = solved
    cal = d / "calibration.json"
    extra: list[str] = []
    out = tmp_path / "x.png"
    if case == "missing":
        cal, expect = tmp_path / "nope.json", "calibration file not found"
    elif case == "bad json":
        cal = tmp_path / "bad.json"
        cal.write_text('{"format": "camnet.calibration/1",\n "cameras": {,}}')
        expect = f"{cal}:2: not valid JSON"
    elif case == "not a rotation":
        data = json.loads((d / "calibration.json").read_text())
        data["cameras"]["3"]["R_world_camera"] = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]
        cal = tmp_path / "rot.json"
        cal.write_text(json.dumps(data))
        expect = "cameras.3: R_world_camera is not a rotation matrix"
    elif case == "observations without intrinsics":
        extra, expect = ["--observations", str(d / "observations.csv")], "--observations: "
    elif case == "suffix":
        out, expect = tmp_path / "x.jpeg", "expected .png, .pdf, .svg"
    else:  # observations of other cameras than the calibration's
        obs = tmp_path / "obs.csv"
        lines = (d / "observations.csv").read_text().splitlines()
        obs.write_text("\n".join([lines[0]] + [x for x in lines[1:] if x.startswith("3,")]) + "\n")
        extra = ["--observations", str(obs), "--intrinsics", str(d / "intrinsics.json")]
        expect = "at most one camera of the calibration"
    code, _, err = cli(["calibrate", "plot", str(cal), "-o", str(out), *extra])
    assert code == 2 and expect in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
