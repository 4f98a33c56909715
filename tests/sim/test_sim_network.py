"""The nodes on the simulated radio (camnet.sim.network) on the small `tiny8` world: p2p calibrates every
camera with a vision path, with bounded memory, the factor solve more accurate than the pose graph at ≤ 1.5x its
bits received, under 20 % loss; the baselines run; the CLI writes its files and replays recorded data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from camnet.node.factors import MSG_BYTES
from camnet.node.pairs import EVICT_BATCH
from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import RadioConfig

RANGE_M = 6.0  # on the 8 m cube: multi-hop


@pytest.fixture(scope="module")
def ds():
    return dataset_from_scenario("tiny8", 0, {"wand.duration_s": 120.0})


def _vision_reachable(ds, radio, min_frames: int) -> set[str]:
    """Cameras linked to the lowest ID by pairs of radio neighbours (the paper's V^i ⊆ S^i) sharing
    ≥ min_frames frames with both LEDs (from the data)."""
    o = ds.obs
    ok = np.isfinite(o.uv1[:, 0]) & np.isfinite(o.uv2[:, 0])
    frames = {c: set(np.round(o.timestamp[(o.camera_id == c) & ok] * 1000).astype(int)) for c in ds.camera_ids}
    ids = ds.camera_ids
    seen, todo = {ids[0]}, [ids[0]]
    while todo:
        a = todo.pop()
        for b in ids:
            if b not in seen and int(b) in radio.neighbours(int(a)) and len(frames[a] & frames[b]) >= min_frames:
                seen.add(b)
                todo.append(b)
    return seen


SETTLE_S = 70.0  # the factor solve publishes after each epoch (every 30 s): two after the last frame


@pytest.fixture(scope="module")
def p2p(ds):
    return run_network(ds, RunOptions(approach="p2p", radio=RadioConfig(range_m=RANGE_M), settle_s=SETTLE_S))


def test_p2p_calibrates_every_camera_with_a_vision_path(ds, p2p):
    s = p2p.summary
    assert s["radio"]["radio_diameter_hops"] >= 2
    reachable = _vision_reachable(ds, p2p.radio, 60)  # pairs with clearly enough frames (the node needs 40 spread ones)
    assert len(reachable) >= 6
    assert reachable <= set(p2p.calibration.cameras)
    assert s["translation_rmse_m"] < 0.05 and s["rotation_rmse_deg"] < 0.5  # centralized: 6 mm, 0.06°
    assert 0.1 < s["mean_nees"] / 6.0 < 6.0  # covariance intersection: consistent, on the conservative side


def test_the_factor_solve_beats_the_pose_graph_within_its_bits_budget():
    """p2p's default, the factor solve, against the pose graph alone on the same 300 s of tiny8 (docs/p2p.md): more
    accurate (measured 3.36 against 4.86 mm, 0.039 against 0.054°), its bits received at most 1.5x the pose
    graph's (measured 1.43x). Shorter runs of this small world are dominated by when an edge or camera joins."""
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 300.0})
    radio = RadioConfig(range_m=RANGE_M)
    p2p = run_network(ds, RunOptions(approach="p2p", radio=radio, settle_s=SETTLE_S))
    graph = run_network(ds, RunOptions(approach="p2p", radio=radio, settle_s=SETTLE_S,
                                       node={"factors.enabled": False}))
    s, s0 = p2p.summary, graph.summary
    assert s["cameras_calibrated"] == s0["cameras_calibrated"] == 8
    assert s["translation_rmse_m"] < 0.85 * s0["translation_rmse_m"]
    assert s["rotation_rmse_deg"] < 0.85 * s0["rotation_rmse_deg"]
    assert s["bits_received"] <= 1.5 * s0["bits_received"]
    k = s["bits_sent_by_kind"]
    assert k["factor"] > 0 and k["census"] > 0
    assert sum(n.counters.get("factor_takeovers", 0) for n in p2p.nodes.values()) >= s["cameras_calibrated"] - 1


@pytest.mark.slow
def test_p2p_memory_is_bounded_and_offline_memory_grows(ds, p2p):
    cfg = p2p.nodes[0].config
    for n in p2p.nodes.values():
        owned = len(n.pairs.state.sets)
        nbr = n.windows.state.nbr
        local = n.frames.local
        # pair sets + evicted frames waiting to be folded into the edge prior + 1 s sighting windows
        # + the multi-view frames (≤ frames.capacity captures × (own + every neighbour)) and 1 s of pending ones
        peers = set(nbr) | {k for d in local.nbr for k in d} | {k for d in n.frames.state.pending.values() for k in d}
        # + the factor solve: ≤ 4 messages per neighbour, 32 poses remembered, a factor over every neighbour, view
        # counts of the kept frames and of the last 2 minutes' (10 Hz)
        m = 1 + len(peers)
        bound = (2 * (cfg.pairs.capacity + EVICT_BATCH) * owned + 2 * 10 * (1 + len(nbr))
                 + (cfg.frames.capacity + 20) * m) * 16
        bound += 4 * m * MSG_BYTES + 32 * 24 + 4 * (3 * m * (6 * m + 1) + 12 * m) + (cfg.frames.capacity + 1300) * 16
        assert p2p.per_node[p2p.ids[n.id]]["peak_memory_bytes"] <= bound
    short = run_network(ds, RunOptions(approach="p2p", radio=RadioConfig(range_m=RANGE_M), steps=600))
    full_pairs = max(len(p) for n in p2p.nodes.values() for p in n.pairs.state.sets.values())
    assert full_pairs == cfg.pairs.capacity  # the sets filled, and stopped there
    # ... and the frames they let go still count: the edge estimate carries them through its prior
    kept = [n.pairs._combine(k).n_frames for n in p2p.nodes.values() for k in n.pairs.state.priors]
    assert kept and max(kept) > cfg.pairs.capacity + 100
    assert p2p.summary["max_peak_memory_bytes"] <= 1.3 * short.summary["max_peak_memory_bytes"] + 2 * 16 * 250
    off_short = run_network(ds, RunOptions(approach="offline", radio=RadioConfig(range_m=RANGE_M), steps=600))
    off = run_network(ds, RunOptions(approach="offline", radio=RadioConfig(range_m=RANGE_M)))
    assert off.summary["max_peak_memory_bytes"] > 1.7 * off_short.summary["max_peak_memory_bytes"]
    assert off.summary["translation_rmse_m"] < 0.05


@pytest.mark.slow
def test_p2p_with_20_percent_loss_still_calibrates_every_reachable_camera(ds, p2p):
    lossy = run_network(ds, RunOptions(approach="p2p", radio=RadioConfig(range_m=RANGE_M, loss=0.2), seed=3))
    assert lossy.summary["radio"]["dropped_deliveries"] > 0
    assert _vision_reachable(ds, p2p.radio, 60) <= set(lossy.calibration.cameras)
    assert lossy.summary["translation_rmse_m"] < 0.08


def test_centralized_routes_every_measurement_to_the_base_station(ds):
    r = run_network(ds, RunOptions(approach="centralized", radio=RadioConfig(range_m=RANGE_M), steps=400))
    sink = r.nodes[0]
    both = np.isfinite(ds.obs.uv1[:, 0]) & np.isfinite(ds.obs.uv2[:, 0])
    t_last = sorted(set(ds.obs.timestamp))[399]
    n_meas = int(np.sum(both & (ds.obs.timestamp <= t_last)))
    assert len(sink.state.store) == n_meas  # no loss: everything arrived, over multi-hop routes
    hops = r.radio.hop_counts(0)
    routed_hops = sum(hops[int(c)] for c, ok, t in zip(ds.obs.camera_id, both, ds.obs.timestamp, strict=True)
                      if ok and t <= t_last)
    assert r.summary["bits_sent_by_kind"]["measurement"] == routed_hops * 20 * 8  # 20-byte routed message/hop
    assert r.summary["cameras_calibrated"] == 8 and r.summary["translation_rmse_m"] < 0.05


def test_runs_do_not_depend_on_the_number_of_worker_processes(ds):
    """The nodes spread over two worker processes give the run the simulator's own process gives: the same
    timeline, bits and estimates, bit for bit (camnet/sim/hosts.py)."""
    opts = dict(approach="p2p", radio=RadioConfig(range_m=RANGE_M, loss=0.1), steps=300, settle_s=5.0)
    a = run_network(ds, RunOptions(**opts, workers=1))
    b = run_network(ds, RunOptions(**opts, workers=2, keep_nodes=True))
    assert a.timeline == b.timeline and a.summary["bits_received"] == b.summary["bits_received"]
    assert a.per_node == b.per_node
    for i, n in a.nodes.items():
        assert n.estimates().keys() == b.nodes[i].estimates().keys()
        for k, e in n.estimates().items():
            assert np.array_equal(e.T_world_cam, b.nodes[i].estimates()[k].T_world_cam)
    cl = [run_network(ds, RunOptions(approach="cluster", radio=RadioConfig(range_m=RANGE_M), steps=200,
                                     settle_s=2.0, workers=w)).timeline for w in (1, 2)]
    assert cl[0] == cl[1]


def test_runs_are_deterministic_by_seed(ds):
    a = run_network(ds, RunOptions(approach="p2p", radio=RadioConfig(range_m=RANGE_M, loss=0.1), steps=300))
    b = run_network(ds, RunOptions(approach="p2p", radio=RadioConfig(range_m=RANGE_M, loss=0.1), steps=300))
    assert a.timeline == b.timeline and a.summary["bits_sent"] == b.summary["bits_sent"]


def test_cli_run_writes_calibration_metrics_and_figures(tmp_path):
    from camnet.cli import app

    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["sim", "run", "--scenario", "tiny8", "--approach", "p2p,centralized", "--steps",
                                   "250", "--range-m", "6", "--settle-s", "5", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "p2p" in res.output and "centralized" in res.output
    for a in ("p2p", "centralized"):
        m = json.loads((out / a / "metrics.json").read_text())
        assert m["summary"]["frames"] == 250 and m["timeline"]
        cal = json.loads((out / a / "calibration.json").read_text())
        assert cal["format"] == "camnet.calibration/1"
    for f in ("fig5_translation_rmse", "fig6_rotation_rmse", "fig7_cameras_calibrated", "fig8_bits", "fig9_memory"):
        assert (out / f"{f}.png").stat().st_size > 1000


def test_cli_replays_recorded_files_and_reports_bad_options(tmp_path):
    from camnet.cli import main

    d = tmp_path / "data"
    with pytest.raises(SystemExit) as e:
        main(["sim", "scenario", "tiny8", "--out", str(d), "--duration-s", "25"])
    assert e.value.code in (0, None)
    out = tmp_path / "replay"
    args = ["sim", "run", "--approach", "offline", "--observations", str(d / "observations.csv"), "--intrinsics",
            str(d / "intrinsics.json"), "--ground-truth", str(d / "ground_truth.json"), "--wand-length", "0.8",
            "--settle-s", "5", "--out", str(out), "--no-progress"]
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code in (0, None)
    assert json.loads((out / "metrics.json").read_text())["summary"]["cameras"] == 8

    runner = CliRunner()
    from camnet.cli import app

    bad = runner.invoke(app, ["sim", "run", "--approach", "p3p", "--out", str(out)])
    assert bad.exit_code != 0 and "unknown approach" in str(bad.exception or bad.output)
    half = runner.invoke(app, ["sim", "run", "--observations", str(d / "observations.csv"), "--out", str(out)])
    assert half.exit_code != 0 and "--ground-truth" in str(half.exception or half.output)


def test_cli_sets_node_parameters_and_refuses_bad_ones(tmp_path):
    """--node-param KEY=VALUE reaches every node (and metrics.json); a typo, a wrong type or a bad value is refused
    before anything runs, naming the key."""
    from camnet.cli import app

    out = tmp_path / "np"
    runner = CliRunner()
    args = ["sim", "run", "--scenario", "tiny8", "--approach", "p2p", "--steps", "120", "--settle-s", "2",
            "--out", str(out), "--no-progress"]
    res = runner.invoke(app, [*args, "--node-param", "factors.enabled=false", "--node-param",
                              "broadcast.min_interval_s=3"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["node_params"] == {"factors.enabled": False, "broadcast.min_interval_s": 3}
    assert summary["node_config"]["broadcast"]["min_interval_s"] == 3.0
    for bad, says in (("factors.enabled", "KEY=VALUE"), ("factors.enabeld=true", "unknown node parameter"),
                      ("factors.enabled=yes", "must be bool"), ("pairs.capacity=2.5", "must be int"),
                      ("factors.cheb_iterations=1", "cheb_iterations must be in 2..128"),
                      ("approach=cluster", "set by --approach"), ("baseline.sink=x", "baseline.sink must be int")):
        r = runner.invoke(app, [*args, "--node-param", bad])
        assert r.exit_code != 0 and says in str(r.exception or r.output), (bad, r.output)
