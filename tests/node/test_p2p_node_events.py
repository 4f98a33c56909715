"""The pure p2p node driven by events alone (no simulator): reference change and loss, adopting the owner's edge instead
of fusing it with its inverse, the local pose-graph solve, a malformed message, snapshots, and a local
calibration from sighting events."""

from __future__ import annotations

import json

import numpy as np
import pytest

from camnet import wire
from camnet.brain import MessageReceived, Tick
from camnet.errors import ConfigError
from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera
from camnet.node import fusion, make_node, pose, restore_node
from camnet.node.base import WandSighting
from camnet.node.config import NodeConfig
from camnet.node.p2p import P2PNode

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
HEARTBEAT_S = NodeConfig.build("p2p", wand_length_m=1.0).broadcast.heartbeat_s


def _T(seed: int, scale: float = 4.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return se3.make(so3.exp(rng.normal(0, 0.6, 3)), rng.normal(0, scale, 3))


def _cov(sd_t: float = 0.02, sd_r: float = 0.003) -> np.ndarray:
    return np.diag([sd_t**2] * 3 + [sd_r**2] * 3)


def _node(i: int, **params) -> P2PNode:
    return make_node(i, CAM, NodeConfig.build("p2p", wand_length_m=1.0, **params), np.random.default_rng(i))


def _pose(node):
    return node.pose.state


def _msg(t: float, src: int, msg) -> MessageReceived:
    return MessageReceived(t, src, wire.encode(msg))


def _sent(outputs, cls):
    return [m for m in (wire.decode(o.payload) for o in outputs) if isinstance(m, cls)]


def test_reference_change_re_expresses_the_global_pose():
    node = _node(5)
    T_3_5, S_35 = _T(1), _cov()
    node.handle(_msg(0.0, 3, wire.PairEstimateMsg(3, 5, 0, 120, T_3_5, S_35)))
    node.handle(_msg(0.1, 3, wire.GlobalPoseMsg(3, 3, 1, 0, 1, np.eye(4), np.zeros((6, 6)))))
    out = node.handle(Tick(1.0))
    (g,) = _sent(out, wire.GlobalPoseMsg)
    assert g.reference == 3 and node.pose.reference == 3
    assert np.allclose(_pose(node).T_world_cam, T_3_5, atol=1e-9)

    # camera 3 joins camera 1's frame: camera 5 follows at once (a reference change is never rate-limited)
    T_1_3, S_13 = _T(2), _cov(0.01, 0.002)
    node.handle(_msg(1.2, 3, wire.GlobalPoseMsg(3, 1, 2, 1, 1, T_1_3, S_13)))
    out = node.handle(Tick(1.5))
    (g,) = _sent(out, wire.GlobalPoseMsg)
    assert g.reference == 1 and g.hops == 2
    assert np.allclose(_pose(node).T_world_cam, T_1_3 @ T_3_5, atol=1e-6)
    # Alg. 2's covariance propagation: Σ_w5 = Σ_w3 + Ad(T_w3) Σ_35 Ad(T_w3)ᵀ (left perturbations)
    A = se3.adjoint(T_1_3)
    assert np.allclose(_pose(node).cov, S_13 + A @ S_35 @ A.T, rtol=1e-6, atol=1e-12)
    assert node.counters["reference_changes"] == 2

    # a neighbour still in a higher reference does not pull the node back
    node.handle(_msg(1.6, 4, wire.PairEstimateMsg(4, 5, 0, 80, _T(3), _cov())))
    node.handle(_msg(1.7, 4, wire.GlobalPoseMsg(4, 4, 1, 0, 1, np.eye(4), np.zeros((6, 6)))))
    node.handle(Tick(2.0))
    assert node.pose.reference == 1


def _pose_msg(k: int, ref: int, seq: int, hops: int, ref_seq: int, T: np.ndarray) -> wire.GlobalPoseMsg:
    return wire.GlobalPoseMsg(k, ref, seq, hops, ref_seq, T, _cov() if hops else np.zeros((6, 6)))


def test_a_reference_is_kept_while_its_numbers_advance_and_lost_when_they_stop():
    """A path that grows longer keeps the reference (its newer numbers still arrive); neighbours cut off from it
    cannot hold each other in it once its numbers stop (count-to-infinity), nor bring it back with a number the
    node has already seen; a newer number brings it back."""
    node = _node(5)
    for k in (2, 3, 4):
        node.handle(_msg(0.0, k, wire.PairEstimateMsg(k, 5, 0, 120, _T(k), _cov())))
    node.handle(_msg(0.1, 3, _pose_msg(3, 1, 1, 1, 10, _T(7))))
    node.handle(_msg(0.2, 4, _pose_msg(4, 1, 1, 3, 10, _T(8))))
    out = node.handle(Tick(1.0))
    assert (node.pose.reference, _pose(node).hops) == (1, 2)
    (g,) = _sent(out, wire.GlobalPoseMsg)
    assert (g.reference, g.ref_seq) == (1, 10)
    # 3's path grew longer, with the reference's next number: kept, and the number goes out with the next pose
    node.handle(_msg(2.0, 3, _pose_msg(3, 1, 2, 4, 11, _T(7))))
    sent = [g for t in np.arange(2.5, 2.0 + HEARTBEAT_S, 0.5) for g in _sent(node.handle(Tick(t)), wire.GlobalPoseMsg)]
    assert (sent[0].reference, sent[0].ref_seq, sent[0].hops) == (1, 11, 4)
    assert node.counters.get("reference_lost", 0) == 0
    # 3 leaves the reference; 4 still says it is in it, but no newer number comes: lost after the expiry
    node.handle(_msg(2.0 + HEARTBEAT_S, 3, _pose_msg(3, 3, 3, 0, 1, np.eye(4))))
    for t in np.arange(3.0 + HEARTBEAT_S, 2.5 + pose.REF_EXPIRY_HEARTBEATS * HEARTBEAT_S, 5.0):
        node.handle(_msg(t - 0.5, 4, _pose_msg(4, 1, int(t), 5, 11, _T(8))))
        node.handle(Tick(t))
        assert node.pose.reference == 1
    t_lost = 3.0 + pose.REF_EXPIRY_HEARTBEATS * HEARTBEAT_S
    node.handle(_msg(t_lost, 4, _pose_msg(4, 1, 90, 5, 11, _T(8))))
    node.handle(Tick(t_lost))
    assert node.pose.reference == 3 and node.counters["reference_lost"] == 1
    node.handle(_msg(t_lost + 1, 4, _pose_msg(4, 1, 91, 6, 11, _T(8))))  # the number it lost the reference at
    node.handle(Tick(t_lost + 2))
    assert node.pose.reference == 3
    node.handle(_msg(t_lost + 3, 2, _pose_msg(2, 1, 1, 1, 12, _T(9))))  # a newer one
    out = node.handle(Tick(t_lost + 4))
    assert (node.pose.reference, _pose(node).hops, _pose(node).lost_ref) == (1, 2, None)
    (g,) = _sent(out, wire.GlobalPoseMsg)
    assert (g.reference, g.ref_seq) == (1, 12)
    restored = restore_node(json.loads(json.dumps(node.snapshot())))
    assert restored.snapshot() == node.snapshot()


def test_the_reference_number_may_come_from_a_neighbour_without_an_edge():
    """A node whose edges all lead to neighbours that reached the reference through it (they repeat its number)
    still keeps the reference while a neighbour it has no edge to carries newer numbers."""
    node = _node(5)
    node.handle(_msg(0.0, 3, wire.PairEstimateMsg(3, 5, 0, 120, _T(3), _cov())))
    node.handle(_msg(0.1, 3, _pose_msg(3, 1, 1, 2, 10, _T(7))))
    node.handle(_msg(0.2, 2, _pose_msg(2, 1, 1, 1, 10, _T(9))))  # no edge: not a candidate for the pose
    node.handle(Tick(1.0))
    assert node.pose.reference == 1
    for j, t in enumerate(np.arange(HEARTBEAT_S, 5 * pose.REF_EXPIRY_HEARTBEATS * HEARTBEAT_S, HEARTBEAT_S)):
        node.handle(_msg(t - 0.3, 3, _pose_msg(3, 1, 2 + j, 2, 10, _T(7))))
        node.handle(_msg(t - 0.2, 2, _pose_msg(2, 1, 2 + j, 1, 11 + j, _T(9))))
        node.handle(Tick(t))
        assert node.pose.reference == 1 and _pose(node).ref_seq == 11 + j
    assert node.counters.get("reference_lost", 0) == 0


def test_a_node_that_hears_nothing_keeps_its_reference():
    """A cluster member's receiver is off most of the time: silence is not a stale number."""
    node = _node(5)
    node.handle(_msg(0.0, 3, wire.PairEstimateMsg(3, 5, 0, 120, _T(3), _cov())))
    node.handle(_msg(0.1, 3, _pose_msg(3, 1, 1, 1, 10, _T(7))))
    for t in np.arange(1.0, 4 * pose.REF_EXPIRY_HEARTBEATS * HEARTBEAT_S, 1.0):
        node.handle(Tick(t))
    assert node.pose.reference == 1
    node.handle(_msg(t + 1, 3, _pose_msg(3, 1, 2, 1, 10, _T(7))))  # heard again, its number no newer
    node.handle(Tick(t + 2))
    assert node.pose.reference == 5 and node.counters["reference_lost"] == 1


def test_a_reference_that_loses_its_last_neighbour_in_it_is_lost_at_once():
    node = _node(5)
    node.handle(_msg(0.0, 3, wire.PairEstimateMsg(3, 5, 0, 120, _T(3), _cov())))
    node.handle(_msg(0.1, 3, _pose_msg(3, 1, 1, 1, 10, _T(7))))
    node.handle(Tick(1.0))
    assert node.pose.reference == 1
    node.handle(_msg(1.1, 3, _pose_msg(3, 3, 2, 0, 1, np.eye(4))))
    node.handle(Tick(2.0))
    assert node.pose.reference == 3 and node.counters["reference_lost"] == 1


def test_the_reference_numbers_its_own_messages():
    node = _node(1)
    node.edges.set_two_view(3, _T(3), _cov(), 120)  # its own estimate of the edge to 3, as its pair set gives it
    out = node.handle(_msg(0.1, 3, _pose_msg(3, 1, 1, 1, 0, _T(3))))
    seqs = [g.ref_seq for g in _sent(out, wire.GlobalPoseMsg)]
    for t in np.arange(1.0, 4 * HEARTBEAT_S, 1.0):
        seqs += [g.ref_seq for g in _sent(node.handle(Tick(t)), wire.GlobalPoseMsg)]
    assert node.pose.is_reference and len(seqs) >= 3 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))


@pytest.mark.parametrize(("ref_seq", "settled"), [(pose.SETTLED_REF_SEQ, True), (pose.SETTLED_REF_SEQ - 1, False)])
def test_a_late_camera_joins_a_settled_frame_instead_of_moving_everyone_into_its_own(ref_seq, settled):
    """Camera 2 arrives with an edge to camera 3, which is posed in camera 5's frame: once that frame has settled
    (its reference has numbered SETTLED_REF_SEQ messages) camera 2 joins it and stays; before, the lowest id founds
    the frame as the paper's reference index has it."""
    node = _node(2)
    T_3_2, T_5_3 = _T(1), _T(2)
    node.edges.set_two_view(3, se3.inverse(T_3_2), _cov(), 120)  # its own estimate (the lower id owns the edge)
    node.handle(_msg(0.1, 3, _pose_msg(3, 5, 1, 1, ref_seq, T_5_3)))
    out = node.handle(Tick(1.0))
    (g,) = _sent(out, wire.GlobalPoseMsg)
    if not settled:
        assert node.pose.is_reference and g.reference == 2
        return
    assert (node.pose.reference, g.reference, g.hops) == (5, 5, 2)
    assert np.allclose(_pose(node).T_world_cam, T_5_3 @ T_3_2, atol=1e-9)
    for t in np.arange(2.0, 2.0 + 2 * HEARTBEAT_S, 1.0):  # the frame's numbers advance: it stays
        node.handle(_msg(t - 0.5, 3, _pose_msg(3, 5, int(t), 1, ref_seq + int(t), T_5_3)))
        node.handle(Tick(t))
        assert node.pose.reference == 5


def test_a_camera_whose_frame_is_in_use_keeps_it_against_a_settled_one():
    """Two frames in use meet: the lower id wins, settled or not (the higher frame's cameras move)."""
    node = _node(2)
    node.edges.set_two_view(3, _T(1), _cov(), 120)
    node.edges.set_two_view(4, _T(3), _cov(), 120)
    node.handle(_msg(0.1, 4, _pose_msg(4, 2, 1, 1, 1, _T(4))))  # camera 4 is in camera 2's frame
    node.handle(_msg(0.2, 3, _pose_msg(3, 5, 1, 1, 40, _T(2))))
    node.handle(Tick(1.0))
    assert node.pose.is_reference


def test_p2p_adopts_the_owners_edge_instead_of_fusing_it_with_its_inverse():
    node = _node(6)
    node.handle(Tick(0.0))
    T_2_6, S = _T(4), _cov()
    node.handle(_msg(0.1, 2, wire.PairEstimateMsg(2, 6, 0, 100, T_2_6, S)))
    e = node.edges.get(2)
    assert node.edges.own(2) is None  # the other end's estimate, not this node's
    assert np.allclose(e.T_i_k, se3.inverse(T_2_6), atol=1e-6)
    assert np.allclose(e.cov, se3.inverse_cov(T_2_6, S), rtol=1e-5, atol=1e-12)
    # the owner re-estimates from its whole bounded set: the new estimate replaces the old (same information,
    # not twice the information); an older sequence number arriving late is ignored
    T_new = se3.exp(np.array([0.01, 0, 0, 0, 0.001, 0])) @ T_2_6
    node.handle(_msg(0.2, 2, wire.PairEstimateMsg(2, 6, 1, 110, T_new, S)))
    node.handle(_msg(0.3, 2, wire.PairEstimateMsg(2, 6, 0, 100, T_2_6, S)))
    assert node.counters["stale_pair"] == 1
    assert np.allclose(node.edges.get(2).T_i_k, se3.inverse(T_new), atol=1e-6)
    assert np.trace(node.edges.get(2).cov) == pytest.approx(np.trace(se3.inverse_cov(T_new, S)), rel=1e-5)
    # node 6 owns its edges with higher IDs: an estimate of such an edge from the other end is refused
    node.handle(_msg(0.4, 9, wire.PairEstimateMsg(9, 6, 0, 100, _T(5), S)))
    assert node.counters["pair_from_non_owner"] == 1 and 9 not in node.edges


def test_the_global_pose_solves_the_local_pose_graph_and_gates_a_wrong_edge():
    node = _node(9)
    T_w9 = _T(7)
    rng = np.random.default_rng(0)
    S = _cov(0.01, 0.002)
    for k, seed in ((3, 8), (4, 9), (5, 10), (6, 11)):
        T_wk = _T(seed)
        T_k9 = se3.inverse(T_wk) @ T_w9
        if k == 6:  # a two-view fit in the wrong basin: 2 m and 10° off
            T_k9 = se3.exp(np.array([2.0, 0, 0, 0, 0.17, 0])) @ T_k9
        else:
            T_k9 = se3.exp(rng.normal(0, [0.01] * 3 + [0.002] * 3)) @ T_k9
        node.handle(_msg(0.0, k, wire.PairEstimateMsg(k, 9, 0, 100, T_k9, S)))
        node.handle(_msg(0.0, k, wire.GlobalPoseMsg(k, 0, 1, 2, 1, T_wk, _cov(0.005, 0.001))))
    node.handle(Tick(1.0))
    ps = _pose(node)
    dt, dr = se3.distance(ps.T_world_cam, T_w9)
    assert node.pose.reference == 0 and dt < 0.05 and dr < np.radians(0.5)
    # honest: the reported covariance (covariance intersection over the paths) is wider than the information
    # sum, which would treat the neighbours' poses as independent, and it covers the actual error
    assert np.trace(ps.cov) > 2.0 * np.trace(ps.cov_info)
    assert fusion.mahalanobis2(ps.T_world_cam, T_w9, ps.cov) < 22.5


def test_a_group_sharing_an_error_does_not_outvote_the_neighbour_closer_to_the_reference():
    # node 9 is posed through 4 and 5 (2 hops from reference 0), which share an error of 0.5 m and 1° (they took it
    # from an early edge); then 3, one hop from the reference and right, is heard: its candidate alone counts
    node = _node(9)
    T_w9 = _T(7)
    err = se3.exp(np.array([0.5, 0.0, 0.0, 0.0, 0.0, np.radians(1.0)]))
    S = _cov(0.01, 0.002)
    poses = {3: (1, _T(8)), 4: (2, err @ _T(9)), 5: (2, err @ _T(10))}
    for k, (_, T_wk) in poses.items():
        T_true_wk = T_wk if k == 3 else se3.inverse(err) @ T_wk
        node.handle(_msg(0.0, k, wire.PairEstimateMsg(k, 9, 0, 100, se3.inverse(T_true_wk) @ T_w9, S)))
    for t, k in ((0.1, 4), (0.1, 5), (2.1, 3)):
        hops, T_wk = poses[k]
        node.handle(_msg(t, k, wire.GlobalPoseMsg(k, 0, 1, hops, 1, T_wk, _cov(0.005, 0.001))))
        node.handle(Tick(t + 0.9))
        if k == 5:
            assert se3.distance(_pose(node).T_world_cam, err @ T_w9)[0] < 1e-6  # the group's error, for now
    ps = _pose(node)
    dt, dr = se3.distance(ps.T_world_cam, T_w9)
    assert node.pose.reference == 0 and ps.hops == 2
    assert dt < 1e-6 and dr < 1e-6


def test_neighbours_farther_from_the_reference_refine_the_pose_where_they_agree():
    node = _node(9)
    T_w9 = _T(7)
    S = _cov(0.01, 0.002)
    for k, hops, seed in ((3, 1, 8), (4, 2, 9), (5, 2, 10)):
        T_wk = _T(seed)
        node.handle(_msg(0.0, k, wire.PairEstimateMsg(k, 9, 0, 100, se3.inverse(T_wk) @ T_w9, S)))
        node.handle(_msg(0.1, k, wire.GlobalPoseMsg(k, 0, 1, hops, 1, T_wk, _cov(0.005, 0.001))))
    node.handle(Tick(1.0))
    ps = _pose(node)
    assert ps.hops == 2 and se3.distance(ps.T_world_cam, T_w9)[0] < 1e-6
    # all three candidates count: the information sum is about three times one candidate's
    one = fusion.candidate_from_neighbour(_T(8), _cov(0.005, 0.001), se3.inverse(_T(8)) @ T_w9, S)[2]
    assert np.trace(ps.cov_info) < 0.5 * np.trace(one)


def test_a_malformed_message_is_counted_and_dropped():
    node = _node(3)
    node.handle(Tick(0.0))
    for payload in (b"\x01\x02garbage", b"", b"\x07\x01" + bytes(16), b"\x01\xfe"):
        assert node.handle(MessageReceived(0.5, 8, payload)) == []
    assert node.counters["malformed"] == 4
    # a message whose sender field lies about the radio source is dropped too
    assert node.handle(_msg(0.6, 8, wire.GlobalPoseMsg(2, 0, 1, 1, 1, np.eye(4), _cov()))) == []
    assert node.counters["inconsistent_sender"] == 1
    assert node.pose.reference == 3 and not _pose(node).neighbours


def _tiny8_best_pair():
    """tiny8's pair sharing the most frames with both LEDs: (scenario, i, k, {camera: {t_ms: uv}}, shared t_ms)."""
    from camnet.world.scenarios import build_scenario

    sc = build_scenario("tiny8", 0)
    obs, _ = sc.observations()
    ids = sc.camera_ids
    rows = {c: {round(t * 1000): np.stack([a, b]) for t, a, b in
                zip(obs.timestamp[obs.camera_id == c], obs.uv1[obs.camera_id == c], obs.uv2[obs.camera_id == c],
                    strict=True)} for c in ids}
    both = {c: {t for t, uv in r.items() if np.isfinite(uv).all()} for c, r in rows.items()}
    i, k = max(((a, b) for a in range(len(ids)) for b in range(a + 1, len(ids))),
               key=lambda p: len(both[ids[p[0]]] & both[ids[p[1]]]))
    return sc, i, k, rows, sorted(both[ids[i]] & both[ids[k]])


def test_short_wands_stay_out_of_the_pair_set():
    """`min_wand_px`: a frame whose wand is shorter than this in either image never enters the pair set (on
    cube500 such frames bias the two-view fit, docs/p2p.md)."""
    from camnet.node.correspondences import wand_px

    sc, i, k, rows, shared = _tiny8_best_pair()
    ci, ck = sc.camera_ids[i], sc.camera_ids[k]
    short = [t for t in shared if min(wand_px(rows[ci][t]), wand_px(rows[ck][t])) < 60.0]
    assert 0 < len(short) < len(shared)
    node = make_node(i, sc.intrinsics[ci], NodeConfig.build(wand_length_m=sc.wand_length_m,
                                                            **{"pairs.min_wand_px": 60.0}), np.random.default_rng(0))
    node.handle(_msg(0.0, k, wire.IntrinsicsMsg.from_camera(k, sc.intrinsics[ck])))
    for t_ms in shared:
        t = t_ms / 1000.0
        node.handle(WandSighting(t, t, rows[ci][t_ms]))
        node.handle(_msg(t + 0.005, k, wire.Measurement(k, t_ms, tuple(rows[ck][t_ms].ravel()))))
    kept = [t for t in shared if t not in set(short)]
    assert node.pairs.state.sets[k].t_ms == kept  # fewer than the set's capacity: nothing evicted
    assert node.counters["short_wand_frames"] == len(short)
    with pytest.raises(ConfigError, match="min_wand_px"):
        NodeConfig.build(**{"pairs.min_wand_px": -1.0})


def test_local_calibration_from_measurement_events_recovers_the_pair():
    sc, i, k, rows, shared = _tiny8_best_pair()
    ci, ck = sc.camera_ids[i], sc.camera_ids[k]
    node = make_node(i, sc.intrinsics[ci], NodeConfig.build(wand_length_m=sc.wand_length_m), np.random.default_rng(0))
    node.handle(_msg(0.0, k, wire.IntrinsicsMsg.from_camera(k, sc.intrinsics[ck])))
    sent_pairs = []
    for t_ms in shared:
        t = t_ms / 1000.0
        node.handle(WandSighting(t, t, rows[ci][t_ms]))
        out = node.handle(_msg(t + 0.005, k, wire.Measurement(k, t_ms, tuple(rows[ck][t_ms].ravel()))))
        out += node.handle(Tick(t + 0.01))
        sent_pairs += _sent(out, wire.PairEstimateMsg)
    T_true = se3.inverse(sc.T_world_cam[ci]) @ sc.T_world_cam[ck]
    e = node.edges.get(k)
    dt, dr = se3.distance(e.T_i_k, T_true)
    assert dt < 0.05 and np.degrees(dr) < 0.3, (dt, np.degrees(dr), e.n_frames)
    assert fusion.mahalanobis2(e.T_i_k, T_true, e.cov) < 30.0  # covariance within reason (6 dof)
    assert sent_pairs and sent_pairs[-1].peer == k
    # bounded memory: the pair set and the multi-view set never exceed their capacities, the windows and the
    # pending captures only hold the last second
    cfg = node.config
    assert len(node.pairs.state.sets[k]) <= cfg.pairs.capacity
    assert len(node.frames.local) <= cfg.frames.capacity
    assert node.memory_bytes() <= (2 * cfg.pairs.capacity + 2 * cfg.frames.capacity + 4 * 10) * 16


def test_a_pair_fit_with_a_singular_covariance_is_refused_not_fatal():
    """A degenerate two-view fit can return a covariance that is singular; the edge estimator counts it and keeps
    no edge from it (folding evicted frames at it would invert it)."""
    import dataclasses

    from camnet.calib.twoview import estimate_pair
    from camnet.node.base import Counters
    from camnet.node.pairs import EdgeEstimator

    sc, i, k, rows, shared = _tiny8_best_pair()
    ci, ck = sc.camera_ids[i], sc.camera_ids[k]
    counters = Counters()
    pairs = EdgeEstimator(sc.intrinsics[ci], NodeConfig.build(wand_length_m=sc.wand_length_m),
                          np.random.default_rng(0), counters,
                          fit=lambda *a, **kw: dataclasses.replace(estimate_pair(*a, **kw), cov=np.zeros((6, 6))))
    made = [pairs.add(k, t_ms, rows[ci][t_ms], rows[ck][t_ms], sc.intrinsics[ck], lambda _: None) for t_ms in shared]
    assert counters["pair_singular_covariance"] >= 1
    assert all(m is None for m in made) and "pair_estimates" not in counters


@pytest.mark.parametrize("peer", [0, 5])
def test_a_measurement_from_a_camera_without_intrinsics_asks_for_them(peer):
    """Announcements at start-up can be lost (a daemon starts before its neighbours subscribe): a node that hears a
    neighbour whose intrinsics it lacks asks for them, lower and higher IDs alike (the lower ones' frames feed the
    multi-view set), at most every 2 s."""
    node = _node(2)
    node.handle(Tick(0.0))  # the start-up announcement
    asked = []
    for j, t in enumerate((1.0, 1.5, 3.5)):
        out = node.handle(_msg(t, peer, wire.Measurement(peer, 1000 + j, (100.0, 100.0, 120.0, 110.0))))
        asked.append([m.request for m in _sent(out, wire.IntrinsicsMsg)])
    assert asked == [[peer], [], [peer]]


def test_the_node_says_whose_sightings_it_needs():
    """The daemon subscribes per peer to what the node `wants`: a p2p node's multi-view frames need every
    neighbour's sightings; under a radio budget it keeps only those of higher ids (it estimates those edges); with
    its receivers off by the budget, nothing but what keeps it in its protocols."""
    from camnet.brain import RadioBudget

    node = _node(3)
    assert [node.wants(p, "m") for p in (1, 5)] == [True, True] and node.wants(1, "e")
    node.handle(RadioBudget(1.0, limited=True, headroom=0.8))
    assert [node.wants(p, "m") for p in (1, 5)] == [False, True] and node.wants(1, "e")
    node.handle(RadioBudget(2.0, limited=True, headroom=0.1, receivers_on=False))
    assert not any(node.wants(1, ch) for ch in ("m", "e", "c"))


def test_windows_expire_by_capture_time_so_late_frames_still_pair():
    """A loaded body (six daemons and a simulator on two cores) hands frames to the node seconds after capture:
    the match windows and the multi-view frames go by capture time, so nothing is lost to the lag."""
    lag_s = 3.0
    node = _node(1)
    node.handle(_msg(0.0, 4, wire.IntrinsicsMsg.from_camera(4, CAM)))
    for j in range(30):
        t = 1.0 + 0.1 * j
        uv = (100.0 + j, 100.0, 140.0 + j, 110.0)
        node.handle(WandSighting(t + lag_s, t, np.array(uv).reshape(2, 2)))
        node.handle(_msg(t + lag_s + 0.005, 4, wire.Measurement(4, round(t * 1000), uv)))
        node.handle(Tick(t + lag_s + 0.01))
    node.handle(Tick(10.0))
    assert len(node.pairs.state.sets[4]) == 30
    assert len(node.frames.local) == 19  # all but the captures within the match window of the latest (2.9–3.9 s)
    own = node.windows.state.own
    assert len(own) == 0 or max(own.by_t) >= 3000  # old own sightings expired


def test_a_neighbour_that_appears_is_sent_the_pose_without_waiting_for_the_heartbeat():
    from camnet.brain import NeighbourUp

    node = _node(5)
    # no pose yet: nothing to send, and no message without a pose
    assert not _sent(node.handle(NeighbourUp(0.0, 3)) + node.handle(Tick(0.05)), wire.GlobalPoseMsg)
    node.handle(_msg(0.1, 3, wire.PairEstimateMsg(3, 5, 0, 120, _T(1), _cov())))
    node.handle(_msg(0.2, 3, wire.GlobalPoseMsg(3, 3, 1, 0, 1, np.eye(4), np.zeros((6, 6)))))
    assert len(_sent(node.handle(Tick(1.0)), wire.GlobalPoseMsg)) == 1
    bc = node.config.broadcast
    t = 1.0 + bc.min_interval_s + 0.5  # past the rate limit, long before the heartbeat: nothing changed, nothing sent
    assert t < 1.0 + bc.heartbeat_s and not _sent(node.handle(Tick(t)), wire.GlobalPoseMsg)
    # a new neighbour has heard nothing: the pose goes out with the event's own outputs
    (g,) = _sent(node.handle(NeighbourUp(t + 0.1, 7)), wire.GlobalPoseMsg)
    assert g.reference == 3
