"""Cluster calibration (camnet/calib/features.py) on synthetic clusters with ground truth: cameras at varied focal
lengths around a point cloud or planar-ish structure, 0.5 px noise, some outlier tracks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from camnet.calib.features import (
    CameraPrior,
    ClusterOptions,
    calibrate_cluster,
    gauge_basis,
    gauge_fixed_covariance,
    marginal_info,
    metric_upgrade,
    projective_factorisation,
    solve_cluster,
)
from camnet.errors import CalibrationError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.vision.cluster_types import PointTracks

W, H = 640, 480


@dataclass
class Cluster:
    tracks: PointTracks
    cams: list[PinholeCamera]
    R_cam_world: np.ndarray  # (m, 3, 3)
    C_world: np.ndarray  # (m, 3)
    X_world: np.ndarray  # (p, 3)
    outlier_rows: np.ndarray  # rows of the tracks replaced by a random pixel


def make_cluster(n_cams: int, n_points: int, seed: int, *, planar: bool = False, noise_px: float = 0.5,
                 outlier_frac: float = 0.0, f_range=(480.0, 900.0), k1: float = 0.0,
                 pp_offset_px: float = 0.0) -> Cluster:
    """Cameras 6–8 m from the origin within ±70° of azimuth, each looking at a point jittered ~0.5 m around the
    origin (so the optical axes do not all meet: that is critical for focal-length self-calibration); points in a
    4 × 3 × 3 m box, or planar-ish: a floor and a wall with ±5 cm relief. Optional radial distortion k1 and
    principal points off the image centre by up to `pp_offset_px`."""
    rng = np.random.default_rng(seed)
    if planar:
        half = n_points // 2
        floor = np.column_stack([rng.uniform(-2, 2, half), rng.uniform(1.0, 1.1, half), rng.uniform(-2, 1.5, half)])
        wall = np.column_stack([rng.uniform(-2, 2, n_points - half), rng.uniform(-1.5, 1.0, n_points - half),
                                rng.uniform(1.45, 1.55, n_points - half)])
        X = np.vstack([floor, wall])
    else:
        X = rng.uniform([-2.0, -1.5, -1.5], [2.0, 1.5, 1.5], (n_points, 3))
    az = np.linspace(-70, 70, n_cams) + rng.uniform(-8, 8, n_cams)
    Rs, Cs, cams = [], [], []
    for a in np.radians(az):
        d = rng.uniform(6.0, 8.0)
        C = np.array([d * math.sin(a), rng.uniform(-1.5, -0.5), -d * math.cos(a)])
        target = rng.normal(0.0, 0.5, 3)
        z = (target - C) / np.linalg.norm(target - C)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.vstack([x, y, z]) @ so3.exp(rng.normal(0, 0.02, 3))  # a small roll/tilt
        f = rng.uniform(*f_range)
        Rs.append(R)
        Cs.append(C)
        dc = rng.uniform(-pp_offset_px, pp_offset_px, 2)
        cams.append(PinholeCamera(W, H, f, f, (W - 1) / 2 + dc[0], (H - 1) / 2 + dc[1], (k1, 0.0, 0.0, 0.0, 0.0)))
    cam_l, pt_l, uv_l = [], [], []
    for k, (R, C, cam) in enumerate(zip(Rs, Cs, cams, strict=True)):
        pc = (X - C) @ R.T
        uv = cam.project(np.where(pc[:, 2:3] > 0.1, pc, 1.0))
        vis = (pc[:, 2] > 0.1) & cam.in_image(uv, margin_px=2.0)
        idx = np.flatnonzero(vis)
        cam_l.append(np.full(len(idx), k))
        pt_l.append(idx)
        uv_l.append(uv[idx] + rng.normal(0.0, noise_px, (len(idx), 2)))
    cam_a, pt_a, uv_a = np.concatenate(cam_l), np.concatenate(pt_l), np.concatenate(uv_l)
    keep = np.bincount(pt_a, minlength=n_points)[pt_a] >= 2
    cam_a, pt_a, uv_a = cam_a[keep], pt_a[keep], uv_a[keep]
    # outlier tracks: one sighting of a track replaced by a random pixel (a wrong match)
    bad_pts = rng.choice(np.unique(pt_a), int(round(outlier_frac * len(np.unique(pt_a)))), replace=False)
    out_rows = np.array([rng.choice(np.flatnonzero(pt_a == j)) for j in bad_pts], dtype=np.int64)
    uv_a[out_rows] = rng.uniform([0, 0], [W - 1, H - 1], (len(out_rows), 2))
    return Cluster(PointTracks(cam_a, pt_a, uv_a), cams, np.array(Rs), np.array(Cs), X, out_rows)


def priors(cl: Cluster, *, known: bool = False, f_err: float = 0.25, seed: int = 0) -> dict[int, CameraPrior]:
    """Known intrinsics, or the focal length guessed within ±f_err of the truth."""
    rng = np.random.default_rng(seed + 1000)
    if known:
        return {k: CameraPrior.known(c) for k, c in enumerate(cl.cams)}
    return {k: CameraPrior(W, H, f_guess_px=c.fx * (1.0 + rng.uniform(-f_err, f_err))) for k, c in enumerate(cl.cams)}


def umeyama(A: np.ndarray, B: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """s, R, t minimising Σ |s R A_i + t − B_i|²."""
    ma, mb = A.mean(0), B.mean(0)
    Ac, Bc = A - ma, B - mb
    U, D, Vt = np.linalg.svd(Bc.T @ Ac / len(A))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / np.mean(np.sum(Ac**2, axis=1)))
    return s, R, mb - s * R @ ma


def errors(cl: Cluster, sol) -> dict[str, float]:
    """After a similarity fit of the reconstructed points to the true ones: the largest centre error (in % of the
    scene size, the diagonal of the box holding points and cameras), rotation error (deg), focal error (%)."""
    est = sol.estimate
    s, R, t = umeyama(est.points_world, cl.X_world[sol.point_ids])
    allp = np.vstack([cl.X_world, cl.C_world])
    size = float(np.linalg.norm(allp.max(0) - allp.min(0)))
    c_err, r_err, f_err = [], [], []
    for k, cam in enumerate(est.cameras):
        C = s * R @ est.theta[k, 3:6] + t
        c_err.append(np.linalg.norm(C - cl.C_world[cam]) / size * 100)
        R_cw = so3.exp(est.theta[k, :3]) @ R.T
        r_err.append(np.degrees(np.linalg.norm(so3.log(R_cw @ cl.R_cam_world[cam].T))))
        f_err.append(abs(est.theta[k, 6] / cl.cams[cam].fx - 1) * 100)
    return {"centre_pct": max(c_err), "rot_deg": max(r_err), "f_pct": max(f_err)}


def truth_theta(cl: Cluster, est) -> np.ndarray:
    """The true θ in the estimate's gauge: owner at the origin with identity rotation, RMS centre distance 1."""
    o = est.cameras.index(est.owner)
    R_o, C_o = cl.R_cam_world[est.cameras[o]], cl.C_world[est.cameras[o]]
    C = np.array([R_o @ (cl.C_world[c] - C_o) for c in est.cameras])
    others = [k for k in range(len(est.cameras)) if k != o]
    C /= np.sqrt(np.mean(np.sum(C[others] ** 2, axis=1)))
    w = np.array([so3.log(cl.R_cam_world[c] @ R_o.T) for c in est.cameras])
    f = np.array([cl.cams[c].fx for c in est.cameras])
    return np.column_stack([w, C, f])


def expected_rms(sol, sigma_px: float, f_known: bool = False) -> float:
    """Per-sighting RMS reprojection error a least-squares fit leaves with Gaussian noise σ per axis:
    σ √2 √(dof / 2n), dof = 2n − 3 points − (7 or 6 per camera) + 7 gauge directions."""
    n = int(sol.inlier.sum())
    m = len(sol.estimate.cameras)
    dof = 2 * n - 3 * len(sol.point_ids) - (6 if f_known else 7) * m + 7
    return sigma_px * math.sqrt(2.0 * dof / (2 * n))


# ------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("n_cams", "planar", "seed"), [(3, False, 1), (5, False, 2), (4, True, 3)])
def test_unknown_focal_recovered(n_cams, planar, seed):
    cl = make_cluster(n_cams, 400, seed, planar=planar, outlier_frac=0.05)
    sol = solve_cluster(cl.tracks, priors(cl, seed=seed), owner=1)
    err = errors(cl, sol)
    assert err["centre_pct"] < 1.0, err
    assert err["rot_deg"] < 0.2, err
    assert err["f_pct"] < 1.0, err
    # reprojection RMS of the inliers ≈ the noise: σ̂ ≈ 0.5 px, the RMS as the degrees of freedom leave it
    assert 0.45 < sol.sigma_px < 0.55, sol.sigma_px
    assert math.isclose(sol.estimate.rms_px, expected_rms(sol, 0.5), rel_tol=0.1), sol.estimate.rms_px
    # the injected outliers are what was dropped
    dropped = np.flatnonzero(~sol.inlier)
    assert len(np.intersect1d(dropped, cl.outlier_rows)) >= 0.9 * len(cl.outlier_rows)
    assert len(dropped) <= 2 * len(cl.outlier_rows) + 5


def test_known_intrinsics_keep_f():
    cl = make_cluster(4, 400, 4, outlier_frac=0.05)
    sol = solve_cluster(cl.tracks, priors(cl, known=True), owner=0)
    err = errors(cl, sol)
    assert err["centre_pct"] < 1.0 and err["rot_deg"] < 0.2, err
    np.testing.assert_array_equal(sol.estimate.theta[:, 6], [c.fx for c in cl.cams])
    assert 0.45 < sol.sigma_px < 0.55, sol.sigma_px
    assert math.isclose(sol.estimate.rms_px, expected_rms(sol, 0.5, f_known=True), rel_tol=0.1)


def test_outliers_down_weighted():
    """The estimate with 5 % outlier tracks is close to the one from the same data without them."""
    clean = make_cluster(4, 300, 5)
    dirty = make_cluster(4, 300, 5, outlier_frac=0.05)
    a = calibrate_cluster(clean.tracks, priors(clean, seed=5), 2)
    b = calibrate_cluster(dirty.tracks, priors(dirty, seed=5), 2)
    sd = np.sqrt(np.diag(gauge_fixed_covariance(a)))
    free = sd > 0
    z = np.abs(a.theta.ravel() - b.theta.ravel())[free] / sd[free]
    assert z.max() < 1.0, z.max()  # within a standard deviation of the clean estimate


def test_information_gauge_and_marginals():
    cl = make_cluster(4, 300, 6)
    est = calibrate_cluster(cl.tracks, priors(cl, seed=6), 1)
    o = est.index(1)
    np.testing.assert_allclose(est.theta[o, :6], 0.0, atol=1e-12)
    others = [k for k in range(4) if k != o]
    assert math.isclose(np.sqrt(np.mean(np.sum(est.theta[others, 3:6] ** 2, axis=1))), 1.0, rel_tol=1e-9)
    N = gauge_basis(est.theta)
    L = est.info
    # singular exactly along the 7 similarity directions, positive definite elsewhere
    d = np.sqrt(np.diag(L))  # unit-free: ω in rad, C in cluster units, f in px
    Ln = L / np.outer(d, d)
    assert np.linalg.norm(Ln @ (N * d[:, None])) < 1e-9
    ev = np.linalg.eigvalsh(Ln)
    assert np.all(np.abs(ev[:7]) < 1e-9) and np.all(ev[7:] > 1e-6), ev[:9]
    # gauge-fixed covariance: zero for the owner's pose, inverse of L on the constraint tangent space
    S = gauge_fixed_covariance(est)
    np.testing.assert_allclose(S[7 * o:7 * o + 6, :], 0.0, atol=1e-12 * np.abs(S).max())
    np.testing.assert_allclose(L @ S @ L, L, rtol=0, atol=1e-6 * np.abs(L).max())
    # a marginal onto two cameras is finite and symmetric with the 7 gauge directions of those two
    M = marginal_info(est, [est.cameras[0], est.cameras[2]])
    assert M.shape == (14, 14) and np.allclose(M, M.T)
    assert np.sum(np.linalg.eigvalsh(M) < 1e-9 * np.abs(M).max()) == 7


def test_covariance_is_honest():
    """Normalised estimation error squared of the gauge-fixed parameters over seeds, against its dof (the
    many-seed figure: tests/bench/bench_cluster_features.py)."""
    nees, dof = [], []
    for seed in range(8):
        cl = make_cluster(4, 150, 100 + seed)
        est = calibrate_cluster(cl.tracks, priors(cl, seed=seed), 0)
        e = (est.theta - truth_theta(cl, est)).ravel()
        nees.append(e @ est.info @ e)
        dof.append(7 * len(est.cameras) - 7)
    ratio = np.mean(nees) / np.mean(dof)
    assert 1 / 1.5 < ratio < 1.5, (ratio, nees)


def test_factorisation_on_its_own():
    """Sturm–Triggs on a noise-free nucleus reproduces the images (rank 4), and the metric upgrade recovers the
    focal lengths from zero skew, unit aspect and the known principal point."""
    cl = make_cluster(5, 60, 7, noise_px=0.0)
    nuc = [j for j in range(60) if np.sum(cl.tracks.point == j) == 5]
    x = np.empty((5, len(nuc), 2))
    for k in range(5):
        for i, j in enumerate(nuc):
            r = np.flatnonzero((cl.tracks.cam == k) & (cl.tracks.point == j))[0]
            x[k, i] = (cl.tracks.uv[r] - [cl.cams[k].cx, cl.cams[k].cy]) / 600.0  # a common focal guess
    P, X = projective_factorisation(x)
    proj = np.einsum("kij,jn->kni", P, X)
    np.testing.assert_allclose(proj[..., :2] / proj[..., 2:], x, atol=1e-6)
    _, a = metric_upgrade(P)
    np.testing.assert_allclose(a * 600.0, [c.fx for c in cl.cams], rtol=0.02)


def test_factorisation_start_solves_a_cluster():
    cl = make_cluster(4, 300, 8)
    sol = solve_cluster(cl.tracks, priors(cl, seed=8), 0, options=ClusterOptions(init="factorisation"))
    err = errors(cl, sol)
    assert err["centre_pct"] < 1.0 and err["rot_deg"] < 0.2 and err["f_pct"] < 1.0, err


def test_refuses_too_few_cameras():
    cl = make_cluster(3, 100, 9)
    two = {k: v for k, v in priors(cl).items() if k < 2}
    with pytest.raises(CalibrationError, match=r"2 cameras \[0, 1\], at least 3 needed"):
        calibrate_cluster(cl.tracks, two, 0)


def test_refuses_small_nucleus():
    cl = make_cluster(3, 100, 10)
    t = cl.tracks
    nuc = [j for j in np.unique(t.point) if np.sum(t.point == j) == 3]
    drop = np.isin(t.point, nuc[7:]) & (t.cam == 2)  # only 7 points left seen by all three
    with pytest.raises(CalibrationError, match=r"nucleus of 7 points seen by all 3 cameras \[0, 1, 2\], at least 8"):
        calibrate_cluster(t.subset(~drop), priors(cl), 0)


def test_k1_and_principal_point_options():
    """Radial distortion the prior does not know: with k1 estimated the fit is back at the noise and the focal
    lengths within 1 %; the principal point as an unknown too is marginalised out of the information."""
    cl = make_cluster(5, 400, 21, k1=-0.08)
    plain = solve_cluster(cl.tracks, priors(cl, seed=1), 0)
    assert plain.sigma_px > 0.55  # the unmodelled distortion shows in the residuals
    sol = solve_cluster(cl.tracks, priors(cl, seed=1), 0, options=ClusterOptions(refine_k1=True))
    assert 0.45 < sol.sigma_px < 0.55
    assert errors(cl, sol)["f_pct"] < 1.0 and errors(cl, sol)["centre_pct"] < 1.0
    np.testing.assert_allclose([c.dist[0] for c in sol.cameras.values()], -0.08, atol=0.02)
    both = solve_cluster(cl.tracks, priors(cl, seed=1), 0,
                         options=ClusterOptions(refine_k1=True, refine_principal_point=True))
    assert 0.45 < both.sigma_px < 0.55
    d = np.sqrt(np.diag(both.estimate.info))
    ev = np.linalg.eigvalsh(both.estimate.info / np.outer(d, d))
    assert np.all(np.abs(ev[:7]) < 1e-9) and np.all(ev[7:] > 1e-6)
    # less information about θ than with the principal point known
    assert np.trace(both.estimate.info[6::7, 6::7]) < np.trace(sol.estimate.info[6::7, 6::7])


def test_a_member_that_cannot_be_registered_is_refused():
    """A member whose sightings are all wrong matches (random pixels) is left out and the others solved as
    without it; a cluster left with fewer than 3 registered cameras is an error that names the refusal."""
    cl = make_cluster(4, 300, 22, outlier_frac=0.05)
    t = cl.tracks
    rng = np.random.default_rng(22)
    uv = t.uv.copy()
    bad = t.cam == 3
    uv[bad] = rng.uniform([0, 0], [W - 1, H - 1], (int(bad.sum()), 2))
    tracks = PointTracks(t.cam, t.point, uv)
    sol = solve_cluster(tracks, priors(cl, seed=22), owner=0)
    assert sol.estimate.cameras == (0, 1, 2) and list(sol.refused) == [3], sol.refused
    err = errors(cl, sol)
    assert err["centre_pct"] < 1.0 and err["rot_deg"] < 0.2 and err["f_pct"] < 1.0, err
    three = {k: v for k, v in priors(cl, seed=22).items() if k != 2}
    with pytest.raises(CalibrationError, match=r"2 of 3 cameras registered .*camera 3: "):
        solve_cluster(tracks.subset(tracks.cam != 2), three, owner=0)
