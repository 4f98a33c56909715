"""Monte Carlo check of the central feature solve's covariances (camnet/calib/feature_solve.py): one textured
scene (camnet/world/textured.py) rendered with several independent draws of the sensor noise, each draw solved
from its images, and the spread of each camera's estimate across the draws set against the σ the solve reports.

    PYTHONPATH=. python tests/bench/bench_feature_covariance.py [--views 8] [--draws 6] [--seeds 0 1]
        [--kinds building room courtyard] [--control SIGMA_PX]

Two gauges, per scene: "fixed" — the solve's output gauge (`network_covariance`: the lowest camera registered in
every draw fixed, the distance to the next one fixed at its true length), errors against the truth expressed in the
same gauge; "aligned" — the scoring's (`aligned_covariance`: a 7-dof similarity of each draw onto the truth over
the cameras registered in every draw, `camnet.vision.bp.align_similarity`). Per parameter group (centre, rotation,
focal), the pooled ratio √mean(z²) of z = (estimate − mean over draws) / σ (σ each draw's own), over the cameras
and axes (the reference's zero-σ parameters excluded), and the same with the error against the truth in place of
the deviation from the mean (bias included). A ratio of 1 is a calibrated covariance; the goal is within 1.5×.

`--control SIGMA_PX`: the same draws' matches and tracks (so the same track sets, varying between draws as the
rendered ones do), with each sighting replaced by the exact projection of its track's point (triangulated with the
true cameras) plus Gaussian noise of SIGMA_PX — the noise the covariance assumes, on the rendered scenes' geometry.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from camnet.calib.feature_solve import (
    aligned_covariance,
    build_tracks,
    match_pair,
    network_covariance,
    solve_network,
)
from camnet.errors import CamnetError
from camnet.geometry import so3
from camnet.sim.graph import priors_for
from camnet.vision import bp
from camnet.vision.cluster_types import PointTracks
from camnet.vision.digest import extract_features
from camnet.world.textured import make_scene, render_view

GROUPS = {"centre": slice(0, 3), "rotation": slice(3, 6), "focal": slice(6, 7)}


def _pose_errors(T_est: dict[int, np.ndarray], f_est: dict[int, float], T_true: dict[int, np.ndarray],
                 f_true: dict[int, float], cams: list[int]) -> np.ndarray:
    """(m, 7) [δC, δψ (R_world_cam = exp(δψ^) R_true), δf] of estimates and truth given in the same frame."""
    out = []
    for c in cams:
        dC = T_est[c][:3, 3] - T_true[c][:3, 3]
        dpsi = so3.log(T_est[c][:3, :3] @ T_true[c][:3, :3].T)
        out.append(np.r_[dC, dpsi, f_est[c] - f_true[c]])
    return np.array(out)


def _in_frame(T: dict[int, np.ndarray], ref: int, pair: int, length: float) -> dict[int, np.ndarray]:
    """The poses re-expressed in camera `ref`'s frame with |C_ref − C_pair| = `length`."""
    T_ref_world = np.linalg.inv(T[ref])
    out = {c: T_ref_world @ Tc for c, Tc in T.items()}
    s = length / float(np.linalg.norm(out[pair][:3, 3]))
    for Tc in out.values():
        Tc[:3, 3] *= s
    return out


def _theta(T: dict[int, np.ndarray], f: dict[int, float], cams: list[int]) -> np.ndarray:
    return np.array([np.r_[so3.log(T[c][:3, :3].T), T[c][:3, 3], f[c]] for c in cams])


def _control_tracks(scene, tracks: PointTracks, sigma_px: float, rng) -> PointTracks:
    """The tracks' sightings made exact projections of their points (DLT with the true cameras) plus noise."""
    views = scene.views
    P = [v.camera.K @ np.linalg.inv(v.T_world_cam)[:3] for v in views]
    und = np.empty_like(tracks.uv)
    for k, v in enumerate(views):
        sel = tracks.cam == k
        und[sel] = v.camera.undistort_to_pixels(tracks.uv[sel])
    uv = np.empty_like(tracks.uv)
    for p in np.unique(tracks.point):
        rows = np.flatnonzero(tracks.point == p)
        A = np.concatenate([[x[0] * P[c][2] - P[c][0], x[1] * P[c][2] - P[c][1]]
                            for c, x in zip(tracks.cam[rows], und[rows], strict=True)])
        Xh = np.linalg.svd(A)[2][-1]
        X = Xh[:3] / Xh[3]
        for r in rows:
            T = np.linalg.inv(views[tracks.cam[r]].T_world_cam)
            uv[r] = views[tracks.cam[r]].camera.project((T[:3, :3] @ X + T[:3, 3])[None])[0]
    return PointTracks(tracks.cam, tracks.point, uv + rng.normal(0.0, sigma_px, uv.shape))


def run_scene(kind: str, views: int, seed: int, draws: int, control_px: float | None = None) -> dict:
    scene = make_scene(kind, views, seed)
    priors = priors_for(scene, 60.0)
    T_true = {i: v.T_world_cam for i, v in enumerate(scene.views)}
    f_true = {i: v.camera.fx for i, v in enumerate(scene.views)}
    rng = np.random.default_rng([seed, 17])
    sols = []
    for d in range(draws):
        feats = [extract_features(render_view(scene, i, seed=1000 + d)) for i in range(views)]
        pairs = [pm for a in range(views) for b in range(a + 1, views)
                 if len((pm := match_pair(feats[a], feats[b], a, b)).idx_a)]
        tracks = build_tracks([len(f) for f in feats], pairs, [f.xy_px for f in feats])
        if control_px is not None:
            tracks = _control_tracks(scene, tracks, control_px, rng)
        try:
            sols.append(solve_network(tracks, dict(enumerate(priors))))
        except CamnetError as e:
            print(f"  {kind} {seed} draw {d}: {e}", flush=True)
    if len(sols) < 3:
        return {"error": f"{len(sols)} draws solved"}
    cams = sorted(set.intersection(*(set(s.T_world_cam) for s in sols)))
    if len(cams) < 3:
        return {"error": f"{len(cams)} cameras registered in every draw"}
    ref, pair = cams[0], cams[1]
    length = float(np.linalg.norm(T_true[ref][:3, 3] - T_true[pair][:3, 3]))
    Tt_ref = _in_frame(T_true, ref, pair, length)
    err = {"fixed": [], "aligned": []}
    sig = {"fixed": [], "aligned": []}
    undetermined = 0
    for s in sols:
        f_est = {c: s.cameras[c].fx for c in s.cameras}
        scale = length / float(np.linalg.norm(s.T_world_cam[ref][:3, 3] - s.T_world_cam[pair][:3, 3]))
        try:
            cov = network_covariance(s, ref, (ref, pair), scale=scale)
        except CamnetError as e:  # a parameter without information: that draw has no σ to compare with
            print(f"  {kind} {seed}: {e}", flush=True)
            undetermined += 1
            continue
        T_out = _in_frame(s.T_world_cam, ref, pair, length)
        err["fixed"].append(_pose_errors(T_out, f_est, Tt_ref, f_true, cams))
        sig["fixed"].append(np.array([_sd7(cov, c) for c in cams]))
        # aligned: the draw's similarity onto the truth in the reference's axes (the covariance's frame)
        g = bp.align_similarity(_theta(T_out, f_est, cams), _theta(Tt_ref, f_true, cams))
        T_al = {}
        for c in cams:
            R_cw = g.R_dst_src @ T_out[c][:3, :3]
            T_al[c] = np.eye(4)
            T_al[c][:3, :3] = R_cw
            T_al[c][:3, 3] = g.scale * g.R_dst_src @ T_out[c][:3, 3] + g.t_dst_src
        err["aligned"].append(_pose_errors(T_al, f_est, Tt_ref, f_true, cams))
        acov = aligned_covariance(cov, T_out, cams)
        sig["aligned"].append(np.array([_sd7(acov, c) for c in cams]))
    if len(err["fixed"]) < 3:
        return {"error": f"{len(err['fixed'])} draws with a covariance"}
    out = {"cameras": cams, "draws": len(err["fixed"]), "undetermined": undetermined,
           "sigma_px": float(np.mean([s.info_sigma_px for s in sols]))}
    for gauge in ("fixed", "aligned"):
        E, S = np.array(err[gauge]), np.array(sig[gauge])  # (draws, m, 7)
        dev = E - E.mean(axis=0)
        dev *= math.sqrt(len(E) / (len(E) - 1))  # the mean is estimated from the same draws
        res = {}
        for name, sl in GROUPS.items():
            s_, d_, e_ = S[:, :, sl], dev[:, :, sl], E[:, :, sl]
            ok = s_ > 1e-6 * max(float(s_.max()), 1e-300)
            if not ok.any():
                continue
            z, zt = d_[ok] / s_[ok], e_[ok] / s_[ok]
            per_cam = [math.sqrt(float(np.mean((d_[:, k][ok[:, k]] / s_[:, k][ok[:, k]]) ** 2)))
                       for k in range(len(cams)) if ok[:, k].any()]
            res[name] = {"spread_over_sigma": math.sqrt(float(np.mean(z**2))),
                         "truth_over_sigma": math.sqrt(float(np.mean(zt**2))),
                         "per_camera_min": min(per_cam), "per_camera_max": max(per_cam),
                         "per_camera_median": float(np.median(per_cam)),
                         "sigma_median": float(np.median(s_[ok]))}
        out[gauge] = res
    return out


def _sd7(cov, c: int) -> np.ndarray:
    """camera c's σ of [C, ψ, f] (0 for a parameter held)."""
    d = np.sqrt(np.maximum(np.diag(cov.block(c)), 0.0))
    names = cov.names[c]
    return np.r_[d[0:6], d[names.index("f_px")] if "f_px" in names else 0.0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--draws", type=int, default=6)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--kinds", nargs="+", default=["building", "room", "courtyard"])
    ap.add_argument("--control", type=float, default=None, metavar="SIGMA_PX",
                    help="exact projections plus this Gaussian noise in place of the rendered features")
    a = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    for kind in a.kinds:
        for seed in a.seeds:
            r = run_scene(kind, a.views, seed, a.draws, a.control)
            rows.append((kind, seed, r))
            print(f"{kind} seed {seed} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    head = ["kind", "seed", "draws", "cameras", "σ̂ px"]
    for gauge in ("fixed", "aligned"):
        head += [f"{gauge} {g} spread/σ (truth/σ; per-camera min-max)" for g in GROUPS]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for kind, seed, r in rows:
        if "error" in r:
            print(f"| {kind} | {seed} | {r['error']} |")
            continue
        cells = [kind, str(seed), str(r["draws"]), str(len(r["cameras"])), f"{r['sigma_px']:.3f}"]
        for gauge in ("fixed", "aligned"):
            for g in GROUPS:
                v = r[gauge].get(g)
                cells.append("-" if v is None else f"{v['spread_over_sigma']:.2f} ({v['truth_over_sigma']:.2f}; "
                             f"{v['per_camera_min']:.2f}-{v['per_camera_max']:.2f})")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
