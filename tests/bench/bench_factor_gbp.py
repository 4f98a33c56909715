"""Benchmark (prototype): Gaussian belief propagation on neighbourhood factors, against the central solve.

Each node owns the multi-view frames in which it is the lowest-numbered observer among itself and its radio
neighbours (so each sighting counts once), keeps at most `--capacity` of its frames, and turns its owned frames
into one factor over its own and its neighbours' poses: the wand structure eliminated by the Schur complement
(the central solve's reduced camera system restricted to those frames). Synchronous GBP iterations then pass
6-dof Gaussian messages between factors and poses, relinearising every factor at the poses' current means.

Printed: RMSE per iteration, the optimum of the same factors (one bundle adjustment over all owned frames), and
the central solve on every frame.

With `--epoch-rounds M` the schedule is the node's (`gbp`, docs/p2p.md): each of `--iterations` epochs
linearises every factor once, runs M synchronous rounds of linear GaBP from empty messages (`--keep-messages`:
carried over from the last epoch instead), then moves every anchored pose to its belief's mean.

    .venv/bin/python tests/bench/bench_factor_gbp.py --iterations 40 [--cache /tmp/edges.pkl]
    .venv/bin/python tests/bench/bench_factor_gbp.py --ownership coverage --epoch-rounds 6 --iterations 6

With `--chebyshev M` each of `--iterations` epochs is the node's Chebyshev solve instead (docs/p2p.md, "The
Chebyshev solve"): M iterations preconditioned by each pose's block, on `--lam-min`/`--lam-max`, then every pose
moves. Both gauges run in the same process: `anchored` (the reference held fixed) and `free` (every pose iterates,
then the world motion that takes the reference back), each with the slowest eigenvalues of D⁻¹H printed.

    .venv/bin/python tests/bench/bench_factor_gbp.py --ownership coverage --chebyshev 20 --iterations 6
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from camnet.calib.bundle import BAState, WandBundleAdjuster
from camnet.geometry import se3
from camnet.node import gbp
from camnet.node.local_ba import frame_observations, wand_start
from camnet.world.scenarios import build_scenario

sys.path.insert(0, str(Path(__file__).parent))
from bench_pose_graph import cached_edges, chain_init


def owned_factors(sc, f, range_m, capacity, rng, ownership="lowest"):
    ids = list(sc.camera_ids)
    centre = np.stack([sc.T_world_cam[c][:3, 3] for c in ids])
    d = np.linalg.norm(centre[:, None] - centre[None], axis=2)
    nbrs = {i: [j for j in range(len(ids)) if j != i and d[i, j] <= range_m] for i in range(len(ids))}
    if ownership == "partition":
        return _partition(f, ids, nbrs, capacity, rng), nbrs
    factors = {}
    for i, c in enumerate(ids):
        ts = sorted(f[c])
        if len(ts) > capacity:
            ts = sorted(rng.choice(ts, capacity, replace=False).tolist())
        frames = []
        for t in ts:
            views = {j: f[ids[j]][t] for j in nbrs[i] if t in f[ids[j]]}
            if not views:
                continue
            if ownership == "lowest":
                own = min(views) > i
            elif ownership == "coverage":  # the observer holding most of the frame's sightings owns it
                own = (_cover(f, ids, nbrs, i, t), -i) > max((_cover(f, ids, nbrs, k, t), -k) for k in views)
            else:
                own = True
            if own:
                views[i] = f[c][t]
                frames.append(views)
        if frames:
            factors[i] = frames
    return factors, nbrs


def _partition(f, ids, nbrs, capacity, rng):
    """Every capture's sightings split into disjoint pieces of ≥ 2, greedily: the node (any node, observer or not)
    that holds most of the sightings not yet taken (its own and its radio neighbours') takes them as one piece,
    with a wand of its own, until no node holds two. Each sighting counts once; a capture's pieces do not share
    their wand. A bound, not a protocol: it needs to know who took what, two hops away."""
    n = len(ids)
    closed = {k: {k, *nbrs[k]} for k in range(n)}
    pieces: dict[int, list] = {}
    for t in sorted(set().union(*(f[c].keys() for c in ids))):
        left = {j for j in range(n) if t in f[ids[j]]}
        while True:
            host = max(range(n), key=lambda k: (len(left & closed[k]), -k))
            piece = left & closed[host]
            if len(piece) < 2:
                break
            pieces.setdefault(host, []).append({j: f[ids[j]][t] for j in piece})
            left -= piece
    return {k: [v[i] for i in sorted(rng.choice(len(v), capacity, replace=False))] if len(v) > capacity else v
            for k, v in pieces.items()}


def _cover(f, ids, nbrs, k, t):
    """How many sightings of capture t camera k's node holds (its own and its radio neighbours')."""
    return sum(1 for j in [k, *nbrs[k]] if t in f[ids[j]])


def problem(sc, frames_list, scope):
    """The bundle adjuster's cameras and rows for `frames_list` over the cameras `scope` (global indices)."""
    obs = frame_observations(frames_list, {g: k for k, g in enumerate(scope)})
    return [sc.intrinsics[sc.camera_ids[g]] for g in scope], obs, len(frames_list)


def rmse(T_cw, truth_cw):
    e = [se3.distance(se3.inverse(T_cw[j]), se3.inverse(truth_cw[j])) for j in range(1, len(truth_cw))]
    return float(np.sqrt(np.mean([a**2 for a, _ in e]))), float(np.degrees(np.sqrt(np.mean([b**2 for _, b in e]))))


def run_epochs(factors_frames, T, cam_of, sc, truth_cw, rounds, epochs, keep, opt) -> None:
    """The node's schedule, synchronous: per epoch one linearisation, `rounds` rounds of GaBP, one move."""
    zero = (np.zeros((6, 6)), np.zeros(6))
    fixed = (gbp.FIXED_INFO * np.eye(6), np.zeros(6))
    fmsg: dict = {}  # (factor, pose) -> (Λ, η)
    vmsg: dict = {}  # (pose, factor) -> (Λ, η)

    def belief(g, without=None):
        L, e = 1e-6 * np.eye(6), np.zeros(6)
        for (f, h), (mL, me) in fmsg.items():
            if h == g and f != without:
                L, e = L + mL, e + me
        return L, e

    for ep in range(1, epochs + 1):
        t0 = time.perf_counter()
        fac = {i: gbp.linearize_factor(cam_of, fr, T, sc.wand_length_m, sc.config.sigma_px)[:3]
               for i, fr in factors_frames.items()}
        if not keep:
            fmsg, vmsg = {}, {}
        for _ in range(rounds):
            for i, (scope, L, e) in fac.items():
                inc = [fixed if g == 0 else belief(g, without=i) if g == i else vmsg.get((g, i), zero)
                       for g in scope]
                for g, m in zip(scope, gbp.factor_messages(L, e, inc), strict=True):
                    fmsg[(i, g)] = m
            for g in T:
                if g:
                    L, e = belief(g)
                    for (f, h), (mL, me) in fmsg.items():
                        if h == g and f != g:
                            vmsg[(g, f)] = (L - mL, e - me)
        moved = {}
        for g in T:
            L, e = belief(g)
            C = np.linalg.inv(L)
            if g and np.trace(C[:3, :3]) < 0.1**2 and np.trace(C[3:, 3:]) < np.radians(1.0) ** 2:
                moved[g] = np.linalg.solve(L, e)
        for g, d in moved.items():
            T[g] = se3.exp(d) @ T[g]
        # carried over (--keep-messages): to first order at the moved poses
        fmsg = {k: (mL, me - mL @ moved.get(k[1], np.zeros(6))) for k, (mL, me) in fmsg.items()}
        vmsg = {k: (mL, me - mL @ moved.get(k[0], np.zeros(6))) for k, (mL, me) in vmsg.items()}
        r = rmse(T, truth_cw)
        print(f"epoch {ep:3d} ({rounds} rounds): {r[0] * 1e3:7.2f} mm / {r[1]:.4f}°  ({r[0] / opt[0]:.2f}× the "
              f"optimum, {len(moved)} poses moved, {time.perf_counter() - t0:.1f} s)", flush=True)


def run_chebyshev(factors_frames, T0, cam_of, sc, truth_cw, m, epochs, lam, opt) -> None:
    """The Chebyshev epochs, synchronous, once with the reference held fixed and once with a free gauge."""
    n = len(T0)
    for gauge in ("anchored", "free"):
        T = dict(T0)
        for ep in range(1, epochs + 1):
            t0 = time.perf_counter()
            H, g = np.zeros((6 * n, 6 * n)), np.zeros(6 * n)
            for frames in factors_frames.values():
                scope, L, e, _ = gbp.linearize_factor(cam_of, frames, T, sc.wand_length_m, sc.config.sigma_px)
                ix = np.concatenate([np.arange(6 * v, 6 * v + 6) for v in scope])
                H[np.ix_(ix, ix)] += L
                g[ix] += e
            k0 = 6 if gauge == "anchored" else 0
            Hf, gf = H[k0:, k0:], g[k0:]
            D = np.kron(np.eye(len(gf) // 6), np.ones((6, 6))) * Hf + 1e-6 * np.eye(len(gf))
            if ep == 1:
                from scipy.linalg import eigh

                ev = eigh(Hf, D, eigvals_only=True, subset_by_index=[0, 8])
                print(f"{gauge}: slowest eigenvalues of D⁻¹H", " ".join(f"{v:.5f}" for v in ev))
            x, d, rho = np.zeros(len(gf)), np.zeros(len(gf)), 0.0
            for k in range(m):
                d, rho = gbp.chebyshev_step(k, np.linalg.solve(D, gf - Hf @ x), d, rho, *lam)
                x = x + d
            x = np.r_[np.zeros(k0), x]
            W = se3.inverse(T[0]) @ se3.exp(-x[:6]) @ T[0]  # the identity when anchored
            T = {v: se3.exp(x[6 * v:6 * v + 6]) @ T[v] @ W for v in range(n)}
            r = rmse(T, truth_cw)
            print(f"{gauge} epoch {ep:3d} ({m} iterations): {r[0] * 1e3:7.2f} mm / {r[1]:.4f}°  ({r[0] / opt[0]:.2f}× "
                  f"the optimum's translation, {r[1] / opt[1]:.2f}× its rotation, {time.perf_counter() - t0:.1f} s)",
                  flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--range-m", type=float, default=10.0)
    ap.add_argument("--capacity", type=int, default=1000)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--damping", type=float, default=0.0)
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--ownership", choices=("lowest", "coverage", "partition", "all"), default="lowest")
    ap.add_argument("--epoch-rounds", type=int, default=0, help="the node's schedule: rounds per epoch")
    ap.add_argument("--keep-messages", action="store_true", help="with --epoch-rounds: carry messages over")
    ap.add_argument("--chebyshev", type=int, default=0, help="Chebyshev epochs of this many iterations, both gauges")
    ap.add_argument("--lam-min", type=float, default=0.003)
    ap.add_argument("--lam-max", type=float, default=4.0)
    a = ap.parse_args()
    sc = build_scenario(a.scenario, a.seed)
    ids = list(sc.camera_ids)
    n = len(ids)
    ref = se3.inverse(sc.T_world_cam[ids[0]])
    truth_cw = [se3.inverse(ref @ sc.T_world_cam[c]) for c in ids]
    f = sc.observations()[0].wand_frames()
    t0 = time.perf_counter()
    factors_frames, _ = owned_factors(sc, f, a.range_m, a.capacity, np.random.default_rng(0),
                                           a.ownership)
    print(f"{len(factors_frames)} factors, {sum(map(len, factors_frames.values()))} owned frames "
          f"({time.perf_counter() - t0:.0f} s)")
    # initialisation: breadth-first chain of two-view edges (as bench_pose_graph)
    edges = cached_edges(sc, a.range_m, 40, a.cache)
    chain = chain_init(edges, n, np.eye(4))
    T = {g: se3.inverse(chain[g]) for g in range(n)}
    print(f"chain init {rmse(T, truth_cw)[0] * 1e3:.1f} mm")
    # the optimum of the same data: one adjustment over every owned frame
    allframes = [v for fr in factors_frames.values() for v in fr]
    cams, obs, n_f = problem(sc, allframes, list(range(n)))
    T_cw0 = np.stack([T[g] for g in range(n)])
    t0 = time.perf_counter()
    res = WandBundleAdjuster(cams, obs, n_f, sc.wand_length_m, {0}).solve(
        BAState(T_cw0, *wand_start(obs, cams, T_cw0, n_f)), sigma_px=sc.config.sigma_px, compute_covariance=False)
    opt = rmse(res.state.T_cam_world, truth_cw)
    print(f"optimum of the owned frames: {opt[0] * 1e3:.2f} mm / {opt[1]:.4f}° ({time.perf_counter() - t0:.0f} s)")
    cam_of = {g: sc.intrinsics[c] for g, c in enumerate(ids)}
    if a.chebyshev:
        run_chebyshev(factors_frames, T, cam_of, sc, truth_cw, a.chebyshev, a.iterations, (a.lam_min, a.lam_max), opt)
        return
    if a.epoch_rounds:
        run_epochs(factors_frames, T, cam_of, sc, truth_cw, a.epoch_rounds, a.iterations, a.keep_messages, opt)
        return
    prior_L = {g: np.eye(6) * (gbp.FIXED_INFO if g == 0 else 1.0) for g in range(n)}
    msg: dict = {}
    for it in range(1, a.iterations + 1):
        t0 = time.perf_counter()
        belief = {g: [prior_L[g].copy(), np.zeros(6)] for g in range(n)}
        for (_, g), (L, e) in msg.items():
            belief[g][0] += L
            belief[g][1] += e
        new = {}
        for i, frames in factors_frames.items():
            scope, Lf, ef, _ = gbp.linearize_factor(cam_of, frames, T, sc.wand_length_m, sc.config.sigma_px)
            zero = (np.zeros((6, 6)), np.zeros(6))
            old_msgs = [msg.get((i, g), zero) for g in scope]
            incoming = [(belief[g][0] - m[0], belief[g][1] - m[1]) for g, m in zip(scope, old_msgs, strict=True)]
            for g, (nL, ne), (mL, me) in zip(scope, gbp.factor_messages(Lf, ef, incoming), old_msgs, strict=True):
                if a.damping:
                    ne = (1 - a.damping) * ne + a.damping * me
                    nL = (1 - a.damping) * nL + a.damping * mL
                new[(i, g)] = (nL, ne)
        msg = new
        belief = {g: [prior_L[g].copy(), np.zeros(6)] for g in range(n)}
        for (_, g), (L, e) in msg.items():
            belief[g][0] += L
            belief[g][1] += e
        for g in range(1, n):
            d = np.linalg.solve(belief[g][0], belief[g][1])
            T[g] = se3.exp(d) @ T[g]
            for (i, h), (L, e) in list(msg.items()):
                if h == g:
                    msg[(i, h)] = (L, e - L @ d)
        r = rmse(T, truth_cw)
        nees = []
        for g in range(1, n):
            e = se3.log(truth_cw[g] @ se3.inverse(T[g]))  # T_true = exp(e) T
            nees.append(float(e @ belief[g][0] @ e))
        print(f"iteration {it:3d}: {r[0] * 1e3:7.2f} mm / {r[1]:.4f}°  ({r[0] / opt[0]:.2f}× optimum, "
              f"belief NEES / 6 {np.median(nees) / 6:.1f} (median), {time.perf_counter() - t0:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
