"""Covariances of the central feature solve (camnet/calib/feature_solve.py: `_network_information`,
`network_covariance`, `aligned_covariance`, and their place in `feature_calibration`'s output), on a synthetic
network of 5 cameras with unknown focal lengths around 150 points (tests/calib/test_features.py's generator) with
Gaussian pixel noise of 0.5 px: the information is singular along exactly the 7 similarity directions, the gauge-
fixed covariance is finite and positive definite off the gauge, and over 10 noise draws of the same network the
spread of each parameter matches the σ reported (the rendered-scene check: tests/bench/bench_feature_covariance.py)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from camnet.calib.feature_solve import (
    FeatureSolveResult,
    aligned_covariance,
    feature_calibration,
    network_covariance,
    solve_network,
)
from camnet.geometry import so3
from camnet.vision.cluster_types import PointTracks

_spec = importlib.util.spec_from_file_location("features_synthetic", Path(__file__).with_name("test_features.py"))
_synth = sys.modules.setdefault("features_synthetic", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(_synth)
make_cluster, priors = _synth.make_cluster, _synth.priors
NOISE_PX = 0.5
DRAWS = 10


@pytest.fixture(scope="module")
def draws():
    cl = make_cluster(5, 150, 7, noise_px=0.0)
    pri = priors(cl, seed=0)
    rng = np.random.default_rng(1)
    out = []
    for _ in range(DRAWS):
        uv = cl.tracks.uv + rng.normal(0.0, NOISE_PX, cl.tracks.uv.shape)
        out.append(solve_network(PointTracks(cl.tracks.cam, cl.tracks.point, uv), pri))
    return cl, out


def _similarity_directions(sol) -> np.ndarray:
    """(n, 7) the similarity's tangent directions in the information's [C, ψ, f, ...] coordinates."""
    G = np.zeros((len(sol.info), 7))
    for c, rows in sol.info_index.items():
        C = sol.T_world_cam[c][:3, 3]
        G[rows[0:3], 0:3] = np.eye(3)
        G[rows[0:3], 3:6] = -so3.hat(C)
        G[rows[0:3], 6] = C
        G[rows[3:6], 3:6] = np.eye(3)
    return G


def test_information_is_singular_along_the_gauge_only(draws):
    _, sols = draws
    sol = sols[0]
    assert sorted(sol.T_world_cam) == [0, 1, 2, 3, 4]
    L = sol.info
    assert L.shape == (35, 35) and np.all(np.isfinite(L))
    assert all(n == ("cx_m", "cy_m", "cz_m", "rx_rad", "ry_rad", "rz_rad", "f_px") for n in sol.info_names.values())
    d = 1.0 / np.sqrt(np.diag(L))
    ev = np.linalg.eigvalsh(L * np.outer(d, d))
    assert np.all(ev[:7] < 1e-9) and ev[7] > 1e-6, ev[:9]  # 7 gauge directions, nothing else undetermined
    G = _similarity_directions(sol)
    assert np.abs(L @ G).max() < 1e-6 * np.abs(L).max() * np.abs(G).max()
    # the noise estimate behind the scaling: within 10 % of the noise drawn
    assert abs(sol.info_sigma_px / NOISE_PX - 1.0) < 0.1, sol.info_sigma_px


def test_gauge_fixed_covariance_finite_and_positive_definite(draws):
    _, sols = draws
    sol = sols[0]
    cov = network_covariance(sol, 0, (0, 1))
    assert np.all(np.isfinite(cov.cov)) and np.allclose(cov.cov, cov.cov.T)
    assert np.abs(cov.block(0)[0:6, 0:6]).max() < 1e-12 * np.abs(cov.cov).max()  # the reference is the gauge
    free = np.setdiff1d(np.arange(len(cov.cov)), cov.index[0][0:6])
    P = cov.cov[np.ix_(free, free)]
    d = 1.0 / np.sqrt(np.diag(P))
    ev = np.linalg.eigvalsh(P * np.outer(d, d))  # the correlations: one direction fixed, the scale pair's distance
    assert abs(ev[0]) < 1e-9 and ev[1] > 1e-6, ev[:3]
    # the scale pair's distance is fixed: its variance vanishes
    u = sol.T_world_cam[1][:3, 3] - sol.T_world_cam[0][:3, 3]
    u /= np.linalg.norm(u)
    R_ref_world = sol.T_world_cam[0][:3, :3].T
    a = np.zeros(len(cov.cov))
    a[cov.index[1][0:3]] = R_ref_world @ u
    assert a @ cov.cov @ a < 1e-12 * np.trace(cov.block(1)[0:3, 0:3])
    # in the aligned gauge the similarity directions carry no variance and every camera has some
    T_ref = {c: np.linalg.inv(sol.T_world_cam[0]) @ T for c, T in sol.T_world_cam.items()}
    ac = aligned_covariance(cov, T_ref)
    assert all(ac.sigma(c)["centre"] > 0 and ac.sigma(c)["rotation_deg"] > 0 for c in ac.index)


def _pooled(E: np.ndarray, S: np.ndarray, sl: slice) -> float:
    dev = (E - E.mean(axis=0)) * math.sqrt(len(E) / (len(E) - 1))
    s, d = S[:, :, sl], dev[:, :, sl]
    ok = s > 1e-6 * s.max()
    return math.sqrt(float(np.mean((d[ok] / s[ok]) ** 2)))


def test_spread_over_noise_draws_matches_sigma(draws):
    """Reference camera 0's frame, |C_0 − C_1| fixed: the estimates of every other camera across the draws against
    the σ each draw reports. Measured spread / σ: centre 1.25, rotation 1.14, focal 1.20 (10 draws)."""
    cl, sols = draws
    E, S = [], []
    for sol in sols:
        T0 = np.linalg.inv(sol.T_world_cam[0])
        Tr = {c: T0 @ T for c, T in sol.T_world_cam.items()}
        s = float(np.linalg.norm(cl.C_world[0] - cl.C_world[1]) / np.linalg.norm(Tr[1][:3, 3]))
        cov = network_covariance(sol, 0, (0, 1), scale=s)
        R0, C0 = cl.R_cam_world[0], cl.C_world[0]
        e, sg = [], []
        for c in sorted(Tr):
            R_wc_true = R0 @ cl.R_cam_world[c].T
            e.append(np.r_[s * Tr[c][:3, 3] - R0 @ (cl.C_world[c] - C0), so3.log(Tr[c][:3, :3] @ R_wc_true.T),
                           sol.cameras[c].fx - cl.cams[c].fx])
            sg.append(np.sqrt(np.maximum(np.diag(cov.block(c)), 0.0)))
        E.append(e)
        S.append(sg)
    E, S = np.array(E), np.array(S)
    for name, sl in (("centre", slice(0, 3)), ("rotation", slice(3, 6)), ("focal", slice(6, 7))):
        r = _pooled(E, S, sl)
        assert 0.7 < r < 1.4, (name, r)


def test_calibration_carries_the_covariances(draws):
    _, sols = draws
    sol = sols[0]
    res = FeatureSolveResult(sol, [f"cam{k}" for k in range(5)], [], PointTracks(np.zeros(0, np.int64),
                             np.zeros(0, np.int64), np.zeros((0, 2))), {})
    cal, _, _ = feature_calibration(res, scale_by=("cam0", "cam2", 3.0))
    assert cal.reference_camera == "cam0"
    assert "camera cam0's pose fixed" in cal.summary["covariance_gauge"] and "|C_cam0 - C_cam2|" in \
        cal.summary["covariance_gauge"]
    assert np.abs(cal.cameras["cam0"].covariance).max() < 1e-12
    k = float(3.0 / np.linalg.norm(sol.T_world_cam[2][:3, 3] - sol.T_world_cam[0][:3, 3]))
    cov = network_covariance(sol, 0, (0, 2), scale=k)
    for c in range(1, 5):
        P = cal.cameras[f"cam{c}"].covariance
        assert P.shape == (6, 6) and np.linalg.eigvalsh(P).min() > 0
        np.testing.assert_allclose(P, cov.block(c)[0:6, 0:6], rtol=1e-9, atol=1e-15)
        assert cal.cameras[f"cam{c}"].extra["sigma"]["f_px"] == pytest.approx(math.sqrt(cov.block(c)[6, 6]))
