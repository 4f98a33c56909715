"""Gaussian belief propagation over neighbourhood factors (camnet.node.gbp, the p2p node's `gbp` option): the message
algebra against exact marginals, a factor against the scenario's ground truth, and the node's handling of
censuses and factor messages by events."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from camnet import wire
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera
from camnet.node import gbp
from camnet.node.config import NodeConfig
from camnet.node.events import MessageReceived, OwnMeasurement, Tick
from camnet.node.node import make_node
from camnet.node.outputs import Broadcast, Unicast
from camnet.world.scenarios import build_scenario

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_messages_on_a_tree_give_the_exact_marginals():
    """A chain x0 — x1 — x2 of 6-dof variables with a prior on x0: belief propagation is exact on a tree."""
    rng = np.random.default_rng(3)
    factors = {"p": ([0], _spd(rng, 6), rng.normal(size=6)), "a": ([0, 1], _spd(rng, 12), rng.normal(size=12)),
               "b": ([1, 2], _spd(rng, 12), rng.normal(size=12))}
    Lj = np.zeros((18, 18))
    ej = np.zeros(18)
    for scope, L, e in factors.values():
        idx = np.concatenate([np.arange(6 * v, 6 * v + 6) for v in scope])
        Lj[np.ix_(idx, idx)] += L
        ej[idx] += e
    mean = np.linalg.solve(Lj, ej)
    cov = np.linalg.inv(Lj)
    msg = {(f, v): (np.zeros((6, 6)), np.zeros(6)) for f, (scope, _, _) in factors.items() for v in scope}
    for _ in range(4):
        belief = {v: [np.zeros((6, 6)), np.zeros(6)] for v in range(3)}
        for (_, v), (L, e) in msg.items():
            belief[v][0] = belief[v][0] + L
            belief[v][1] = belief[v][1] + e
        new = {}
        for f, (scope, L, e) in factors.items():
            inc = [(belief[v][0] - msg[(f, v)][0], belief[v][1] - msg[(f, v)][1]) for v in scope]
            for v, m in zip(scope, gbp.factor_messages(L, e, inc), strict=True):
                new[(f, v)] = m
        msg = new
    for v in range(3):
        L = sum(m[0] for (_, w), m in msg.items() if w == v)
        e = sum(m[1] for (_, w), m in msg.items() if w == v)
        s = slice(6 * v, 6 * v + 6)
        np.testing.assert_allclose(np.linalg.solve(L, e), mean[s], atol=1e-9)
        np.testing.assert_allclose(np.linalg.inv(L), cov[s, s], atol=1e-9)


def test_covariance_conversion_is_the_first_order_map_of_the_inverse_pose():
    rng = np.random.default_rng(1)
    T_wc = se3.exp(rng.normal(size=6))
    cov = np.linalg.inv(_spd(rng, 6)) * 1e-4
    info = gbp.info_cw_from_cov_wc(T_wc, cov)
    np.testing.assert_allclose(gbp.cov_wc_from_info_cw(T_wc, info), cov, rtol=1e-8, atol=1e-16)
    # T_wc = exp(ξ) T̄_wc  ⇒  T_cw = exp(ξ') T̄_cw with ξ' = −Ad(T̄_cw) ξ, so Λ_cw = (Ad Σ Adᵀ)⁻¹
    xi = 1e-6 * rng.normal(size=6)
    xi_cw = se3.log(se3.inverse(se3.exp(xi) @ T_wc) @ T_wc)
    A = se3.adjoint(se3.inverse(T_wc))
    np.testing.assert_allclose(xi_cw, -A @ xi, rtol=1e-4, atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(info), A @ cov @ A.T, rtol=1e-8, atol=1e-16)
    assert np.allclose(gbp.info_cw_from_cov_wc(T_wc, np.zeros((6, 6))), gbp.FIXED_INFO * np.eye(6))


@pytest.fixture(scope="module")
def world():
    sc = build_scenario("tiny8", 0, {"wand.duration_s": 120.0})
    return sc, {int(c): d for c, d in sc.observations()[0].wand_frames().items()}


def test_a_factor_pulls_a_displaced_pose_to_the_bundle_adjustment_optimum(world):
    """The factor of four cameras' frames, linearised with camera 3 displaced by 3 cm / 0.6° and the other three
    held at the truth (FIXED_INFO): three Gauss-Newton steps take camera 3 to the full bundle adjustment's
    solution on the same frames (< 0.05 mm), and that is within its covariance of the truth."""
    from camnet.calib.bundle import BAState, WandBundleAdjuster
    from camnet.node.local_ba import frame_observations, wand_start

    sc, f = world
    ids = [0, 1, 2, 3]
    times = sorted(set().union(*(f[k].keys() for k in ids)))
    frames = [v for v in ({k: f[k][t] for k in ids if t in f[k]} for t in times) if len(v) >= 2]
    cams = {k: sc.intrinsics[str(k)] for k in ids}
    truth = {k: se3.inverse(sc.T_world_cam[str(k)]) for k in ids}  # T_cam_world
    T = dict(truth)
    T[3] = se3.exp(np.array([0.02, -0.015, 0.015, 0.006, -0.004, 0.005])) @ truth[3]
    for _ in range(3):
        scope, L, eta, sigma = gbp.linearize_factor(cams, frames, T, sc.wand_length_m, None)
        assert scope == ids
        held = L.copy()
        for j in range(3):
            held[6 * j:6 * j + 6, 6 * j:6 * j + 6] += gbp.FIXED_INFO * np.eye(6)
        T[3] = se3.exp(np.linalg.solve(held, eta)[18:24]) @ T[3]
    assert abs(sigma - sc.config.sigma_px) < 0.2 * sc.config.sigma_px  # σ estimated at the last linearisation
    # the same problem solved by the central engine
    obs = frame_observations(frames, {k: k for k in ids})
    T0 = np.stack([T[k] for k in ids])
    ba = WandBundleAdjuster([cams[k] for k in ids], obs, len(frames), sc.wand_length_m, {0, 1, 2})
    res = ba.solve(BAState(T0, *wand_start(obs, [cams[k] for k in ids], T0, len(frames))))
    gap = se3.log(T[3] @ se3.inverse(res.state.T_cam_world[3]))
    assert np.linalg.norm(gap[:3]) < 5e-5 and np.linalg.norm(gap[3:]) < 1e-6
    err = se3.log(T[3] @ se3.inverse(truth[3]))
    assert err @ np.linalg.solve(res.cam_cov[3], err) < 22.46  # χ²(6) 99.9 %


def _uv(x: float) -> tuple[float, float, float, float]:
    return (100.0 + x, 120.0, 300.0 + x, 140.0)


def test_the_census_decides_which_node_counts_a_frame():
    """Node 1 announces how many cameras took part in each matured frame; a frame in which a neighbour holds
    more sightings is that neighbour's to count, not node 1's."""
    node = make_node(1, CAM, NodeConfig(approach="p2p", gbp=True), np.random.default_rng(0))
    out = []
    for j, t_ms in enumerate((1000, 1100)):
        out += node.handle(OwnMeasurement(t_ms / 1000.0, t_ms / 1000.0, np.array(_uv(j)).reshape(2, 2)))
        out += node.handle(MessageReceived(t_ms / 1000.0 + 0.01, 2, wire.encode(wire.Measurement(2, t_ms, _uv(5)))))
    out += node.handle(OwnMeasurement(3.0, 3.0, np.array(_uv(9)).reshape(2, 2)))  # moves the capture horizon on
    for t in (3.5, 9.0):
        out += node.handle(Tick(t))
    census = [wire.decode(o.payload) for o in out if isinstance(o, Broadcast) and o.kind == "census"]
    assert [c.entries for c in census] == [((1000, 2), (1100, 2))]
    assert len(node._owned_frames({2})) == 2
    node.handle(MessageReceived(9.5, 3, wire.encode(wire.FrameCensusMsg(3, 1100, ((1100, 3),)))))
    owned = node._owned_frames({2})
    assert len(owned) == 1 and np.allclose(owned[0][1], np.array(_uv(0)).reshape(2, 2))
    # a tie goes to the lower ID: node 0's count of 2 takes frame 1000 from node 1
    node.handle(MessageReceived(9.6, 0, wire.encode(wire.FrameCensusMsg(0, 1000, ((1000, 2),)))))
    assert node._owned_frames({2}) == []


def test_factor_messages_are_used_only_at_a_pose_the_node_broadcast():
    node = make_node(1, CAM, NodeConfig(approach="p2p", gbp=True), np.random.default_rng(0))
    entry = wire.FactorEntry(1, 7, np.eye(6), np.zeros(6))
    node.handle(MessageReceived(1.0, 2, wire.encode(wire.FactorMsg(2, 1, (entry,)))))
    assert node.counters.get("factor_unknown_pose") == 1  # seq 7 was never broadcast
    node.handle(MessageReceived(1.1, 2, wire.encode(wire.FactorMsg(2, 0, (entry,)))))
    assert node.counters.get("factor_other_reference") == 1  # node 1 is not in camera 0's frame
    other = wire.FactorEntry(5, 7, np.eye(6), np.zeros(6))
    node.handle(MessageReceived(1.2, 2, wire.encode(wire.FactorMsg(2, 1, (other,)))))
    assert node.gbp_inbox == {}


def test_malformed_census_and_factor_messages_are_counted_and_dropped():
    node = make_node(1, CAM, NodeConfig(approach="p2p", gbp=True), np.random.default_rng(0))
    good = wire.encode(wire.FactorMsg(2, 1, (wire.FactorEntry(1, 0, np.eye(6), np.zeros(6)),)))
    census = wire.encode(wire.FrameCensusMsg(2, 0, ((0, 2), (5, 3))))
    node.handle(Tick(0.0))  # the start-up announcement
    for bad in (good[:-3], census[:-1], census + b"\x00"):
        assert node.handle(MessageReceived(1.0, 2, bad)) == []
    assert node.counters["malformed"] == 3
    with pytest.raises(wire.WireError):
        wire.encode(wire.FrameCensusMsg(2, 0, ((70_000, 2),)))


def test_a_node_in_the_middle_of_belief_propagation_restores_from_its_snapshot():
    """A daemon restarted mid-run resumes the messages, censuses and remembered poses exactly."""
    import json

    from camnet.node.node import Node
    from camnet.sim.network import RunOptions, dataset_from_scenario, run_network

    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 50.0}),
                      RunOptions(approach="p2p", node={"gbp": True}, settle_s=5.0))
    node = max(res.nodes.values(), key=lambda n: len(n.gbp_inbox) + len(n.gbp_var_in))
    assert node.gbp_inbox and node.gbp_var_in and node.census_best and node.lin_hist
    twin = Node.restore(json.loads(json.dumps(node.snapshot())))
    assert json.dumps(twin.snapshot(), sort_keys=True) == json.dumps(node.snapshot(), sort_keys=True)
    t = node.last_t_s
    for ev in (Tick(t + 0.5), Tick(t + 30.0)):
        a, b = node.handle(ev), twin.handle(ev)
        assert [o.payload for o in a] == [o.payload for o in b]
    assert np.allclose(node.T_world, twin.T_world)


def test_a_node_in_the_middle_of_a_chebyshev_epoch_restores_from_its_snapshot():
    """The cluster approach's default alternates solvers; stopped 20 s into a Chebyshev epoch a node resumes its
    preconditioner, gradients, iterate and published pose exactly."""
    import json

    from camnet.node.node import Node
    from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
    from camnet.transport.memory import RadioConfig

    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 435.0}),
                      RunOptions(approach="cluster", radio=RadioConfig(range_m=6.0), settle_s=5.0))
    node = max(res.nodes.values(), key=lambda n: len(n.cheb_diag) + len(n.cheb_xi))
    assert node.cheb_diag and node.cheb_grad and node.cheb_base is not None and node.gbp_pub is not None
    twin = Node.restore(json.loads(json.dumps(node.snapshot())))
    assert json.dumps(twin.snapshot(), sort_keys=True) == json.dumps(node.snapshot(), sort_keys=True)
    t = node.last_t_s
    for ev in (Tick(t + 1.0), Tick(t + 2.0), Tick(t + 40.0)):
        a, b = node.handle(ev), twin.handle(ev)
        assert [o.payload for o in a] == [o.payload for o in b]
    assert np.allclose(node.T_world, twin.T_world)
    assert np.allclose(node.estimates()[node.id].T_world_cam, twin.estimates()[twin.id].T_world_cam)


@pytest.mark.parametrize("bad", [{"gbp_epoch_rounds": 1}, {"gbp_interval_s": 0.0}, {"census_interval_s": -1.0},
                                 {"gbp_min_frames": 0}, {"gbp_keep_epochs": 0}, {"cluster_gbp_interval_s": 0.0}])
def test_belief_propagation_parameters_are_checked(bad):
    from camnet.errors import ConfigError

    with pytest.raises(ConfigError, match="gbp_epoch_rounds ≥ 2"):
        NodeConfig(**bad)


def test_belief_propagation_runs_in_epochs_of_rounds_on_the_shared_clock(monkeypatch):
    """Factors send at the start of a round, poses at its middle; in an epoch's last round the poses move instead
    of sending (docs/p2p.md, "Belief propagation"). Observed at the radio."""
    from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
    from camnet.transport.memory import SimRadio

    sent: list[tuple[float, type]] = []
    unicast = SimRadio.unicast

    def record(self, src, dst, payload, t_s, kind=""):
        if kind == "factor":
            sent.append((t_s, type(wire.decode(payload))))
        return unicast(self, src, dst, payload, t_s, kind)

    monkeypatch.setattr(SimRadio, "unicast", record)
    cfg = NodeConfig()
    dt, m = cfg.gbp_interval_s, cfg.gbp_epoch_rounds
    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 70.0}),
                      RunOptions(approach="p2p", node={"gbp": True}, settle_s=5.0, tick_s=0.5))
    factor_t = [t for t, k in sent if k is wire.FactorMsg]
    var_t = [t for t, k in sent if k is wire.VariableMsg]
    assert factor_t and var_t
    # each within one tick (0.5 s) of its phase of the clock
    assert all(t % dt < 0.5 + 1e-9 for t in factor_t)
    assert all(0.5 * dt - 1e-9 <= t % dt < 0.5 * dt + 0.5 + 1e-9 for t in var_t)
    rounds = {math.floor(t / dt - 0.5) % m for t in var_t}
    assert m - 1 not in rounds and len(rounds) == m - 1
    assert sum(n.counters.get("gbp_takeovers", 0) for n in res.nodes.values()) >= 1


def test_messages_carry_into_the_next_epoch_only_within_a_keep_cycle_and_only_if_renewed(monkeypatch):
    """`gbp_keep_epochs` = 2: at the second epoch's relinearisation a pose's message to the factor is carried to the
    new linearisation point (η ← η − Λδ, citing the new pose), one that was not renewed in the epoch is dropped;
    at the next cycle's start everything restarts from empty. On the pose's side the same at the epoch's end."""
    node = make_node(1, CAM, NodeConfig(approach="p2p", gbp=True, gbp_keep_epochs=2), np.random.default_rng(0))
    node.ref, node.edges = 0, {2: None}
    T_old, T_new = np.eye(4), se3.exp(np.r_[0.01, 0.0, 0.0, 0.0, 0.0, 0.002])
    Lm = _spd(np.random.default_rng(1), 6)
    eta = np.arange(6.0)
    scope = [1, 2, 3]
    node.gbp_factor = (scope, np.eye(18, dtype=np.float32), np.zeros(18, dtype=np.float32),
                       {1: (np.eye(4), -1), 2: (T_old, 4), 3: (T_old, 4)})
    fresh = {1: (np.eye(4), -1), 2: (T_new, 5), 3: (T_new, 9)}
    monkeypatch.setattr(node, "_gbp_linearize", lambda: (scope, np.eye(18, dtype=np.float32),
                                                         np.zeros(18, dtype=np.float32), fresh))
    for k in (2, 3):
        node.gbp_var_in[k] = (Lm, eta, 4)
    node.gbp_fresh_poses = {2}  # pose 3 sent nothing this epoch
    node._gbp_factor_step(relinearise=True, restart=False)
    assert set(node.gbp_var_in) == {2}
    L2, e2, seq2 = node.gbp_var_in[2]
    assert L2 is Lm  # the precision carries over unchanged
    assert seq2 == 5 and np.allclose(e2, gbp.reexpress(Lm, eta, T_old, T_new))
    node._gbp_factor_step(relinearise=True, restart=True)
    assert node.gbp_var_in == {}
    # the pose's side: a factor's message survives the epoch's end only if renewed in it
    node.T_world = np.eye(4)
    node.gbp_inbox = {7: (Lm, eta, np.eye(4), 3), 8: (Lm, eta, np.eye(4), 3)}
    node.gbp_fresh_factors = {7}
    node._gbp_variable_step(last=True, restart_next=False)
    assert set(node.gbp_inbox) == {7} and not node.gbp_fresh_factors
    node._gbp_variable_step(last=True, restart_next=True)
    assert node.gbp_inbox == {}


def _chebyshev_network(monkeypatch, m: int, lam: tuple[float, float], gauge: str = "free"):
    """Nodes 0 (the reference) to 3, each with one factor over three of the poses, linearised at the poses they
    broadcast; one epoch of the Chebyshev solve driven by ticks, every unicast (and what it sets off: the gauge's
    relays) delivered at once. The factors are invariant to a rigid motion of the world, as a bundle adjustment's
    are: Λ_f annihilates the scope's rigid motions and η_f is in Λ_f's range. Returns the nodes, their poses
    before, the factors and the poses seen during the epoch."""
    rng = np.random.default_rng(5)
    cfg = NodeConfig(approach="p2p", gbp=True, gbp_solver="chebyshev", cheb_iterations=m, cheb_interval_s=1.0,
                     cheb_lambda_min=lam[0], cheb_lambda_max=lam[1], cheb_gauge=gauge)
    nodes = {i: make_node(i, CAM, cfg, np.random.default_rng(i)) for i in range(4)}
    T_cw = {i: se3.exp(np.r_[rng.normal(0, 1.0, 3), rng.normal(0, 0.3, 3)]) for i in range(4)}
    scopes = {0: [0, 1, 3], 1: [0, 1, 2], 2: [1, 2, 3], 3: [0, 2, 3]}
    factors = {}
    for i, node in nodes.items():
        node.ref, node.T_world = 0, se3.inverse(T_cw[i])
        node.lin_hist[10 + i] = T_cw[i]
        B = np.vstack([se3.adjoint(T_cw[g]) for g in scopes[i]])  # the world's rigid motions, per pose
        Q = np.eye(18) - B @ np.linalg.solve(B.T @ B, B.T)
        L = Q @ _spd(rng, 18) @ Q
        L = ((L + L.T) / 2).astype(np.float32)
        eta = (L.astype(float) @ rng.normal(0, 1e-4, 18)).astype(np.float32)
        lin = {g: (T_cw[g], -1 if g == i else 10 + g) for g in scopes[i]}
        factors[i] = (scopes[i], L, eta, lin)
        monkeypatch.setattr(node, "_gbp_linearize", lambda f=factors[i]: f)
    during = []
    t = 0.0
    while t < m - 0.1:
        queue = [(i, o) for i, node in nodes.items() for o in node.handle(Tick(t))]
        while queue:
            i, o = queue.pop(0)
            if isinstance(o, Unicast):  # factor, pose and gauge messages; broadcasts have no listener here
                queue += [(o.dst, r) for r in nodes[o.dst].handle(MessageReceived(t, i, o.payload))]
        during.append({i: n.T_world.copy() for i, n in nodes.items()})
        t += 0.25
    return nodes, T_cw, factors, during


def _summed_system(factors):
    H, g = np.zeros((24, 24)), np.zeros(24)
    for scope, L, eta, _ in factors.values():
        idx = np.concatenate([np.arange(6 * v, 6 * v + 6) for v in scope])
        H[np.ix_(idx, idx)] += L.astype(float)
        g[idx] += eta.astype(float)
    return H, g


def _block_diagonal(H):
    return np.kron(np.eye(len(H) // 6), np.ones((6, 6))) * H + 1e-6 * np.eye(len(H))


@pytest.mark.parametrize("gauge", ["free", "anchored"])
def test_the_chebyshev_solve_is_the_preconditioned_iteration_of_the_summed_factors(monkeypatch, gauge):
    """Each pose takes the block of the Chebyshev iteration of H δ = g (H, g the sums of the factors),
    preconditioned by its own block of H, that a central solver would compute; it moves only at the epoch's end
    and the reference never moves. Anchored, the reference is left out of the iteration; with the free gauge it
    iterates too, and every pose's step is followed by the world motion that takes the reference back."""
    m, lam = 7, (0.05, 3.0)
    nodes, T_cw, factors, during = _chebyshev_network(monkeypatch, m, lam, gauge)
    H, g = _summed_system(factors)
    free = 0 if gauge == "free" else 6  # the poses that iterate start at this row
    H, g = H[free:, free:], g[free:]
    D = _block_diagonal(H)
    x, d, rho = np.zeros(len(g)), np.zeros(len(g)), 0.0
    for k in range(m):
        d, rho = gbp.chebyshev_step(k, np.linalg.solve(D, g - H @ x), d, rho, *lam)
        x = x + d
    x = np.r_[np.zeros(free), x]
    W = se3.inverse(T_cw[0]) @ se3.exp(-x[:6]) @ T_cw[0] if gauge == "free" else np.eye(4)
    assert all(np.allclose(p[i], se3.inverse(T_cw[i])) for p in during[:-2] for i in nodes)
    assert np.allclose(nodes[0].T_world, se3.inverse(T_cw[0]))
    assert gauge == "anchored" or np.abs(x[:6]).max() > 1e-6  # the reference's own step is not nil
    for i in (1, 2, 3):
        assert nodes[i].gbp_ok
        expected = se3.exp(x[6 * i:6 * i + 6]) @ T_cw[i] @ W
        assert np.allclose(se3.inverse(nodes[i].T_world), expected, rtol=1e-5, atol=1e-9), i
        assert not nodes[i].counters.get("gbp_gauge_missing")


@pytest.mark.parametrize("gauge", ["free", "anchored"])
def test_the_chebyshev_solve_converges_to_the_gauss_newton_step(monkeypatch, gauge):
    """With the interval holding the preconditioned spectrum (its non-zero part, with the free gauge), 40
    iterations reach the Gauss–Newton step with the reference fixed, H⁻¹g on the other poses: the factors'
    optimum is the fixed point, whatever each factor's share of the gradient, and the gauge only removes the
    rigid motion the free iteration leaves."""
    _, _, factors0, _ = _chebyshev_network(monkeypatch, 2, (0.05, 3.0))
    H, g = _summed_system(factors0)
    free = 0 if gauge == "free" else 6
    ev = np.linalg.eigvals(np.linalg.solve(_block_diagonal(H[free:, free:]), H[free:, free:])).real
    ev = ev[ev > 1e-6]
    assert gauge == "anchored" or np.sum(np.linalg.eigvalsh(H) < 1e-6 * np.abs(H).max()) == 6  # the gauge
    nodes, T_cw, _, _ = _chebyshev_network(monkeypatch, 40, (0.9 * ev.min(), 1.1 * ev.max()), gauge)
    x = np.linalg.solve(H[6:, 6:], g[6:])
    for i in (1, 2, 3):
        step = se3.log(se3.inverse(nodes[i].T_world) @ se3.inverse(T_cw[i]))
        assert np.allclose(step, x[6 * (i - 1):6 * i], rtol=1e-3, atol=1e-9), i


def test_a_pose_that_misses_the_gauge_stays():
    """With the free gauge a pose's step waits for the reference's world motion; one that has not come when the
    next epoch's factors are linearised is dropped, and counted."""
    node = make_node(2, CAM, NodeConfig(approach="p2p", gbp=True, gbp_solver="chebyshev"), np.random.default_rng(0))
    node.ref, node.T_world = 0, se3.exp(np.r_[0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    before = node.T_world.copy()
    node.cheb_pending = (7, se3.exp(np.full(6, 0.001)) @ se3.inverse(node.T_world), se3.inverse(node.T_world),
                         np.eye(6))
    node._cheb_factor_step(0)
    assert node.cheb_pending is None and node.counters["gbp_gauge_missing"] == 1
    assert np.array_equal(node.T_world, before)
    # a gauge of another reference is not used, nor relayed
    node.cheb_pending = (8, se3.exp(np.full(6, 0.001)) @ se3.inverse(node.T_world), se3.inverse(node.T_world),
                         np.eye(6))
    out = node.handle(MessageReceived(1.0, 1, wire.encode(wire.GaugeMsg(1, 1, 8, np.zeros(6)))))
    assert not [o for o in out if isinstance(o, Unicast)] and node.counters["gauge_other_reference"] == 1
    assert np.array_equal(node.T_world, before)
    node.cheb_peers = {1, 3}
    out = node.handle(MessageReceived(1.0, 1, wire.encode(wire.GaugeMsg(1, 0, 8, np.zeros(6)))))
    assert sorted(o.dst for o in out if isinstance(o, Unicast)) == [3]  # relayed once, not back to its sender
    assert node.cheb_pending is None and not np.array_equal(node.T_world, before)
    again = node.handle(MessageReceived(1.1, 3, wire.encode(wire.GaugeMsg(3, 0, 8, np.zeros(6)))))
    assert not [o for o in again if isinstance(o, Unicast)]


def test_a_step_waiting_for_its_gauge_survives_a_restart():
    """Snapshot and restore between a pose's last Chebyshev step and its gauge: the twin takes the same move and
    relays the gauge to the same links."""
    import json

    from camnet.node.node import Node

    node = make_node(2, CAM, NodeConfig(approach="p2p", gbp=True, gbp_solver="chebyshev"), np.random.default_rng(0))
    node.ref, node.T_world = 0, se3.exp(np.r_[0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    T_cw = se3.inverse(node.T_world)
    node.cheb_pending = (9, se3.exp(np.full(6, 0.001)) @ T_cw, T_cw, 2.0 * np.eye(6))
    node.cheb_peers, node.cheb_gauges = {1, 3, 4}, {8: np.full(6, 1e-4)}
    twin = Node.restore(json.loads(json.dumps(node.snapshot())))
    gauge = wire.encode(wire.GaugeMsg(1, 0, 9, np.r_[0.0, 0.0, 0.002, 0.0, 0.001, 0.0]))
    a, b = node.handle(MessageReceived(2.0, 1, gauge)), twin.handle(MessageReceived(2.0, 1, gauge))
    assert [(o.dst, o.payload) for o in a if isinstance(o, Unicast)] == [
        (o.dst, o.payload) for o in b if isinstance(o, Unicast)] and len(a) >= 2
    assert node.gbp_ok and np.allclose(node.T_world, twin.T_world) and twin.cheb_pending is None


def test_the_alternate_solver_takes_belief_propagation_and_chebyshev_epochs_in_turn(monkeypatch):
    """The cluster approach's default: in each cycle of epochs on the shared clock the first runs belief
    propagation (factor and pose messages), the others the Chebyshev solve (its diagonal blocks at iteration 0,
    then 6-vectors); the estimate a node publishes changes only when a Chebyshev epoch ends. Observed at the
    radio and at the node."""
    from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
    from camnet.transport.memory import RadioConfig, SimRadio

    sent: list[tuple[float, object]] = []
    unicast = SimRadio.unicast

    def record(self, src, dst, payload, t_s, kind=""):
        if kind == "factor":
            sent.append((t_s, wire.decode(payload)))
        return unicast(self, src, dst, payload, t_s, kind)

    monkeypatch.setattr(SimRadio, "unicast", record)
    from camnet.node.p2p import P2PNode

    published: dict[int, list] = {}
    estimates = P2PNode.estimates

    def record_estimates(self):
        out = estimates(self)
        if self.id in out:
            published.setdefault(self.id, []).append((self.last_t_s, out[self.id].T_world_cam,
                                                      (self.gbp_ok, self.ref)))
        return out

    monkeypatch.setattr(P2PNode, "estimates", record_estimates)
    cfg = NodeConfig()
    assert cfg.cluster_gbp_solver == "alternate"
    epoch_s = cfg.cheb_interval_s * cfg.cheb_iterations
    assert epoch_s == cfg.cluster_gbp_interval_s * cfg.gbp_epoch_rounds
    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 400.0}),
                      RunOptions(approach="cluster", radio=RadioConfig(range_m=6.0), settle_s=20.0, sample_s=1.0))
    cycle, cheb = 2, {1}  # belief propagation's epoch, then a Chebyshev one
    phase = {type(m): set() for _, m in sent}
    for t, m in sent:
        phase[type(m)].add(math.floor(t / epoch_s) % cycle)
    assert phase[wire.VariableMsg] == {0} and phase[wire.SolveStepMsg] == cheb
    assert phase[wire.FactorMsg] == {0} | cheb  # belief propagation's messages; the Chebyshev diagonal blocks
    kinds = {m.kind for _, m in sent if isinstance(m, wire.SolveStepMsg)}
    assert kinds == {0, 1}
    # once a pose is belief propagation's, what it publishes changes only when a Chebyshev epoch ends (its last
    # middle); the point it is linearised at moves at belief propagation's epoch ends too
    moved_at = [(j + 1) * epoch_s - 0.5 * cfg.cheb_interval_s for j in cheb]
    changes = [t % (cycle * epoch_s) for seq in published.values()
               for (_, a, ok), (t, b, now) in itertools.pairwise(seq)
               if ok[0] and now == ok and not np.array_equal(a, b)]  # (a change of reference starts afresh)
    assert changes and all(any(m - 1e-6 <= u <= m + 1.0 for m in moved_at) for u in changes), sorted(changes)
    assert any(not np.array_equal(n.T_world, n.estimates()[i].T_world_cam) for i, n in res.nodes.items()
               if i != min(res.nodes))


@pytest.mark.parametrize(("bad", "match"), [
    ({"gbp_solver": "cg"}, "gbp_solver must be"), ({"cluster_gbp_solver": "gabp"}, "cluster_gbp_solver must be"),
    ({"cheb_lambda_min": 2.0, "cheb_lambda_max": 1.0}, "cheb_lambda_min"), ({"cheb_iterations": 1}, "cheb_iterations"),
    ({"cheb_interval_s": 0.0}, "cheb_interval_s"), ({"gbp_step_max_deg": 0.0}, "gbp_step_max_deg"),
])
def test_chebyshev_parameters_are_checked(bad, match):
    from camnet.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        NodeConfig(**bad)


def test_the_alternate_solver_needs_equal_epochs():
    """p2p's belief propagation epochs are 30 s (5 s rounds), the Chebyshev ones 60 s: `alternate` is refused
    until they are equal."""
    from camnet.errors import ConfigError

    with pytest.raises(ConfigError, match="as long as the Chebyshev one"):
        make_node(1, CAM, NodeConfig(approach="p2p", gbp=True, gbp_solver="alternate"), np.random.default_rng(0))
    node = make_node(1, CAM, NodeConfig(approach="p2p", gbp=True, gbp_solver="alternate", cheb_interval_s=1.5),
                     np.random.default_rng(0))
    assert node.gbp_solver == "alternate"
