"""Bounded sufficient statistics: frames evicted from a pair set keep their information (camnet.node.marginal),
so a 60-frame set plus the prior of the evicted frames estimates the edge as well as all frames together."""

from __future__ import annotations

import numpy as np

from camnet.calib.twoview import estimate_pair
from camnet.geometry import se3
from camnet.node.marginal import EdgePrior, evicted_information
from camnet.world.scenarios import build_scenario


def test_set_plus_prior_matches_the_all_frames_estimate():
    sc = build_scenario("tiny8", 0, {"wand.duration_s": 120.0})
    obs, _ = sc.observations()
    ids = sc.camera_ids

    def frames(c):
        m = obs.camera_id == c
        return {round(t * 1000): np.stack([a, b]) for t, a, b in zip(obs.timestamp[m], obs.uv1[m], obs.uv2[m],
                                                                      strict=True) if np.isfinite([*a, *b]).all()}

    f = {c: frames(c) for c in ids}
    ci, ck = max(((a, b) for a in ids for b in ids if int(a) < int(b)), key=lambda p: len(f[p[0]].keys() & f[p[1]]))
    ts = sorted(f[ci].keys() & f[ck].keys())
    assert len(ts) > 250
    uv_i = np.stack([f[ci][t] for t in ts])
    uv_k = np.stack([f[ck][t] for t in ts])
    cam_i, cam_k, L = sc.intrinsics[ci], sc.intrinsics[ck], sc.wand_length_m
    T_true = se3.inverse(sc.T_world_cam[ci]) @ sc.T_world_cam[ck]
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(ts))
    keep, gone = perm[:60], perm[60:]
    full = estimate_pair(cam_i, cam_k, uv_i, uv_k, L, rng=np.random.default_rng(1))
    small = estimate_pair(cam_i, cam_k, uv_i[keep], uv_k[keep], L, rng=np.random.default_rng(1))
    prior = EdgePrior()
    for chunk in np.array_split(gone, 4):
        H, g, n = evicted_information(cam_i, cam_k, small.T_cam_i_cam_k, uv_i[chunk], uv_k[chunk], L,
                                      small.sigma_px)
        prior.add(small.T_cam_i_cam_k, H, g, n)
    assert prior.frames >= 0.95 * len(gone)
    T, cov = prior.combine(small.T_cam_i_cam_k, small.cov)
    # the combination is the all-frames estimate to first order: far closer to it than the set alone's σ
    dt, dr = se3.distance(T, full.T_cam_i_cam_k)
    sd_t = np.sqrt(np.trace(full.cov[:3, :3]))
    sd_r = np.sqrt(np.trace(full.cov[3:, 3:]))
    assert dt < 0.3 * sd_t and dr < 0.3 * sd_r
    # and its covariance is the all-frames one (information added, not double counted)
    assert 0.8 < np.trace(cov) / np.trace(full.cov) < 1.25
    assert np.trace(cov) < 0.5 * np.trace(small.cov)
    e = se3.log(T @ se3.inverse(T_true))
    assert e @ np.linalg.solve(cov, e) < 22.5
