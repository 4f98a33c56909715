"""The cluster-based calibration node (camnet.node.cluster) driven by events: two cameras of the tiny8 world form a
cluster, the member's tuples reach the head only, the head calibrates the edge when it loses the wand and the
member adopts it; receivers of members are off; two wands are never mixed; snapshots round-trip."""

from __future__ import annotations

import numpy as np
import pytest

from camnet import state, wire
from camnet.brain import Broadcast, MessageReceived, NeighbourUp, RadioBudget, Tick, Unicast
from camnet.errors import WireError
from camnet.geometry import se3, so3
from camnet.node import make_node, restore_node
from camnet.node.base import WandSighting
from camnet.node.cluster import ClusterNode
from camnet.node.cluster_messages import HeadAnnounce, JoinAck
from camnet.node.clustering import State
from camnet.node.config import NodeConfig
from camnet.sim.network import dataset_from_scenario
from camnet.wire import ClusterMeasurement, MemberEdgeMsg, PairFramesMsg

A, B = 1, 7  # tiny8 cameras 1 and 7 share ~300 frames with both LEDs in 60 s


@pytest.fixture(scope="module")
def ds():
    return dataset_from_scenario("tiny8", 0, {"wand.duration_s": 60.0})


def _nodes(ds, ids=(A, B), **kw):
    cfg = NodeConfig.build("cluster", wand_length_m=ds.wand_length_m, **kw)
    return {i: make_node(i, ds.intrinsics[str(i)], cfg, np.random.default_rng([5, i])) for i in ids}


class Wire:
    """Instant delivery between a few nodes, a broadcast only to receivers that want its channel (as the
    simulated radio)."""

    def __init__(self, nodes):
        self.nodes = nodes
        self.received_by = {i: [] for i in nodes}  # (src, kind)
        self.unheard = {i: 0 for i in nodes}

    def send(self, src, outs, t_s):
        queue = [(src, o) for o in outs]
        while queue:
            s, o = queue.pop(0)
            dsts = [o.dst] if isinstance(o, Unicast) else [d for d in self.nodes if d != s]
            for d in dsts:
                n = self.nodes[d]
                if isinstance(o, Broadcast) and not n.wants(s, o.channel):
                    self.unheard[d] += 1
                    continue
                self.received_by[d].append((s, o.kind))
                queue += [(d, x) for x in n.handle(MessageReceived(t_s, s, o.payload))]

    def event(self, i, ev):
        self.send(i, self.nodes[i].handle(ev), ev.t_s)


def _run_frames(ds, net, t_end_s, step_s=0.05, target_of=lambda cam: 0, obs=None):
    o = ds.obs if obs is None else obs
    rows = [r for r in range(len(o.timestamp)) if int(o.camera_id[r]) in net.nodes and o.timestamp[r] < t_end_s]
    for i in net.nodes:
        for k in net.nodes:
            if k != i:
                net.event(i, NeighbourUp(0.0, k))
    t = 0.0
    for r in sorted(rows, key=lambda r: o.timestamp[r]):
        while t + step_s <= o.timestamp[r]:
            t += step_s
            for i in net.nodes:
                net.event(i, Tick(t))
        i = int(o.camera_id[r])
        uv = np.stack([o.uv1[r], o.uv2[r]])
        net.event(i, WandSighting(float(o.timestamp[r]), float(o.timestamp[r]), uv, target_of(i)))
    return t


def _settle(net, t, seconds, step_s=0.05):
    for _ in range(int(seconds / step_s)):
        t += step_s
        for i in net.nodes:
            net.event(i, Tick(t))
    return t


def test_head_calibrates_its_member_on_leaving_and_the_member_adopts_it(ds):
    net = Wire(_nodes(ds))
    t = _run_frames(ds, net, 60.0)
    heads = [i for i, n in net.nodes.items() if n.counters.get("head_sessions")]
    assert heads, "a cluster formed and its head left it"
    t = _settle(net, t, 3.0)  # the wand is gone: the last head loses it, hands off or dissolves
    for n in net.nodes.values():
        assert n.collection.proto.state(0) is State.IDLE
    # only heads store pairs, and the measurement tuples went by unicast to the head, never broadcast
    sent_meas = [k for i in net.nodes for (_, k) in net.received_by[i] if k in ("measurement",)]
    assert sent_meas == []
    assert any(k == "cluster_measurement" for i in net.nodes for (_, k) in net.received_by[i])
    T_true = se3.inverse(ds.truth.cameras[str(A)].T_world_camera) @ ds.truth.cameras[str(B)].T_world_camera
    a, b = net.nodes[A], net.nodes[B]
    assert B in a.edges and A in b.edges
    for T_est in (a.edges.get(B).T_i_k, se3.inverse(b.edges.get(A).T_i_k)):
        assert np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) < 0.03  # m, for a 2.5 m baseline, 0.5 px noise
        assert np.degrees(np.linalg.norm(so3.log(T_est[:3, :3] @ T_true[:3, :3].T))) < 0.3
    # one owner per correspondence set: the frames in A's set and in B's set are disjoint
    sa, sb = a.pairs.state.sets, b.pairs.state.sets
    ta = set(sa[B].t_ms) if B in sa else set()
    tb = set(sb[A].t_ms) if A in sb else set()
    assert not ta & tb
    assert len(ta) + len(tb) >= 40
    if b.edges.own(A) is None:  # B (the higher id) could not estimate from its frames: they moved to A
        assert b.counters.get("pair_frames_moved", 0) == a.counters.get("pair_frames_adopted", 0)
    # what an end sends is its own estimate only (fused estimates would count the other end's frames twice)
    for n, k in ((a, B), (b, A)):
        own, peer = n.edges.own(k), n.edges.state.peer.get(k)
        if own is not None and peer is not None:
            assert n.edges.get(k).n_frames == own.n_frames + peer.n_frames


def test_a_member_hears_only_its_head_and_unicasts(ds):
    n = _nodes(ds, ids=(3,))[3]
    n.handle(NeighbourUp(0.0, 5))
    n.handle(MessageReceived(0.0, 5, wire.encode(HeadAnnounce(5, 0, epoch=0, criterion=0.9, n_members=0))))
    out = n.handle(WandSighting(0.1, 0.1, np.array([[300.0, 200.0], [340.0, 220.0]]), 0))
    proto = n.collection.proto
    assert proto.state(0) is State.JOINING
    assert any(isinstance(o, Unicast) and o.dst == 5 and o.kind == "protocol:join" for o in out)
    assert n.wants(9, "e")  # joining: receiver on
    n.handle(MessageReceived(0.12, 5, wire.encode(JoinAck(5, 0, dst_id=3, epoch=0))))
    assert proto.state(0) is State.MEMBER
    assert n.wants(5, "c")  # its head's protocol broadcasts (heartbeats, handoffs)
    assert not n.wants(5, "e")  # the head's data broadcasts: off
    assert not n.wants(9, "c")  # other clusters: off
    assert not n.wants(9, "e")
    out = n.handle(WandSighting(0.2, 0.2, np.array([[301.0, 201.0], [341.0, 221.0]]), 0))
    meas = [o for o in out if o.kind == "cluster_measurement"]
    assert len(meas) == 1 and isinstance(meas[0], Unicast) and meas[0].dst == 5
    msg = wire.decode(meas[0].payload)
    assert isinstance(msg, ClusterMeasurement) and msg.sender == 3 and msg.t_ms == 200
    assert len(meas[0].payload) == 16  # no target descriptor, no LED mask: 2 bytes less than a Measurement
    assert not any(isinstance(o, Broadcast) and o.kind == "cluster_measurement" for o in out)
    # a second wand it sees and is not a member for: the receiver is on again
    n.handle(WandSighting(0.25, 0.25, np.array([[100.0, 100.0], [140.0, 120.0]]), 1))
    assert proto.state(1) is State.CANDIDATE and n.wants(9, "e")


def test_cluster_measurement_codec():
    m = ClusterMeasurement(12, 123456, (1.5, 2.25, 639.0, -3.0))
    back = wire.decode(wire.encode(m))
    assert back.sender == 12 and back.t_ms == 123456
    assert np.allclose(back.uv_px, m.uv_px, atol=1 / 32)
    with pytest.raises(WireError, match="ClusterMeasurement body must be 14 bytes"):
        wire.decode(wire.encode(m)[:-1])
    with pytest.raises(WireError, match="outside the wire range"):
        wire.encode(ClusterMeasurement(1, 0, (5000.0, 0.0, 0.0, 0.0)))


def test_pair_frames_codec():
    m = PairFramesMsg(9, 2, (100, 200), ((1.0, 2.0, 3.0, 4.0), (5.0, 6.0, 7.0, 8.0)),
                      ((10.0, 20.0, 30.0, 40.0), (50.0, 60.0, 70.0, 80.0)))
    data = wire.encode(m)
    assert len(data) == 2 + 5 + 2 * 20
    back = wire.decode(data)
    assert back.t_ms == (100, 200) and np.allclose(back.uv_peer, m.uv_peer) and np.allclose(back.uv_sender, m.uv_sender)
    with pytest.raises(WireError, match="with 2 frames must be"):
        wire.decode(data[:-3])
    with pytest.raises(WireError, match=r"0\.\.255 frames"):
        wire.encode(PairFramesMsg(9, 2, (1,), (), ()))


def test_member_edge_codec():
    T = se3.exp(np.array([1.0, -2.0, 0.5, 0.1, 0.2, -0.3]))
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
    data = wire.encode(MemberEdgeMsg(4, 2, 9, 70000, 31, T, cov))
    assert len(data) == 2 + 10 + 27 * 4
    back = wire.decode(data)
    assert (back.sender, back.a, back.b, back.seq, back.n_frames) == (4, 2, 9, 70000 & 0xFFFF, 31)
    assert np.allclose(back.T_a_b, T, atol=1e-5) and np.allclose(back.cov, cov, rtol=1e-5)
    with pytest.raises(WireError, match="ordered a < b"):
        wire.decode(wire.encode(MemberEdgeMsg(4, 9, 2, 0, 31, T, cov)))


def test_heads_estimate_the_edges_between_their_members(ds):
    """Four tiny8 cameras: members do not hear each other, so a head's neighbourhood adjustment estimates the
    edges between its members and unicasts them to both; each end fuses the heads' parts (disjoint frames) with
    its own and the peer's. Every part is checked against the truth (χ², 99.9 %)."""
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 180.0})
    # tiny8's heads hold few frames of two members at once: the thresholds are lowered to see it in 180 s
    net = Wire(_nodes(ds, ids=(1, 5, 6, 7), **{"frames.min_frames": 15, "frames.adjust_interval_s": 20.0}))
    t = _run_frames(ds, net, 180.0)
    _settle(net, t, 6.0)
    assert sum(n.counters.get("member_edges_sent", 0) for n in net.nodes.values()) >= 1
    parts = 0
    for i, n in net.nodes.items():
        for k, by_head in n.edges.state.member.items():
            T_true = se3.inverse(ds.truth.cameras[str(i)].T_world_camera) @ ds.truth.cameras[str(k)].T_world_camera
            for h, e in by_head.items():
                assert h not in (i, k) and ("member_edge" in {kind for (s, kind) in net.received_by[i] if s == h})
                d = se3.log(e.T_i_k @ se3.inverse(T_true))
                assert d @ np.linalg.solve(e.cov, d) < 22.46, (i, k, h)  # χ²(6) 99.9 %
                parts += 1
            # the fused edge counts every part's frames once (own, the peer's, each head's) unless one disagreed
            n_parts = sum(e.n_frames for e in [n.edges.own(k), n.edges.state.peer.get(k), *by_head.values()] if e)
            assert n.edges.get(k).n_frames == n_parts or n.counters.get("edge_halves_disagree")
    assert parts >= 2  # both ends of at least one pair
    for n in net.nodes.values():  # the parts survive a restart
        m = restore_node(n.snapshot())
        assert state.equal(m.state, n.state) and m.edges.fused.keys() == n.edges.fused.keys()


def test_a_head_resects_a_member_without_an_edge_into_its_adjustment():
    """A member with no edge to its head and no pose (its pairs fail the two-view gate; its receiver is off, so it
    cannot resect itself) enters the head's adjustment from PnP on the wand the head and the started members
    triangulate: the start is already close to the truth (tiny8, head camera 7, its frames with four members)."""
    from camnet.world.scenarios import build_scenario

    sc = build_scenario("tiny8", 0, {"wand.duration_s": 60.0})
    f = sc.observations()[0].wand_frames()
    head, members = 7, (1, 4, 5, 6)
    cfg = NodeConfig.build("cluster", wand_length_m=sc.wand_length_m)
    node = make_node(head, sc.intrinsics[str(head)], cfg, np.random.default_rng(0))
    for k in members:
        node.handle(MessageReceived(0.0, k, wire.encode(wire.IntrinsicsMsg.from_camera(k, sc.intrinsics[str(k)]))))
    for t_ms, uv in sorted(f[str(head)].items()):
        seen = {k: f[str(k)][t_ms] for k in members if t_ms in f[str(k)]}
        if seen:
            node.frames.local.add(t_ms, uv, seen, node.rng)
    T_head = {k: se3.inverse(sc.T_world_cam[str(head)]) @ sc.T_world_cam[str(k)] for k in members}
    starts = {k: T_head[k] for k in members if k != 5}
    cams = node.cameras.state.cameras
    out = node.frames.resect_members(starts, set(), cams)
    assert set(out) == set(members) and node.counters.get("nbhd_resected_members") == 1
    dt, dr = se3.distance(out[5], T_head[5])
    assert dt < 0.05 and np.degrees(dr) < 0.5, (dt, np.degrees(dr))  # m, deg: 0.5 px noise, 1 m wand
    # a member whose pose the head has heard (in its reference) is left to the edges
    node.handle(MessageReceived(1.0, 5, wire.encode(wire.GlobalPoseMsg(5, head, 1, 1, 1, T_head[5], np.eye(6) * 1e-4))))
    assert node.pose.state.neighbours[5].reference == node.pose.reference == head
    exclude = {k for k, g in node.pose.state.neighbours.items() if g.reference == node.pose.reference}
    assert set(node.frames.resect_members(starts, exclude, cams)) == set(starts)


def test_short_wands_stay_out_of_the_pair_sets(ds):
    """`min_wand_px`: a wand a few pixels long fixes its depth too poorly for a two-view fit (docs/p2p.md)."""
    net = Wire(_nodes(ds, **{"pairs.min_wand_px": 1e4}))
    _run_frames(ds, net, 20.0)
    assert all(not n.pairs.state.sets for n in net.nodes.values())
    assert sum(n.counters.get("short_wand_frames", 0) for n in net.nodes.values()) > 20
    net = Wire(_nodes(ds))
    _run_frames(ds, net, 20.0)
    assert any(n.pairs.state.sets for n in net.nodes.values())


def test_frames_move_only_toward_the_lower_id(ds):
    n = _nodes(ds, ids=(3,))[3]
    for k in (5, 2):
        n.handle(MessageReceived(0.0, k, wire.encode(wire.IntrinsicsMsg.from_camera(k, ds.intrinsics[str(k)]))))
    uv = ((300.0, 200.0, 340.0, 220.0),)
    n.handle(MessageReceived(0.0, 5, wire.encode(PairFramesMsg(5, 3, (100,), uv, uv))))
    assert n.pairs.set_size(5) == 1 and n.counters["pair_frames_adopted"] == 1
    n.handle(MessageReceived(0.1, 2, wire.encode(PairFramesMsg(2, 3, (100,), uv, uv))))  # from a lower id
    assert n.pairs.set_size(2) is None and n.counters["pair_frames_refused"] == 1


def test_malformed_and_spoofed_cluster_frames_are_counted_and_dropped(ds):
    n = _nodes(ds, ids=(3,))[3]
    out = n.handle(MessageReceived(0.0, 5, bytes([wire.WIRE_VERSION, 0x21, 0, 5])))
    assert [o.kind for o in out] == ["intrinsics"]  # its first event: it announces itself, nothing else
    assert n.counters["malformed"] == 1
    spoof = wire.encode(HeadAnnounce(6, 0, epoch=0, criterion=0.9, n_members=0))  # says 6, comes from 5
    n.handle(MessageReceived(0.1, 5, spoof))
    assert n.counters["inconsistent_sender"] == 1
    assert n.collection.proto.targets() == []


def test_two_wands_are_never_mixed(ds):
    """Two real wands at once, seen by both cameras at the same capture times: a head that paired a member's
    wand-1 tuple with its own wand-0 tuple of the same ms would wreck the edge. When the member is in the same
    head's cluster for both wands, its tuples carry the descriptor (the head could not tell them apart)."""
    ds2 = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 60.0, "wand.count": 2})
    net = Wire(_nodes(ds2))
    events = []
    for w, o in enumerate([ds2.obs, *ds2.extra_wands]):
        for r in range(len(o.timestamp)):
            if int(o.camera_id[r]) in (A, B) and o.timestamp[r] < 60.0:
                events.append((float(o.timestamp[r]), w, int(o.camera_id[r]), np.stack([o.uv1[r], o.uv2[r]])))
    # within a capture, camera B reports its wands in the other order than A: a store keyed by capture time alone
    # would pair A's wand-1 sighting with B's wand-0 one
    events.sort(key=lambda e: (e[0], e[1] if e[2] == A else -e[1], e[2]))
    both = {w: set() for w in (0, 1)}
    for w in (0, 1):
        for ts, ww, i, _ in events:
            if ww == w:
                both[w].add((round(ts * 1000), i))
    shared = {t for (t, i) in both[0] if i == A} & {t for (t, i) in both[1] if i == B}
    assert len(shared) > 20  # the same capture ms carry wand 0 in one camera and wand 1 in the other
    for i in net.nodes:
        for k in net.nodes:
            if k != i:
                net.event(i, NeighbourUp(0.0, k))
    t = 0.0
    for ts, w, i, uv in events:
        while t + 0.05 <= ts:
            t += 0.05
            for j in net.nodes:
                net.event(j, Tick(t))
        net.event(i, WandSighting(ts, ts, uv, w))
    _settle(net, t, 3.0)
    T_true = se3.inverse(ds2.truth.cameras[str(A)].T_world_camera) @ ds2.truth.cameras[str(B)].T_world_camera
    a, b = net.nodes[A], net.nodes[B]
    assert B in a.edges
    T_est = a.edges.get(B).T_i_k
    assert np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) < 0.03
    assert np.degrees(np.linalg.norm(so3.log(T_est[:3, :3] @ T_true[:3, :3].T))) < 0.3
    assert a.counters.get("member_tuples_with_descriptor", 0) + b.counters.get("member_tuples_with_descriptor", 0) > 0
    for n in net.nodes.values():
        for t_id in (0, 1):
            assert n.collection.proto.state(t_id) is State.IDLE
    assert a.counters.get("cluster_measurement_unplaced", 0) + b.counters.get("cluster_measurement_unplaced", 0) \
        < 0.1 * len(events)
    # the heads' multi-view frames (the neighbourhood adjustment's and the factor solve's data): every sighting of
    # a frame is of one wand
    seen = {(round(ts * 1000), i, w): uv for ts, w, i, uv in events}
    frames = 0
    for n in net.nodes.values():
        local = n.frames.local
        for t_ms, own, nbr in zip(local.t_ms, local.own, local.nbr, strict=True):
            views = {n.id: own, **nbr}
            assert any(all((t_ms, k, w) in seen and np.abs(seen[(t_ms, k, w)] - uv).max() < 0.1
                           for k, uv in views.items()) for w in (0, 1)), (n.id, t_ms)
            frames += 1
    assert frames > 20


def test_snapshot_restore_keeps_the_calibration_state(ds):
    net = Wire(_nodes(ds))
    t = _run_frames(ds, net, 40.0)
    _settle(net, t, 3.0)
    for n in net.nodes.values():
        m = restore_node(n.snapshot())
        assert isinstance(m, ClusterNode)
        assert state.equal(m.state, n.state)
        for k in n.edges:
            assert np.allclose(m.edges.get(k).T_i_k, n.edges.get(k).T_i_k)
        assert m.collection.proto.targets() == []  # clustering is soft state: a restarted node rejoins as idle


def test_a_node_short_of_radio_budget_declines_the_head_role(ds):
    """Below half its radio budget a camera enters elections with criterion 0, so it becomes head less often (only
    when it alone sees the wand, or a departing head has no one else to hand to)."""
    heads = {}
    for headroom in (1.0, 0.3):
        net = Wire(_nodes(ds))
        net.event(A, RadioBudget(0.0, limited=True, headroom=headroom))
        _run_frames(ds, net, 20.0)
        heads[headroom] = {i: n.counters.get("role_head", 0) for i, n in net.nodes.items()}
    assert heads[0.3][A] < heads[1.0][A]
    assert heads[0.3][A] < heads[0.3][B]
