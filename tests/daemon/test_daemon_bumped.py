"""A camera bumped mid-run in the daemon network (docs/p2p.md, "A moved camera"): six `camnet daemon` processes on
real Zenoh over loopback (routers on free ports, multicast scouting off; configs/scenarios/ring6.toml), camera
`BUMPED`'s mock turned by 2° about its own y axis (a pan) at `BUMP_AT_S` of the shared clock
(`mock://wand?bump_at_s=...&bump_deg=2`). Watched through the status replies, as an operator does: the bumped
node says it moved within `DETECT_S`, holds a pose again and comes back within `TOL_M` / `TOL_DEG` of its moved
pose (the scenario's ground truth through camnet/world/bump.py) within `RECALIBRATE_S`, and every other camera
ends within `K_SIGMA` of its reported σ of its pose before the bump, with no move detected by any of them.
Every process is stopped by process group in the finalizer."""

from __future__ import annotations

import functools
import math
import os
import time

import numpy as np
import pytest

from camnet.cli_daemon import LocalNetwork, wait_for_session, wait_until
from camnet.geometry import se3, so3
from camnet.status import network_calibrated, query_status
from camnet.world.bump import Bump
from camnet.world.scenarios import build_scenario

pytestmark = pytest.mark.slow

# test_daemon_network.py's room parameters, with 20 s factor epochs: the run covers the two epochs after the bumped
# camera is back (the first one it takes part in moves the others most, docs/p2p.md "A moved camera")
ROOM_PARAMS = {"pairs.capacity": 600, "frames.adjust_interval_s": 5.0, "factors.lambda_min": 0.05,
               "factors.epoch_s": 20.0}
BUMPED = 3
BUMP_AT_S = 30.0  # shared clock (s since the network's epoch)
END_S = 82.0  # the run is stopped here (shared clock): after the epochs ending at 60 and 80 s
DETECT_S = 10.0  # the bump is said in status within this (s)
RECALIBRATE_S = 30.0  # ... and the moved pose recovered within this
TOL_M, TOL_DEG = 0.02, 0.2  # the moved pose's tolerance (the daemons' 320x240 images: 1 px is 0.35°)
K_SIGMA = 3.0  # the others' position and rotation changes within this many of their σ

_wait = functools.partial(wait_until, poll_s=1.0)


def _pose(st: dict) -> tuple[np.ndarray, float, float] | None:
    p = st.get("pose")
    if not st.get("calibrated") or p is None or p["reference"] != 0:
        return None
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(p["R_world_camera"]), np.asarray(p["t_world_camera"])
    return T, p["sigma_position_m"], p["sigma_rotation_deg"]


def _errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Centre distance (m) and rotation angle (deg) between two poses."""
    return (float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])),
            math.degrees(float(np.linalg.norm(so3.log(T_a[:3, :3] @ T_b[:3, :3].T)))))


def test_bumped_camera_detected_recalibrated_others_kept(tmp_path):
    sc = build_scenario("ring6", 0)
    bump = Bump(sc.camera_ids[BUMPED], BUMP_AT_S, 2.0, "y")
    T_ref = sc.T_world_cam[sc.camera_ids[0]]
    T_moved = se3.inverse(T_ref) @ bump.moved(sc.T_world_cam[bump.camera])  # in camera 0's frame
    net = LocalNetwork(tmp_path, "ring6", 0, network=f"b{os.getpid()}", node_params=ROOM_PARAMS,
                       camera_extra={BUMPED: f"&bump_at_s={BUMP_AT_S}&bump_deg=2&bump_axis=y"})
    net.prepare()
    net.start_all()
    clock = lambda: time.time() - net.epoch_unix_s  # noqa: E731 - the shared clock, as the daemons keep it
    before: dict[int, tuple[np.ndarray, float, float]] = {}
    detected = recalibrated = None
    snap: dict = {}
    trace: list[str] = []  # the bumped node's pose error at each poll after the bump
    try:
        session = wait_for_session(net, 30.0)
        try:
            snap = _wait(lambda: (s := query_status(session, net.network, 2.0)) and network_calibrated(s, 6) and s,
                         BUMP_AT_S - 2.0 - clock(), "all six daemons to calibrate before the bump")
            while clock() < END_S:
                snap = query_status(session, net.network, 2.0)
                t = clock()
                for k, st in snap["nodes"].items():
                    p = _pose(st)
                    if p is not None and t < BUMP_AT_S - 1.0:
                        before[k] = p  # the last pose each node reported before the bump
                b = snap["nodes"].get(BUMPED, {})
                mv = b.get("moved") or {}
                if detected is None and mv.get("moves", 0) >= 1:
                    detected = mv["t_s"] - BUMP_AT_S
                p = _pose(b)
                if t >= BUMP_AT_S:
                    e = None if p is None else _errors(p[0], T_moved)
                    trace.append(f"{t - BUMP_AT_S:.1f}: " + ("-" if e is None else f"{e[0] * 1e3:.1f} mm {e[1]:.3f}°")
                                 + f" moves={mv.get('moves')} source={b.get('pose_source')}")
                if detected is not None and recalibrated is None and p is not None:
                    err_m, err_deg = _errors(p[0], T_moved)
                    if err_m <= TOL_M and err_deg <= TOL_DEG:
                        recalibrated = t - BUMP_AT_S
                time.sleep(1.0)
        finally:
            session.close()
    finally:
        codes = net.stop_all(timeout_s=15.0)
    assert codes == {i: 0 for i in net.ids}, codes
    nodes = snap["nodes"]
    b = nodes[BUMPED]
    end = _pose(b)
    assert end is not None, f"the bumped node holds no pose at the end: {b.get('moved')}"
    err_m, err_deg = _errors(end[0], T_moved)
    changes = {}
    for k, (T_b, s_pos, s_rot) in sorted(before.items()):
        if k in (0, BUMPED):
            continue
        p = _pose(nodes[k])
        assert p is not None, f"camera {k} lost its pose"
        d_m, d_deg = _errors(p[0], T_b)
        changes[k] = (d_m / s_pos, d_deg / s_rot)
    print("\n".join(trace))
    print(f"bump at {BUMP_AT_S} s: detected after {detected} s, moved pose within {TOL_M * 1e3:.0f} mm / "
          f"{TOL_DEG}° after {recalibrated} s; at the end {err_m * 1e3:.1f} mm / {err_deg:.3f}° off; the others' "
          "changes in σ (position, rotation): " + ", ".join(f"{k}: {a:.2f}, {r:.2f}" for k, (a, r) in changes.items()))
    assert detected is not None and 0.0 <= detected <= DETECT_S, b.get("moved")
    assert recalibrated is not None and recalibrated <= RECALIBRATE_S, (err_m, err_deg)
    assert err_m <= TOL_M and err_deg <= TOL_DEG
    assert len(changes) == 4
    assert all(a <= K_SIGMA and r <= K_SIGMA for a, r in changes.values()), changes
    assert all((nodes[k].get("moved") or {}).get("moves", 0) == 0 for k in nodes if k != BUMPED), \
        {k: nodes[k].get("moved") for k in nodes}
    assert all(nodes[k]["counters"].get("neighbour_moved", 0) >= 1 for k in nodes if k != BUMPED)
