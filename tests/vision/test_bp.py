"""Belief propagation over cluster estimates (camnet/vision/bp.py) on synthetic networks with exact information.

The network: cameras along a facade, looking at it (yaw within ±40°, so every rotation vector in the world frame
is far from π and the reference fusion below can work in θ coordinates). A cluster is a node and its
vision-graph neighbours; its estimate is the truth plus Gaussian noise drawn from a known, correlated covariance,
re-expressed in a random similarity frame. Its information is that covariance's inverse with the similarity
eliminated (a Schur complement over the 7 gauge directions at the estimate), so it is exact to first order and
free along the gauge, as a bundle adjustment's normal matrix with the structure eliminated is.

The reference ("exact centralised fusion") is written here independently of bp's tangent machinery: the product of
all clusters' Gaussians in one frame, in θ coordinates, each cluster mapped by its best-fit similarity, by
Gauss-Newton with the global gauge fixed by the least-norm step.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from camnet.errors import CalibrationError, InputError
from camnet.vision import bp
from camnet.vision.cluster_types import ClusterEstimate

SIG_ROT_RAD = 3e-3
SIG_CENTRE_M = 0.03  # the facade network's scene scale is ~ 5 m
SIG_F_PX = 5.0


# ------------------------------------------------------------------------------------------------
# synthetic network (θ maps written here, not taken from bp)
# ------------------------------------------------------------------------------------------------
def facade(n: int, seed: int) -> np.ndarray:
    """Ground truth θ (n, 7): centres along x, 8 m in front of a facade at z = 6, looking at it."""
    rng = np.random.default_rng(seed)
    theta = np.empty((n, 7))
    for k in range(n):
        C = np.array([1.5 * (k - (n - 1) / 2), rng.normal(0, 0.3), -2.0 + rng.normal(0, 0.3)])
        target = np.array([0.6 * C[0] + rng.normal(0, 0.5), rng.normal(0, 0.5), 6.0])
        z = (target - C) / np.linalg.norm(target - C)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R_cw = np.stack([x, np.cross(z, x), z])  # rows: camera axes in the world
        R_cw = Rotation.from_rotvec([0, 0, rng.normal(0, 0.05)]).as_matrix() @ R_cw
        theta[k, :3] = Rotation.from_matrix(R_cw).as_rotvec()
        theta[k, 3:6] = C
        theta[k, 6] = 800.0 + rng.normal(0, 40)
    return theta


def sim_theta(s: float, R: np.ndarray, t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """θ in the frame X' = s R X + t."""
    out = theta.copy()
    out[:, :3] = (Rotation.from_rotvec(theta[:, :3]) * Rotation.from_matrix(R).inv()).as_rotvec()
    out[:, 3:6] = s * theta[:, 3:6] @ R.T + t
    return out


def numeric_jacobian(f, theta: np.ndarray, h: float = 1e-6) -> np.ndarray:
    x = theta.reshape(-1)
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f((x + e).reshape(theta.shape)) - f((x - e).reshape(theta.shape))).reshape(-1) / (2 * h))
    return np.stack(cols, axis=1)


def gauge_theta(theta: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """(7m × 7) θ-coordinate directions of the similarity action at θ, by central differences."""
    cols = []
    for a in range(7):
        def act(eps, a=a):
            rho, tau, sig = np.zeros(3), np.zeros(3), 0.0
            if a < 3:
                rho[a] = eps
            elif a < 6:
                tau[a - 3] = eps
            else:
                sig = eps
            return sim_theta(np.exp(sig), Rotation.from_rotvec(rho).as_matrix(), tau, theta).reshape(-1)
        cols.append((act(h) - act(-h)) / (2 * h))
    return np.stack(cols, axis=1)


def eliminate_gauge(L: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Information with an unknown similarity (flat prior) marginalised: null along G."""
    LG = L @ G
    return L - LG @ np.linalg.solve(G.T @ LG, LG.T)


def random_similarity(rng) -> tuple[float, np.ndarray, np.ndarray]:
    return float(np.exp(rng.uniform(-1, 1))), Rotation.random(random_state=rng).as_matrix(), rng.normal(0, 5, 3)


def make_cluster(truth: np.ndarray, owner: int, cams: list[int], rng, noise: float = 1.0) -> ClusterEstimate:
    m = len(cams)
    n = 7 * m
    sig = noise * np.tile([SIG_ROT_RAD] * 3 + [SIG_CENTRE_M] * 3 + [SIG_F_PX], m)
    A = rng.normal(size=(n, n))
    cov = sig[:, None] * (A @ A.T / n + 0.3 * np.eye(n)) * sig[None, :]
    noisy = truth[cams] + (np.linalg.cholesky(cov) @ rng.normal(size=n)).reshape(m, 7)
    L_world = eliminate_gauge(np.linalg.inv(cov), gauge_theta(noisy))
    s, R, t = random_similarity(rng)
    J = numeric_jacobian(lambda th: sim_theta(s, R, t, th), noisy)
    Jinv = np.linalg.inv(J)
    info = Jinv.T @ L_world @ Jinv
    return ClusterEstimate(owner, tuple(cams), sim_theta(s, R, t, noisy), 0.5 * (info + info.T),
                           np.zeros((0, 3)), 0.5, "free")


def network(n: int, hops: int, seed: int, noise: float = 1.0) -> tuple[np.ndarray, list[ClusterEstimate]]:
    """Truth and one cluster per node: the node and its neighbours within `hops` along the facade; every noise
    level multiplied by `noise`."""
    truth = facade(n, seed)
    rng = np.random.default_rng(seed + 1000)
    ests = [make_cluster(truth, k, list(range(max(0, k - hops), min(n, k + hops + 1))), rng, noise)
            for k in range(n)]
    return truth, ests


def exact_fusion(ests: list[ClusterEstimate], theta0: np.ndarray, iterations: int = 30
                 ) -> tuple[np.ndarray, np.ndarray]:
    """argmin Σ_i ‖θ_{C_i} − g_i(θ̂_i)‖²_{Λ_i mapped by g_i}: the product of the clusters' Gaussians in one frame,
    g_i the best-fit similarity of cluster i onto θ (relinearised each step; its θ and information maps are
    checked against finite differences in test_theta_and_information_maps_follow_the_similarity). Returns θ and
    the joint information."""
    theta = theta0.copy()
    N = len(theta)
    for _ in range(iterations):
        H, b = np.zeros((7 * N, 7 * N)), np.zeros(7 * N)
        for e in ests:
            cams = list(e.cameras)
            rows = (7 * np.array(cams)[:, None] + np.arange(7)).reshape(-1)
            g = bp.align_similarity(e.theta, theta[cams])
            Lg = g.apply_information(e.theta, e.info)
            H[np.ix_(rows, rows)] += Lg
            b[rows] += Lg @ (g.apply_theta(e.theta) - theta[cams]).reshape(-1)
        Q, _ = np.linalg.qr(gauge_theta(theta))
        kappa = np.trace(H) / len(H)
        step = np.linalg.solve(H + kappa * Q @ Q.T, b - Q @ (Q.T @ b))
        theta = theta + step.reshape(N, 7)
        if np.abs(step).max() < 1e-12:
            break
    return theta, H


def deviation(ests, theta_ref: np.ndarray) -> np.ndarray:
    """Largest |centre| (ref units), rotation (rad) and focal (px) deviation of any cluster's estimate from
    theta_ref, each cluster aligned onto it by a 7-dof fit."""
    worst = np.zeros(3)
    for e in ests:
        cams = list(e.cameras)
        th = bp.align_similarity(e.theta, theta_ref[cams]).apply_theta(e.theta)
        ang = (Rotation.from_rotvec(th[:, :3]) * Rotation.from_rotvec(theta_ref[cams, :3]).inv()).magnitude()
        worst = np.maximum(worst, [np.linalg.norm(th[:, 3:6] - theta_ref[cams, 3:6], axis=1).max(), ang.max(),
                                   np.abs(th[:, 6] - theta_ref[cams, 6]).max()])
    return worst


def schur(H: np.ndarray, keep: np.ndarray) -> np.ndarray:
    rest = np.setdiff1d(np.arange(len(H)), keep)
    return H[np.ix_(keep, keep)] - H[np.ix_(keep, rest)] @ np.linalg.solve(H[np.ix_(rest, rest)], H[np.ix_(rest, keep)])


# ------------------------------------------------------------------------------------------------
# frame alignment and the maps
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("m", [2, 3, 6])
def test_alignment_recovers_a_known_similarity_exactly(m):
    rng = np.random.default_rng(m)
    theta_src = facade(m, seed=m)
    theta_src = sim_theta(*random_similarity(rng), theta_src)  # rotations anywhere, some near π
    s, R, t = random_similarity(rng)
    g = bp.align_similarity(theta_src, sim_theta(s, R, t, theta_src))
    assert abs(g.scale / s - 1) < 1e-12
    assert np.abs(g.R_dst_src - R).max() < 1e-12
    assert np.abs(g.t_dst_src - t).max() < 1e-10 * (1 + np.abs(t).max())
    # the inverse and composition close the loop
    back = g.inverse().compose(g)
    assert abs(back.scale - 1) < 1e-12 and np.abs(back.R_dst_src - np.eye(3)).max() < 1e-12
    assert np.abs(back.t_dst_src).max() < 1e-10


def test_theta_and_information_maps_follow_the_similarity():
    rng = np.random.default_rng(5)
    theta = sim_theta(*random_similarity(rng), facade(4, seed=5))
    s, R, t = random_similarity(rng)
    g = bp.Similarity(s, R, t)
    mapped = g.apply_theta(theta)
    same = sim_theta(s, R, t, theta)
    assert np.abs(mapped[:, 3:] - same[:, 3:]).max() < 1e-9
    ang = (Rotation.from_rotvec(mapped[:, :3]) * Rotation.from_rotvec(same[:, :3]).inv()).magnitude()
    assert ang.max() < 1e-12
    J_num = numeric_jacobian(lambda th: sim_theta(s, R, t, th), theta)
    J = g.theta_jacobian(theta)
    assert np.abs(J - J_num).max() < 1e-6 * np.abs(J_num).max()
    A = rng.normal(size=(28, 28))
    info = A @ A.T
    Jinv = np.linalg.inv(J_num)
    assert np.allclose(g.apply_information(theta, info), Jinv.T @ info @ Jinv, rtol=1e-6,
                       atol=1e-9 * np.abs(info).max())


def test_gauge_free_information_accepts_free_and_fixed_gauges():
    _, ests = network(6, 1, seed=11)
    e = ests[2]  # cameras 1, 2, 3
    free = bp.free_gauge_information(e.theta, e.info)
    assert np.linalg.norm(free - e.info) < 1e-8 * np.linalg.norm(e.info)
    # the same cluster with its gauge fixed in the solve: the owner's ω, C and one coordinate of camera 3's centre
    # held, their rows and columns zero (the information restricted to the fixed slice)
    fixed_rows = [7, 8, 9, 10, 11, 12, 17]
    keep = np.setdiff1d(np.arange(21), fixed_rows)
    info_fixed = np.zeros_like(e.info)
    info_fixed[np.ix_(keep, keep)] = e.info[np.ix_(keep, keep)]
    back = bp.free_gauge_information(e.theta, info_fixed)
    assert np.linalg.norm(back - e.info) < 1e-6 * np.linalg.norm(e.info)
    with pytest.raises(CalibrationError, match="no 7-dimensional null space"):
        bp.free_gauge_information(e.theta, e.info + 1e-3 * np.trace(e.info) * np.eye(21))  # a gauge prior
    short = e.info.copy()
    short[:, 20] = short[20, :] = 0.0  # camera 3's focal length undetermined
    with pytest.raises(CalibrationError, match="more than the 7 gauge directions"):
        bp.free_gauge_information(e.theta, short)


# ------------------------------------------------------------------------------------------------
# belief propagation
# ------------------------------------------------------------------------------------------------
def test_tree_full_bp_reaches_the_exact_centralised_fusion():
    """A path vision graph: clusters {k-1, k, k+1}, adjacent when they share 2 cameras: a chain (a tree, with the
    running intersection property). BP's fixed point and the product of the Gaussians differ only at second order
    in the noise (each maps information by similarities fitted to noisy cameras, and fits them differently): the
    deviation ratio below measured 0.080 / 0.0070 / 0.00069 (centre) at noise × 1 / 0.1 / 0.01, the information's
    1.4e-3 / 1.3e-4 / 1.3e-5. Here at noise × 0.005 (measured 3.4e-4 and 6.6e-6)."""
    truth, ests = network(8, 1, seed=3, noise=0.005)
    exact, H = exact_fusion(ests, truth)
    run = bp.run_bp_report(ests, variant="full", iterations=100, tol=1e-10, damping=1.0)  # a tree needs none
    assert run.converged
    refined = list(run.estimates.values())
    before, after = deviation(ests, exact), deviation(refined, exact)
    assert np.all(after <= 1e-3 * before), (before, after)
    # the beliefs are the exact joint's marginals over their cameras
    for e in refined:
        cams = list(e.cameras)
        rows = (7 * np.array(cams)[:, None] + np.arange(7)).reshape(-1)
        info = bp.align_similarity(e.theta, exact[cams]).apply_information(e.theta, e.info)
        marg = schur(H, rows)
        assert np.linalg.norm(info - marg) < 1e-4 * np.linalg.norm(marg)


@pytest.fixture(scope="module")
def loopy():
    """10 cameras, vision-graph neighbours within 2 along the facade: clusters of up to 5, each adjacent to up to
    6 others over 2-4 shared cameras."""
    truth, ests = network(10, 2, seed=7)
    return truth, ests, bp.consistency(ests)


@pytest.mark.parametrize("variant", ["full", "diagonal"])
def test_loopy_bp_converges_and_makes_the_clusters_consistent(loopy, variant):
    truth, ests, spread0 = loopy
    t0 = time.process_time()
    run = bp.run_bp_report(ests, variant=variant)
    cpu_s = time.process_time() - t0
    assert run.converged and run.iterations < bp.MAX_ITERATIONS
    refined = list(run.estimates.values())
    spread1 = bp.consistency(refined)
    factors = bp.spread_reduction(spread0, spread1)
    # the paper's 15 real images: 6 (centre), 2 (rotation), 1.5 (focal); a converged fixed point agrees on every
    # shared camera, so here the spread falls to the stopping rule's level (measured 250-16000x)
    assert min(factors) > 50, factors
    ref_truth = {k: truth[k] for k in range(len(truth))}
    acc0, acc1 = bp.compare_to_reference(ests, ref_truth), bp.compare_to_reference(refined, ref_truth)
    assert acc1.centre_rel < acc0.centre_rel and acc1.rotation_rad < acc0.rotation_rad
    assert acc1.focal_px < acc0.focal_px
    print(f"\n{variant}: {run.iterations} iterations, {cpu_s:.2f} s CPU; spread factors centre {factors[0]:.0f}, "
          f"rotation {factors[1]:.0f}, focal {factors[2]:.0f}; centre error vs truth {acc0.centre_rel:.2e} -> "
          f"{acc1.centre_rel:.2e} of scene scale")


def test_node_by_node_messages_in_any_order_reach_the_same_fixed_point():
    """The brain-side API as a daemon would drive it: one ClusterBP per node, messages delivered one at a time in
    a random order, each receiver updating on every message; on a tree the fixed point is the lockstep one (up to
    each cluster's position along its gauge, which the schedule changes and which moves the fixed point only at
    second order in the noise: hence the small noise)."""
    _, ests = network(5, 1, seed=9, noise=0.01)
    graph = bp.cluster_graph(ests)
    by = {e.owner: e for e in ests}
    nodes = {o: bp.ClusterBP(by[o], {j: by[j].cameras for j in graph[o]}) for o in by}
    edges = [(i, j) for i in graph for j in graph[i]]
    rng = np.random.default_rng(0)
    for _ in range(15):
        for k in rng.permutation(len(edges)):
            i, j = edges[k]
            nodes[j].take_message(nodes[i].message_for(j))
            nodes[j].update()
    sync = bp.run_bp_report(ests, iterations=200, tol=1e-10).estimates
    def centre_err(e: ClusterEstimate, ref: ClusterEstimate) -> float:
        return float(np.abs(bp.align_similarity(e.theta, ref.theta).apply_theta(e.theta)[:, 3:6]
                            - ref.theta[:, 3:6]).max())

    for o, node in nodes.items():
        assert centre_err(node.estimate(), sync[o]) < 1e-3 * centre_err(by[o], sync[o]), o


# ------------------------------------------------------------------------------------------------
# bad inputs
# ------------------------------------------------------------------------------------------------
def test_bad_inputs_are_refused_clearly():
    _, ests = network(6, 1, seed=2)
    e = ests[2]
    with pytest.raises(CalibrationError, match="needs ≥ 2 shared cameras"):
        bp.align_similarity(e.theta[:1], e.theta[:1])
    with pytest.raises(CalibrationError, match="must hold the same cameras"):
        bp.align_similarity(e.theta, e.theta[:2])
    with pytest.raises(CalibrationError, match=r"\(m, 7\)"):
        bp.align_similarity(e.theta[:, :6], e.theta[:, :6])
    with pytest.raises(CalibrationError, match="do not fit 3 cameras"):
        ClusterEstimate(e.owner, e.cameras, e.theta, e.info[:14, :14], e.points_world, e.rms_px)
    # two clusters sharing a single camera cannot be aligned
    a = ClusterEstimate(1, (0, 1, 2), ests[1].theta, ests[1].info, e.points_world, 0.5)
    b = ClusterEstimate(4, (2, 3, 4), ests[3].theta, ests[3].info, e.points_world, 0.5)
    with pytest.raises(CalibrationError, match="fewer than 2 cameras with every other cluster"):
        bp.run_bp([a, b], iterations=5)
    with pytest.raises(CalibrationError, match="shares 1 camera"):
        bp.ClusterBP(a, {4: b.cameras})
    with pytest.raises(CalibrationError, match="two cluster estimates of owner"):
        bp.run_bp([ests[1], ests[1]])
    with pytest.raises(InputError, match="variant 'sparse'"):
        bp.run_bp(ests, variant="sparse")
    # a neighbour's malformed message is its error, raised clearly
    graph = bp.cluster_graph(ests)
    n2 = bp.ClusterBP(ests[2], {j: ests[j].cameras for j in graph[2]})
    n3 = bp.ClusterBP(ests[3], {j: ests[j].cameras for j in graph[3]})
    msg = n3.message_for(2)
    bad = bp.BPMessage(msg.sender, msg.receiver, msg.variant, msg.cameras, msg.theta, msg.info[:7, :7], msg.eta)
    with pytest.raises(CalibrationError, match="do not fit"):
        n2.take_message(bad)
    with pytest.raises(CalibrationError, match="the clusters share"):
        n2.take_message(bp.BPMessage(3, 2, "full", (2, 3, 4), msg.theta, msg.info, msg.eta))
    with pytest.raises(CalibrationError, match="variant 'diagonal'"):
        n2.take_message(bp.BPMessage(3, 2, "diagonal", msg.cameras, msg.theta, msg.info, msg.eta))
