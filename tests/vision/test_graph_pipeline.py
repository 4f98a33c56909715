"""The vision-graph pipeline end to end: the cluster solve's information fed to belief propagation (the tangent
they share), the wire messages 0x51-0x53, the central feature solve and the distributed brains on a small
textured scene, and the commands' errors. Ground truth is synthetic; tolerances are stated at each assert."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet import wire
from camnet.calib.features import CameraPrior, calibrate_cluster
from camnet.errors import WireError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.vision import bp
from camnet.vision.cluster_types import PointTracks
from camnet.vision.graph_messages import BeliefMsg, ClusterEstimateMsg, EdgeMatches, FeatureMatchesMsg

W, H = 640, 480


# ------------------------------------------------------------------------------------------------------------
# features.py's information is bp.py's: clusters calibrated from tracks, refined by BP
def _network(seed: int = 3, n: int = 6):
    """Cameras 7 m out within ±60° of azimuth around a 4 × 3 × 3 m point cloud, focal lengths 500-800 px."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([-2, -1.5, -1.5], [2, 1.5, 1.5], (400, 3))
    Rs, Cs, cams = [], [], []
    for a in np.radians(np.linspace(-60, 60, n)):
        C = np.array([7 * math.sin(a), rng.uniform(-1.5, -0.5), -7 * math.cos(a)])
        z = rng.normal(0, 0.5, 3) - C
        z /= np.linalg.norm(z)
        x = np.cross([0, 1, 0], z)
        x /= np.linalg.norm(x)
        Rs.append(np.vstack([x, np.cross(z, x), z]))
        Cs.append(C)
        f = rng.uniform(500, 800)
        cams.append(PinholeCamera(W, H, f, f, (W - 1) / 2, (H - 1) / 2, (0, 0, 0, 0, 0)))
    return X, Rs, Cs, cams


def _tracks(X, Rs, Cs, cams, members, seed):
    """Each cluster sees the points with its own noise (0.5 px): clusters disagree as real ones do."""
    r = np.random.default_rng(seed)
    c, p, u = [], [], []
    for k in members:
        pc = (X - Cs[k]) @ Rs[k].T
        uv = cams[k].project(pc)
        idx = np.flatnonzero((pc[:, 2] > 0.1) & cams[k].in_image(uv, margin_px=2))
        c.append(np.full(len(idx), k))
        p.append(idx)
        u.append(uv[idx] + r.normal(0, 0.5, (len(idx), 2)))
    return PointTracks(np.concatenate(c), np.concatenate(p), np.concatenate(u))


@pytest.fixture(scope="module")
def clusters():
    X, Rs, Cs, cams = _network()
    members = {1: [0, 1, 2, 3], 2: [1, 2, 3, 4], 3: [2, 3, 4, 5]}
    ests = {o: calibrate_cluster(_tracks(X, Rs, Cs, cams, m, o),
                                 {k: CameraPrior(W, H, f_guess_px=cams[k].fx * 1.15) for k in m}, o)
            for o, m in members.items()}
    truth = {k: np.r_[so3.log(Rs[k]), Cs[k], cams[k].fx] for k in range(len(cams))}
    return ests, truth


def test_cluster_information_drives_bp_to_consistency(clusters):
    """features.py's `info` is for additive changes of θ = (ω, C, f), the convention bp.py converts from; fed
    to BP, overlapping clusters converge, their spread shrinks and their error against the truth does not grow."""
    ests, truth = clusters
    run = bp.run_bp_report(ests)
    assert run.converged and run.iterations <= 20, run.max_move
    red = bp.spread_reduction(bp.consistency(ests), bp.consistency(run.estimates))
    assert red[0] > 5 and red[1] > 5 and red[2] > 5, red  # measured 76 / 226 / 174
    before = bp.compare_to_reference(ests, truth)
    after = bp.compare_to_reference(run.estimates, truth)
    assert after.centre_rel <= before.centre_rel * 1.05 and after.rotation_rad <= before.rotation_rad * 1.05
    assert after.focal_px <= before.focal_px * 1.05


def test_bp_over_the_wire_reaches_the_same_fixed_point(clusters):
    """Every BP message through BeliefMsg (f32) and back: the refined centres agree with the in-memory run to
    1e-5 of the scene."""
    ests, _ = clusters
    graph = bp.cluster_graph(ests)
    nodes = {o: bp.ClusterBP(ests[o], {j: ests[j].cameras for j in graph[o]}) for o in ests}
    for _ in range(bp.MAX_ITERATIONS):
        msgs = [wire.decode(wire.encode(BeliefMsg(nodes[i].message_for(j)))).message for i in nodes
                for j in sorted(graph[i])]
        for m in msgs:
            nodes[m.receiver].take_message(m)
        if max(n.update() for n in nodes.values()) < bp.TOL_SCENE:
            break
    ref = bp.run_bp(ests)
    for o, n in nodes.items():
        scale = bp.scene_scale(ref[o].theta)
        assert np.abs(n.estimate().theta[:, 3:6] - ref[o].theta[:, 3:6]).max() < 1e-5 * scale


# ------------------------------------------------------------------------------------------------------------
# wire messages
def _bp_message(variant: str, n: int = 3) -> bp.BPMessage:
    rng = np.random.default_rng(1)
    d = 7 * n
    A = rng.normal(size=(d, d))
    return bp.BPMessage(4, 9, variant, tuple(range(10, 10 + n)), rng.normal(size=(n, 7)),
                        A @ A.T if variant == "full" else np.diag(rng.uniform(1, 5, d)), rng.normal(size=d))


def test_messages_round_trip_with_their_sizes():
    e = EdgeMatches(7, 40, np.array([0, 3, 255]), np.array([[100, 200], [65535, 0], [5, 6]]))
    fm = FeatureMatchesMsg(3, 544.0, False, (319.5, 239.5), (-0.1, 0.02, 0.0, 0.0, 0.0), (e, EdgeMatches(
        8, 16, np.zeros(0, int), np.zeros((0, 2), int))))
    b = wire.encode(fm)
    assert len(b) == fm.size_bits // 8 == 2 + 36 + (6 + 18) + 6
    back = wire.decode(b)
    assert back.sender == 3 and back.edges[0].peer == 7 and back.edges[0].score == 40
    np.testing.assert_array_equal(back.edges[0].xy_code, e.xy_code)
    np.testing.assert_array_equal(back.edges[0].peer_index, e.peer_index)
    assert back.principal_point_px == pytest.approx((319.5, 239.5)) and not back.f_known
    th = np.random.default_rng(0).normal(size=(3, 7))
    ce = ClusterEstimateMsg(2, 0.3, 0.25, (1, 2, 5), th)
    b = wire.encode(ce)
    assert len(b) == ce.size_bits // 8 == 2 + 11 + 30 * 3
    back = wire.decode(b)
    assert back.cameras == (1, 2, 5) and np.allclose(back.theta, th, rtol=1e-6, atol=1e-6)
    for variant, n_info in (("full", 21 * 22 // 2), ("diagonal", 21)):
        m = _bp_message(variant)
        b = wire.encode(BeliefMsg(m))
        assert len(b) == BeliefMsg(m).size_bits // 8 == 2 + 6 + 6 + 4 * (42 + n_info)
        got = wire.decode(b).message
        assert got.variant == variant and got.cameras == m.cameras and (got.sender, got.receiver) == (4, 9)
        np.testing.assert_allclose(got.info, m.info, rtol=1e-6, atol=1e-5 * np.abs(m.info).max())
        np.testing.assert_allclose(got.eta, m.eta, rtol=1e-6, atol=1e-6)


def test_messages_reject_bad_bytes():
    e = EdgeMatches(7, 40, np.array([0, 3]), np.array([[100, 200], [5, 6]]))
    good = wire.encode(FeatureMatchesMsg(3, 544.0, False, (319.5, 239.5), (0.0,) * 5, (e,)))
    for bad in (good[:-1], good + b"\0", good[:20]):
        with pytest.raises(WireError):
            wire.decode(bad)
    b = bytearray(good)
    b[2 + 2 + 4] = 7  # f_known neither 0 nor 1
    with pytest.raises(WireError):
        wire.decode(bytes(b))
    ce = wire.encode(ClusterEstimateMsg(2, 0.3, 0.25, (1, 2), np.zeros((2, 7))))
    with pytest.raises(WireError):
        wire.decode(ce[:-4])
    bm = bytearray(wire.encode(BeliefMsg(_bp_message("diagonal"))))
    with pytest.raises(WireError):
        wire.decode(bytes(bm[:-4]))
    bm2 = bytearray(bm)
    bm2[6] = 9  # variant code
    with pytest.raises(WireError):
        wire.decode(bytes(bm2))
    bm[-4:] = np.array([np.inf], "<f4").tobytes()
    with pytest.raises(WireError):
        wire.decode(bytes(bm))
    with pytest.raises(WireError):
        ClusterEstimateMsg(9, 0.3, 0.2, (1, 2), np.zeros((2, 7)))  # owner not a member
    with pytest.raises(WireError):
        EdgeMatches(1, 2, np.array([70000]), np.array([[0, 0]]))
