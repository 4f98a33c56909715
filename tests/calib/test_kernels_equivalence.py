"""The bundle adjuster's kernels (vectorised NumPy and the compiled passes of `calib.ba_kernels`) against
straightforward reference computations (a camera, a point, a group at a time; dense matrices), on small hand-made
problems.

Where a kernel does the reference's floating-point operations in the reference's order, the test asks for exact
equality. Against the dense textbook forms, which sum in another order, relative 1e-9 of the largest entry.
"""

from __future__ import annotations

import numpy as np
import pytest

from camnet.calib.bundle import BAState, WandBundleAdjuster, WandObservations, tangent_basis
from camnet.geometry import se3, so3
from camnet.geometry.camera import CameraRows, PinholeCamera

CAM_D = PinholeCamera(640, 480, 500.0, 505.0, 320.0, 240.0, (-0.12, 0.03, 0.001, -0.0007, 0.002))
CAM_0 = PinholeCamera(800, 600, 620.0, 615.0, 400.0, 300.0)
L = 0.5


# --- references: the textbook forms, one camera / point at a time -------------------------------------------
def ref_project_with_jacobian(cam: PinholeCamera, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = p[2]
    xy = p[:2] / z
    uv = cam.normalized_to_pixel(cam.distort(xy))
    dxy = np.array([[1 / z, 0, -xy[0] / z], [0, 1 / z, -xy[1] / z]])
    J = cam.distort_jacobian(xy) @ dxy
    return uv, np.diag([cam.fx, cam.fy]) @ J


def ref_tangent_basis(u: np.ndarray) -> np.ndarray:
    """np.cross and np.linalg.norm on the whole batch."""
    a = np.where(np.abs(u[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    b1 = np.cross(u, a)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    return np.stack([b1, np.cross(u, b1)], axis=2)


def _problem(seed: int, C: int = 4, F: int = 40, fixed=(0,)):
    rng = np.random.default_rng(seed)
    cams = [CAM_D if c % 2 else CAM_0 for c in range(C)]
    T = np.stack([np.eye(4)] + [se3.exp(np.r_[rng.normal(0, 0.3, 3), rng.normal(0, 0.05, 3)])
                                for _ in range(C - 1)])
    m = np.array([0.0, 0.0, 5.0]) + rng.uniform(-1, 1, (F, 3))
    u = rng.normal(size=(F, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cam, frame, led = np.meshgrid(np.arange(C), np.arange(F), np.arange(2), indexing="ij")
    keep = rng.random(cam.shape) < 0.8
    keep[:2] = True
    n = int(keep.sum())
    obs = WandObservations(cam[keep], frame[keep], led[keep], rng.normal(0, 3, (n, 2)))
    state = BAState(T, m, u)
    # observations near the projections, so that residuals are small and the weights vary
    for j in range(n):
        c, f, s = obs.cam[j], obs.frame[j], 1.0 if obs.led[j] == 0 else -1.0
        X = se3.transform_points(T[c], m[f] + s * 0.5 * L * u[f])
        obs.uv[j] += cams[c].project(X)
    return cams, obs, state, set(fixed), rng.uniform(0.2, 1.0, n)


def ref_jacobians(cams, obs: WandObservations, state: BAState):
    """Per observation: residual e (2), d e / d ξ_cam (2×6, left perturbation), d e / d (m, u-tangent) (2×5)."""
    Bu = ref_tangent_basis(state.u)
    out = []
    for j in range(len(obs)):
        c, f = obs.cam[j], obs.frame[j]
        s = (1.0 if obs.led[j] == 0 else -1.0) * 0.5 * L
        Xw = state.m[f] + s * state.u[f]
        Xc = state.T_cam_world[c, :3, :3] @ Xw + state.T_cam_world[c, :3, 3]
        uv, Jp = ref_project_with_jacobian(cams[c], Xc)
        A = Jp @ np.hstack([np.eye(3), -so3.hat(Xc)])
        B = Jp @ state.T_cam_world[c, :3, :3] @ np.hstack([np.eye(3), s * Bu[f]])
        out.append((uv - obs.uv[j], A, B))
    return out


def ref_dense_system(cams, obs, state, w, fixed):
    """The dense normal matrix H and right-hand side g of all unknowns (free cameras' 6-blocks, then frames')."""
    C, F = len(cams), len(state.m)
    free = [c for c in range(C) if c not in fixed]
    nc = 6 * len(free)
    H = np.zeros((nc + 5 * F, nc + 5 * F))
    g = np.zeros(nc + 5 * F)
    for j, (e, A, B) in enumerate(ref_jacobians(cams, obs, state)):
        J = np.zeros((2, nc + 5 * F))
        if obs.cam[j] in free:
            i = free.index(obs.cam[j])
            J[:, 6 * i:6 * i + 6] = A
        J[:, nc + 5 * obs.frame[j]:nc + 5 * obs.frame[j] + 5] = B
        H += w[j] * J.T @ J
        g -= w[j] * J.T @ e
    return H, g, nc


def ref_reduced_system(cams, obs, state, w, fixed):
    """The dense normal matrix of all unknowns, its frame block eliminated by a dense inverse."""
    H, g, nc = ref_dense_system(cams, obs, state, w, fixed)
    Hff = H[nc:, nc:] + 1e-12 * np.eye(H.shape[0] - nc)
    X = np.linalg.solve(Hff, np.c_[H[nc:, :nc], g[nc:]])
    return H[:nc, :nc] - H[:nc, nc:] @ X[:, :nc], g[:nc] - H[:nc, nc:] @ X[:, nc]


# --- camera ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", [[0, 1, 2], [1], [0, 2]])
def test_camera_rows_match_each_camera(which):
    rng = np.random.default_rng(2)
    cams = [[CAM_D, CAM_0, PinholeCamera(800, 600, 610.0, 612.0, 400.0, 300.0, (0.05, -0.01, 0, 0, 0))][i]
            for i in which]
    idx = rng.integers(0, len(cams), 200)
    P = np.c_[rng.uniform(-1, 1, (200, 2)), rng.uniform(2, 6, 200)]
    rows = CameraRows(cams, idx)
    uv, J = rows.project_with_jacobian(P)
    uv_plain = rows.project(P)
    for c, cam in enumerate(cams):
        sel = idx == c
        ruv, rJ = cam.project_with_jacobian(P[sel])
        np.testing.assert_array_equal(uv[sel], ruv)  # the same arithmetic, row by row
        np.testing.assert_array_equal(J[sel], rJ)
        np.testing.assert_array_equal(uv_plain[sel], cam.project(P[sel]))


def test_tangent_basis_matches_cross_products():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(100, 3))
    u[:10, 0] = 5.0  # both branches
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_array_equal(tangent_basis(u), ref_tangent_basis(u))


# --- the bundle adjuster ----------------------------------------------------------------------------------
@pytest.mark.parametrize("seed, fixed", [(0, (0,)), (1, (0, 2)), (2, ())])
def test_reduced_camera_system_matches_dense_elimination(seed, fixed):
    cams, obs, state, fixed, w = _problem(seed, fixed=fixed)
    adj = WandBundleAdjuster(cams, obs, len(state.m), L, fixed)
    S, rhs = adj.reduced_camera_system(state, w[adj.order])
    S_ref, rhs_ref = ref_reduced_system(cams, adj.obs, state, w[adj.order], fixed)
    np.testing.assert_allclose(S, S_ref, rtol=0, atol=1e-9 * np.abs(S_ref).max())
    np.testing.assert_allclose(rhs, rhs_ref, rtol=0, atol=1e-9 * np.abs(rhs_ref).max())


@pytest.mark.parametrize("seed, fixed", [(0, (0,)), (3, ())])
def test_reduced_system_is_symmetric_and_frame_steps_solve_the_frame_rows(seed, fixed):
    """S is exactly symmetric (the Cholesky and the covariance's pseudo-inverse read one triangle), and the frames'
    step for a camera step dc is the dense back-substitution Hff⁻¹ (g_f − H_fc dc)."""
    cams, obs, state, fixed, w = _problem(seed, fixed=fixed)
    adj = WandBundleAdjuster(cams, obs, len(state.m), L, fixed)
    U, V, Wp, gc, gf = adj._normal_equations(state, w[adj.order])
    S, rhs, Vinv = adj._reduced_system(U, V, Wp, gc, gf)
    np.testing.assert_array_equal(S, S.T)
    dc = np.random.default_rng(seed).normal(size=len(rhs))
    df = adj._frame_steps(Vinv, gf, Wp, dc)
    H, g, nc = ref_dense_system(cams, adj.obs, state, w[adj.order], fixed)
    Hff = H[nc:, nc:] + 1e-12 * np.eye(H.shape[0] - nc)
    ref = np.linalg.solve(Hff, g[nc:] - H[nc:, :nc] @ dc).reshape(-1, 5)
    np.testing.assert_allclose(df, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_standardized_r2_matches_per_point_leverage():
    cams, obs, state, fixed, _ = _problem(4)
    adj = WandBundleAdjuster(cams, obs, len(state.m), L, fixed)
    jac = ref_jacobians(cams, adj.obs, state)
    V = np.zeros((len(state.m), 5, 5))
    for j, (_, _, B) in enumerate(jac):
        V[adj.obs.frame[j]] += B.T @ B
    ref = np.empty(len(obs))
    for j, (e, _, B) in enumerate(jac):
        H = B @ np.linalg.inv(V[adj.obs.frame[j]] + 1e-12 * np.eye(5)) @ B.T
        M = np.eye(2) - H + 1e-3 * np.eye(2)
        ref[adj.order[j]] = e @ np.linalg.inv(M) @ e / 0.7**2
    np.testing.assert_allclose(adj.standardized_r2(state, 0.7), ref, rtol=1e-9)


def test_residuals_flag_points_behind_a_camera():
    cams, obs, state, fixed, _ = _problem(5)
    state.m[3] = (0.0, 0.0, -5.0)  # behind every camera
    adj = WandBundleAdjuster(cams, obs, len(state.m), L, fixed)
    e = adj.residuals(state)
    behind = adj.obs.frame == 3
    assert np.all(e[behind] == 1e6 - adj.obs.uv[behind])
    for j in np.flatnonzero(~behind)[:50]:
        c, f = adj.obs.cam[j], adj.obs.frame[j]
        s = (1.0 if adj.obs.led[j] == 0 else -1.0) * 0.5 * L
        X = se3.transform_points(state.T_cam_world[c], state.m[f] + s * state.u[f])
        np.testing.assert_allclose(e[j], cams[c].project(X) - adj.obs.uv[j], rtol=1e-13, atol=1e-12)


def test_small_inverse_is_numpys_and_refuses_a_singular_matrix():
    from camnet.calib import ba_kernels

    rng = np.random.default_rng(7)
    for n in (2, 5, 6):
        A = rng.normal(size=(n, n))
        A[0] *= 1e-6  # a badly scaled row: the pivoting matters
        out = np.empty((n, n))
        ba_kernels._inverse(A, out)
        np.testing.assert_allclose(out @ A, np.eye(n), rtol=0, atol=1e-8)
    with pytest.raises(np.linalg.LinAlgError):
        ba_kernels._inverse(np.zeros((5, 5)), np.empty((5, 5)))


def test_intrinsic_columns_are_the_residuals_derivatives():
    """The focal, principal-point and k1 columns of the compiled normal equations: the gradient's intrinsic entries
    against central differences of the residuals (fy follows fx at the camera's aspect ratio)."""
    cams, obs, state, fixed, w = _problem(6)
    free = {1: ("focal", "principal_point", "k1"), 2: ("focal",)}
    adj = WandBundleAdjuster(cams, obs, len(state.m), L, fixed, free)
    st = BAState(state.T_cam_world, state.m, state.u, adj.initial_intrinsics())
    wo = w[adj.order]
    _, _, _, gc, _ = adj._normal_equations(st, wo)
    e0 = adj.residuals(st)
    for c, entries in ((1, ((0, 6), (1, 7), (2, 8), (3, 9))), (2, ((0, 6),))):
        for k, col in entries:
            h = 1e-5 * max(1.0, abs(st.intr[c, k]))
            up, down = st.copy(), st.copy()
            up.intr[c, k] += h
            down.intr[c, k] -= h
            J = (adj.residuals(up) - adj.residuals(down)) / (2 * h)
            ref = -np.sum(wo[:, None] * J * e0)
            np.testing.assert_allclose(gc[c, col], ref, rtol=1e-5, atol=1e-9 * np.abs(gc).max())
    assert np.all(gc[2, 7:] == 0.0) and np.all(gc[0, 6:] == 0.0)  # slots a camera does not estimate


def test_huber_cost_and_weights_are_the_formulas():
    from camnet.calib import ba_kernels

    rng = np.random.default_rng(5)
    e = rng.normal(size=(400, 2)) * np.where(rng.random((400, 1)) < 0.1, 20.0, 1.0)  # 10 % far beyond k
    e[0] = 0.0
    sigma, k = 1.3, 2.5
    r = np.hypot(e[:, 0], e[:, 1]) / sigma
    assert (r > k).sum() > 20
    cost = np.sum(np.where(r <= k, 0.5 * r**2, k * r - 0.5 * k * k))
    assert ba_kernels.huber_cost(e, sigma, k) == pytest.approx(cost, rel=1e-12)
    np.testing.assert_allclose(ba_kernels.huber_weights(e, sigma, k), np.where(r <= k, 1.0, k / np.maximum(r, 1e-300)),
                               rtol=1e-12)
