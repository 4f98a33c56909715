"""The link between two real daemons made faulty (docs/daemon.md, "Faults"): each daemon is a Zenoh router on its
own free loopback port (multicast scouting off) and the two are not linked; a relay with a client session on each
router is their only link. It carries every put of one node's keys to the other side with payload and attachment
(camnet's dedupe tag) unchanged, and each node's liveliness token, as a router would. The relay delays samples
(seeded, uniform up to a bound, so they arrive out of order) and delivers some twice; or it cuts the link (stops
forwarding and withdraws the tokens: a partition) and restores it (the healing).

Against ring6's ground truth (cameras 0 and 1): with the delays and duplicates the pair calibrates as on a clean
link; every duplicate is dropped and counted; a partition shorter than `clock.neighbour_grace_s` leaves both poses
where they were and the pair set grows again once it heals."""

from __future__ import annotations

import heapq
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from camnet.cli_daemon import free_ports
from camnet.cli_daemon import wait_until as _until
from camnet.daemon import Daemon, daemon_config_from_dict
from camnet.status import query_status
from camnet.transport.zenoh_transport import KeySpace, open_session, zenoh_config

CAMERA = "mock://wand?scenario=ring6&camera={cam}&seed=0&width=320&height=240"


def _client(ep):
    try:
        return open_session(zenoh_config(mode="client", connect=[ep]))
    except Exception:
        return None


class Relay:
    """The only link between router A (node 0) and router B (node 1). `delay_s`: each sample waits uniform(0,
    delay_s); `duplicate`: the share delivered twice; `cut()` / `heal()`: the partition."""

    def __init__(self, net: str, ep_a: str, ep_b: str, *, delay_s: float = 0.0, duplicate: float = 0.0,
                 seed: int = 0) -> None:
        self.keys = KeySpace(net)
        self.delay_s, self.duplicate = delay_s, duplicate
        self.rng = np.random.default_rng(seed)
        self.lock = threading.Condition()
        self.queue: list = []
        self.n = 0
        self.forwarded = 0  # samples carried (each once)
        self.late = 0  # samples put after one that was heard later
        self.up = True
        self.a = _until(lambda: _client(ep_a), 20.0, "router A")
        self.b = _until(lambda: _client(ep_b), 20.0, "router B")
        r = self.keys.root
        # what node 1 puts (its broadcasts, its unicasts to 0) goes to A; what node 0 puts goes to B
        self.subs = [self.b.declare_subscriber(f"{r}/1/**", lambda s: self._heard(s, self.a)),
                     self.b.declare_subscriber(f"{r}/0/*/u/1", lambda s: self._heard(s, self.a)),
                     self.a.declare_subscriber(f"{r}/0/**", lambda s: self._heard(s, self.b)),
                     self.a.declare_subscriber(f"{r}/1/*/u/0", lambda s: self._heard(s, self.b))]
        self.tokens = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        self.heal()

    def _heard(self, sample, to) -> None:
        key = str(sample.key_expr)
        r = self.keys.root
        # the relay's own puts, heard back on the side it put them: not carried again
        if to is self.b and key.startswith(f"{r}/0/") and "/u/1" in key:
            return
        if to is self.a and key.startswith(f"{r}/1/") and "/u/0" in key:
            return
        att = sample.attachment
        item = (key, sample.payload.to_bytes(), None if att is None else att.to_bytes(), to)
        with self.lock:
            if not self.up:
                return
            self.n += 1
            copies = 2 if self.rng.random() < self.duplicate else 1
            for _ in range(copies):
                due = time.monotonic() + (self.rng.uniform(0.0, self.delay_s) if self.delay_s else 0.0)
                heapq.heappush(self.queue, (due, self.n, item))
            self.forwarded += 1
            self.lock.notify()

    def _run(self) -> None:
        last_n = 0
        while not self.stop.is_set():
            with self.lock:
                while not self.queue or self.queue[0][0] > time.monotonic():
                    wait = 0.05 if not self.queue else max(0.0, self.queue[0][0] - time.monotonic())
                    self.lock.wait(min(wait, 0.05))
                    if self.stop.is_set():
                        return
                _, n, (key, payload, att, to) = heapq.heappop(self.queue)
                if n < last_n:
                    self.late += 1
                last_n = max(last_n, n)
                up = self.up
            if up:
                to.put(key, payload, attachment=att)

    def cut(self) -> None:
        with self.lock:
            self.up = False
            self.queue.clear()
        for t in self.tokens:
            t.undeclare()
        self.tokens = []

    def heal(self) -> None:
        self.tokens = [self.a.liveliness().declare_token(self.keys.alive(1)),
                       self.b.liveliness().declare_token(self.keys.alive(0))]
        with self.lock:
            self.up = True

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5.0)
        for s in (self.a, self.b):
            s.close()


class Pair:
    """Nodes 0 and 1 of ring6, in-process, each on its own router, neighbours of each other, and the relay."""

    def __init__(self, tmp: Path, net: str, grace_s: float = 10.0, **relay_kw) -> None:
        pa, pb = free_ports(2)
        self.ep = {0: f"tcp/127.0.0.1:{pa}", 1: f"tcp/127.0.0.1:{pb}"}
        self.net = net
        epoch = time.time() - 1.0
        self.daemons, self.threads, self.operators = {}, {}, {}
        for i in (0, 1):
            cfg = daemon_config_from_dict({
                "node": {"id": i, "camera": CAMERA.format(cam=i), "network": net, "neighbours": [1 - i],
                         "state_dir": str(tmp / f"s{i}"), "log_observations": False},
                "clock": {"epoch_unix_s": epoch, "status_interval_s": 0.2, "neighbour_grace_s": grace_s},
                "zenoh": {"listen": [self.ep[i]]},
                # the first fit at 25 frames (default 40) and estimates at most every second (default 4 s): short
                # runs, each change seen sooner
                "calibration": {"wand_length_m": 0.6, "pairs": {"min_frames": 25},
                                "broadcast": {"min_interval_s": 1.0}}})
            self.daemons[i] = Daemon(cfg)
            self.threads[i] = threading.Thread(target=self.daemons[i].run, kwargs={"install_signals": False},
                                               daemon=True)
            self.threads[i].start()
        for i in (0, 1):
            self.operators[i] = _until(lambda i=i: _client(self.ep[i]), 20.0, f"router {i}")
        self.relay = Relay(net, self.ep[0], self.ep[1], **relay_kw)
        self.last: dict = {}

    def status(self, i: int) -> dict | None:
        s = query_status(self.operators[i], self.net, 1.0)["nodes"].get(i)
        self.last[i] = s
        return s

    def detail(self) -> str:
        return "; ".join(f"{i}: calibrated={s and s['calibrated']} pairs={s and s['pairs']} "
                         f"last_error={s and s['last_error']}" for i, s in self.last.items())

    def close(self) -> None:
        for d in self.daemons.values():
            d.stop_event.set()
        for t in self.threads.values():
            t.join(timeout=15.0)
        for o in self.operators.values():
            o.close()
        self.relay.close()


def _truth_0_1() -> np.ndarray:
    from camnet.world.scenarios import build_scenario

    T = build_scenario("ring6", 0).T_world_cam
    return np.linalg.inv(T["0"]) @ T["1"]


def _pose(s: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = s["pose"]["R_world_camera"]
    T[:3, 3] = s["pose"]["t_world_camera"]
    return T


def _calibrated_pair(p: Pair):
    s0, s1 = p.status(0), p.status(1)
    ok = s0 and s1 and s0["calibrated"] and s1["calibrated"] and s1["reference"] == 0 \
        and (s0["pairs"].get("1") or {}).get("calibrated")
    return ok and (s0, s1)


@pytest.mark.slow
def test_delayed_reordered_and_duplicated_messages_calibrate_the_pair_and_duplicates_are_dropped(tmp_path):
    p = Pair(tmp_path, "linkdelay", delay_s=0.6, duplicate=0.3, seed=5)
    try:
        s0, s1 = _until(lambda: _calibrated_pair(p), 60.0, "the pair calibrated over the faulty link", p.detail)
        assert p.relay.late > 0, "the relay reordered nothing"
        T = np.linalg.inv(_pose(s0)) @ _pose(s1)  # camera 1 in camera 0's frame, as the daemons hold it
        truth = _truth_0_1()
        err_m = float(np.linalg.norm(T[:3, 3] - truth[:3, 3]))
        cos = (np.trace(T[:3, :3].T @ truth[:3, :3]) - 1.0) / 2.0
        err_deg = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        print(f"relayed {p.relay.forwarded}, {p.relay.late} out of order; camera 1 in camera 0's frame: "
              f"{err_m * 1e3:.1f} mm, {err_deg:.2f} deg from the truth")
        # the first two-view fit (25 frames, delays up to 0.6 s within the 1 s match window): a broken pairing
        # (mismatched captures) gives decimetres
        assert err_m <= 0.05 * 0.6 and err_deg <= 2.0, (err_m, err_deg)
        dups = {i: p.status(i)["traffic"]["duplicates_dropped"] for i in (0, 1)}
        assert sum(dups.values()) > 0, dups
    finally:
        p.close()


@pytest.mark.slow
def test_a_partition_shorter_than_the_grace_keeps_the_poses_and_the_pair_grows_again_after_it_heals(tmp_path):
    p = Pair(tmp_path, "linkcut")
    try:
        s0, s1 = _until(lambda: _calibrated_pair(p), 60.0, "the pair calibrated", p.detail)
        frames = s0["pairs"]["1"]["correspondences"]
        p.relay.cut()
        _until(lambda: (s := p.status(0)) and 1 not in s["present"], 15.0, "node 1 gone from node 0's view")
        time.sleep(2.0)
        c0, c1 = p.status(0), p.status(1)
        for before, during in ((s0, c0), (s1, c1)):  # each half keeps its pose and reference
            assert during["calibrated"] and during["reference"] == before["reference"] == 0
            assert np.allclose(_pose(during), _pose(before), atol=0.02), (_pose(before), _pose(during))
        p.relay.heal()
        s = _until(lambda: (x := p.status(0)) and 1 in x["present"]
                   and (x["pairs"].get("1") or {}).get("correspondences", 0) > frames and x, 30.0,
                   "the pair set growing after the healing", p.detail)
        a0, a1 = s, p.status(1)
        assert a1["calibrated"] and a1["reference"] == 0
        assert np.allclose(_pose(a1), _pose(c1), atol=0.05)  # no jump at the healing
        assert a0["brain_errors"] == {} and a1["brain_errors"] == {}
    finally:
        p.close()


@pytest.mark.slow
def test_after_a_partition_longer_than_the_grace_the_pair_comes_back_in_its_frame_without_a_jump(tmp_path):
    """Past `clock.neighbour_grace_s` (1 s here) each side takes the other's departure (NeighbourDown): the p2p
    node drops the edge's pose and, alone, holds no network pose (camnet/node/pose.py). What must hold after the
    healing: the pair set gathered before is kept (the estimate resumes from it, not from zero), and both nodes are
    back in camera 0's frame with camera 1 where it was (a new estimate from more frames, not another frame), and
    soon: each node sends its pose to a neighbour that comes back (P2PNode._neighbour_up)."""
    p = Pair(tmp_path, "linklong", grace_s=1.0)
    try:
        s0, s1 = _until(lambda: _calibrated_pair(p), 60.0, "the pair calibrated", p.detail)
        frames = s0["pairs"]["1"]["correspondences"]
        p.relay.cut()
        _until(lambda: (s := p.status(1)) and 0 not in s["present"] and s, 15.0, "node 0 gone from node 1's view")
        time.sleep(1.0 + 1.5)  # the partition outlasts the grace: each side has taken the other's departure
        gone = p.status(1)
        p.relay.heal()
        back = _until(lambda: (x := p.status(0)) and "1" in x["pairs"] and x, 15.0, "node 1 back in node 0's pairs",
                      lambda: f"{p.last[0]['present']} {p.last[0]['neighbours']} {p.last[0]['pairs']}")
        assert back["pairs"]["1"]["correspondences"] >= frames  # kept through the partition
        t_back = time.monotonic()
        _, a1 = _until(lambda: _calibrated_pair(p), 30.0, "the pair calibrated again", p.detail)
        # a neighbour that comes back is sent the pose at once (the rate limit allows it), not at the next heartbeat
        # (broadcast.heartbeat_s, 15 s)
        late_s = time.monotonic() - t_back
        assert late_s < 7.5, f"node 1 back in camera 0's frame {late_s:.1f} s after node 0 saw it again"

        moved_m = float(np.linalg.norm(_pose(a1)[:3, 3] - _pose(s1)[:3, 3]))
        print(f"during the partition node 1 calibrated={gone['calibrated']}; camera 1 moved {moved_m * 1e3:.1f} mm "
              "across the partition and the healing")
        assert moved_m < 0.02 and a1["reference"] == 0
    finally:
        p.close()
