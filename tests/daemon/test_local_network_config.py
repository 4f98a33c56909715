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


def _links(net: LocalNetwork) -> set[frozenset[str]]:
    """The Zenoh links the written configs make: {listener endpoint, connector endpoint} per connect entry."""
    out = set()
    for i in net.ids:
        z = tomllib.loads(net.config_path(i).read_text())["zenoh"]
        assert z["mode"] == "router" and z["listen"] == [net.endpoint(i)]
        out |= {frozenset((net.endpoint(i), c)) for c in z["connect"]}
    return out


def _connected(nodes: set[str], links: set[frozenset[str]]) -> bool:
    seen, todo = set(), [next(iter(nodes))]
    while todo:
        n = todo.pop()
        if n not in seen:
            seen.add(n)
            todo += [m for link in links if n in link for m in link if m in nodes]
    return seen == nodes


def test_the_demo_links_its_routers_as_a_tree_that_survives_a_daemon_killed(tmp_path):
    """Routers linked with cycles deliver samples more than once while their routes converge (docs/daemon.md,
    "Topology"): the demo's daemons are linked to one hub router only, a tree (one route between any two), in
    which any daemon killed leaves the others linked."""
    net = LocalNetwork(tmp_path, "ring6", 0, network="topo")
    net.prepare()
    links = _links(net)
    nodes = {net.endpoint(i) for i in net.ids} | {net.hub_endpoint()}
    assert links == {frozenset((net.endpoint(i), net.hub_endpoint())) for i in net.ids}
    assert len(links) == len(nodes) - 1 and _connected(nodes, links)  # a tree
    for i in net.ids:
        rest = nodes - {net.endpoint(i)}
        assert _connected(rest, {link for link in links if link <= rest})
    mesh = LocalNetwork(tmp_path / "mesh", "ring6", 0, network="topo", topology="mesh")
    mesh.prepare()
    assert len(_links(mesh)) == 15  # every pair of the six: cycles
    with pytest.raises(InputError, match="topology"):
        LocalNetwork(tmp_path, "ring6", 0, topology="ring")
