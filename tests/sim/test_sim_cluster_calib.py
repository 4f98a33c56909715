"""The cluster-based approaches on the simulated radio, small `tiny8` world (8 cameras, 6 m radio range:
multi-hop): accuracy close to p2p's, far fewer bits received, less memory than distributed offline, receivers
of members really off, bits split into data and protocol, clusters over time; two wands at once calibrate
sooner than one; the CLI runs it."""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from camnet.node.pose import FACTORS
from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import RadioConfig

RANGE_M = 6.0


@pytest.fixture(scope="module")
def ds():
    return dataset_from_scenario("tiny8", 0, {"wand.duration_s": 120.0})


@pytest.fixture(scope="module")
def runs(ds):
    radio = RadioConfig(range_m=RANGE_M)
    out = {a: run_network(ds, RunOptions(approach=a, radio=radio)) for a in ("cluster", "p2p", "offline")}
    # the paper's data paths: the heads' edges and the pose graph, and p2p's, without the factor solve
    off = {"factors.enabled": False}
    out["cluster_pose_graph"] = run_network(ds, RunOptions(approach="cluster", radio=radio, node=off))
    out["p2p_pose_graph"] = run_network(ds, RunOptions(approach="p2p", radio=radio, node=off))
    return out


def test_cluster_accuracy_close_to_p2p(runs):
    c, p = runs["cluster"].summary, runs["p2p"].summary
    assert c["cameras_calibrated"] >= p["cameras_calibrated"] - 1  # edges exist only between a head and a member
    assert c["translation_rmse_m"] < 0.05 and c["rotation_rmse_deg"] < 0.3
    assert c["translation_rmse_m"] < 1.3 * p["translation_rmse_m"] + 0.01
    assert c["mean_nees"] / 6.0 < 5.0  # the reported covariance roughly describes the errors


def test_cluster_receives_far_fewer_bits_than_p2p(runs):
    """The paper's data path within 40 % of p2p's bits received (both without the factor solve; tiny8: 38.8 %);
    the factor solve adds its unicasts, each heard by its addressee even with its receiver off (tiny8: 5.3 % of
    p2p's bits), and the broadcasts of the poses it moves: with it, cluster stays within half of p2p's pose graph
    (tiny8: 45.5 %; cube50: docs/results.md)."""
    c, p = runs["cluster"].summary, runs["p2p_pose_graph"].summary
    assert runs["cluster_pose_graph"].summary["bits_received"] <= 0.4 * p["bits_received"]
    gbp_bits = c["bits_received_by_kind"]["factor"]
    assert gbp_bits == c["bits_sent_by_kind"]["factor"] > 0  # unicasts: every one heard, by one node
    assert c["bits_received"] <= 0.5 * p["bits_received"]
    assert gbp_bits <= 0.1 * p["bits_received"]
    assert c["bits_received_data"] + c["bits_received_protocol"] == c["bits_received"]
    assert c["bits_received_protocol"] > 0 and p["bits_received_protocol"] == 0
    kinds = c["bits_received_by_kind"]
    assert "measurement" not in kinds  # no tuple is broadcast: members unicast to their head
    assert kinds["cluster_measurement"] == c["bits_sent_by_kind"]["cluster_measurement"]  # heard by one node each
    assert c["bits_unheard_receiver_off"] > 0  # members' receivers were off for some traffic


@pytest.fixture(scope="module")
def long_runs():
    """tiny8 for 360 s: the bounded stores have mostly filled, and the factor solve has had six epochs."""
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 360.0})
    return {a: run_network(ds, RunOptions(approach=a, radio=RadioConfig(range_m=RANGE_M)))
            for a in ("cluster", "offline")}


def test_cluster_memory_below_half_of_distributed_offline(long_runs):
    """Compared once the cluster's bounded stores (1000 multi-view frames at a head, the factor solve's state)
    have mostly filled: offline's grows with the run. tiny8, 360 s: 47.7 against 101.1 KB; cube50: docs/results.md."""
    mem = {a: r.summary["max_peak_memory_bytes"] for a, r in long_runs.items()}
    assert mem["cluster"] <= 0.5 * mem["offline"], mem


def test_the_factor_solve_takes_over_in_the_cluster_approach(long_runs):
    """The heads' factors and the members' poses exchange unicasts, heard with the members' receivers off; no
    census is sent (a head's frames are its own). By 360 s every non-reference pose is the factor solve's, within
    2 cm and 0.3° of the truth (measured 4.6 mm / 0.061°; without the factors 15.3 mm / 0.145°)."""
    r = long_runs["cluster"]
    s = r.summary
    assert "census" not in s["bits_sent_by_kind"]
    assert s["bits_received_by_kind"]["factor"] == s["bits_sent_by_kind"]["factor"] > 0
    assert s["bits_unheard_receiver_off"] > 0
    ref = int(r.score["reference_camera"])  # the network's frame (docs/p2p.md step 7)
    assert all(n.pose.state.source == FACTORS for i, n in r.nodes.items() if i != ref)
    assert s["cameras_calibrated"] == len(r.nodes)
    assert s["translation_rmse_m"] < 0.02 and s["rotation_rmse_deg"] < 0.3


def test_cluster_timeline_has_clusters_and_maintenance_messages(runs):
    tl = runs["cluster"].timeline
    assert max(r["clusters"] for r in tl) >= 1
    assert tl[-1]["clusters"] == 0  # the wand is gone at the end: every cluster dissolved
    msgs = [r["protocol_messages"] for r in tl]
    assert msgs == sorted(msgs) and msgs[-1] > 0
    assert all("clusters" not in r for r in runs["p2p"].timeline)


def test_two_wands_calibrate_sooner_than_one():
    radio = RadioConfig(range_m=RANGE_M)

    def first_time(res, n):
        return next((r["t_s"] for r in res.timeline if r["cameras_calibrated"] >= n), math.inf)

    one = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 60.0}),
                      RunOptions(approach="cluster", radio=radio, sample_s=5.0))
    two = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 60.0, "wand.count": 2}),
                      RunOptions(approach="cluster", radio=radio, sample_s=5.0))
    n = one.summary["cameras_calibrated"]
    assert n >= 3
    # in the same 60 s, twice the frames: more cameras calibrated, the one-wand count reached no later
    assert two.summary["cameras_calibrated"] > n
    assert first_time(two, n) <= first_time(one, n)
    assert first_time(two, n + 1) < first_time(one, n + 1) == math.inf
    assert two.summary["translation_rmse_m"] < 0.05


def test_cli_runs_cluster_faithful_and_writes_the_figures(tmp_path):
    from camnet.cli import app

    res = CliRunner().invoke(app, ["sim", "run", "--scenario", "tiny8", "--approach", "cluster-faithful",
                                   "--steps", "200", "--range-m", "6", "--out", str(tmp_path), "--no-progress"])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["summary"]["approach"] == "cluster-faithful"
    assert m["summary"]["bits_received_protocol"] > 0
    for f in ("fig8b_bits_received_split.png", "fig10_clusters.png", "fig7_cameras_calibrated.png"):
        assert (tmp_path / f).stat().st_size > 1000
    bad = CliRunner().invoke(app, ["sim", "run", "--scenario", "cube50x2", "--approach", "p2p", "--steps", "5",
                                   "--out", str(tmp_path / "bad"), "--no-progress"])
    assert bad.exit_code != 0 and "does not tell wands apart" in str(bad.exception or bad.output)
