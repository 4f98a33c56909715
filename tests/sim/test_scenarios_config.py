"""Bad scenario configs give a ConfigError naming the file, the section/key and the problem; and a
scenario's files (observations, intrinsics, ground truth) read back through the format readers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from camnet.calib.formats import read_ground_truth, read_intrinsics, read_observations
from camnet.errors import CamnetError, ConfigError
from camnet.packaged import packaged_file
from camnet.sim.run_scenario import run_scenario
from camnet.world.scenarios import build_scenario, load_scenario_config, scenario_names


def _err(name="cube50", overrides=None, build=False) -> str:
    with pytest.raises(ConfigError) as ei:
        if build:
            build_scenario(name, 0, overrides=overrides)
        else:
            load_scenario_config(name, overrides)
    assert isinstance(ei.value, CamnetError)
    return str(ei.value)


def test_shipped_scenarios_load():
    assert {"cube50", "room12"} <= set(scenario_names())
    for n in scenario_names():
        assert load_scenario_config(n).name == n


def test_unknown_scenario_name():
    msg = _err("cube51")
    assert "unknown scenario 'cube51'" in msg and "cube50" in msg and "room12" in msg and ".toml" in msg


@pytest.mark.parametrize(("key", "value", "section", "expect"), [
    ("cameras.count", "50", "[cameras]", "'count' must be int"),
    ("cameras.count", 50.0, "[cameras]", "'count' must be int"),
    ("noise.sigma_px", "half", "[noise]", "'sigma_px' must be float"),
    ("wand.rate_hz", True, "[wand]", "'rate_hz' must be float"),
    ("world.layout", 3, "[world]", "'layout' must be str"),
    ("world.size_m", [20.0, 20.0], "[world]", "'size_m' must be a list of 3 numbers"),
    ("realism.drop_rate", "often", "[realism]", "'drop_rate' must be a finite number"),
    ("cameras.principal_jitter_px", [4], "[cameras]", "'principal_jitter_px' must be a finite number"),
    ("wand.height_range_m", [1.0], "[wand]", "'height_range_m' must be a list of 2 numbers"),
    ("cameras.resolutions", [[640, 480, "f", 505.0]], "[cameras]", "resolutions must be [width, height"),
    ("cameras.resolutions", [[640.5, 480, 495.0, 505.0]], "[cameras]", "resolutions must be [width, height"),
    ("cameras.resolutions", [[640, 480, 505.0, 495.0]], "[cameras]", "f_min_px <= f_max_px"),
    ("cameras.distortion.k1", 0.1, "[cameras.distortion]", "'k1' must be a list of 2 numbers"),
])
def test_bad_key_type(key, value, section, expect):
    msg = _err(overrides={key: value})
    assert "cube50.toml" in msg and section in msg and expect in msg, msg


def test_unknown_distortion_coefficient():
    # a nested override reaches its nested table: an unknown coefficient there is an error, not a silently
    # ignored top-level key "cameras.distortion"
    msg = _err(overrides={"cameras.distortion.k4": [0.0, 0.1]})
    assert "cube50.toml" in msg and "[cameras.distortion]" in msg
    assert "unknown distortion coefficient 'k4'" in msg


def test_unknown_distortion_coefficient_in_a_file(tmp_path):
    text = packaged_file("scenarios", "room12.toml").read_text().replace("p2 = [-0.001, 0.001]", "k7 = [0.0, 0.1]")
    p = tmp_path / "bad.toml"
    p.write_text(text)
    msg = _err(p)
    assert str(p) in msg and "[cameras.distortion]" in msg and "'k7'" in msg


def test_nested_override_takes_effect():
    cfg = load_scenario_config("room12", {"cameras.distortion.k3": [0.01, 0.02]})
    assert cfg.distortion["k3"] == (0.01, 0.02) and cfg.distortion["k1"] == (-0.30, -0.18)


@pytest.mark.parametrize(("key", "named", "where"), [
    ("wand.duraton_s", "wand.duraton_s", "[wand]"), ("realism.swaprate", "realism.swaprate", "[realism]"),
    ("seed", "seed", "[top level]"), ("camera.count", "camera", "[top level]"),
])
def test_unknown_key_is_an_error_not_ignored(key, named, where):
    msg = _err(overrides={key: 1.0})
    assert f"unknown key '{named}'" in msg and where in msg and "expected one of" in msg


def test_out_of_range_values():
    assert "realism.drop_rate must be in [0, 1)" in _err(overrides={"realism.drop_rate": 1.0})
    assert "cameras.count ≥ 2" in _err(overrides={"cameras.count": 1})
    assert "noise.sigma_px must be ≥ 0" in _err(overrides={"noise.sigma_px": -0.5})
    assert "world.layout must be" in _err(overrides={"world.layout": "sphere"})
    assert "volume is empty" in _err(overrides={"wand.wall_margin_m": 10.0}, build=True)
    assert "unknown plane 'floor'" in _err(overrides={"cameras.planes": ["floor"]}, build=True)


def test_invalid_toml(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = 'x'\n[world\n")
    msg = _err(p)
    assert str(p) in msg and "not valid TOML" in msg


def test_missing_required_key(tmp_path):
    text = packaged_file("scenarios", "cube50.toml").read_text().replace("sigma_px = 0.5", "")
    p = tmp_path / "nosigma.toml"
    p.write_text(text)
    msg = _err(p)
    assert str(p) in msg and "[noise]" in msg and "missing key 'sigma_px'" in msg


def test_scenario_files_read_back(tmp_path):
    out = tmp_path / "room"
    summary = run_scenario("room12", seed=5, out_dir=out,
                           overrides={"wand.duration_s": 3.0, "realism.swap_rate": 0.05})
    sc = build_scenario("room12", 5, overrides={"wand.duration_s": 3.0, "realism.swap_rate": 0.05})
    obs_mem, injected = sc.observations()
    obs = read_observations(out / "observations.csv")
    assert len(obs) == len(obs_mem) and f"{len(obs)} rows" in summary
    np.testing.assert_allclose(obs.uv1, obs_mem.uv1, atol=5e-5)  # 4 decimals in the file
    assert read_intrinsics(out / "intrinsics.json") == sc.intrinsics
    gt = read_ground_truth(out / "ground_truth.json")
    assert gt.reference_camera == "0" and gt.wand_length_m == 0.5
    for cid, T in sc.T_world_cam.items():
        np.testing.assert_array_equal(gt.cameras[cid].T_world_camera, T)
    data = json.loads((out / "ground_truth.json").read_text())
    assert data["injected"] == json.loads(json.dumps(injected)) and len(injected["swaps"]) > 0
    assert data["scenario"]["seed"] == 5 and data["scenario"]["config"]["duration_s"] == 3.0
