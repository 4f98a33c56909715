"""The local-network harness (camnet.cli_daemon.LocalNetwork) writes daemon configs that TOML reads back as given,
booleans and strings included (a Python repr of True is not TOML)."""

from __future__ import annotations

import tomllib

import pytest

from camnet.cli_daemon import LocalNetwork
from camnet.errors import InputError


def test_node_params_and_budgets_round_trip_through_toml(tmp_path):
    """Dotted node parameters land in the [calibration] table and its sub-tables, and the daemon's config
    loader reads them back into the node's config."""
    from camnet.daemon import load_daemon_config

    params = {"factors.enabled": False, "frames.member_edges": False, "pairs.capacity": 600,
              "factors.cheb_iterations": 30, "match_window_s": 1.5}
    net = LocalNetwork(tmp_path, "ring6", 0, network="cfgtest", node_params=params,
                       budgets={1: {"energy_j_per_hour": 0.6, "burst_s": 10.0}})
    net.prepare()
    for i in net.ids:
        d = tomllib.loads(net.config_path(i).read_text())
        assert d["calibration"] == {"approach": "p2p", "wand_length_m": net.wand_length_m, "match_window_s": 1.5,
                                    "factors": {"enabled": False, "cheb_iterations": 30},
                                    "frames": {"member_edges": False}, "pairs": {"capacity": 600}}
        assert ("budget" in d) == (i == 1)
        cfg = load_daemon_config(net.config_path(i)).calibration
        assert cfg.overrides() == {**params, "wand_length_m": net.wand_length_m}
    assert tomllib.loads(net.config_path(1).read_text())["budget"] == {"energy_j_per_hour": 0.6, "burst_s": 10.0}


def test_a_value_toml_cannot_hold_is_refused(tmp_path):
    net = LocalNetwork(tmp_path, "ring6", 0, network="cfgtest", node_params={"sigma_px": None})
    with pytest.raises(InputError, match="TOML"):
        net.prepare()
