"""The tracking loop closed without hardware: three `camnet daemon` processes of the paper's room on real Zenoh
over loopback (routers on free ports, multicast scouting off), each a mock PTZ camera (`mock://targets`) rendered
through its own emulated VISCA head (`viscaemu://evi-d70`, the real driver on a pty) — camera → marker detector →
tracker brain (consensus over Zenoh) → the turns → VISCA → head → camera, with the head's own motion time.
Asserted against the walkers the mock cameras render and the heads' own readings: the heads reach what the turns
commanded before the image it was commanded for, every walker is tracked (within P̄ = 1 m and sure of it) for at
least half of the run, and a track that follows a walker is on it to centimetres. The EVI-D70's 48° lens on these
heads sees a band of the floor a few metres deep, and the value of a setting counts only the targets that have
tracks, so nobody looks for a walker that no camera sees: the share of the time every walker is tracked is below
the tracking issue's 95 % (docs/tracking.md, "The daemon"). Every process is killed by process group in the
finalizer."""

from __future__ import annotations

import csv
import time

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from camnet.cli_daemon import TrackingNetwork, wait_for_session
from camnet.status import query_status

RUN_S = 45.0
START_S = 10.0  # the first images: tracks are born, the turns start from the wide setting


@pytest.mark.slow
def test_three_tracking_daemons_track_every_walker_and_their_heads_reach_the_commanded_settings(tmp_path):
    net = TrackingNetwork(tmp_path, network="trk", targets=3, seed=2)
    net.prepare()
    samples = []
    try:
        net.start_all()
        session = wait_for_session(net, 60.0)
        try:
            t_end = time.monotonic() + 60.0 + RUN_S
            while time.monotonic() < t_end:
                snap = query_status(session, "trk", 2.0)
                st = {n: s["tracking"] for n, s in snap["nodes"].items() if s.get("tracking")}
                if len(st) == 3:
                    samples.append(st)
                    if min(s["cycle"] for s in st.values()) >= RUN_S:
                        break
                time.sleep(1.0)
        finally:
            session.close()
    finally:
        codes = net.stop_all()
    assert all(c == 0 for c in codes.values()), codes
    assert samples and min(s["cycle"] for s in samples[-1].values()) >= RUN_S, "the daemons did not reach the end"

    # each node's tracks at its last image against the walkers then
    walkers = net.walkers()
    tracked, errors, n = np.zeros(net.targets), [], 0
    for st in samples:
        for s in st.values():
            if s["targets_t_s"] < START_S:
                continue
            n += 1
            truth = walkers.at(s["targets_t_s"])[:, :2]
            est = np.array([[t["x_m"], t["y_m"], t["sd_m"]] for t in s["targets"].values()]).reshape(-1, 3)
            if not len(est):
                continue
            D = np.linalg.norm(truth[:, None] - est[None, :, :2], axis=2)
            r, c = linear_sum_assignment(D)
            on = (D[r, c] <= 1.0) & (est[c, 2] <= 1.0)  # within P̄ = 1 m and sure of it
            tracked[r[on]] += 1
            errors += D[r, c][on].tolist()
    assert n >= 60
    assert np.all(tracked / n >= 0.5), f"each walker tracked in {np.round(tracked / n, 2)} of the samples"
    assert np.median(errors) < 0.1

    # the heads reach what the turns commanded, before the image it was commanded for
    diffs, moved = [], 0
    for i in net.ids:
        with open(net.state_dir(i) / "track.csv") as f:
            rows = [r for r in csv.DictReader(f) if r["commanded_pan_deg"]]
        assert len(rows) >= RUN_S - START_S
        for r in rows:
            d = [abs(float(r[f"reached_{k}"]) - float(r[f"commanded_{k}"])) for k in ("pan_deg", "tilt_deg")]
            diffs.append(max(d))
            dz = abs(float(r["reached_focal_px"]) / float(r["commanded_focal_px"]) - 1.0)
            diffs[-1] = max(diffs[-1], 0.0 if dz < 0.02 else 99.0)
        moved += len({(r["commanded_pan_deg"], r["commanded_tilt_deg"]) for r in rows})
    diffs = np.array(diffs)
    # the EVI-D70 reaches whole units of 0.075°; a long slew (100°/s at most, with its acceleration) may not end
    # within the half period the turns leave it
    assert np.median(diffs) < 0.2 and np.mean(diffs < 1.0) >= 0.8, np.percentile(diffs, [50, 80, 95])
    assert moved >= 3 * 10  # the heads are steered, not parked
