"""The wand bundle adjustment's per-observation kernels, compiled by numba.

Each kernel is one pass over the observations (or the frames) with the arithmetic of one point written out:
projection with distortion, its Jacobian, the camera (2×6) and wand (2×5) blocks, and their sums into the normal
equations. NumPy's batched forms of the same products spend most of their time on tiny (2×3, 2×6) matrices and on
temporaries; one compiled loop over the rows does the same work without either, which is what lets the simulator's
hundreds of nodes adjust their neighbourhoods often (docs/results.md, simulator speed).

Layout conventions (as `bundle.WandBundleAdjuster` holds them): observations sorted by camera then frame;
`intr[c]` = (fx, fy, cx, cy, k1, k2, p1, p2, k3) of camera c; `sh[j]` = ±L/2, the signed half wand length of the
observation's LED; `T[c]` = T_cam_world. A point with camera depth below 1e-6 is projected to (1e6, 1e6) with the
Jacobian of a point on the optical axis, so the adjustment sees a huge, smooth residual instead of a NaN.

Compiled on first use and cached next to this file (`cache=True`), so a process pays the compilation once per
installation, not once per run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

MIN_DEPTH = 1e-6  # camera depth below which a point counts as behind the camera
BEHIND_PX = 1e6  # the pixel such a point is projected to


@njit(cache=True)
def _pixel(p, x, y):
    """Distorted pixel of normalised (x, y): PinholeCamera.normalized_to_pixel(distort(xy))."""
    k1, k2, p1, p2, k3 = p[4], p[5], p[6], p[7], p[8]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return p[0] * xd + p[2], p[1] * yd + p[3]


@njit(cache=True)
def _pixel_jacobian(p, X, Y, Z, J):
    """J (2×3) = d(u, v)/d(X, Y, Z) at a point in front of the camera; returns (u, v)."""
    k1, k2, p1, p2, k3 = p[4], p[5], p[6], p[7], p[8]
    iz = 1.0 / Z
    x = X * iz
    y = Y * iz
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    a00 = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
    a01 = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
    a11 = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
    fx, fy = p[0], p[1]
    J[0, 0] = fx * a00 * iz
    J[0, 1] = fx * a01 * iz
    J[0, 2] = -fx * (a00 * x + a01 * y) * iz
    J[1, 0] = fy * a01 * iz
    J[1, 1] = fy * a11 * iz
    J[1, 2] = -fy * (a01 * x + a11 * y) * iz
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return fx * xd + p[2], fy * yd + p[3]


@njit(cache=True)
def _camera_point(T, m, u, c, f, s):
    """The LED's world point m_f + s u_f in camera c: (Xw, Xc) as 3-tuples."""
    w0 = m[f, 0] + s * u[f, 0]
    w1 = m[f, 1] + s * u[f, 1]
    w2 = m[f, 2] + s * u[f, 2]
    c0 = T[c, 0, 0] * w0 + T[c, 0, 1] * w1 + T[c, 0, 2] * w2 + T[c, 0, 3]
    c1 = T[c, 1, 0] * w0 + T[c, 1, 1] * w1 + T[c, 1, 2] * w2 + T[c, 1, 3]
    c2 = T[c, 2, 0] * w0 + T[c, 2, 1] * w1 + T[c, 2, 2] * w2 + T[c, 2, 3]
    return c0, c1, c2


@njit(cache=True)
def _blocks(T, Bu, intr, c, f, s, X0, X1, X2, J, A, B):
    """Projection of camera point X (in front or not) with the camera block's pose columns A[:, :6] (left
    perturbation [ρ, φ]) and the wand block B (2×5: midpoint, then the direction's two tangent coordinates).
    Returns (u, v)."""
    if X2 < MIN_DEPTH:
        J[0, 0], J[0, 1], J[0, 2] = intr[c, 0], 0.0, 0.0
        J[1, 0], J[1, 1], J[1, 2] = 0.0, intr[c, 1], 0.0
        pu, pv = BEHIND_PX, BEHIND_PX
    else:
        pu, pv = _pixel_jacobian(intr[c], X0, X1, X2, J)
    for r in range(2):
        j0, j1, j2 = J[r, 0], J[r, 1], J[r, 2]
        # d X_c / d[ρ, φ] = [I, −X_c^]
        A[r, 0], A[r, 1], A[r, 2] = j0, j1, j2
        A[r, 3] = -(j1 * X2 - j2 * X1)
        A[r, 4] = -(j2 * X0 - j0 * X2)
        A[r, 5] = -(j0 * X1 - j1 * X0)
        # d X_c / d(m, tangent) = R [I, s Bu]
        jr0 = j0 * T[c, 0, 0] + j1 * T[c, 1, 0] + j2 * T[c, 2, 0]
        jr1 = j0 * T[c, 0, 1] + j1 * T[c, 1, 1] + j2 * T[c, 2, 1]
        jr2 = j0 * T[c, 0, 2] + j1 * T[c, 1, 2] + j2 * T[c, 2, 2]
        B[r, 0], B[r, 1], B[r, 2] = jr0, jr1, jr2
        B[r, 3] = s * (jr0 * Bu[f, 0, 0] + jr1 * Bu[f, 1, 0] + jr2 * Bu[f, 2, 0])
        B[r, 4] = s * (jr0 * Bu[f, 0, 1] + jr1 * Bu[f, 1, 1] + jr2 * Bu[f, 2, 1])
    return pu, pv


@njit(cache=True)
def _inverse(A, out):
    """out = A⁻¹ of a small square matrix by Gauss-Jordan elimination with partial pivoting (LAPACK's getrf/getri
    in effect; a hand-written loop compiles in a fraction of the time numba's LAPACK bindings take). Raises
    LinAlgError on an exactly singular matrix, as np.linalg.inv does."""
    n = A.shape[0]
    M = A.copy()
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        big = abs(M[col, col])
        for r in range(col + 1, n):
            if abs(M[r, col]) > big:
                big = abs(M[r, col])
                piv = r
        if big == 0.0:
            raise np.linalg.LinAlgError("Singular matrix")
        if piv != col:
            for j in range(n):
                M[col, j], M[piv, j] = M[piv, j], M[col, j]
                out[col, j], out[piv, j] = out[piv, j], out[col, j]
        d = 1.0 / M[col, col]
        for j in range(n):
            M[col, j] *= d
            out[col, j] *= d
        for r in range(n):
            if r != col:
                f = M[r, col]
                if f != 0.0:
                    for j in range(n):
                        M[r, j] -= f * M[col, j]
                        out[r, j] -= f * out[col, j]


@njit(cache=True)
def residuals(T, m, u, cam, frame, sh, intr, uv):
    """Reprojection residuals (n, 2), pixels."""
    n = cam.shape[0]
    e = np.empty((n, 2))
    for j in range(n):
        c = cam[j]
        X0, X1, X2 = _camera_point(T, m, u, c, frame[j], sh[j])
        if X2 < MIN_DEPTH:
            e[j, 0] = BEHIND_PX - uv[j, 0]
            e[j, 1] = BEHIND_PX - uv[j, 1]
        else:
            pu, pv = _pixel(intr[c], X0 / X2, X1 / X2)
            e[j, 0] = pu - uv[j, 0]
            e[j, 1] = pv - uv[j, 1]
    return e


@njit(cache=True)
def tangent_basis(u):
    """(F, 3, 2) orthonormal bases of the planes perpendicular to the unit vectors u (F, 3): b1 = u × a / |u × a|
    with a = x̂ unless u is within 26° of it (then ŷ), b2 = u × b1."""
    F = u.shape[0]
    out = np.empty((F, 3, 2))
    for f in range(F):
        u0, u1, u2 = u[f, 0], u[f, 1], u[f, 2]
        if abs(u0) < 0.9:  # a = (1, 0, 0)
            b0, b1_, b2 = 0.0, u2, -u1
        else:  # a = (0, 1, 0)
            b0, b1_, b2 = -u2, 0.0, u0
        n = math.sqrt(b0 * b0 + b1_ * b1_ + b2 * b2)
        b0, b1_, b2 = b0 / n, b1_ / n, b2 / n
        out[f, 0, 0], out[f, 1, 0], out[f, 2, 0] = b0, b1_, b2
        out[f, 0, 1] = u1 * b2 - u2 * b1_
        out[f, 1, 1] = u2 * b0 - u0 * b2
        out[f, 2, 1] = u0 * b1_ - u1 * b0
    return out


@njit(cache=True)
def frame_update(m, u, Bu, df):
    """The frames' step: m + df[:, :3] and u moved in its tangent plane by df[:, 3:], renormalised."""
    F = m.shape[0]
    m_new = np.empty((F, 3))
    u_new = np.empty((F, 3))
    for f in range(F):
        for i in range(3):
            m_new[f, i] = m[f, i] + df[f, i]
            u_new[f, i] = u[f, i] + Bu[f, i, 0] * df[f, 3] + Bu[f, i, 1] * df[f, 4]
        n = math.sqrt(u_new[f, 0] ** 2 + u_new[f, 1] ** 2 + u_new[f, 2] ** 2)
        for i in range(3):
            u_new[f, i] /= n
    return m_new, u_new


@njit(cache=True)
def huber_cost(e, sigma, k):
    """Σ ρ(|e_j| / σ) over the (n, 2) residuals, Huber's ρ: r²/2 within k, k r − k²/2 beyond."""
    total = 0.0
    for j in range(e.shape[0]):
        r = math.sqrt(e[j, 0] * e[j, 0] + e[j, 1] * e[j, 1]) / sigma
        total += 0.5 * r * r if r <= k else k * r - 0.5 * k * k
    return total


@njit(cache=True)
def huber_weights(e, sigma, k):
    """The IRLS weights of Huber's ρ: 1 within k, k / r beyond."""
    n = e.shape[0]
    w = np.empty(n)
    for j in range(n):
        r = math.sqrt(e[j, 0] * e[j, 0] + e[j, 1] * e[j, 1]) / sigma
        w[j] = 1.0 if r <= k else k / max(r, 1e-300)
    return w


@njit(cache=True)
def normal_equations(T, m, u, Bu, cam, frame, pair, sh, intr, uv, w, n_pairs, active, col_focal, col_pp, col_k1):
    """The weighted Gauss-Newton blocks: U (C, d, d) per camera, V (F, 5, 5) per frame, W (P, d, 5) per
    (camera, frame) pair, the gradients gc (C, d) and gf (F, 5) (negated: the right-hand sides), and the
    residuals e (n, 2). A camera's d unknowns are its pose's 6, then the intrinsic columns in use (`col_focal`,
    `col_pp` (two), `col_k1`; −1 when not estimated): the focal length fx (fy = fx · the camera's fy/fx), the
    principal point, k1. `active` (C, d) is 1 where a camera estimates the unknown, 0 where it holds it (no
    column)."""
    n = cam.shape[0]
    C = T.shape[0]
    F = m.shape[0]
    d = active.shape[1]
    e = np.empty((n, 2))
    U = np.zeros((C, d, d))
    V = np.zeros((F, 5, 5))
    W = np.zeros((n_pairs, d, 5))
    gc = np.zeros((C, d))
    gf = np.zeros((F, 5))
    J = np.empty((2, 3))
    A = np.zeros((2, d))
    B = np.empty((2, 5))
    for j in range(n):
        c = cam[j]
        f = frame[j]
        s = sh[j]
        X0, X1, X2 = _camera_point(T, m, u, c, f, s)
        pu, pv = _blocks(T, Bu, intr, c, f, s, X0, X1, X2, J, A, B)
        if d > 6:
            for a in range(6, d):
                A[0, a] = 0.0
                A[1, a] = 0.0
            if X2 >= MIN_DEPTH:  # a point behind the camera: flagged by its residual, no pull on the intrinsics
                if col_focal >= 0:  # u = fx x_d + cx, v = (fy/fx) fx y_d + cy
                    A[0, col_focal] = (pu - intr[c, 2]) / intr[c, 0]
                    A[1, col_focal] = (pv - intr[c, 3]) / intr[c, 0]
                if col_pp >= 0:
                    A[0, col_pp] = 1.0
                    A[1, col_pp + 1] = 1.0
                if col_k1 >= 0:  # x_d gains x r², y_d gains y r²
                    x = X0 / X2
                    y = X1 / X2
                    r2 = x * x + y * y
                    A[0, col_k1] = intr[c, 0] * x * r2
                    A[1, col_k1] = intr[c, 1] * y * r2
        for a in range(d):
            A[0, a] *= active[c, a]
            A[1, a] *= active[c, a]
        e0 = pu - uv[j, 0]
        e1 = pv - uv[j, 1]
        e[j, 0] = e0
        e[j, 1] = e1
        wj = w[j]
        p = pair[j]
        for a in range(d):
            wa0 = wj * A[0, a]
            wa1 = wj * A[1, a]
            gc[c, a] -= wa0 * e0 + wa1 * e1
            for b in range(a, d):
                U[c, a, b] += wa0 * A[0, b] + wa1 * A[1, b]
            for b in range(5):
                W[p, a, b] += wa0 * B[0, b] + wa1 * B[1, b]
        for a in range(5):
            wb0 = wj * B[0, a]
            wb1 = wj * B[1, a]
            gf[f, a] -= wb0 * e0 + wb1 * e1
            for b in range(a, 5):
                V[f, a, b] += wb0 * B[0, b] + wb1 * B[1, b]
    for c in range(C):
        for a in range(d):
            for b in range(a + 1, d):
                U[c, b, a] = U[c, a, b]
    for f in range(F):
        for a in range(5):
            for b in range(a + 1, 5):
                V[f, b, a] = V[f, a, b]
    return e, U, V, W, gc, gf


@njit(cache=True)
def standardized_r2(T, m, u, Bu, cam, frame, sh, intr, uv, sigma):
    """Per point eᵀ (σ² (I − H + 10⁻³ I))⁻¹ e with H = B V⁻¹ Bᵀ its leverage in its frame's (unweighted) wand fit,
    in the observations' order."""
    n = cam.shape[0]
    F = m.shape[0]
    Bs = np.empty((n, 2, 5))
    es = np.empty((n, 2))
    V = np.zeros((F, 5, 5))
    J = np.empty((2, 3))
    A = np.empty((2, 6))
    B = np.empty((2, 5))
    for j in range(n):
        c = cam[j]
        f = frame[j]
        s = sh[j]
        X0, X1, X2 = _camera_point(T, m, u, c, f, s)
        pu, pv = _blocks(T, Bu, intr, c, f, s, X0, X1, X2, J, A, B)
        es[j, 0] = pu - uv[j, 0]
        es[j, 1] = pv - uv[j, 1]
        for r in range(2):
            for a in range(5):
                Bs[j, r, a] = B[r, a]
        for a in range(5):
            for b in range(5):
                V[f, a, b] += B[0, a] * B[0, b] + B[1, a] * B[1, b]
    Vinv = np.empty((F, 5, 5))
    for f in range(F):
        for a in range(5):
            V[f, a, a] += 1e-12
        _inverse(V[f], Vinv[f])
    out = np.empty(n)
    BV = np.empty((2, 5))
    for j in range(n):
        f = frame[j]
        for r in range(2):
            for b in range(5):
                acc = 0.0
                for a in range(5):
                    acc += Bs[j, r, a] * Vinv[f, a, b]
                BV[r, b] = acc
        h00 = 0.0
        h01 = 0.0
        h10 = 0.0
        h11 = 0.0
        for b in range(5):
            h00 += BV[0, b] * Bs[j, 0, b]
            h01 += BV[0, b] * Bs[j, 1, b]
            h10 += BV[1, b] * Bs[j, 0, b]
            h11 += BV[1, b] * Bs[j, 1, b]
        # M = I − H, its leverage capped (a point that alone fixes its frame carries no test power)
        m00 = 1.0 - h00 + 1e-3
        m01 = -h01
        m10 = -h10
        m11 = 1.0 - h11 + 1e-3
        det = m00 * m11 - m01 * m10
        e0 = es[j, 0]
        e1 = es[j, 1]
        out[j] = (e0 * (m11 * e0 - m01 * e1) + e1 * (-m10 * e0 + m00 * e1)) / det / (sigma * sigma)
    return out


@njit(cache=True)
def reduced_system(U, V, W, gc, gf, pair_slot, frame_ptr, frame_pairs, free):
    """Schur complement on the frames: S = U − Σ_f W_f V_f⁻¹ W_fᵀ over the free cameras (d·nf square, d a camera's
    unknowns) and its right-hand side gc − Σ_f W_f V_f⁻¹ gf, with V⁻¹ (V + 10⁻¹² I inverted per frame).
    `frame_pairs[frame_ptr[f]:frame_ptr[f + 1]]` are frame f's pairs with a free camera, `pair_slot[p]` that
    camera's block."""
    F = V.shape[0]
    d = U.shape[1]
    nf = free.shape[0]
    N = d * nf
    S = np.zeros((N, N))
    rhs = np.zeros(N)
    for i in range(nf):
        c = free[i]
        for a in range(d):
            rhs[d * i + a] = gc[c, a]
            for b in range(d):
                S[d * i + a, d * i + b] = U[c, a, b]
    Vinv = np.empty((F, 5, 5))
    kmax = 0
    for f in range(F):
        kmax = max(kmax, frame_ptr[f + 1] - frame_ptr[f])
    Y = np.empty((kmax, d, 5))
    Vf = np.empty((5, 5))
    for f in range(F):
        for a in range(5):
            for b in range(5):
                Vf[a, b] = V[f, a, b]
            Vf[a, a] += 1e-12
        Vi = Vinv[f]
        _inverse(Vf, Vi)
        lo = frame_ptr[f]
        k = frame_ptr[f + 1] - lo
        for q in range(k):
            p = frame_pairs[lo + q]
            r0 = d * pair_slot[p]
            for a in range(d):
                for b in range(5):
                    acc = 0.0
                    for t in range(5):
                        acc += W[p, a, t] * Vi[t, b]
                    Y[q, a, b] = acc
                acc = 0.0
                for b in range(5):
                    acc += Y[q, a, b] * gf[f, b]
                rhs[r0 + a] -= acc
        for q1 in range(k):
            r1 = d * pair_slot[frame_pairs[lo + q1]]
            for q2 in range(q1, k):
                p2 = frame_pairs[lo + q2]
                r2 = d * pair_slot[p2]
                for a in range(d):
                    for b in range(a if q1 == q2 else 0, d):  # a diagonal block is symmetric: its upper half
                        acc = 0.0
                        for t in range(5):
                            acc += Y[q1, a, t] * W[p2, b, t]
                        S[r1 + a, r2 + b] -= acc
                        if q1 != q2 or a != b:
                            S[r2 + b, r1 + a] -= acc
    return S, rhs, Vinv


@njit(cache=True)
def frame_steps(Vinv, gf, W, pair_slot, pair_frame, free_pairs, dc):
    """Each frame's step given the cameras' step dc (d per free camera): V_f⁻¹ (gf_f − Σ_c W_cfᵀ dc_c), (F, 5)."""
    F = Vinv.shape[0]
    d = W.shape[1]
    t = gf.copy()
    for q in range(free_pairs.shape[0]):
        p = free_pairs[q]
        f = pair_frame[p]
        r0 = d * pair_slot[p]
        for b in range(5):
            acc = 0.0
            for a in range(d):
                acc += W[p, a, b] * dc[r0 + a]
            t[f, b] -= acc
    df = np.empty((F, 5))
    for f in range(F):
        for a in range(5):
            acc = 0.0
            for b in range(5):
                acc += Vinv[f, a, b] * t[f, b]
            df[f, a] = acc
    return df
