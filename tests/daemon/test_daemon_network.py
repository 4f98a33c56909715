"""Six `camnet daemon` processes on real Zenoh over loopback (each a router on a free port, multicast scouting
off), mock cameras of one world (configs/scenarios/ring6.toml): all calibrate; the result, read two factor epochs
after the wand session ends, is compared with the central solve on the very observations the daemons detected;
`camnet calibrate status --json` from another process lists every node; a daemon killed mid-run (SIGKILL) and
restarted resumes from its state; a node with a radio-power budget below what p2p needs stays within it, still
calibrates, and its status says so. The factor solve's messages travel over Zenoh in rounds of the daemons' shared
clock and it takes the poses over. Every process is killed by process group in the finalizer."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from camnet.cli_daemon import LocalNetwork, wait_for_session, wait_until
from camnet.node.config import FactorsConfig
from camnet.status import network_calibrated, query_status

BUDGET_NODE = 5
KILLED_NODE = 3
# node 5's budget: 1.0 J/h with a 10 s bucket, 278 µJ/s. Its receptions (five neighbours' sighting digests and
# estimates, 3-4 kbit/s at 50 nJ/bit) take 150-200 µJ/s of it, and a measurement broadcast costs 8·(17 + 30) bits at
# 60 nJ/bit (E_elec + eps_amp·(10 m)²) = 22.6 µJ, so 3-5 measurements/s are left against the ~6/s the wand gives
# it: the budget binds (the test checks it did: throttled > 0), and the pairs with node 5, which the others
# estimate from its measurements, reach their first fit's 40 frames in ~12 s. (At 0.6-0.8 J/h that takes 12 s to
# over 120 s, the wand session's length: the receptions leave too little.)
BUDGET = {"energy_j_per_hour": 1.0, "burst_s": 10.0}


# a six-camera room, each camera seeing every other: the neighbourhood adjustment every 5 s (the run is short), and
# the factor solve's Chebyshev interval at the room's spectrum, whose slowest mode is far above cube50's 0.0014 (the
# default's bound): 0.05 converges in two epochs after the data stops, 0.003 in four, overshooting on the way
ROOM_PARAMS = {"pairs.capacity": 600, "frames.adjust_interval_s": 5.0, "factors.lambda_min": 0.05}
WAND_END_S = 120.0  # the wand session ends at this time of the shared clock (every daemon's mock camera stops)

_P2P_RX_BITS_PER_S: dict[int, float] = {}  # from the p2p run, for the cluster run's comparison


def _rx_rates(snap: dict) -> dict[int, float]:
    return {n: s["traffic"]["bits_received"] / s["uptime_s"] for n, s in snap["nodes"].items()}


_wait = functools.partial(wait_until, poll_s=1.0)  # a status query over Zenoh costs the daemons


def _calibration_state(snap: dict | None) -> str:
    """Per node: calibrated, reference, and the neighbours it has no edge with yet (for a timeout's message)."""
    if not snap:
        return "no status"
    return "; ".join(f"{k}: calibrated={s['calibrated']} reference={s['reference']} lacking={s.get('pairs_lacking')}"
                     f" measurements={s['measurements']}" for k, s in sorted(snap["nodes"].items()))


def _snapshot_after(n: LocalNetwork, ready, what: str, timeout_s: float, settle_s: float) -> dict:
    """Start the network, wait until ready(status), let it run settle_s more, and return the status then; every
    daemon is stopped (and must exit 0) whatever happens."""
    n.prepare()
    n.start_all()
    try:
        session = wait_for_session(n, 30.0)
        try:
            _wait(lambda: ready(query_status(session, n.network, 2.0)), timeout_s, what)
            time.sleep(settle_s)
            snap = query_status(session, n.network, 2.0)
        finally:
            session.close()
    finally:
        codes = n.stop_all(timeout_s=15.0)
    assert codes == {i: 0 for i in n.ids}, codes
    return snap


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    n = LocalNetwork(tmp_path_factory.mktemp("daemons"), "ring6", 0, network=f"t{os.getpid()}",
                     budgets={BUDGET_NODE: BUDGET},
                     node_params=ROOM_PARAMS, extra_url=f"&end_s={WAND_END_S}")
    n.prepare()
    n.start_all()
    try:
        yield n
    finally:
        n.stop_all(timeout_s=10.0)
        for p in n.procs.values():
            assert p.poll() is not None


def test_six_daemons_calibrate_resume_and_report(net: LocalNetwork):
    session = wait_for_session(net, 30.0)
    t0 = time.monotonic()
    first_in_ref0: dict[int, float] = {}  # node -> seconds until it first held a pose in camera 0's frame

    seen: dict = {}

    def poll():
        s = seen["last"] = query_status(session, net.network, 2.0)
        for k, st in s["nodes"].items():
            if st["calibrated"] and st["reference"] == 0:
                first_in_ref0.setdefault(k, time.monotonic() - t0)
        return network_calibrated(s, 6) and s

    try:
        snap = _wait(poll, 120.0, "all six daemons to calibrate in one frame",
                     detail=lambda: _calibration_state(seen.get("last")))
        # every camera sees the wand from the start: the lowest id founds the frame before any frame settles
        assert all(st["reference"] == 0 for st in snap["nodes"].values()), _calibration_state(snap)
        t_all_s = time.monotonic() - t0
        print(f"all 6 calibrated {t_all_s:.1f} s after the operator connected; first in camera 0's frame: "
              + ", ".join(f"{k}: {v:.1f} s" for k, v in sorted(first_in_ref0.items())))

        # -- kill one daemon mid-run, restart it: it resumes from its state --------------------------
        time.sleep(net_save_margin_s := 3.0)  # > clock.save_interval_s: its calibrated state is on disk
        saved = json.loads((net.state_dir(KILLED_NODE) / "state.json").read_text())
        saved_node = saved["brains"]["calib"]["state"]
        assert saved_node["edges"]["order"], "the killed node had calibrated edges when its state was saved"
        net.kill(KILLED_NODE)
        _wait(lambda: KILLED_NODE not in query_status(session, net.network, 1.0)["nodes"], 15.0,
              "the killed node to disappear")
        net.start(KILLED_NODE)
        back = _wait(lambda: query_status(session, net.network, 2.0)["nodes"].get(KILLED_NODE), 45.0,
                     "the restarted node to answer", poll_s=0.5)
        assert back["restored"] and back["starts"] == 2
        assert back["measurements"] >= saved["detections"] > 0
        assert back["calibrated"], "a restarted node resumes with its estimate, it does not start from zero"
        assert back["counters"]["received"] >= saved_node["counters"]["received"]
        del net_save_margin_s

        # -- the operator's view from another process --------------------------------------------------
        r = subprocess.run([sys.executable, "-m", "camnet", "calibrate", "status", "--network", net.network,
                            "--connect", net.endpoint(1), "--json", "--timeout", "3"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        cli = json.loads(r.stdout)
        assert sorted(int(k) for k in cli["nodes"]) == net.ids
        for k, s in cli["nodes"].items():
            for key in ("role", "calibrated", "reference", "pose", "pose_age_s", "neighbours", "measurements",
                        "pairs", "traffic", "budget", "last_error", "coverage"):
                assert key in s, (k, key)

        # -- keep waving a little, then the final state ------------------------------------------------
        snap = _wait(lambda: (s := query_status(session, net.network, 2.0)) and network_calibrated(s, 6) and s,
                     60.0, "the network to be calibrated again after the restart")
        _P2P_RX_BITS_PER_S.update(_rx_rates(snap))  # while the wand moves, as in the cluster run
        # the operator stops waving; the factor solve moves a pose at an epoch's end by what the factors made at
        # its start know, so the result is read two epochs after the data stops
        time.sleep(max(0.0, net.epoch_unix_s + WAND_END_S - time.time()))
        time.sleep(2 * FactorsConfig().epoch_s)
        snap = query_status(session, net.network, 2.0)
        assert network_calibrated(snap, 6)
        for k, s in snap["nodes"].items():  # every calibrated pose has an age, within the daemon's uptime
            assert s["pose_age_s"] is not None and 0.0 <= s["pose_age_s"] <= s["uptime_s"] + 1e-6, (k, s["pose_age_s"])
    finally:
        session.close()

    from camnet.export import calibration_from_status, write_export

    cal, intr = calibration_from_status(snap, net.wand_length_m)
    assert sorted(cal.cameras) == [str(i) for i in net.ids] and not cal.uncalibrated
    out = net.out_dir / "export"
    write_export(cal, intr, "json", out / "calibration.json")
    write_export(cal, intr, "opencv", out / "calibration.yaml")
    write_export(cal, intr, "colmap", out / "colmap")

    # -- budget: below what p2p needs, within it, still calibrated, and the status says so -------------
    b = snap["nodes"][BUDGET_NODE]["budget"]
    print(f"budget node: spent {b['spent_j'] * 1e3:.2f} mJ of {b['allowed_j'] * 1e3:.2f} mJ allowed, "
          f"{b['throttled_measurements']} measurements held back, receivers off {b['receivers_off_s']:.1f} s")
    assert b["enabled"] and b["within"] and b["limiting"] and b["throttled_measurements"] > 0
    assert b["spent_j"] <= b["allowed_j"]
    assert snap["nodes"][BUDGET_NODE]["calibrated"]
    others = [s["measurements"] for n, s in snap["nodes"].items() if n != BUDGET_NODE]
    sent = {n: s["traffic"]["by_kind_bits_sent"].get("measurement", 0) for n, s in snap["nodes"].items()}
    print(f"measurement bits sent per node: {sent}")
    assert sent[BUDGET_NODE] < min(v for n, v in sent.items() if n not in (BUDGET_NODE, KILLED_NODE))
    del others

    # -- clean shutdown: SIGTERM, exit 0, state saved ------------------------------------------------
    codes = net.stop_all(timeout_s=15.0)
    assert codes == {i: 0 for i in net.ids}, codes
    for i in net.ids:
        st = json.loads((net.state_dir(i) / "state.json").read_text())
        assert st["format"] == "camnet.daemon_state/3"

    # -- accuracy against the central solve on the same observations ------------------------------------
    from camnet.calib.score import score
    from camnet.calib.solve import solve

    obs, intr_logged = net.logged_observations()
    central = solve(obs, intr_logged, net.wand_length_m)
    truth = net.truth()
    # the same pure node in the simulator's body on the same detections: what the daemon body must reproduce
    from camnet.sim.network import Dataset, RunOptions, run_network
    from camnet.transport.memory import RadioConfig

    replay = run_network(Dataset("daemon-logs", obs, intr_logged, truth, net.wand_length_m),
                         RunOptions(approach="p2p", radio=RadioConfig(range_m=100.0),
                                    settle_s=2 * FactorsConfig().epoch_s,
                                    node=ROOM_PARAMS))

    # the budget node published only part of what it detected (and its log has all): compare the others
    def rmse(c):
        per = score(truth, c)["per_camera"]
        keep = [v for k, v in per.items() if k != str(BUDGET_NODE)]
        return (float(np.sqrt(np.mean([v["translation_error_m"] ** 2 for v in keep]))),
                float(np.sqrt(np.mean([v["rotation_error_deg"] ** 2 for v in keep]))))

    s_d, s_c, s_r = rmse(cal), rmse(central.calibration), rmse(replay.calibration)
    ratio_t, ratio_r = s_d[0] / s_c[0], s_d[1] / s_c[1]
    figures = {"daemons": s_d, "central": s_c, "sim_replay_p2p": s_r, "ratio_translation": ratio_t,
               "ratio_rotation": ratio_r, "observations": len(obs), "t_all_calibrated_s": t_all_s,
               "budget_node_error": score(truth, cal)["per_camera"][str(BUDGET_NODE)]}
    Path(net.out_dir / "figures.json").write_text(json.dumps(figures, default=str))
    print(f"cameras 0-4 (m, deg RMSE): daemons {s_d}, central solve on the same {len(obs)} observations {s_c} "
          f"(ratios {ratio_t:.2f}, {ratio_r:.2f}), p2p in the simulator on the same observations {s_r}")
    # near the central solve on the same observations: the full-range target is 2x (docs/results.md measures it in
    # the simulator); read two epochs after the wand, the daemons over Zenoh land at 0.76x to 2.18x of it from run to
    # run (message timing), hence 2.5x here. Also on the ground truth: 5 % of the wand length in position, 1° in
    # rotation (a broken chain — mismatched capture times, wrong intrinsics, lost messages — gives decimetres or no
    # calibration).
    assert ratio_t <= 2.5 and ratio_r <= 2.5, figures
    assert s_d[0] <= 0.05 * net.wand_length_m and s_d[1] <= 1.0, s_d
    per = score(truth, cal)["per_camera"]
    assert all(v["translation_error_m"] <= 0.05 * net.wand_length_m and v["rotation_error_deg"] <= 1.0
               for v in per.values()), per

    # -- the factor solve ran between the daemons: its messages travelled as Zenoh unicasts in rounds of the
    # shared clock and it took the poses over ----------------------------------------------------------------
    assert all(s["solver"] == "factors" for s in snap["nodes"].values())
    counters = {k: s["counters"] for k, s in snap["nodes"].items()}
    took = [k for k, c in counters.items() if c.get("factor_takeovers", 0)]
    factor_bits = {k: s["traffic"]["by_kind_bits_sent"].get("factor", 0) for k, s in snap["nodes"].items()}
    print(f"factor bits sent per node: {factor_bits}; factor takeovers: {took}")
    assert len(took) >= 3 and sum(v > 0 for v in factor_bits.values()) >= 3, counters
    assert sum(c.get("factors_made", 0) for c in counters.values()) > 0
    # a message cites the pose it is linearised at; one the receiver does not remember is rare, not the rule
    unknown = sum(c.get("factor_unknown_pose", 0) for c in counters.values())
    assert unknown <= 0.1 * sum(c.get("received", 0) for c in counters.values()), counters


def test_cluster_mode_receives_fewer_bytes_per_node(tmp_path):
    """The same six daemons with the cluster strategy: members keep their receivers off (one subscription, their
    head's protocol channel), so each node is delivered fewer bytes than in the p2p run, as the transport counts."""
    if not _P2P_RX_BITS_PER_S:
        pytest.fail("run together with test_six_daemons_calibrate_resume_and_report (it measures the p2p rates)")
    n = LocalNetwork(tmp_path, "ring6", 0, network=f"c{os.getpid()}", approach="cluster")
    snap = _snapshot_after(n, lambda s: len(s["nodes"]) == 6, "six cluster daemons", 30.0, 20.0)
    roles = {k: s["role"] for k, s in snap["nodes"].items()}
    subs = {k: len(s["subscriptions"]) for k, s in snap["nodes"].items()}
    cl = _rx_rates(snap)
    p2p = {k: v for k, v in _P2P_RX_BITS_PER_S.items() if k not in (BUDGET_NODE, KILLED_NODE)}
    print(f"roles {roles}, subscriptions {subs}")
    print("received bits/s per node: cluster " + ", ".join(f"{k}: {v:.0f}" for k, v in cl.items())
          + "; p2p " + ", ".join(f"{k}: {v:.0f}" for k, v in _P2P_RX_BITS_PER_S.items()))
    members = [k for k, r in roles.items() if r == "cluster member"]
    assert members, roles
    assert all(subs[k] <= 1 for k in members)  # receivers off: no data subscription
    mean_cl = float(np.mean(list(cl.values())))
    mean_p2p = float(np.mean(list(p2p.values())))
    print(f"mean received per node: cluster {mean_cl:.0f} bit/s, p2p {mean_p2p:.0f} bit/s "
          f"(ratio {mean_cl / mean_p2p:.2f})")
    assert mean_cl < mean_p2p
