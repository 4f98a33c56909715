"""The local-network harness (camnet.cli_daemon.LocalNetwork) writes daemon configs that TOML reads back as given,
booleans and strings included (a Python repr of True is not TOML)."""

from __future__ import annotations

import tomllib

import pytest

from camnet.cli_daemon import LocalNetwork
from camnet.errors import InputError


def test_node_params_and_budgets_round_trip_through_toml(tmp_path):
    params = {"gbp": True, "nbhd_ba": False, "pair_capacity": 600, "gbp_epoch_rounds": 8, "approach": 'p2p "x"'}
    net = LocalNetwork(tmp_path, "ring6", 0, network="cfgtest", node_params=params,
                       budgets={1: {"energy_j_per_hour": 0.6, "burst_s": 10.0}})
    net.prepare()
    for i in net.ids:
        d = tomllib.loads(net.config_path(i).read_text())
        assert d["node_params"] == params
        assert ("budget" in d) == (i == 1)
    assert tomllib.loads(net.config_path(1).read_text())["budget"] == {"energy_j_per_hour": 0.6, "burst_s": 10.0}


def test_a_value_toml_cannot_hold_is_refused(tmp_path):
    net = LocalNetwork(tmp_path, "ring6", 0, network="cfgtest", node_params={"sigma_px": None})
    with pytest.raises(InputError, match="TOML"):
        net.prepare()
