"""Benchmark: how fast the distributed pose-graph fusion converges, against the exact pose-graph optimum.

Estimates every radio-range pair edge of a scenario from all its shared two-LED frames (`estimate_pair`, the ML
two-view adjustment), initialises every camera along a breadth-first chain from camera 0, then runs synchronous
sweeps of the per-node fusion (camnet.node.fusion, as the p2p node does) with two weightings:

* `edge`: each candidate weighted by its edge's information alone (the Jacobi iteration of the pose graph),
* `full`: weighted by edge ⊕ the neighbour's covariance-intersection covariance (what the p2p node does),

and prints the translation / rotation RMSE (camera 0's frame, no fit) per sweep next to the exact pose-graph
optimum (Gauss–Newton on all poses at once, camera 0 fixed) in the same process.

    .venv/bin/python tests/bench/bench_pose_graph.py --scenario cube50 --sweeps 80 [--cache /tmp/edges.pkl]
"""

from __future__ import annotations

import argparse
import pickle
import time
from collections import deque
from pathlib import Path

import numpy as np

from camnet.calib.twoview import PairFailure, estimate_pair
from camnet.geometry import se3
from camnet.node import fusion
from camnet.world.scenarios import build_scenario


def edges_of(sc, range_m: float, min_frames: int) -> dict:
    ids = list(sc.camera_ids)
    f = sc.observations()[0].wand_frames()
    centre = {c: sc.T_world_cam[c][:3, 3] for c in ids}
    edges = {}
    for i, a in enumerate(ids):
        for j in range(i + 1, len(ids)):
            b = ids[j]
            ts = sorted(f[a].keys() & f[b].keys())
            if np.linalg.norm(centre[a] - centre[b]) > range_m or len(ts) < min_frames:
                continue
            try:
                est = estimate_pair(sc.intrinsics[a], sc.intrinsics[b], np.stack([f[a][t] for t in ts]),
                                    np.stack([f[b][t] for t in ts]), sc.wand_length_m, rng=np.random.default_rng(1))
            except PairFailure:
                continue
            edges[(i, j)] = (est.T_cam_i_cam_k, est.cov)
    return edges


def cached_edges(sc, range_m: float, min_frames: int, cache: Path | None) -> dict:
    """edges_of, read from the pickle `cache` when it exists, else computed (and written there if given)."""
    if cache and cache.exists():
        return pickle.loads(cache.read_bytes())
    edges = edges_of(sc, range_m, min_frames)
    if cache:
        cache.write_bytes(pickle.dumps(edges))
    return edges


def chain_init(edges: dict, n: int, T_world_0: np.ndarray) -> dict:
    """T_world_cam of every camera reached from camera 0 along a breadth-first chain of the edges."""
    adj: dict[int, dict] = {i: {} for i in range(n)}
    for (i, j), (Tij, _) in edges.items():
        adj[i][j] = Tij
        adj[j][i] = se3.inverse(Tij)
    chain = {0: T_world_0}
    q = deque([0])
    while q:
        i = q.popleft()
        for k, Tik in adj[i].items():
            if k not in chain:
                chain[k] = chain[i] @ Tik
                q.append(k)
    return chain


def rmse(T: dict, truth: list) -> tuple[float, float]:
    e = [se3.distance(T[j], truth[j]) for j in T if j]
    return float(np.sqrt(np.mean([a**2 for a, _ in e]))), float(np.degrees(np.sqrt(np.mean([b**2 for _, b in e]))))


def exact_optimum(edges: dict, T0: dict, n: int, iterations: int = 15) -> dict:
    T = dict(T0)
    W = {k: np.linalg.inv(cov) for k, (_, cov) in edges.items()}

    def r(Ti, Tj, Tij):
        return se3.log(Tij @ se3.inverse(se3.inverse(Ti) @ Tj))

    for _ in range(iterations):
        H = np.zeros((6 * n, 6 * n))
        g = np.zeros(6 * n)
        for (i, j), (Tij, _) in edges.items():
            if i not in T or j not in T:
                continue
            e = r(T[i], T[j], Tij)
            J = np.zeros((6, 12))
            for a in range(6):
                dx = np.zeros(6)
                dx[a] = 1e-6
                J[:, a] = (r(se3.exp(dx) @ T[i], T[j], Tij) - e) / 1e-6
                J[:, 6 + a] = (r(T[i], se3.exp(dx) @ T[j], Tij) - e) / 1e-6
            idx = np.r_[6 * i:6 * i + 6, 6 * j:6 * j + 6]
            H[np.ix_(idx, idx)] += J.T @ W[(i, j)] @ J
            g[idx] += J.T @ W[(i, j)] @ e
        free = [q for q in range(1, n) if q in T]
        sel = np.concatenate([np.arange(6 * q, 6 * q + 6) for q in free])
        dx = -np.linalg.solve(H[np.ix_(sel, sel)], g[sel])
        for m, q in enumerate(free):
            T[q] = se3.exp(dx[6 * m:6 * m + 6]) @ T[q]
        if np.linalg.norm(dx) < 1e-9:
            break
    return T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--range-m", type=float, default=10.0)
    ap.add_argument("--min-frames", type=int, default=40)
    ap.add_argument("--sweeps", type=int, default=80)
    ap.add_argument("--cache", type=Path, help="pickle of the edges (computed once, then reused)")
    a = ap.parse_args()
    sc = build_scenario(a.scenario, a.seed)
    n = len(sc.camera_ids)
    t0 = time.perf_counter()
    edges = cached_edges(sc, a.range_m, a.min_frames, a.cache)
    print(f"{len(edges)} edges in {time.perf_counter() - t0:.0f} s")
    ref = se3.inverse(sc.T_world_cam[sc.camera_ids[0]])
    truth = [ref @ sc.T_world_cam[c] for c in sc.camera_ids]
    adj: dict[int, dict] = {i: {} for i in range(n)}
    for (i, j), (Tij, cov) in edges.items():
        adj[i][j] = (Tij, cov)
        adj[j][i] = (se3.inverse(Tij), se3.inverse_cov(Tij, cov))
    chain = chain_init(edges, n, truth[0])
    opt = rmse(exact_optimum(edges, chain, n), truth)
    print(f"chain initialisation {rmse(chain, truth)[0] * 1e3:.1f} mm; exact pose-graph optimum "
          f"{opt[0] * 1e3:.1f} mm / {opt[1]:.3f}°")
    runs = {}
    for weighting in ("edge", "full"):
        T = dict(chain)
        P = {i: (np.zeros((6, 6)) if i == 0 else np.eye(6)) for i in T}
        hist = []
        for _ in range(a.sweeps):
            src, srcP = dict(T), dict(P)
            for i in T:
                if i == 0:
                    continue
                Cs, infos, fulls = [], [], []
                for k, (Tik, cov) in adj[i].items():
                    if k in src:
                        C, cov_e, cov_f = fusion.candidate_from_neighbour(src[k], srcP[k], Tik, cov)
                        Cs.append(C)
                        infos.append(fusion.safe_inv(cov_e))
                        fulls.append(cov_f)
                w = infos if weighting == "edge" else [fusion.safe_inv(F) for F in fulls]
                T[i], _ = fusion.fuse_se3(Cs, w, src[i])
                P[i] = fusion.covariance_intersection(fulls)
            hist.append(rmse(T, truth))
        runs[weighting] = hist
    print("sweep  edge-weights mm (deg)   full-weights mm (deg)   full / optimum")
    for s in (1, 2, 5, 10, 20, 40, 80, 120, 200):
        if s <= a.sweeps:
            e, f = runs["edge"][s - 1], runs["full"][s - 1]
            print(f"{s:5d}  {e[0] * 1e3:8.1f} ({e[1]:.3f})      {f[0] * 1e3:8.1f} ({f[1]:.3f})      "
                  f"{f[0] / opt[0]:.2f}")


if __name__ == "__main__":
    main()
