"""The tracking simulator end to end: walking targets, the tracker brains on the simulated radio, the cameras
choosing settings, the heads moving. Short runs; the comparisons at length are `camnet sim track`'s."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from camnet.cli import app
from camnet.errors import InputError
from camnet.sim.track import HeadRates, TrackOptions, run_tracking
from camnet.tracking.views import PtzSetting


def test_fixed_wide_cameras_track_three_walkers_and_the_cooperative_control_keeps_them_tracked():
    fixed = run_tracking(TrackOptions(control="fixed", targets=3, steps=24, seed=1)).summary
    coop = run_tracking(TrackOptions(control="cooperative", targets=3, steps=24, seed=1)).summary
    assert fixed["target_tracked_fraction"] >= 0.95 and fixed["rmse_m"] < 0.4
    assert coop["target_tracked_fraction"] >= 0.9 and coop["rmse_m"] < 0.4
    assert coop["turns_per_image"] >= 3 and fixed["turns_per_image"] == 0 and fixed["turn_bits_per_node_per_image"] == 0
    # every node sends its shares: 10 rounds of 60 bytes a track plus the header
    assert 10 * 8 * 60 <= coop["bits_per_target_per_image"] <= 10 * 8 * (60 + 10)


def test_heads_move_at_their_rates():
    r = HeadRates(pan_rad_s=math.radians(50.0), tilt_rad_s=math.radians(20.0), zoom_per_s=100.0)
    s = r.move(PtzSetting(0.0, 0.0, 300.0), PtzSetting(math.radians(80.0), math.radians(-10.0), 320.0), 1.0)
    assert s.pan_rad == pytest.approx(math.radians(50.0)) and s.tilt_rad == pytest.approx(math.radians(-10.0))
    assert s.zoom == pytest.approx(320.0)


def test_bad_options_are_input_errors():
    with pytest.raises(InputError, match="--control"):
        TrackOptions(control="psychic")
    with pytest.raises(InputError, match="--weights"):
        TrackOptions(targets=2, weights=(1.0,))


def test_the_cli_writes_every_control_s_metrics(tmp_path):
    res = CliRunner().invoke(app, ["sim", "track", "--control", "fixed,best", "--targets", "2", "--steps", "5",
                                   "--weights", "1,5", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert set(data) == {"fixed", "best"}
    assert len(data["best"]["rows"]) == 5 and np.isfinite(data["best"]["summary"]["rmse_m"])
    row = data["best"]["rows"][-1]
    assert len(row["truth_m"]) == 2 and all(m is None or len(m) == 2 for m in row["track_m"])
    figures = {"topview_fixed.png", "topview_best.png", "settings_fixed.png", "settings_best.png", "uncertainty.png"}
    assert figures <= {p.name for p in tmp_path.iterdir()}
    for name in figures:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = CliRunner().invoke(app, ["sim", "track", "--weights", "a,b", "--steps", "2"])
    assert isinstance(bad.exception, InputError) and "--weights" in str(bad.exception)


def test_the_ellipse_is_the_covariance_s_two_sigma_contour():
    from camnet.sim.track_plots import ellipse_xy

    cov = np.array([[4.0, 1.0], [1.0, 1.0]])
    e = ellipse_xy(cov, np.array([3.0, -1.0]), sigmas=2.0)
    d = e - [3.0, -1.0]
    assert np.allclose(np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d), 4.0)
