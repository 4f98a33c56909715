"""The local bundle adjustment of one node's pose (camnet.node.local_ba) against the scenario's ground truth, and
the p2p node taking its pose from posed neighbours by events alone (no pair edge: resection + adjustment)."""

from __future__ import annotations

import numpy as np
import pytest

from camnet import wire
from camnet.brain import MessageReceived, Tick
from camnet.geometry import se3
from camnet.node import make_node
from camnet.node.base import WandSighting
from camnet.node.config import NodeConfig
from camnet.node.local_ba import LocalBAFailure, LocalFrames, refine_own_pose, resect_own_pose
from camnet.world.scenarios import build_scenario

CHI2_6_999 = 22.46


@pytest.fixture(scope="module")
def world():
    sc = build_scenario("tiny8", 0, {"wand.duration_s": 120.0})
    return sc, sc.observations()[0].wand_frames()


def _frames(sc, f, own, n=250, seed=0):
    others = [c for c in sc.camera_ids if c != own]
    own_uv, nbr_uv = [], []
    for t, uv in f[own].items():
        d = {int(c): f[c][t] for c in others if t in f[c]}
        if d:
            own_uv.append(uv)
            nbr_uv.append(d)
    sel = np.random.default_rng(seed).permutation(len(own_uv))[:n]
    return [own_uv[j] for j in sel], [nbr_uv[j] for j in sel], others


def test_refine_recovers_the_own_pose_with_true_neighbours(world):
    sc, f = world
    own = sc.camera_ids[3]
    own_uv, nbr_uv, others = _frames(sc, f, own)
    T_true = sc.T_world_cam[own]
    T0 = se3.exp(np.array([0.05, -0.03, 0.04, 0.01, 0.02, -0.01])) @ T_true  # 7 cm, 1.4° off
    cams = {int(c): sc.intrinsics[c] for c in others}
    Tw = {int(c): sc.T_world_cam[c] for c in others}
    cov0 = {int(c): np.zeros((6, 6)) for c in others}
    res = refine_own_pose(sc.intrinsics[own], T0, own_uv, nbr_uv, cams, Tw, cov0, sc.wand_length_m)
    e = se3.log(res.T_world_cam @ se3.inverse(T_true))
    assert np.linalg.norm(e[:3]) < 0.01 and np.degrees(np.linalg.norm(e[3:])) < 0.1
    assert e @ np.linalg.solve(res.cov, e) < CHI2_6_999  # the covariance describes the error
    assert abs(res.sigma_px - sc.config.sigma_px) < 0.1 * sc.config.sigma_px
    # a common motion of every neighbour moves the own pose with it: the sensitivities sum to the identity
    np.testing.assert_allclose(sum(res.sensitivity.values()), np.eye(6), atol=1e-6)
    # neighbours' uncertainty reaches the own pose: never below the conditional covariance, and it grows
    cov1 = {k: np.diag([1e-4] * 3 + [1e-6] * 3) for k in cov0}
    res1 = refine_own_pose(sc.intrinsics[own], T0, own_uv, nbr_uv, cams, Tw, cov1, sc.wand_length_m)
    assert np.allclose(res.cov, res.cov_conditional)
    assert np.linalg.eigvalsh(res1.cov - res1.cov_conditional).min() > -1e-12
    assert np.trace(res1.cov[:3, :3]) > 2 * np.trace(res.cov[:3, :3])
    # ... also when one of them is the reference (zero covariance): it must not take all of the covariance
    # intersection's weight and hide the others' uncertainty
    cov2 = dict(cov1)
    cov2[min(cov2)] = np.zeros((6, 6))
    res2 = refine_own_pose(sc.intrinsics[own], T0, own_uv, nbr_uv, cams, Tw, cov2, sc.wand_length_m)
    np.testing.assert_allclose(res2.cov - res2.cov_conditional, res1.cov - res1.cov_conditional, rtol=1e-9)


def test_resection_finds_the_pose_from_the_neighbours_wand(world):
    sc, f = world
    own = sc.camera_ids[5]
    own_uv, nbr_uv, others = _frames(sc, f, own)
    cams = {int(c): sc.intrinsics[c] for c in others}
    Tw = {int(c): sc.T_world_cam[c] for c in others}
    T0 = resect_own_pose(sc.intrinsics[own], own_uv, nbr_uv, cams, Tw)
    dt, dr = se3.distance(T0, sc.T_world_cam[own])
    assert dt < 0.1 and np.degrees(dr) < 1.0
    with pytest.raises(LocalBAFailure):
        resect_own_pose(sc.intrinsics[own], own_uv[:3], nbr_uv[:3], cams, Tw)


def test_outlier_neighbour_rows_are_gated(world):
    sc, f = world
    own = sc.camera_ids[3]
    own_uv, nbr_uv, others = _frames(sc, f, own)
    rng = np.random.default_rng(4)
    bad = 0
    for d in nbr_uv[::10]:  # every tenth frame: one neighbour reports a reflection 40 px away
        k = next(iter(d))
        d[k] = d[k] + rng.normal(0.0, 40.0, (2, 2))
        bad += 1
    cams = {int(c): sc.intrinsics[c] for c in others}
    Tw = {int(c): sc.T_world_cam[c] for c in others}
    res = refine_own_pose(sc.intrinsics[own], sc.T_world_cam[own], own_uv, nbr_uv, cams, Tw,
                          {int(c): np.zeros((6, 6)) for c in others}, sc.wand_length_m)
    assert res.n_outlier_rows >= 0.8 * bad
    dt, dr = se3.distance(res.T_world_cam, sc.T_world_cam[own])
    assert dt < 0.01 and np.degrees(dr) < 0.1


def test_local_frames_stay_bounded_and_spread():
    lf = LocalFrames(40, (640, 480))
    rng = np.random.default_rng(0)
    for t in range(400):  # 360 frames in one corner, then 40 spread over the image
        c = np.array([50.0, 50.0]) if t < 360 else rng.uniform([0, 0], [640, 480])
        uv = np.stack([c, c + np.array([10.0, 0.0])])
        lf.add(t, uv, {1: uv}, rng)
    assert len(lf) == 40 and lf.total_seen == 400
    assert lf.cells.distinct() >= 8  # the late spread frames displaced the corner's crowd
    twin = LocalFrames.from_json(lf.to_json())
    assert twin.to_json() == lf.to_json()


def test_a_full_set_gives_up_the_frames_others_count_first():
    """With `keep` (the node's frames in the factor solve), a full set evicts, within the crowded cell, frames it
    does not own while it has any: of 400 frames in one cell, the even-numbered ones owned, the 40 kept are owned
    but the newest."""
    lf = LocalFrames(40, (640, 480))
    rng = np.random.default_rng(0)
    c = np.array([50.0, 50.0])
    uv = np.stack([c, c + np.array([10.0, 0.0])])
    for t in range(400):
        lf.add(t, uv, {1: uv}, rng, keep=lambda frames: [t_ms % 2 == 0 for t_ms, _ in frames])
    assert len(lf) == 40 and all(t % 2 == 0 or t == 399 for t in lf.t_ms)


def test_p2p_node_takes_its_pose_from_posed_neighbours_by_events(world):
    """A node that has no pair edge of its own (here: it is the highest id, so every edge's owner is a neighbour
    that never reports) hears its neighbours' sightings and global poses and calibrates itself by resection."""
    sc, f = world
    ids = sc.camera_ids
    me = len(ids) - 1
    cfg = NodeConfig.build(wand_length_m=sc.wand_length_m, **{"frames.resection_interval_s": 1.0,
                                                               "factors.enabled": False})
    node = make_node(me, sc.intrinsics[ids[me]], cfg, np.random.default_rng(0))
    T0 = se3.inverse(sc.T_world_cam[ids[0]])  # world = camera 0's frame

    def msg(t, src, m):
        return MessageReceived(t, src, wire.encode(m))

    for j in range(me):
        node.handle(msg(0.0, j, wire.IntrinsicsMsg.from_camera(j, sc.intrinsics[ids[j]])))
        node.handle(msg(0.0, j, wire.GlobalPoseMsg(j, 0, 1, 1 if j else 0, 1, T0 @ sc.T_world_cam[ids[j]],
                                                   np.diag([1e-6] * 3 + [1e-8] * 3))))
    for t_ms in sorted(f[ids[me]])[:900]:
        t = t_ms / 1000.0
        node.handle(WandSighting(t, t, f[ids[me]][t_ms]))
        for j in range(me):
            if t_ms in f[ids[j]]:
                node.handle(msg(t + 0.005, j, wire.Measurement(j, t_ms, tuple(f[ids[j]][t_ms].ravel()))))
        node.handle(Tick(t + 0.01))
        if t_ms % 2000 < 40:  # neighbours re-broadcast (with the reference's newer numbers): the node re-adjusts
            node.handle(msg(t + 0.02, 1, wire.GlobalPoseMsg(1, 0, 2 + t_ms // 2000, 1, 2 + t_ms // 2000,
                                                            T0 @ sc.T_world_cam[ids[1]],
                                                            np.diag([1e-6] * 3 + [1e-8] * 3))))
    assert not node.edges.fused
    est = node.estimates()[me]
    assert est.reference == 0
    dt, dr = se3.distance(est.T_world_cam, T0 @ sc.T_world_cam[ids[me]])
    assert dt < 0.01 and np.degrees(dr) < 0.1, (dt, np.degrees(dr), node.counters)
    assert node.counters.get("resections", 0) == 1 and node.counters.get("local_ba", 0) >= 2


def test_neighbourhood_adjustment_beats_two_view_edges_on_the_same_frames(world):
    """The owner's edges from a bundle adjustment of its whole neighbourhood (own camera the gauge) on 250
    multi-view frames, against two-view estimates of each edge from the frames the pair shares among them."""
    from camnet.calib.twoview import estimate_pair
    from camnet.node.local_ba import neighbourhood_edges

    sc, f = world
    own = sc.camera_ids[7]  # sees the wand with every other camera of tiny8
    own_uv, nbr_uv, others = _frames(sc, f, own)
    T_true = {int(c): se3.inverse(sc.T_world_cam[own]) @ sc.T_world_cam[c] for c in others}
    rng = np.random.default_rng(2)
    starts = {k: se3.exp(np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.01, 3)]) @ T for k, T in T_true.items()}
    cams = {int(c): sc.intrinsics[c] for c in others}
    edges, sigma = neighbourhood_edges(sc.intrinsics[own], own_uv, nbr_uv, cams, starts, sc.wand_length_m)
    assert abs(sigma - sc.config.sigma_px) < 0.1 * sc.config.sigma_px
    err_nb, err_2v = [], []
    for k, e in edges.items():
        d = se3.log(e.T_own_k @ se3.inverse(T_true[k]))
        assert d @ np.linalg.solve(e.cov, d) < CHI2_6_999, k  # the covariance describes the error
        err_nb.append(np.linalg.norm(d[:3]))
        rows = [j for j, dd in enumerate(nbr_uv) if k in dd]
        two = estimate_pair(sc.intrinsics[own], cams[k], np.stack([own_uv[j] for j in rows]),
                            np.stack([nbr_uv[j][k] for j in rows]), sc.wand_length_m, rng=np.random.default_rng(1))
        err_2v.append(np.linalg.norm(two.T_cam_i_cam_k[:3, 3] - T_true[k][:3, 3]))
    assert len(edges) >= 4
    # measured: 6.4 mm against 7.7 mm RMS over the 6 edges (tiny8: 2-3 cameras per frame; cube50 has more)
    rms = [float(np.sqrt(np.mean(np.square(x)))) for x in (err_nb, err_2v)]
    assert rms[0] < 0.9 * rms[1], (err_nb, err_2v)


def test_neighbourhood_adjustment_gives_the_edges_between_neighbours(world):
    """A cluster head's estimate for two members (`between`): T_cam_a_cam_b from the same adjustment, its
    covariance from the pair's joint block, consistent with the truth (χ², 99.9 %); the same relative pose as the
    two adjusted edges to the head compose to."""
    from camnet.node.local_ba import neighbourhood_edges

    sc, f = world
    own = sc.camera_ids[7]
    own_uv, nbr_uv, others = _frames(sc, f, own)
    T_own = {int(c): se3.inverse(sc.T_world_cam[own]) @ sc.T_world_cam[c] for c in others}
    rng = np.random.default_rng(3)
    starts = {k: se3.exp(np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.01, 3)]) @ T for k, T in T_own.items()}
    cams = {int(c): sc.intrinsics[c] for c in others}
    between: dict = {}
    edges, _ = neighbourhood_edges(sc.intrinsics[own], own_uv, nbr_uv, cams, starts, sc.wand_length_m,
                                   between=between)
    assert len(between) >= 3
    for (a, b), e in between.items():
        assert a < b and a in edges and b in edges
        T_true = se3.inverse(T_own[a]) @ T_own[b]
        d = se3.log(e.T_own_k @ se3.inverse(T_true))
        assert d @ np.linalg.solve(e.cov, d) < CHI2_6_999, (a, b)
        dt, _ = se3.distance(e.T_own_k, se3.inverse(edges[a].T_own_k) @ edges[b].T_own_k)
        assert dt < 1e-9
