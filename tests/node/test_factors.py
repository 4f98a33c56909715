"""The factor solve (camnet.node.factors, camnet.node.factor_math): a factor against the scenario's ground truth,
the census, the epochs of Chebyshev iteration with the free gauge against a central solver's iteration, the
trust region, the schedule on the shared clock, and snapshots in the middle of an epoch."""

from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
import pytest

from camnet import state, wire
from camnet.brain import Broadcast, MessageReceived, Tick, Unicast
from camnet.errors import ConfigError
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera
from camnet.node import factor_math, make_node, restore_node
from camnet.node.base import WandSighting
from camnet.node.config import NodeConfig
from camnet.node.factors import Factor, PendingStep, tie_rank
from camnet.node.pose import FACTORS
from camnet.sim.network import Observer, RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import RadioConfig
from camnet.world.scenarios import build_scenario

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_covariance_conversion_is_the_first_order_map_of_the_inverse_pose():
    rng = np.random.default_rng(1)
    T_wc = se3.exp(rng.normal(size=6))
    cov = np.linalg.inv(_spd(rng, 6)) * 1e-4
    info = factor_math.info_cw_from_cov_wc(T_wc, cov)
    np.testing.assert_allclose(factor_math.cov_wc_from_info_cw(T_wc, info), cov, rtol=1e-8, atol=1e-16)
    # T_wc = exp(ξ) T̄_wc  ⇒  T_cw = exp(ξ') T̄_cw with ξ' = −Ad(T̄_cw) ξ, so Λ_cw = (Ad Σ Adᵀ)⁻¹
    xi = 1e-6 * rng.normal(size=6)
    xi_cw = se3.log(se3.inverse(se3.exp(xi) @ T_wc) @ T_wc)
    A = se3.adjoint(se3.inverse(T_wc))
    np.testing.assert_allclose(xi_cw, -A @ xi, rtol=1e-4, atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(info), A @ cov @ A.T, rtol=1e-8, atol=1e-16)
    assert np.allclose(factor_math.info_cw_from_cov_wc(T_wc, np.zeros((6, 6))), factor_math.FIXED_INFO * np.eye(6))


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
        scope, L, eta, sigma = factor_math.linearize_factor(cams, frames, T, sc.wand_length_m, None)
        assert scope == ids
        held = L.copy()
        for j in range(3):
            held[6 * j:6 * j + 6, 6 * j:6 * j + 6] += factor_math.FIXED_INFO * np.eye(6)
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


def _node(i: int, **params):
    return make_node(i, CAM, NodeConfig.build("p2p", **params), np.random.default_rng(0))


def test_the_census_decides_which_node_counts_a_frame():
    """Node 1 announces how many cameras took part in each matured frame; a frame in which a neighbour holds
    more sightings is that neighbour's to count, not node 1's."""
    node = _node(1)
    out = []
    for j, t_ms in enumerate((1000, 1100)):
        out += node.handle(WandSighting(t_ms / 1000.0, t_ms / 1000.0, np.array(_uv(j)).reshape(2, 2)))
        out += node.handle(MessageReceived(t_ms / 1000.0 + 0.01, 2, wire.encode(wire.Measurement(2, t_ms, _uv(5)))))
    out += node.handle(WandSighting(3.0, 3.0, np.array(_uv(9)).reshape(2, 2)))  # moves the capture horizon on
    for t in (3.5, 9.0):
        out += node.handle(Tick(t))
    census = [wire.decode(o.payload) for o in out if isinstance(o, Broadcast) and o.kind == "census"]
    assert [c.entries for c in census] == [((1000, 2), (1100, 2))]
    assert len(node.factors.owned_frames({2})) == 2
    node.handle(MessageReceived(9.5, 3, wire.encode(wire.FrameCensusMsg(3, 1100, ((1100, 3),)))))
    owned = node.factors.owned_frames({2})
    assert len(owned) == 1 and np.allclose(owned[0][1], np.array(_uv(0)).reshape(2, 2))
    # a tie goes to the node of the higher tie rank, a hash of (frame, id) that spreads tied frames over the nodes
    loser = next(p for p in (0, 3, 4, 5, 6, 7) if tie_rank(1000, p) < tie_rank(1000, 1))
    winner = next(p for p in (0, 3, 4, 5, 6, 7) if tie_rank(1000, p) > tie_rank(1000, 1))
    node.handle(MessageReceived(9.6, loser, wire.encode(wire.FrameCensusMsg(loser, 1000, ((1000, 2),)))))
    assert len(node.factors.owned_frames({2})) == 1
    node.handle(MessageReceived(9.7, winner, wire.encode(wire.FrameCensusMsg(winner, 1000, ((1000, 2),)))))
    assert node.factors.owned_frames({2}) == []
    spread = Counter(max(range(6), key=lambda i: tie_rank(t, i)) for t in range(0, 600_000, 100))
    assert min(spread.values()) > 0.9 * 6000 / 6  # 6000 tied frames: about 1000 each


def test_factor_messages_are_used_only_at_a_pose_the_node_broadcast():
    node = _node(1)
    entry = wire.FactorEntry(1, 7, np.eye(6), np.zeros(6))
    node.handle(MessageReceived(1.0, 2, wire.encode(wire.FactorMsg(2, 1, (entry,)))))
    assert node.counters.get("factor_unknown_pose") == 1  # seq 7 was never broadcast
    node.handle(MessageReceived(1.1, 2, wire.encode(wire.FactorMsg(2, 0, (entry,)))))
    assert node.counters.get("factor_other_reference") == 1  # node 1 is not in camera 0's frame
    other = wire.FactorEntry(5, 7, np.eye(6), np.zeros(6))
    node.handle(MessageReceived(1.2, 2, wire.encode(wire.FactorMsg(2, 1, (other,)))))
    assert node.factors.state.diag == {} and node.factors.state.grads == {}


def test_malformed_census_and_factor_messages_are_counted_and_dropped():
    node = _node(1)
    good = wire.encode(wire.FactorMsg(2, 1, (wire.FactorEntry(1, 0, np.eye(6), np.zeros(6)),)))
    census = wire.encode(wire.FrameCensusMsg(2, 0, ((0, 2), (5, 3))))
    node.handle(Tick(0.0))  # the start-up announcement
    for bad in (good[:-3], census[:-1], census + b"\x00"):
        assert node.handle(MessageReceived(1.0, 2, bad)) == []
    assert node.counters["malformed"] == 3
    with pytest.raises(wire.WireError):
        wire.encode(wire.FrameCensusMsg(2, 0, ((70_000, 2),)))


def _assert_twins(node, twin, events):
    assert state.equal(node.state, twin.state)
    for ev in events:
        a, b = node.handle(ev), twin.handle(ev)
        assert [o.payload for o in a] == [o.payload for o in b]
    assert state.equal(node.state, twin.state)


def test_a_p2p_node_in_the_middle_of_an_epoch_restores_from_its_snapshot():
    """A daemon restarted 17 s into an epoch (60-90 s) resumes its preconditioner, gradients, trial points,
    censuses and remembered poses exactly."""
    import json

    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 72.0}),
                      RunOptions(approach="p2p", settle_s=5.0))
    node = max(res.nodes.values(), key=lambda n: len(n.factors.state.diag) + len(n.factors.state.trial))
    st = node.factors.state
    assert st.diag and st.grads and st.trial and st.base is not None and node.census.state.best and st.lin_hist
    twin = restore_node(json.loads(json.dumps(node.snapshot())))
    t = res.summary["simulated_s"]
    _assert_twins(node, twin, (Tick(t + 0.5), Tick(t + 30.0)))


def test_a_cluster_node_in_the_middle_of_an_epoch_restores_from_its_snapshot():
    """Stopped 15 s into an epoch (the cluster approach's are 60 s), a node resumes its preconditioner,
    gradients, iterate and published pose exactly."""
    import json

    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 430.0}),
                      RunOptions(approach="cluster", radio=RadioConfig(range_m=6.0), settle_s=5.0))
    node = max(res.nodes.values(), key=lambda n: len(n.factors.state.diag) + len(n.factors.state.trial))
    st = node.factors.state
    assert st.diag and st.grads and st.base is not None and node.pose.state.published is not None
    twin = restore_node(json.loads(json.dumps(node.snapshot())))
    t = res.summary["simulated_s"]
    _assert_twins(node, twin, (Tick(t + 1.0), Tick(t + 2.0), Tick(t + 40.0)))
    assert np.allclose(node.estimates()[node.id].T_world_cam, twin.estimates()[twin.id].T_world_cam)


@pytest.mark.parametrize(("bad", "match"), [
    ({"factors.epoch_s": 0.0}, "epoch_s"),
    ({"factors.census_interval_s": -1.0}, "census_interval_s"), ({"factors.min_frames": 0}, "min_frames"),
    ({"factors.lambda_min": 2.0, "factors.lambda_max": 1.0}, "lambda_min"),
    ({"factors.cheb_iterations": 1}, "cheb_iterations"), ({"factors.step_max_deg": 0.0}, "step_max"),
    ({"factors.max_missing": 1.0}, "max_missing"), ({"factors.min_headroom": 1.0}, "min_headroom"),
    ({"factors.enabled": 1}, "must be bool"), ({"factors.solver": "bp"}, "unknown node parameter"),
    ({"factors.bp_rounds": 6}, "unknown node parameter"),
])
def test_factor_parameters_are_checked(bad, match):
    with pytest.raises(ConfigError, match=match):
        NodeConfig.build(**bad)


class _FactorLog(Observer):
    def __init__(self) -> None:
        self.msgs: list[tuple[float, object]] = []
        self.published: dict[int, list] = {}

    def sent(self, t_s, src, output) -> None:
        if isinstance(output, Unicast) and output.kind == "factor":
            self.msgs.append((t_s, wire.decode(output.payload)))

    def sampled(self, t_s, nodes) -> None:
        for i, n in nodes.items():
            e = n.estimates().get(i)
            if e is not None:
                self.published.setdefault(i, []).append((t_s, e.T_world_cam, (n.pose.state.source, e.reference)))


def test_the_solve_runs_in_iterations_on_the_shared_clock():
    """Factors send at an iteration's start (the diagonal blocks and gradients at iteration 0, gradients after),
    poses their trial points once they heard every factor's gradient, at the latest at its middle (iteration 0's at
    its middle); the pose moves at an epoch's last step instead of sending (docs/p2p.md, "The factor solve").
    Observed at the radio."""
    log = _FactorLog()
    fc = NodeConfig.build("p2p").factors
    dt, m = fc.cheb_interval_s, fc.cheb_iterations
    res = run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 85.0}),  # to the end of epoch 2
                      RunOptions(approach="p2p", settle_s=5.0, tick_s=0.5), observer=log)
    blocks = [t for t, k in log.msgs if type(k) is wire.FactorMsg]
    grads = [(t, k.iteration) for t, k in log.msgs if type(k) is wire.SolveStepMsg and k.kind == 1]
    trials = [(t, k.iteration) for t, k in log.msgs if type(k) is wire.SolveStepMsg and k.kind == 0]
    assert blocks and grads and trials
    # each within one tick (0.5 s) of its phase of the clock
    assert all(t % fc.epoch_s < 0.5 + 1e-9 for t in blocks)  # iteration 0: the epoch's start
    assert all(t % dt < 0.5 + 1e-9 and math.floor(t / dt + 1e-9) % m == k for t, k in grads)
    assert all(t % dt < 0.5 * dt + 0.5 + 1e-9 for t, _ in trials)
    assert all(0.5 * dt - 1e-9 <= t % dt for t, k in trials if k == 0)
    # the radio delivers within 15 ms: the later iterations' steps do not wait for the middle
    later = [t % dt for t, k in trials if k > 0]
    assert sum(t < 0.5 * dt - 1e-9 for t in later) > 0.9 * len(later)
    assert {k for _, k in trials} == set(range(m - 1))  # no trial point at the last middle: the pose moves
    assert sum(n.counters.get("factor_takeovers", 0) for n in res.nodes.values()) >= 1


def test_every_epoch_starts_from_a_new_linearisation():
    """At an epoch's first iteration the factor is relinearised and the last epoch's trial points are forgotten;
    at its last middle the pose's preconditioner and gradients are."""
    node = _node(1)
    f = node.factors
    node.pose.state.reference = 0
    calls = []
    scope = [0, 1, 2]
    lin = {0: (np.eye(4), 3), 1: (np.eye(4), -1), 2: (np.eye(4), 4)}

    def linearize():
        calls.append(1)
        return Factor(scope, np.eye(18, dtype=np.float32), np.zeros(18, dtype=np.float32), lin)

    f.linearize = linearize
    f.state.trial[2] = (5, np.ones(6))
    epoch_s = node.config.factors.epoch_s
    node.handle(Tick(2 * epoch_s))  # an epoch's first iteration
    assert calls == [1] and f.state.factor is not None and f.state.trial == {}
    assert f.state.diag  # the own factor's block on the own pose
    node.handle(Tick(3 * epoch_s - 0.5 * node.config.factors.cheb_interval_s))  # its last middle
    assert f.state.diag == {} and f.state.grads == {} and f.state.base is None


def test_a_long_step_is_shortened_to_the_trust_region():
    """An epoch's step that would move the camera 1 m is taken for step_max_m (0.3 m) along the same twist, and
    counted; a smaller one is taken whole."""
    node = _node(2)
    ps = node.pose.state
    ps.reference, ps.T_world_cam = 0, np.eye(4)
    T_cw = np.eye(4)
    node.factors.state.pending = PendingStep(9, se3.exp(np.r_[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]) @ T_cw, T_cw, np.eye(6))
    node.handle(MessageReceived(2.0, 1, wire.encode(wire.GaugeMsg(1, 0, 9, np.zeros(6)))))
    moved_m, _ = se3.distance(ps.T_world_cam, np.eye(4))
    assert moved_m == pytest.approx(node.config.factors.step_max_m) and node.counters["factor_steps_shortened"] == 1
    assert ps.source == FACTORS and np.allclose(ps.T_world_cam[:3, :3], np.eye(3))
    node.factors.state.pending = PendingStep(10, se3.exp(np.r_[0.0, 0.1, 0.0, 0.0, 0.0, 0.0]) @ T_cw, T_cw, np.eye(6))
    node.handle(MessageReceived(3.0, 1, wire.encode(wire.GaugeMsg(1, 0, 10, np.zeros(6)))))
    assert np.allclose(se3.inverse(ps.T_world_cam)[:3, 3], [0.0, 0.1, 0.0])
    assert node.counters["factor_steps_shortened"] == 1


def test_a_step_from_a_pose_another_source_replaced_is_not_taken():
    """An epoch's step starts from the pose the node held at the epoch's start. When another source moved the pose
    farther than one step could in the meantime (the pose graph replacing a wrong resection, 6 m away on cube50
    seed 4), the step would put the old pose back: it is dropped and counted, and the pose stays."""
    node = _node(2)
    ps = node.pose.state
    ps.reference, ps.T_world_cam = 0, np.eye(4)
    T_base = np.eye(4)
    node.factors.state.pending = PendingStep(9, se3.exp(np.r_[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]) @ T_base, T_base,
                                             np.eye(6))
    replaced = se3.make(np.eye(3), np.array([6.0, 0.0, 0.0]))
    ps.T_world_cam = replaced.copy()
    node.handle(MessageReceived(2.0, 1, wire.encode(wire.GaugeMsg(1, 0, 9, np.zeros(6)))))
    assert np.array_equal(ps.T_world_cam, replaced) and ps.source != FACTORS
    assert node.counters["factor_steps_stale"] == 1
    ps.T_world_cam = np.eye(4)
    node.factors.state.pending = PendingStep(10, se3.exp(np.r_[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]) @ T_base, T_base,
                                             np.eye(6))
    node.handle(MessageReceived(3.0, 1, wire.encode(wire.GaugeMsg(1, 0, 10, np.zeros(6)))))
    assert np.allclose(se3.inverse(ps.T_world_cam)[:3, 3], [0.1, 0.0, 0.0]) and ps.source == FACTORS


def _chebyshev_network(m: int, lam: tuple[float, float]):
    """Nodes 0 (the reference) to 3, each with one factor over three of the poses, linearised at the poses they
    broadcast; one Chebyshev epoch of m iterations (1 s each) driven by ticks, every unicast (and what it sets
    off: the gauge's relays) delivered at once. The factors are invariant to a rigid motion of the world, as a
    bundle adjustment's are: Λ_f annihilates the scope's rigid motions and η_f is in Λ_f's range. Returns the
    nodes, their poses before, the factors and the poses seen during the epoch."""
    rng = np.random.default_rng(5)
    cfg = NodeConfig.build("p2p", **{"factors.cheb_iterations": m, "factors.epoch_s": float(m),
                                     "factors.lambda_min": lam[0],
                                     "factors.lambda_max": lam[1]})
    nodes = {i: make_node(i, CAM, cfg, np.random.default_rng(i)) for i in range(4)}
    T_cw = {i: se3.exp(np.r_[rng.normal(0, 1.0, 3), rng.normal(0, 0.3, 3)]) for i in range(4)}
    scopes = {0: [0, 1, 3], 1: [0, 1, 2], 2: [1, 2, 3], 3: [0, 2, 3]}
    factors = {}
    for i, node in nodes.items():
        node.pose.state.reference, node.pose.state.T_world_cam = 0, se3.inverse(T_cw[i])
        node.factors.state.lin_hist[10 + i] = T_cw[i]
        B = np.vstack([se3.adjoint(T_cw[g]) for g in scopes[i]])  # the world's rigid motions, per pose
        Q = np.eye(18) - B @ np.linalg.solve(B.T @ B, B.T)
        L = Q @ _spd(rng, 18) @ Q
        L = ((L + L.T) / 2).astype(np.float32)
        eta = (L.astype(float) @ rng.normal(0, 1e-4, 18)).astype(np.float32)
        lin = {g: (T_cw[g], -1 if g == i else 10 + g) for g in scopes[i]}
        factors[i] = Factor(scopes[i], L, eta, lin)
        node.factors.linearize = lambda f=factors[i]: f
    during = []
    t = float(m)  # epoch 1
    while t < 2 * m - 0.1:
        queue = [(i, o) for i, node in nodes.items() for o in node.handle(Tick(t))]
        while queue:
            i, o = queue.pop(0)
            if isinstance(o, Unicast):  # factor, pose and gauge messages; broadcasts have no listener here
                queue += [(o.dst, r) for r in nodes[o.dst].handle(MessageReceived(t, i, o.payload))]
        during.append({i: n.pose.state.T_world_cam.copy() for i, n in nodes.items()})
        t += 0.25
    return nodes, T_cw, factors, during


def _summed_system(factors):
    H, g = np.zeros((24, 24)), np.zeros(24)
    for f in factors.values():
        idx = np.concatenate([np.arange(6 * v, 6 * v + 6) for v in f.scope])
        H[np.ix_(idx, idx)] += f.info.astype(float)
        g[idx] += f.eta.astype(float)
    return H, g


def _block_diagonal(H):
    return np.kron(np.eye(len(H) // 6), np.ones((6, 6))) * H + 1e-6 * np.eye(len(H))


def _within_per_half(got: np.ndarray, want: np.ndarray, frac: float) -> bool:
    """6-vectors [ρ, φ] that agree within `frac` of each half's largest entry of `want` (the wire's 8-bit halves,
    wire.pack_q6, keep each message's vector within 1/127 of its half's largest; an iteration sums and
    recurs on them)."""
    return all(np.abs(got[h] - want[h]).max() <= frac * np.abs(want[h]).max() for h in (slice(0, 3), slice(3, 6)))


def test_the_chebyshev_solve_is_the_preconditioned_iteration_of_the_summed_factors():
    """Each pose takes the block of the Chebyshev iteration of H δ = g (H, g the sums of the factors),
    preconditioned by its own block of H, that a central solver would compute, the reference's pose too (the
    free gauge), up to the messages' rounding (2 % of the step); it moves only in the epoch's last iteration, by its
    step followed by the world motion that takes the reference back, and the reference does not move."""
    m, lam = 7, (0.05, 3.0)
    nodes, T_cw, factors, during = _chebyshev_network(m, lam)
    H, g = _summed_system(factors)
    D = _block_diagonal(H)
    x, d, rho = np.zeros(len(g)), np.zeros(len(g)), 0.0
    for k in range(m):
        d, rho = factor_math.chebyshev_step(k, np.linalg.solve(D, g - H @ x), d, rho, *lam)
        x = x + d
    W = se3.inverse(T_cw[0]) @ se3.exp(-x[:6]) @ T_cw[0]
    # sampled every 0.25 s: still where they were before the last iteration's start (1 s before the epoch's end)
    assert all(np.allclose(p[i], se3.inverse(T_cw[i])) for p in during[:-4] for i in nodes)
    assert np.allclose(nodes[0].pose.state.T_world_cam, se3.inverse(T_cw[0]))
    assert np.abs(x[:6]).max() > 1e-6  # the reference's own step is not nil
    for i in (1, 2, 3):
        assert nodes[i].pose.state.source == FACTORS
        expected = se3.exp(x[6 * i:6 * i + 6]) @ T_cw[i] @ W
        got = se3.inverse(nodes[i].pose.state.T_world_cam)
        assert _within_per_half(se3.log(got @ se3.inverse(T_cw[i])), se3.log(expected @ se3.inverse(T_cw[i])),
                                0.02), i
        assert not nodes[i].counters.get("factor_gauge_missing")


def test_the_chebyshev_solve_converges_to_the_gauss_newton_step():
    """With the interval holding the non-zero part of the preconditioned spectrum, 40 iterations reach the
    Gauss-Newton step with the reference fixed, H⁻¹g on the other poses (within 1 % of the step: the messages'
    rounding): the factors' optimum is the fixed point, whatever each factor's share of the gradient, and the gauge
    only removes the rigid motion the free iteration leaves."""
    _, _, factors0, _ = _chebyshev_network(2, (0.05, 3.0))
    H, g = _summed_system(factors0)
    ev = np.linalg.eigvals(np.linalg.solve(_block_diagonal(H), H)).real
    ev = ev[ev > 1e-6]
    assert np.sum(np.linalg.eigvalsh(H) < 1e-6 * np.abs(H).max()) == 6  # the gauge
    nodes, T_cw, _, _ = _chebyshev_network(40, (0.9 * ev.min(), 1.1 * ev.max()))
    x = np.linalg.solve(H[6:, 6:], g[6:])
    for i in (1, 2, 3):
        step = se3.log(se3.inverse(nodes[i].pose.state.T_world_cam) @ se3.inverse(T_cw[i]))
        assert _within_per_half(step, x[6 * (i - 1):6 * i], 0.01), i


def _waiting(node, epoch: int):
    ps = node.pose.state
    ps.reference, ps.T_world_cam = 0, se3.exp(np.r_[0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    T_cw = se3.inverse(ps.T_world_cam)
    node.factors.state.pending = PendingStep(epoch, se3.exp(np.full(6, 0.001)) @ T_cw, T_cw, 2.0 * np.eye(6))
    return ps.T_world_cam.copy()


def test_a_pose_that_misses_the_gauge_stays():
    """A pose's step waits for the reference's world motion; one that has not come when the next epoch's factors
    are linearised is dropped, and counted. A gauge of another reference is neither used nor relayed; each gauge
    is relayed once, not back to its sender."""
    node = _node(2)
    before = _waiting(node, 7)
    node.handle(Tick(2 * node.config.factors.epoch_s))  # the next epoch starts
    assert node.factors.state.pending is None and node.counters["factor_gauge_missing"] == 1
    assert np.array_equal(node.pose.state.T_world_cam, before)
    before = _waiting(node, 8)
    out = node.handle(MessageReceived(61.0, 1, wire.encode(wire.GaugeMsg(1, 1, 8, np.zeros(6)))))
    assert not [o for o in out if isinstance(o, Unicast)] and node.counters["gauge_other_reference"] == 1
    assert np.array_equal(node.pose.state.T_world_cam, before)
    node.factors.state.links = {1, 3}
    out = node.handle(MessageReceived(61.0, 1, wire.encode(wire.GaugeMsg(1, 0, 8, np.zeros(6)))))
    assert sorted(o.dst for o in out if isinstance(o, Unicast)) == [3]  # relayed once, not back to its sender
    assert node.factors.state.pending is None and not np.array_equal(node.pose.state.T_world_cam, before)
    again = node.handle(MessageReceived(61.1, 3, wire.encode(wire.GaugeMsg(3, 0, 8, np.zeros(6)))))
    assert not [o for o in again if isinstance(o, Unicast)]


def test_a_step_waiting_for_its_gauge_survives_a_restart():
    """Snapshot and restore between a pose's last Chebyshev step and its gauge: the twin takes the same move and
    relays the gauge to the same links."""
    import json

    node = _node(2)
    _waiting(node, 9)
    node.factors.state.links, node.factors.state.gauges = {1, 3, 4}, {8: np.full(6, 1e-4)}
    twin = restore_node(json.loads(json.dumps(node.snapshot())))
    gauge = wire.encode(wire.GaugeMsg(1, 0, 9, np.r_[0.0, 0.0, 0.002, 0.0, 0.001, 0.0]))
    a, b = node.handle(MessageReceived(2.0, 1, gauge)), twin.handle(MessageReceived(2.0, 1, gauge))
    assert [(o.dst, o.payload) for o in a if isinstance(o, Unicast)] == [
        (o.dst, o.payload) for o in b if isinstance(o, Unicast)] and len(a) >= 2
    assert node.pose.state.source == FACTORS and state.equal(node.state, twin.state)
    assert twin.factors.state.pending is None


def test_poses_move_only_when_an_epoch_ends():
    """Every epoch runs the Chebyshev solve (its diagonal blocks at iteration 0, then 6-vectors each way); the
    estimate a node publishes changes only when an epoch ends (in its last iteration). Observed at the radio and at the
    node, in the cluster approach."""
    log = _FactorLog()
    fc = NodeConfig.build("cluster").factors
    epoch_s = fc.epoch_s
    run_network(dataset_from_scenario("tiny8", 0, {"wand.duration_s": 400.0}),
                RunOptions(approach="cluster", radio=RadioConfig(range_m=6.0), settle_s=20.0, sample_s=1.0),
                observer=log)
    assert {type(m) for _, m in log.msgs} == {wire.FactorMsg, wire.SolveStepMsg}
    assert {m.kind for _, m in log.msgs if isinstance(m, wire.SolveStepMsg)} == {0, 1}
    last = epoch_s - fc.cheb_interval_s  # the last iteration's start: its step comes once its gradients are in
    changes = [t % epoch_s for seq in log.published.values()
               for (_, a, ok), (t, b, now) in itertools.pairwise(seq)
               if ok[0] == FACTORS and now == ok and not np.array_equal(a, b)]  # (a new reference starts afresh)
    assert changes and all(last - 1e-6 <= u <= last + 0.5 * fc.cheb_interval_s + 1.0 for u in changes), sorted(changes)
