"""Benchmark (prototype): Gaussian belief propagation on neighbourhood factors, against the central solve.

Each node owns the multi-view frames in which it is the lowest-numbered observer among itself and its radio
neighbours (so each sighting counts once), keeps at most `--capacity` of its frames, and turns its owned frames
into one factor over its own and its neighbours' poses: the wand structure eliminated by the Schur complement
(the central solve's reduced camera system restricted to those frames). Synchronous GBP iterations then pass
6-dof Gaussian messages between factors and poses, relinearising every factor at the poses' current means.

Printed: RMSE per iteration, the optimum of the same factors (one bundle adjustment over all owned frames), and
the central solve on every frame.

    .venv/bin/python tests/bench/bench_factor_gbp.py --iterations 40 [--cache /tmp/edges.pkl]
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

from camnet.calib.bundle import BAState, WandBundleAdjuster, WandObservations
from camnet.geometry import se3
from camnet.sim.scenarios import build_scenario

sys.path.insert(0, str(Path(__file__).parent))
from bench_pose_graph import edges_of


def per_camera_frames(sc):
    obs, _ = sc.observations()
    f = {}
    for c in sc.camera_ids:
        m = obs.camera_id == c
        f[c] = {round(t * 1000): np.stack([a, b]) for t, a, b in zip(obs.timestamp[m], obs.uv1[m], obs.uv2[m],
                                                                    strict=True) if np.isfinite([*a, *b]).all()}
    return f


def owned_factors(sc, f, range_m, capacity, rng, ownership="lowest"):
    ids = list(sc.camera_ids)
    centre = np.stack([sc.T_world_cam[c][:3, 3] for c in ids])
    d = np.linalg.norm(centre[:, None] - centre[None], axis=2)
    nbrs = {i: [j for j in range(len(ids)) if j != i and d[i, j] <= range_m] for i in range(len(ids))}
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


def _cover(f, ids, nbrs, k, t):
    """How many sightings of capture t camera k's node holds (its own and its radio neighbours')."""
    return sum(1 for j in [k, *nbrs[k]] if t in f[ids[j]])


def build_problem(sc, frames_list, scope):
    """WandObservations over the cameras `scope` (list of global indices) for the given frames."""
    idx = {g: k for k, g in enumerate(scope)}
    rc, rf, rl, ruv = [], [], [], []
    for n_f, views in enumerate(frames_list):
        for g, uv in views.items():
            for led in (0, 1):
                rc.append(idx[g])
                rf.append(n_f)
                rl.append(led)
                ruv.append(uv[led])
    obs = WandObservations(np.asarray(rc), np.asarray(rf), np.asarray(rl), np.asarray(ruv, dtype=float))
    cams = [sc.intrinsics[sc.camera_ids[g]] for g in scope]
    return cams, obs, len(frames_list)


def triangulate(cams, obs, n_f, T_cw):
    from camnet.node.local_ba import _ray_midpoints
    P = []
    for led in (0, 1):
        sels = [(c, (obs.cam == c) & (obs.led == led)) for c in range(len(cams))]
        P.append(_ray_midpoints(n_f, ((obs.frame[sel], cams[c], se3.inverse(T_cw[c]), obs.uv[sel])
                                      for c, sel in sels if sel.any())))
    dvec = P[0] - P[1]
    return 0.5 * (P[0] + P[1]), dvec / np.linalg.norm(dvec, axis=1, keepdims=True)


class Factor:
    def __init__(self, sc, frames, sigma_px):
        self.scope = sorted({g for v in frames for g in v})
        cams, obs, n_f = build_problem(sc, frames, self.scope)
        self.L = sc.wand_length_m
        self.struct = WandBundleAdjuster(cams, obs, n_f, self.L, set(range(len(self.scope))))
        self.full = WandBundleAdjuster(cams, obs, n_f, self.L, set())
        self.cams, self.obs, self.n_f = cams, obs, n_f
        self.sigma = sigma_px
        self.m = self.u = None

    def linearize(self, T_cw_global):
        T_cw = np.stack([T_cw_global[g] for g in self.scope])
        if self.m is None:
            self.m, self.u = triangulate(self.cams, self.obs, self.n_f, T_cw)
        st = self.struct.solve(BAState(T_cw, self.m, self.u), sigma_px=self.sigma, max_iterations=4,
                               compute_covariance=False)
        self.m, self.u = st.state.m, st.state.u
        U, V, Wp, gc, gf = self.full._normal_equations(st.state, st.weights)
        S, rhs, _, _ = self.full._reduced_system(U, V, Wp, gc, gf)
        return S / self.sigma**2, rhs / self.sigma**2


def schur_to(Lam, eta, k):
    """Marginal (info form) of block k of a joint Gaussian in information form."""
    n = Lam.shape[0] // 6
    a = np.arange(6 * k, 6 * k + 6)
    r = np.concatenate([np.arange(6 * q, 6 * q + 6) for q in range(n) if q != k]) if n > 1 else np.zeros(0, int)
    if not len(r):
        return Lam, eta
    Lrr = Lam[np.ix_(r, r)]
    Lar = Lam[np.ix_(a, r)]
    X = np.linalg.solve(Lrr, np.c_[Lar.T, eta[r]])
    return Lam[np.ix_(a, a)] - Lar @ X[:, :6], eta[a] - Lar @ X[:, 6]


def rmse(T_cw, truth_cw):
    e = [se3.distance(se3.inverse(T_cw[j]), se3.inverse(truth_cw[j])) for j in range(1, len(truth_cw))]
    return float(np.sqrt(np.mean([a**2 for a, _ in e]))), float(np.degrees(np.sqrt(np.mean([b**2 for _, b in e]))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--range-m", type=float, default=10.0)
    ap.add_argument("--capacity", type=int, default=1000)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--damping", type=float, default=0.0)
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--ownership", choices=("lowest", "coverage", "all"), default="lowest")
    a = ap.parse_args()
    sc = build_scenario(a.scenario, a.seed)
    ids = list(sc.camera_ids)
    n = len(ids)
    ref = se3.inverse(sc.T_world_cam[ids[0]])
    truth_cw = [se3.inverse(ref @ sc.T_world_cam[c]) for c in ids]
    f = per_camera_frames(sc)
    t0 = time.perf_counter()
    factors_frames, _ = owned_factors(sc, f, a.range_m, a.capacity, np.random.default_rng(0),
                                           a.ownership)
    print(f"{len(factors_frames)} factors, {sum(map(len, factors_frames.values()))} owned frames "
          f"({time.perf_counter() - t0:.0f} s)")
    # initialisation: breadth-first chain of two-view edges (as bench_pose_graph)
    if a.cache and a.cache.exists():
        edges = pickle.loads(a.cache.read_bytes())
    else:
        edges = edges_of(sc, a.range_m, 40)
        if a.cache:
            a.cache.write_bytes(pickle.dumps(edges))
    adj: dict[int, dict] = {i: {} for i in range(n)}
    for (i, j), (Tij, _) in edges.items():
        adj[i][j] = Tij
        adj[j][i] = se3.inverse(Tij)
    chain = {0: np.eye(4)}
    q = deque([0])
    while q:
        i = q.popleft()
        for k, Tik in adj[i].items():
            if k not in chain:
                chain[k] = chain[i] @ Tik
                q.append(k)
    T = {g: se3.inverse(chain[g]) for g in range(n)}
    print(f"chain init {rmse(T, truth_cw)[0] * 1e3:.1f} mm")
    # the optimum of the same data: one adjustment over every owned frame
    allframes = [v for fr in factors_frames.values() for v in fr]
    cams, obs, n_f = build_problem(sc, allframes, list(range(n)))
    T_cw0 = np.stack([T[g] for g in range(n)])
    m0, u0 = triangulate(cams, obs, n_f, T_cw0)
    t0 = time.perf_counter()
    res = WandBundleAdjuster(cams, obs, n_f, sc.wand_length_m, {0}).solve(
        BAState(T_cw0, m0, u0), sigma_px=sc.config.sigma_px, compute_covariance=False)
    opt = rmse(res.state.T_cam_world, truth_cw)
    print(f"optimum of the owned frames: {opt[0] * 1e3:.2f} mm / {opt[1]:.4f}° ({time.perf_counter() - t0:.0f} s)")
    F = {i: Factor(sc, fr, sc.config.sigma_px) for i, fr in factors_frames.items()}
    prior_L = {g: np.eye(6) * (1e12 if g == 0 else 1.0) for g in range(n)}
    msg = {(i, g): (np.zeros((6, 6)), np.zeros(6)) for i, fac in F.items() for g in fac.scope}
    for it in range(1, a.iterations + 1):
        t0 = time.perf_counter()
        belief = {g: [prior_L[g].copy(), np.zeros(6)] for g in range(n)}
        for (_, g), (L, e) in msg.items():
            belief[g][0] += L
            belief[g][1] += e
        new = {}
        for i, fac in F.items():
            Lf, ef = fac.linearize(T)
            for k, g in enumerate(fac.scope):
                bL, be = belief[g]
                mL, me = msg[(i, g)]
                s = np.arange(6 * k, 6 * k + 6)
                Lf[np.ix_(s, s)] += bL - mL
                ef[s] += be - me
            for k, g in enumerate(fac.scope):
                bL, be = belief[g]
                mL, me = msg[(i, g)]
                s = np.arange(6 * k, 6 * k + 6)
                L2, e2 = Lf.copy(), ef.copy()
                L2[np.ix_(s, s)] -= bL - mL
                e2[s] -= be - me
                nL, ne = schur_to(L2, e2, k)
                nL = 0.5 * (nL + nL.T)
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
