"""Benchmark of the simulator's numeric kernels on fixed inputs (cube50, seed 0): the median wall and CPU time
of each over repeats, and a checksum of its output so that two commits can be compared for equal results: two
sums to 12 digits, and a hash of the exact bits (equal when the arithmetic is the same operation for operation).
The CPU time is the steadier figure on a shared machine.

Not collected by pytest. Run from the repository root:

    .venv/bin/python tests/bench/bench_kernels.py [--repeats 5] [--only neighbourhood,twoview]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import statistics
import time
from collections.abc import Callable

import numpy as np

from camnet import wire
from camnet.calib.twoview import estimate_pair
from camnet.geometry import se3, so3
from camnet.node import factor_math, fusion
from camnet.node.correspondences import PairSet
from camnet.node.local_ba import neighbourhood_edges, refine_own_pose, resect_own_pose
from camnet.node.marginal import evicted_information
from camnet.world.scenarios import build_scenario

RADIO_RANGE_M = 10.0  # the simulated radio's default range


def _perturb(T: np.ndarray, rng: np.random.Generator, t_sd: float = 0.02, r_sd: float = 0.01) -> np.ndarray:
    return se3.exp(np.r_[rng.normal(0, t_sd, 3), rng.normal(0, r_sd, 3)]) @ T


def _checksum(values) -> str:
    """Two sums to ~12 digits (equal when only rounding differs) and a hash of the exact bits."""
    flat = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])
    digest = hashlib.sha1(np.ascontiguousarray(flat + 0.0).tobytes()).hexdigest()[:12]  # + 0.0: -0 as +0
    flat = flat[np.isfinite(flat)]
    w = np.sin(np.arange(len(flat)) + 1.0)  # order-sensitive
    return f"n={len(flat)} sum|x|={np.sum(np.abs(flat)):.12e} w·x={float(w @ flat):.12e} sha1={digest}"


class Inputs:
    """Everything built once, deterministically, from cube50 seed 0."""

    def __init__(self) -> None:
        sc = build_scenario("cube50", 0)
        self.sc = sc
        obs, _ = sc.observations()
        self.ids = list(sc.camera_ids)
        self.frames = obs.wand_frames()  # {camera: {t_ms: (2, 2)}}
        self.cams = {j: sc.intrinsics[c] for j, c in enumerate(self.ids)}
        self.T_world = {j: sc.T_world_cam[c] for j, c in enumerate(self.ids)}
        self.L = sc.wand_length_m
        centre = {j: T[:3, 3] for j, T in self.T_world.items()}
        # the node with the most frames shared with its radio neighbours
        best = None
        for j in self.cams:
            nb = [k for k in self.cams if k != j and np.linalg.norm(centre[j] - centre[k]) <= RADIO_RANGE_M]
            shared = sum(1 for t in self.frames[self.ids[j]] if any(t in self.frames[self.ids[k]] for k in nb))
            if best is None or shared > best[0]:
                best = (shared, j, nb)
        _, self.own, self.nbrs = best
        own_f = self.frames[self.ids[self.own]]
        own_uv, nbr_uv = [], []
        for t in sorted(own_f):
            d = {k: self.frames[self.ids[k]][t] for k in self.nbrs if t in self.frames[self.ids[k]]}
            if d:
                own_uv.append(own_f[t])
                nbr_uv.append(d)
        self.own_uv, self.nbr_uv = own_uv[:1000], nbr_uv[:1000]
        rng = np.random.default_rng(12345)
        T_own_inv = se3.inverse(self.T_world[self.own])
        self.T_own_k = {k: _perturb(T_own_inv @ self.T_world[k], rng) for k in self.nbrs}
        self.T_own_start = _perturb(self.T_world[self.own], rng)
        self.nbr_cov = {k: np.diag([1e-4] * 3 + [1e-5] * 3) * (1 + 0.1 * i) for i, k in enumerate(self.nbrs)}
        # a pair: the neighbour sharing the most frames with the own camera, its first 150 shared frames
        k = max(self.nbrs, key=lambda k: sum(1 for d in self.nbr_uv if k in d))
        self.pair_k = k
        ts = sorted(own_f.keys() & self.frames[self.ids[k]].keys())[:150]
        self.uv_i = np.stack([own_f[t] for t in ts])
        self.uv_k = np.stack([self.frames[self.ids[k]][t] for t in ts])
        self.T_i_k_start = self.T_own_k[k]
        # a factor: frames with ≥ 2 views among the own camera and its neighbours, at perturbed poses
        scope_frames = []
        for u, d in zip(self.own_uv, self.nbr_uv, strict=True):
            if len(d) >= 2:
                scope_frames.append({self.own: u, **d})
        self.factor_frames = scope_frames[:300]
        rng = np.random.default_rng(777)
        self.factor_T_cw = {j: se3.inverse(_perturb(self.T_world[j], rng, 0.005, 0.002)) for j in self.cams}
        # fusion: six candidates around the own pose
        rng = np.random.default_rng(99)
        self.cands = [_perturb(self.T_world[self.own], rng, 0.03, 0.01) for _ in range(6)]
        self.cand_covs = []
        for _ in range(6):
            M = rng.normal(size=(6, 6)) * 0.01
            self.cand_covs.append(M @ M.T + np.diag([1e-4] * 3 + [1e-5] * 3))
        # wire messages
        rng = np.random.default_rng(5)
        self.msgs = {
            "Measurement": wire.Measurement(3, 123456, (100.25, 200.5, 300.75, 400.0)),
            "PairEstimateMsg": wire.PairEstimateMsg(3, 4, 17, 150, self.cands[0], self.cand_covs[0]),
            "GlobalPoseMsg": wire.GlobalPoseMsg(3, 0, 9, 2, 1, self.cands[1], self.cand_covs[1]),
            "FactorMsg": wire.FactorMsg(3, 0, tuple(wire.FactorEntry(k, 5, self.cand_covs[k % 6], rng.normal(size=6))
                                                    for k in range(4))),
            "SolveStepMsg": wire.SolveStepMsg(0, 7, 2, 1, rng.normal(size=6)),
        }
        self.encoded = {name: wire.encode(m) for name, m in self.msgs.items()}
        # PairSet adds: 3000 frames of the pair, capacity 150
        ts = sorted(own_f.keys() & self.frames[self.ids[k]].keys())
        self.pair_stream = [(t, own_f[t], self.frames[self.ids[k]][t]) for t in ts][:3000]
        self.size_i = (self.cams[self.own].width, self.cams[self.own].height)
        self.size_k = (self.cams[k].width, self.cams[k].height)


def k_neighbourhood(x: Inputs):
    between: dict = {}
    out, sigma = neighbourhood_edges(x.cams[x.own], x.own_uv, x.nbr_uv, x.cams, x.T_own_k, x.L, between=between)
    vals = [sigma]
    for k in sorted(out):
        vals += [out[k].T_own_k, out[k].cov]
    for ab in sorted(between):
        vals += [between[ab].T_own_k, between[ab].cov]
    return vals


def k_twoview(x: Inputs):
    e = estimate_pair(x.cams[x.own], x.cams[x.pair_k], x.uv_i, x.uv_k, x.L, rng=np.random.default_rng(1))
    return [e.T_cam_i_cam_k, e.cov, e.n_frames, e.sigma_px, e.rms_px]


def k_twoview_warm(x: Inputs):
    e = estimate_pair(x.cams[x.own], x.cams[x.pair_k], x.uv_i, x.uv_k, x.L, T_init_cam_i_cam_k=x.T_i_k_start,
                      rng=np.random.default_rng(1))
    return [e.T_cam_i_cam_k, e.cov, e.n_frames, e.sigma_px, e.rms_px]


def k_refine(x: Inputs):
    T_nbr = {k: x.T_world[k] for k in x.nbrs}
    r = refine_own_pose(x.cams[x.own], x.T_own_start, x.own_uv, x.nbr_uv, x.cams, T_nbr, x.nbr_cov, x.L)
    return [r.T_world_cam, r.cov, r.cov_conditional, r.sigma_px, r.rms_px, r.n_rows] + [r.sensitivity[k]
                                                                                       for k in sorted(r.sensitivity)]


def k_resect(x: Inputs):
    T_nbr = {k: x.T_world[k] for k in x.nbrs}
    return [resect_own_pose(x.cams[x.own], x.own_uv, x.nbr_uv, x.cams, T_nbr)]


def k_linearize(x: Inputs):
    scope, L, eta, s = factor_math.linearize_factor(x.cams, x.factor_frames, x.factor_T_cw, x.L, None)
    return [scope, L, eta, s]


def k_evicted(x: Inputs):
    H, g, n = evicted_information(x.cams[x.own], x.cams[x.pair_k], x.T_i_k_start, x.uv_i[:60], x.uv_k[:60], x.L,
                                  0.5)
    return [H, g, n]


def k_fusion(x: Inputs):
    vals = []
    for _ in range(20):
        keep = fusion.gate_candidates(x.cands, x.cand_covs, x.cands[0])
        T, S = fusion.fuse_se3([x.cands[m] for m in keep], [fusion.safe_inv(x.cand_covs[m]) for m in keep],
                               x.cands[0])
        ci = fusion.covariance_intersection(x.cand_covs)
        vals = [keep, T, S, ci]
    return vals


def k_geometry(x: Inputs):
    acc = np.zeros(6)
    for j, T in enumerate(x.cands * 300):
        xi = se3.log(T @ se3.inverse(x.cands[j % 6 - 1]))
        acc += se3.left_jacobian_inv(xi) @ xi + se3.adjoint(se3.exp(0.5 * xi)) @ xi
        acc[3:] += so3.log(so3.exp(xi[3:]))
    return [acc]


def _k_decode(name: str):
    def run(x: Inputs):
        b = x.encoded[name]
        m = None
        for _ in range(10_000):
            wire._decode_shared.cache_clear()  # the decoding itself, not the receivers' shared copy of it
            m = wire.decode(b)
        vals = []
        for f in dataclasses.fields(m):
            v = getattr(m, f.name)
            if isinstance(v, tuple) and v and isinstance(v[0], wire.FactorEntry):
                vals += [[e.target, e.seq] for e in v] + [e.info for e in v] + [e.eta for e in v]
            else:
                vals.append(v)
        return vals
    return run


def k_pairset(x: Inputs):
    s = PairSet(150, x.size_i, x.size_k)
    rng = np.random.default_rng(3)
    ev = []
    for t, a, b in x.pair_stream:
        r = s.add(t, a, b, rng)
        if r is not None:
            ev.append(r[0][0, 0])
    return [s.cells.of_slot, s.t_ms, np.stack(s.uv_i), ev]


KERNELS: dict[str, Callable] = {
    "neighbourhood": k_neighbourhood,
    "twoview": k_twoview,
    "twoview_warm": k_twoview_warm,
    "refine": k_refine,
    "resect": k_resect,
    "linearize": k_linearize,
    "evicted": k_evicted,
    "fusion": k_fusion,
    "geometry": k_geometry,
    **{f"decode_{n}": _k_decode(n) for n in ("Measurement", "PairEstimateMsg", "GlobalPoseMsg", "FactorMsg",
                                              "SolveStepMsg")},
    "pairset": k_pairset,
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", default="")
    args = ap.parse_args()
    t = time.perf_counter()
    x = Inputs()
    print(f"inputs built in {time.perf_counter() - t:.1f} s: own camera {x.own}, {len(x.nbrs)} radio neighbours, "
          f"{len(x.own_uv)} multi-view frames, pair with {x.pair_k} on {len(x.uv_i)} frames, "
          f"factor on {len(x.factor_frames)} frames, {len(x.pair_stream)} PairSet adds", flush=True)
    names = [n for n in KERNELS if not args.only or n in args.only.split(",")]
    for name in names:
        fn = KERNELS[name]
        times, cpu, out = [], [], None
        for _ in range(args.repeats):
            t, c = time.perf_counter(), time.process_time()
            out = fn(x)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            if hasattr(fn, "inner"):  # the kernel's own time, without its inputs' preparation
                times[-1], cpu[-1] = fn.inner
        print(f"{name:24s} median {1e3 * statistics.median(times):9.2f} ms  cpu {1e3 * statistics.median(cpu):9.2f} ms"
              f"  (n={args.repeats}, min {1e3 * min(times):8.2f})  {_checksum(out)}", flush=True)


if __name__ == "__main__":
    main()
