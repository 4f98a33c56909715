"""The paper's baselines (camnet.sim.baselines) by events: the faithful node fuses the neighbour's inverse with
Eqs. 11-13 and so counts the same correspondences twice; every baseline restores from its snapshot to a node that
answers the same events the same way."""

from __future__ import annotations

import json

import numpy as np
import pytest

from camnet import state, wire
from camnet.brain import MessageReceived, Tick
from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import WandSighting
from camnet.sim.baselines import paper_pose as pp
from camnet.sim.nodes import make_sim_node, sim_configs

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)


def _T(seed: int, scale: float = 4.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return se3.make(so3.exp(rng.normal(0, 0.6, 3)), rng.normal(0, scale, 3))


def _cov(sd_t: float = 0.02, sd_r: float = 0.003) -> np.ndarray:
    return np.diag([sd_t**2] * 3 + [sd_r**2] * 3)


def _node(i: int, approach: str):
    cfg, base = sim_configs(approach, {"wand_length_m": 1.0})
    extra = {"intrinsics": {j: CAM for j in range(8)}, "ids": [str(j) for j in range(8)]} \
        if approach == "centralized" else {}
    return make_sim_node(approach, i, CAM, cfg, base, np.random.default_rng(i), **extra)


def _msg(t: float, src: int, msg) -> MessageReceived:
    return MessageReceived(t, src, wire.encode(msg))


def test_faithful_fuses_the_neighbours_inverse_with_eqs_11_to_13_and_double_counts():
    node = _node(2, "faithful")
    node.handle(Tick(0.0))
    T_4_2, S = _T(6, 2.0), _cov()
    p = pp.p_from_T(T_4_2)
    Sp = pp.cov_tangent_to_p(T_4_2, S)

    def m1(p_):
        pair = wire.FaithfulPair(2, tuple(p_), Sp)
        return wire.FaithfulState(4, 4, True, tuple(pp.p_from_T(np.eye(4))), np.zeros((6, 6)), (pair,))

    node.handle(_msg(0.1, 4, m1(p)))
    p_ik, S_ik = pp.p_inverse(p, Sp)
    assert np.allclose(node.state.rel[4][0], p_ik, atol=1e-6)
    # the same correspondences, estimated once more at the other end, come back: Eq. 13 halves the covariance
    p2 = p + np.array([0.0, 0.0, 0.0, 0.01, 0.0, 0.0])
    node.handle(_msg(1.1, 4, m1(p2)))
    p2_ik, S2_ik = pp.p_inverse(p2, Sp)
    K = S_ik @ np.linalg.pinv(S_ik + S2_ik)
    assert np.allclose(node.state.rel[4][0], p_ik + K @ (p2_ik - p_ik), atol=1e-9)
    assert np.trace(node.state.rel[4][1]) == pytest.approx(0.5 * np.trace(S_ik), rel=0.02)
    # chained reference (Alg. 2): the sender's id and reference (4) are higher, so node 2 keeps its own
    assert node.state.reference == 2


@pytest.mark.parametrize("approach", ["faithful", "cluster-faithful", "offline", "centralized"])
def test_a_baseline_restores_from_its_snapshot(approach):
    node = _node(5 if approach != "centralized" else 0, approach)
    node.handle(Tick(0.0))
    node.handle(WandSighting(0.1, 0.1, np.array([[100.0, 120.0], [150.0, 160.0]])))
    node.handle(_msg(0.2, 3, wire.PairEstimateMsg(3, 5, 0, 120, _T(1), _cov())))
    node.handle(_msg(0.3, 3, wire.GlobalPoseMsg(3, 0, 1, 1, 1, _T(2), _cov())))
    node.handle(Tick(0.9))  # (cluster-faithful: the wand lost, the clustering idle: it is not saved)
    twin = type(node).restore(json.loads(json.dumps(node.snapshot())))
    assert state.equal(node.state, twin.state)
    for ev in (Tick(1.0), WandSighting(1.1, 1.1, np.array([[200.0, 100.0], [220.0, 130.0]])), Tick(3.5)):
        a, b = node.handle(ev), twin.handle(ev)
        assert [o.payload for o in a] == [o.payload for o in b]
    assert state.equal(node.state, twin.state)
    assert node.estimates().keys() == twin.estimates().keys()
