"""Refinement of cluster calibrations by Gaussian belief propagation (paper 001 §IV-B; docs/belief_propagation.md).

Every node's cluster calibration (`ClusterEstimate`) gives its member cameras' θ_k = (ω_k, C_k, f_k) and their
joint information, in the cluster's own frame and scale. Clusters that share cameras disagree on them; belief
propagation over the *cluster graph* (clusters adjacent when they share ≥ 2 cameras) makes them agree by passing
Gaussian messages over the shared cameras, each node only talking to its neighbours.

**Frames.** A `Similarity` (s, R, t) maps cluster j's frame into cluster i's: X_i = s R X_j + t, so
R_cam_world ↦ R_cam_world Rᵀ, C ↦ s R C + t, f ↦ f (`align_similarity` fits it to the cameras two clusters share:
≥ 2 cameras, closed-form start, Gauss-Newton on all 7 dof with centres and rotations).

**Tangent.** Inside, every Gaussian is in information form (Λ, η), density ∝ exp(−½ δᵀΛδ + ηᵀδ), over a
per-camera tangent δ = (δφ, δc, δf) at a stated linearisation point θ̄: R_cam_world = exp(δφ^) R̄_cam_world (δφ in
camera axes), C = C̄ + R̄_cam_worldᵀ δc (δc in camera axes, the cluster's length unit), f = f̄ + δf. In these
coordinates a similarity acts as diag(1, 1, 1, s, s, s, 1) per camera, whatever its rotation: a message mapped
into another cluster's frame keeps its structure (and a diagonal one stays diagonal). The θ-coordinate
information of `ClusterEstimate` (additive in ω, C, f) is converted at the boundary.

**Gauge.** A cluster's information is singular along the 7 similarity directions of its cameras (its frame is
arbitrary). `free_gauge_information` accepts it free (the bundle adjustment's normal matrix with the structure
eliminated and no gauge prior) or with the gauge fixed by zero information along 7 fixed directions (e.g. the
owner's pose and one scale coordinate not estimated) and returns it free. BP keeps it free: messages carry only
what the clusters know about the *shape* of the shared cameras; the gauge is fixed explicitly at each mean update
by taking the step of least norm (no motion along the similarity directions, in a metric with centres in units
of the cluster's scene scale), so a cluster's frame stays where its own estimate put it.

**Messages** (i → j over S = C_i ∩ C_j): the cavity (i's belief without j's last message, which divides out what
j sent, exactly) marginalised onto S by a Schur complement, damped against the last message sent
(α new + (1−α) old, `DAMPING`), sent with i's mean of S as its linearisation point. The receiver fits the
similarity from that mean to its own mean of S (so the alignment is relinearised every time the means move),
maps the message into its frame and re-centres it at its own mean when it forms its belief.

**Variants.** "full" passes the full information; "diagonal" replaces each covariance by its diagonal (the
cluster's prior in the minimum-norm gauge, then every message), as the paper did and found better on real data;
there the belief is a product of independent scalar Gaussians and a message is a selection, no Schur complement.

Defaults: `DAMPING` 0.5 (the usual choice for loopy Gaussian BP: undamped messages over the dense loops of
overlapping clusters can oscillate); stop when no shared camera centre moves more than `TOL_SCENE` = 1e-4 of its
cluster's scene scale (RMS distance of its centres from their centroid) in an iteration, or after
`MAX_ITERATIONS` = 50 (the synthetic loopy networks of 10-15 cameras stop in 8-12 at damping 0.5).

On a tree-shaped cluster graph with full covariances the fixed point is the exact centralised fusion (the product
of all clusters' Gaussians in one frame); on loopy graphs information shared around loops is counted more than
once (the beliefs are over-confident), the means stay close. `consistency` measures the paper's metric: the
spread of several clusters' estimates of each camera after aligning all clusters to one common frame;
`compare_to_reference` the error against a reference (a centralised estimate, or ground truth) after a 7-dof fit.

The wand pipeline's factor solve (camnet/node/factors.py, factor_math.py) fits in its conventions (information
form in a tangent at a linearisation point, η − Λξ as the gradient, re-centring as marginal.EdgePrior does) but
not as code: it solves one linear system in one global frame (the reference camera's) over SE(3) poses with known
intrinsics and wand factors, while here each cluster keeps its own similarity frame, the unknowns carry a focal
length, and what is passed are marginals over camera sets.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from camnet.errors import CalibrationError, InputError
from camnet.geometry import so3
from camnet.vision.cluster_types import THETA_DIM, ClusterEstimate

VARIANTS = ("full", "diagonal")
DAMPING = 0.5  # weight of the new message against the last one sent
TOL_SCENE = 1e-4  # stop when no shared centre moves more than this × scene scale in an iteration
MAX_ITERATIONS = 50
GAUGE_DIM = 7  # rotation 3, translation 3, scale 1
_NULL_REL = 1e-6  # an information's gauge eigenvalues, relative to its largest (after Jacobi scaling)
_GAP = 1e3  # the 8th smallest eigenvalue must exceed the 7th by this


# ------------------------------------------------------------------------------------------------
# θ and its tangent
# ------------------------------------------------------------------------------------------------
def _as_theta(theta, what: str) -> np.ndarray:
    th = np.asarray(theta, dtype=float)
    if th.ndim != 2 or th.shape[1] != THETA_DIM:
        raise CalibrationError(f"{what}: θ must be (m, {THETA_DIM}) (ω, C, f per camera), got {th.shape}")
    if not np.all(np.isfinite(th)):
        raise CalibrationError(f"{what}: θ holds a non-finite value")
    return th


def _rot(theta: np.ndarray) -> np.ndarray:
    """R_cam_world of each camera (m, 3, 3)."""
    return so3.exp(theta[:, :3]).reshape(-1, 3, 3)


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (m, 3) of rotations (m, 3, 3), angle ≤ π: vectorised (this runs for every message),
    the rare angles within 0.1 rad of π by so3.log, which is stable there."""
    R = R.reshape(-1, 3, 3)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sin2 = np.linalg.norm(w, axis=1)  # 2 sin θ
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) * 0.5, -1.0, 1.0)
    theta = np.arctan2(0.5 * sin2, cos)
    small = theta < 1e-6
    coef = np.where(small, 0.5 * (1.0 + theta**2 / 6.0), theta / np.where(small, 1.0, sin2))
    out = coef[:, None] * w
    for k in np.flatnonzero(np.pi - theta <= 0.1):
        out[k] = so3.log(R[k])
    return out


def boxminus(theta_a: np.ndarray, theta_b: np.ndarray) -> np.ndarray:
    """The tangent δ (m, 7) at θ_b with θ_a = θ_b ⊞ δ (module docstring: δφ, δc in camera axes, δf)."""
    Ra, Rb = _rot(theta_a), _rot(theta_b)
    d = np.empty_like(theta_a)
    d[:, :3] = _log(Ra @ Rb.transpose(0, 2, 1))
    d[:, 3:6] = np.einsum("kij,kj->ki", Rb, theta_a[:, 3:6] - theta_b[:, 3:6])
    d[:, 6] = theta_a[:, 6] - theta_b[:, 6]
    return d


def boxplus(theta_b: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """θ_b moved by the tangent δ (m, 7); rotation vectors canonical (angle ≤ π)."""
    Rb = _rot(theta_b)
    out = np.empty_like(theta_b)
    out[:, :3] = _log(so3.exp(delta[:, :3]).reshape(-1, 3, 3) @ Rb)
    out[:, 3:6] = theta_b[:, 3:6] + np.einsum("kji,kj->ki", Rb, delta[:, 3:6])
    out[:, 6] = theta_b[:, 6] + delta[:, 6]
    return out


def _block_diag(blocks: np.ndarray) -> np.ndarray:
    m, b, _ = blocks.shape
    out = np.zeros((m * b, m * b))
    for k in range(m):
        out[k * b:(k + 1) * b, k * b:(k + 1) * b] = blocks[k]
    return out


def _tangent_from_theta_jac(theta: np.ndarray) -> np.ndarray:
    """J (7m × 7m) with δ = J dθ for an additive change dθ of θ (ω, C, f) at θ: δφ = J_l(ω) dω, δc = R dC."""
    R = _rot(theta)
    blocks = np.zeros((len(theta), THETA_DIM, THETA_DIM))
    for k in range(len(theta)):
        blocks[k, :3, :3] = so3.left_jacobian(theta[k, :3])
        blocks[k, 3:6, 3:6] = R[k]
        blocks[k, 6, 6] = 1.0
    return _block_diag(blocks)


def _theta_from_tangent_jac(theta: np.ndarray) -> np.ndarray:
    """The inverse of _tangent_from_theta_jac."""
    R = _rot(theta)
    blocks = np.zeros((len(theta), THETA_DIM, THETA_DIM))
    for k in range(len(theta)):
        blocks[k, :3, :3] = so3.left_jacobian_inv(theta[k, :3])
        blocks[k, 3:6, 3:6] = R[k].T
        blocks[k, 6, 6] = 1.0
    return _block_diag(blocks)


def gauge_basis(theta: np.ndarray) -> np.ndarray:
    """(7m × 7) tangent directions of the similarity action at θ (columns: rotation ρ, translation τ, scale σ of
    X ↦ (1+σ) exp(ρ) X + τ). The information of a cluster's shape is null along them."""
    R = _rot(theta)
    G = np.zeros((THETA_DIM * len(theta), GAUGE_DIM))
    for k in range(len(theta)):
        r = THETA_DIM * k
        C = theta[k, 3:6]
        G[r:r + 3, 0:3] = -R[k]
        G[r + 3:r + 6, 0:3] = -R[k] @ so3.hat(C)
        G[r + 3:r + 6, 3:6] = R[k]
        G[r + 3:r + 6, 6] = R[k] @ C
    return G


def scene_scale(theta: np.ndarray) -> float:
    """RMS distance of the camera centres from their centroid (the length the stopping rule is relative to)."""
    C = theta[:, 3:6]
    return float(np.sqrt(np.mean(np.sum((C - C.mean(axis=0)) ** 2, axis=1))))


def _metric(m: int, scale: float) -> np.ndarray:
    """Per-coordinate units of the gauge metric: 1 rad, `scale` length, 1 px."""
    u = np.tile(np.array([1.0, 1.0, 1.0, scale, scale, scale, 1.0]), m)
    return u


def _sym(S: np.ndarray) -> np.ndarray:
    return 0.5 * (S + S.T)


def _orth(G: np.ndarray) -> np.ndarray:
    Q, _ = np.linalg.qr(G)
    return Q


def _project_free(L: np.ndarray, eta: np.ndarray, theta: np.ndarray, scale: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(Λ, η) with their components along the similarity directions at θ removed (orthogonally, in the metric
    with centres in units of `scale`)."""
    u = _metric(len(theta), scale)
    Q = _orth(gauge_basis(theta) / u[:, None])  # the gauge in the scaled coordinates δ / u
    P = np.eye(len(u)) - Q @ Q.T
    Lu = L * np.outer(u, u)
    Lu = _sym(P @ Lu @ P)
    return Lu / np.outer(u, u), (P @ (eta * u)) / u


def _gauge_fixed_solve(L: np.ndarray, eta: np.ndarray, theta: np.ndarray, scale: float) -> np.ndarray:
    """The step δ solving Λ δ = η with no component along the similarity directions at θ (least norm in the
    metric with centres in units of `scale`); Λ is singular along them."""
    u = _metric(len(theta), scale)
    Q = _orth(gauge_basis(theta) / u[:, None])
    Lu = L * np.outer(u, u)
    b = eta * u
    b = b - Q @ (Q.T @ b)  # the gauge part of η: what alignment left inconsistent, no information moves it
    kappa = max(float(np.trace(Lu)) / len(u), 1e-300)
    x = np.linalg.solve(_sym(Lu) + kappa * (Q @ Q.T), b)
    x = x - Q @ (Q.T @ x)
    return x * u


def free_gauge_information(theta: np.ndarray, info: np.ndarray, *, what: str = "cluster") -> np.ndarray:
    """The information of θ (ClusterEstimate's θ coordinates) made free along the 7 similarity directions.

    Accepts an information that is singular along 7 directions: either the similarity directions themselves
    (a free gauge; returned as it is, its numerical leakage along them removed) or 7 fixed directions transversal
    to them (a gauge fixed in the solve, the fixed parameters with zero information); then the free information
    is Πᵀ Λ Π, Π = I − G (EᵀG)⁻¹ Eᵀ (G the similarity directions, E the null directions, both in θ's own
    coordinates, where a solve holds parameters): the information of any θ is that of its gauge-equivalent on
    the fixed slice {Eᵀ dθ = 0}. Raises `CalibrationError` for an information of full
    rank (a gauge fixed by a prior), or singular along more than 7 directions (a parameter the cluster does not
    determine)."""
    theta = _as_theta(theta, what)
    m = len(theta)
    info = np.asarray(info, dtype=float)
    n = THETA_DIM * m
    if info.shape != (n, n):
        raise CalibrationError(f"{what}: information {info.shape} does not fit {m} cameras of {THETA_DIM}")
    if not np.all(np.isfinite(info)):
        raise CalibrationError(f"{what}: information holds a non-finite value")
    asym = np.abs(info - info.T).max()
    if asym > 1e-8 * max(np.abs(info).max(), 1e-300):
        raise CalibrationError(f"{what}: information is not symmetric (max |Λ − Λᵀ| = {asym:.3g})")
    if m < 2:
        raise CalibrationError(f"{what}: one camera has no shape to refine; a cluster needs ≥ 2 cameras")
    L = _sym(info)
    d = np.diag(L).copy()
    dmax = float(d.max())
    if not dmax > 0:
        raise CalibrationError(f"{what}: information is zero")
    s = np.sqrt(np.where(d > 1e-12 * dmax, d, dmax))  # Jacobi scaling for the rank decision only
    w, V = np.linalg.eigh(L / np.outer(s, s))
    wmax = float(w[-1])
    if w[GAUGE_DIM - 1] > _NULL_REL * wmax:
        raise CalibrationError(
            f"{what}: information has no 7-dimensional null space (its 7 smallest eigenvalues relative to the "
            f"largest: {np.array2string(w[:GAUGE_DIM] / wmax, precision=2)}); belief propagation needs the "
            "information of θ free along the similarity (no gauge prior) or with 7 fixed directions given zero "
            "information")
    if n > GAUGE_DIM and w[GAUGE_DIM] <= max(_GAP * abs(w[GAUGE_DIM - 1]), 1e-12 * wmax):
        raise CalibrationError(
            f"{what}: information is singular along more than the 7 gauge directions (8th smallest eigenvalue "
            f"{w[GAUGE_DIM] / wmax:.2g} of the largest): some camera parameter is not determined by the cluster")
    # the slice is {Eᵀ dθ = 0} in θ's own coordinates, where a solve fixes parameters (and where a gauge-fixed
    # covariance's null space is the slice's normal): no rescaling here
    E = _orth(V[:, :GAUGE_DIM] / s[:, None])
    G = _theta_from_tangent_jac(theta) @ gauge_basis(theta)
    G = G / np.linalg.norm(G, axis=0)
    EG = E.T @ G
    if np.linalg.cond(EG) > 1e8:
        raise CalibrationError(f"{what}: information is singular along directions a similarity cannot absorb "
                               "(its null space is not transversal to the gauge)")
    Pi = np.eye(n) - G @ np.linalg.solve(EG, E.T)
    return _sym(Pi.T @ L @ Pi)


def _transport(p: np.ndarray, q: np.ndarray, L: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Λ, η) of a Gaussian in the tangent at θ = p re-expressed in the tangent at θ = q (first order):
    δ_p = M⁻¹ (δ_q − d), d = p ⊟ q, so Λ_q = M⁻ᵀ Λ_p M⁻¹, η_q = M⁻ᵀ η_p + Λ_q d (marginal.EdgePrior.recentre's
    re-centring on this tangent)."""
    d = boxminus(p, q)
    Rp, Rq = _rot(p), _rot(q)
    blocks = np.zeros((len(p), THETA_DIM, THETA_DIM))
    for k in range(len(p)):
        blocks[k, :3, :3] = so3.left_jacobian(d[k, :3])  # exp(x) exp(d) = exp(d + J_l(d)⁻¹ x)
        blocks[k, 3:6, 3:6] = Rp[k] @ Rq[k].T
        blocks[k, 6, 6] = 1.0
    Minv = _block_diag(blocks)
    Lq = _sym(Minv.T @ L @ Minv)
    return Lq, Minv.T @ eta + Lq @ d.reshape(-1)


def _diagonalise(L: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian with the same mean and the diagonal of its covariance (Λ full rank)."""
    if np.count_nonzero(L - np.diag(np.diag(L))) == 0:
        return L, eta
    cov = np.linalg.inv(L)
    mean = cov @ eta
    Ld = np.diag(1.0 / np.diag(cov))
    return Ld, Ld @ mean


# ------------------------------------------------------------------------------------------------
# Frame alignment
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Similarity:
    """X_dst = scale · R_dst_src X_src + t_dst_src (cluster src's frame into cluster dst's)."""

    scale: float
    R_dst_src: np.ndarray
    t_dst_src: np.ndarray

    @classmethod
    def identity(cls) -> Similarity:
        return cls(1.0, np.eye(3), np.zeros(3))

    def inverse(self) -> Similarity:
        R = self.R_dst_src.T
        return Similarity(1.0 / self.scale, R, -R @ self.t_dst_src / self.scale)

    def compose(self, inner: Similarity) -> Similarity:
        """self ∘ inner: first inner (a → b), then self (b → c)."""
        return Similarity(self.scale * inner.scale, self.R_dst_src @ inner.R_dst_src,
                          self.scale * self.R_dst_src @ inner.t_dst_src + self.t_dst_src)

    def apply_points(self, X_src: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(X_src, dtype=float) @ self.R_dst_src.T + self.t_dst_src

    def apply_theta(self, theta_src: np.ndarray) -> np.ndarray:
        """θ in the dst frame: R_cam_dst = R_cam_src R_dst_srcᵀ, C ↦ s R C + t, f unchanged."""
        th = _as_theta(theta_src, "similarity")
        out = np.empty_like(th)
        out[:, :3] = _log(_rot(th) @ self.R_dst_src.T)
        out[:, 3:6] = self.apply_points(th[:, 3:6])
        out[:, 6] = th[:, 6]
        return out

    def theta_jacobian(self, theta_src: np.ndarray) -> np.ndarray:
        """∂θ_dst/∂θ_src (7m × 7m, block diagonal): dω' = J_l(ω')⁻¹ J_l(ω) dω, dC' = s R dC, df' = df."""
        th = _as_theta(theta_src, "similarity")
        out = self.apply_theta(th)
        blocks = np.zeros((len(th), THETA_DIM, THETA_DIM))
        for k in range(len(th)):
            blocks[k, :3, :3] = so3.left_jacobian_inv(out[k, :3]) @ so3.left_jacobian(th[k, :3])
            blocks[k, 3:6, 3:6] = self.scale * self.R_dst_src
            blocks[k, 6, 6] = 1.0
        return _block_diag(blocks)

    def apply_information(self, theta_src: np.ndarray, info_src: np.ndarray) -> np.ndarray:
        """The information of θ mapped into the dst frame: J⁻ᵀ Λ J⁻¹ with J = theta_jacobian (first order)."""
        Jinv = np.linalg.inv(self.theta_jacobian(theta_src))
        return _sym(Jinv.T @ np.asarray(info_src, dtype=float) @ Jinv)


def _similarity_cost(g: Similarity, C_s, R_s, C_d, R_d, scale_d: float) -> float:
    rc = (g.apply_points(C_s) - C_d) / scale_d
    rr = _log(R_s @ g.R_dst_src.T @ R_d.transpose(0, 2, 1))
    return float(np.sum(rc**2) + np.sum(rr**2))


def _scale_translation(R: np.ndarray, C_s: np.ndarray, C_d: np.ndarray) -> Similarity | None:
    ms, md = C_s.mean(axis=0), C_d.mean(axis=0)
    a, b = C_s - ms, C_d - md
    s = float(np.sum(b * (a @ R.T)) / np.sum(a * a))
    if not s > 0:
        return None
    return Similarity(s, R, md - s * R @ ms)


def align_similarity(theta_src: np.ndarray, theta_dst: np.ndarray, *, iterations: int = 10) -> Similarity:
    """The similarity mapping the src frame into the dst frame, from the same cameras' θ in both (row k of each
    is one camera): a closed-form start (the chordal mean of the cameras' rotation offsets, and Umeyama on the
    centres when ≥ 3 of them are not collinear; scale and translation from the centres), then Gauss-Newton on all
    7 dof over centre residuals (in units of the dst scene scale) and rotation residuals (rad).

    Needs ≥ 2 cameras with distinct centres: centres fix 6 of the 7 dof from 2 cameras (not the roll about their
    baseline, which the rotations fix). Hand-written Gauss-Newton rather than scipy's least_squares: 7 unknowns,
    closed-form Jacobians, and it runs once per message per iteration."""
    ts = _as_theta(theta_src, "alignment (src)")
    td = _as_theta(theta_dst, "alignment (dst)")
    if ts.shape != td.shape:
        raise CalibrationError(f"alignment: src θ {ts.shape} and dst θ {td.shape} must hold the same cameras")
    if len(ts) < 2:
        raise CalibrationError(f"alignment: {len(ts)} shared camera(s); a similarity between two clusters' "
                               "frames needs ≥ 2 shared cameras (their centres and rotations)")
    C_s, C_d = ts[:, 3:6], td[:, 3:6]
    R_s, R_d = _rot(ts), _rot(td)
    L_s, L_d = scene_scale(ts), scene_scale(td)
    if not (L_s > 1e-12 * (1.0 + np.abs(C_s).max()) and L_d > 1e-12 * (1.0 + np.abs(C_d).max())):
        raise CalibrationError("alignment: the shared cameras' centres coincide in one of the frames; "
                               "scale is undetermined")
    starts = [so3.project_to_so3(np.sum(R_d.transpose(0, 2, 1) @ R_s, axis=0))]  # chordal mean of R_dst_src
    a, b = C_s - C_s.mean(axis=0), C_d - C_d.mean(axis=0)
    sv = np.linalg.svd(a, compute_uv=False)
    if len(ts) >= 3 and sv[1] > 1e-6 * sv[0]:
        H = b.T @ a  # Umeyama: R maximising tr(Rᵀ Σ b aᵀ), det +1
        U, _, Vt = np.linalg.svd(H)
        starts.append(U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt)
    cands = [g for g in (_scale_translation(R, C_s, C_d) for R in starts) if g is not None]
    if not cands:
        raise CalibrationError("alignment: no positive scale maps the src centres onto the dst centres")
    g = min(cands, key=lambda c: _similarity_cost(c, C_s, R_s, C_d, R_d, L_d))
    m = len(ts)
    J = np.zeros((m, 6, 7))
    J[:, :3, 3:6] = np.eye(3)
    for _ in range(iterations):
        RC = C_s @ g.R_dst_src.T  # (m, 3)
        rc = (g.scale * RC + g.t_dst_src - C_d) / L_d
        Mk = R_s @ g.R_dst_src.T  # mapped R_cam_dst before the residual's R_d
        rr = _log(Mk @ R_d.transpose(0, 2, 1))
        J[:, :3, 0:3] = -g.scale * so3.hat(RC) / L_d
        J[:, :3, 6] = g.scale * RC / L_d
        J[:, 3:, 0:3] = -(np.eye(3) - 0.5 * so3.hat(rr)) @ Mk  # J_l(r)⁻¹ to first order: enough for a GN step
        r = np.concatenate([rc, rr], axis=1).reshape(-1)
        step = -np.linalg.lstsq(J.reshape(-1, 7), r, rcond=None)[0]
        g = Similarity(g.scale * math.exp(step[6]), so3.exp(step[:3]) @ g.R_dst_src,
                       g.t_dst_src + L_d * step[3:6])
        if float(np.abs(step).max()) < 1e-11:
            break
    return g


# ------------------------------------------------------------------------------------------------
# One cluster's belief propagation (a node's brain part)
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BPMessage:
    """sender → receiver over `cameras` (sorted), in the sender's frame: the Gaussian ∝ exp(−½ δᵀΛδ + ηᵀδ) over
    the tangent at `theta` (the sender's mean of those cameras, which the receiver aligns to)."""

    sender: int
    receiver: int
    variant: str
    cameras: tuple[int, ...]
    theta: np.ndarray  # (n, 7)
    info: np.ndarray  # (7n, 7n)
    eta: np.ndarray  # (7n,)

    def n_floats(self) -> int:
        """Numbers on the wire: θ, η and the upper triangle of Λ (full) or its diagonal."""
        n = THETA_DIM * len(self.cameras)
        return 2 * n + (n if self.variant == "diagonal" else n * (n + 1) // 2)


@dataclass
class _Gaussian:
    cameras: tuple[int, ...]
    theta: np.ndarray  # linearisation point, own frame
    info: np.ndarray
    eta: np.ndarray


class ClusterBP:
    """One cluster's side of the belief propagation. Its state is its belief's mean (the linearisation point),
    its prior, the last message from each neighbour (mapped into its frame) and the last one sent to each.

    `message_for(j)` makes the message to neighbour j, `take_message(msg)` files one received, `update()` moves
    the mean to the belief's and says how far the shared centres moved (× scene scale); `estimate()` is the
    refined `ClusterEstimate`. A daemon runs one per node; `run_bp` runs them all in lockstep."""

    def __init__(self, estimate: ClusterEstimate, neighbours: Mapping[int, Sequence[int]], *,
                 variant: str = "full", damping: float = DAMPING) -> None:
        if variant not in VARIANTS:
            raise InputError(f"belief propagation variant {variant!r}: expected one of {', '.join(VARIANTS)}")
        if not 0.0 < damping <= 1.0:
            raise InputError(f"belief propagation damping {damping}: expected 0 < damping ≤ 1 (1 = undamped)")
        self.owner = estimate.owner
        self.variant = variant
        self.damping = damping
        self.source = estimate
        self.cameras = tuple(estimate.cameras)
        what = f"cluster of {self.owner}"
        theta0 = _as_theta(estimate.theta, what)
        self.scale = scene_scale(theta0)
        if not self.scale > 0:
            raise CalibrationError(f"{what}: its camera centres coincide; no scene scale")
        info_free = free_gauge_information(theta0, estimate.info, what=what)
        Jinv = _theta_from_tangent_jac(theta0)
        L0 = _sym(Jinv.T @ info_free @ Jinv)
        if variant == "diagonal":  # the diagonal of the covariance in the minimum-norm gauge
            u = _metric(len(theta0), self.scale)
            w, V = np.linalg.eigh(L0 * np.outer(u, u))
            keep = w > _NULL_REL * w[-1]
            cov_u = (V[:, keep] / w[keep]) @ V[:, keep].T
            L0 = np.diag(1.0 / (np.diag(cov_u) * u * u))
        self.prior = _Gaussian(self.cameras, theta0, L0, np.zeros(len(L0)))
        self.mean = theta0.copy()
        self.shared: dict[int, tuple[int, ...]] = {}
        for j, cams in neighbours.items():
            s = tuple(sorted(set(cams) & set(self.cameras)))
            if len(s) < 2:
                raise CalibrationError(f"{what}: neighbour {j} shares {len(s)} camera(s) {s}; aligning two "
                                       "clusters' frames needs ≥ 2 shared cameras")
            self.shared[j] = s
        self.incoming: dict[int, _Gaussian] = {}
        self.sent: dict[int, _Gaussian] = {}
        self._terms: dict[int | None, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # at the current mean
        shared_cams = sorted({c for s in self.shared.values() for c in s})
        self._shared_idx = np.array([self.cameras.index(c) for c in shared_cams], dtype=int)

    # -- helpers ----------------------------------------------------------------------------------------
    def _idx(self, cams: Sequence[int]) -> np.ndarray:
        return np.array([self.cameras.index(c) for c in cams], dtype=int)

    def _rows(self, idx: np.ndarray) -> np.ndarray:
        return (THETA_DIM * idx[:, None] + np.arange(THETA_DIM)).reshape(-1)

    def _at_mean(self, g: _Gaussian) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """g re-centred at the current mean of its cameras: (rows in the belief, Λ, η)."""
        idx = self._idx(g.cameras)
        L, eta = _transport(g.theta, self.mean[idx], g.info, g.eta)
        if self.variant == "diagonal":
            L, eta = _diagonalise(L, eta)
        return self._rows(idx), L, eta

    def _term(self, j: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The prior (None) or neighbour j's last message at the current mean, made once per mean."""
        t = self._terms.get(j)
        if t is None:
            t = self._terms[j] = self._at_mean(self.prior if j is None else self.incoming[j])
        return t

    def belief(self, *, without: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(Λ, η) of the belief over all the cluster's cameras in the tangent at the mean (without one
        neighbour's message: the cavity)."""
        n = THETA_DIM * len(self.cameras)
        L, eta = np.zeros((n, n)), np.zeros(n)
        for j in [None, *self.incoming]:
            if j is not None and j == without:
                continue
            rows, Lg, eg = self._term(j)
            L[np.ix_(rows, rows)] += Lg
            eta[rows] += eg
        return L, eta

    # -- the protocol -----------------------------------------------------------------------------------
    def message_for(self, j: int) -> BPMessage:
        """The message to neighbour j: the cavity without j's last message, marginalised onto the shared cameras,
        damped against the last message sent to j."""
        if j not in self.shared:
            raise CalibrationError(f"cluster of {self.owner}: {j} is not a neighbour ({sorted(self.shared)})")
        cams = self.shared[j]
        idx = self._idx(cams)
        L, eta = self.belief(without=j)
        S = self._rows(idx)
        Rr = np.setdiff1d(np.arange(len(eta)), S)
        if self.variant == "diagonal" or len(Rr) == 0:
            LS, eS = L[np.ix_(S, S)], eta[S]
        else:  # Schur complement onto S (Λ_RR is regular: ≥ 2 shared cameras pin the cluster's gauge)
            LRR = L[np.ix_(Rr, Rr)]
            LRR = LRR + 1e-12 * max(float(np.trace(LRR)) / len(Rr), 1e-300) * np.eye(len(Rr))
            K = np.linalg.solve(LRR, L[np.ix_(Rr, S)]).T  # Λ_SR Λ_RR⁻¹
            LS = _sym(L[np.ix_(S, S)] - K @ L[np.ix_(Rr, S)])
            eS = eta[S] - K @ eta[Rr]
        theta_S = self.mean[idx].copy()
        old = self.sent.get(j)
        if old is not None and self.damping < 1.0:
            Lo, eo = _transport(old.theta, theta_S, old.info, old.eta)
            if self.variant == "diagonal":
                Lo, eo = _diagonalise(Lo, eo)
            a = self.damping
            LS, eS = a * LS + (1 - a) * Lo, a * eS + (1 - a) * eo
        self.sent[j] = _Gaussian(cams, theta_S, LS, eS)
        return BPMessage(self.owner, j, self.variant, cams, theta_S, LS.copy(), eS.copy())

    def take_message(self, msg: BPMessage) -> None:
        """File a neighbour's message: align its linearisation point onto this cluster's mean of the shared
        cameras, map it into this frame. A malformed message raises `CalibrationError` (the sender's error)."""
        what = f"cluster of {self.owner}: message from {msg.sender}"
        if msg.receiver != self.owner:
            raise CalibrationError(f"{what} is addressed to {msg.receiver}")
        if msg.sender not in self.shared:
            raise CalibrationError(f"{what}: not a neighbour ({sorted(self.shared)})")
        if msg.variant != self.variant:
            raise CalibrationError(f"{what}: variant {msg.variant!r}, this cluster runs {self.variant!r}")
        cams = tuple(msg.cameras)
        if cams != self.shared[msg.sender]:
            raise CalibrationError(f"{what}: over cameras {cams}, the clusters share {self.shared[msg.sender]}")
        n = THETA_DIM * len(cams)
        theta = _as_theta(msg.theta, what)
        L, eta = np.asarray(msg.info, dtype=float), np.asarray(msg.eta, dtype=float)
        if theta.shape != (len(cams), THETA_DIM) or L.shape != (n, n) or eta.shape != (n,):
            raise CalibrationError(f"{what}: θ {theta.shape}, Λ {L.shape}, η {eta.shape} do not fit "
                                   f"{len(cams)} cameras")
        if not (np.all(np.isfinite(L)) and np.all(np.isfinite(eta))):
            raise CalibrationError(f"{what}: non-finite information")
        idx = self._idx(cams)
        g = align_similarity(theta, self.mean[idx])
        D = np.tile(np.array([1.0, 1.0, 1.0, g.scale, g.scale, g.scale, 1.0]), len(cams))  # δ_dst = D δ_src
        theta_own = g.apply_theta(theta)
        L_own, eta_own = L / np.outer(D, D), eta / D
        if self.variant == "full":  # what the map's linearisation left along this frame's gauge
            L_own, eta_own = _project_free(L_own, eta_own, theta_own, self.scale)
        self.incoming[msg.sender] = _Gaussian(cams, theta_own, L_own, eta_own)
        self._terms.pop(msg.sender, None)

    def update(self) -> float:
        """Move the mean to the belief's (one Gauss-Newton step at the current linearisation, the gauge fixed by
        the least-norm step); returns the largest move of a shared camera centre, in units of the scene scale."""
        L, eta = self.belief()
        if self.variant == "diagonal":
            delta = eta / np.diag(L)
        else:
            delta = _gauge_fixed_solve(L, eta, self.mean, self.scale)
        new = boxplus(self.mean, delta.reshape(-1, THETA_DIM))
        idx = self._shared_idx
        moved = np.linalg.norm(new[idx, 3:6] - self.mean[idx, 3:6], axis=1) if len(idx) else np.zeros(1)
        self.mean = new
        self._terms.clear()
        return float(moved.max()) / self.scale

    def estimate(self) -> ClusterEstimate:
        """The refined estimate: the belief's mean and its information in θ coordinates, free along the gauge
        (for the diagonal variant, the diagonal belief with its gauge components removed). Points and
        reprojection error are the cluster's own: the least-norm gauge keeps its frame."""
        L, eta = self.belief()
        L, _ = _project_free(L, eta, self.mean, self.scale)
        J = _tangent_from_theta_jac(self.mean)
        gauge = f"{self.source.gauge}; " if self.source.gauge else ""
        return ClusterEstimate(self.owner, self.cameras, self.mean.copy(), _sym(J.T @ L @ J),
                               self.source.points_world, self.source.rms_px,
                               gauge + f"bp-{self.variant}: information free along the similarity")


# ------------------------------------------------------------------------------------------------
# The synchronous driver
# ------------------------------------------------------------------------------------------------
def _by_owner(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate]) -> dict[int, ClusterEstimate]:
    items = list(estimates.values()) if isinstance(estimates, Mapping) else list(estimates)
    out: dict[int, ClusterEstimate] = {}
    for e in items:
        if not isinstance(e, ClusterEstimate):
            raise CalibrationError(f"belief propagation takes ClusterEstimates, got {type(e).__name__}")
        if e.owner in out:
            raise CalibrationError(f"two cluster estimates of owner {e.owner}")
        out[e.owner] = e
    return out


def cluster_graph(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate]
                  ) -> dict[int, dict[int, tuple[int, ...]]]:
    """owner → {neighbour owner: shared cameras} for the clusters sharing ≥ 2 cameras (fewer cannot be aligned).
    Raises `CalibrationError` for a cluster that shares < 2 cameras with every other (when there are others)."""
    by = _by_owner(estimates)
    graph: dict[int, dict[int, tuple[int, ...]]] = {o: {} for o in by}
    best: dict[int, tuple[int, int | None]] = {o: (0, None) for o in by}
    owners = sorted(by)
    for a_i, a in enumerate(owners):
        for b in owners[a_i + 1:]:
            s = tuple(sorted(set(by[a].cameras) & set(by[b].cameras)))
            for x, y in ((a, b), (b, a)):
                if len(s) > best[x][0]:
                    best[x] = (len(s), y)
            if len(s) >= 2:
                graph[a][b] = s
                graph[b][a] = s
    if len(by) > 1:
        for o in owners:
            if not graph[o]:
                n, other = best[o]
                detail = f"at most {n}, with the cluster of {other}" if other is not None else "none"
                raise CalibrationError(f"cluster of {o} shares fewer than 2 cameras with every other cluster "
                                       f"({detail}); aligning two clusters' frames needs ≥ 2 shared cameras")
    return graph


@dataclass
class BPRun:
    """What `run_bp_report` did: the refined estimates, iterations run, whether the stopping rule was met, and
    the largest shared-centre move (× scene scale) of each iteration."""

    estimates: dict[int, ClusterEstimate]
    iterations: int
    converged: bool
    max_move: list[float] = field(default_factory=list)


def run_bp_report(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate], *,
                  iterations: int = MAX_ITERATIONS, variant: str = "full", damping: float = DAMPING,
                  tol: float = TOL_SCENE) -> BPRun:
    """Belief propagation over the cluster graph in lockstep: every cluster sends to every neighbour, takes its
    messages, updates; until no shared centre moves more than `tol` × its scene scale, or `iterations`."""
    by = _by_owner(estimates)
    graph = cluster_graph(by)
    nodes = {o: ClusterBP(by[o], {j: by[j].cameras for j in graph[o]}, variant=variant, damping=damping)
             for o in sorted(by)}
    moves: list[float] = []
    converged = False
    it = 0
    for it in range(1, iterations + 1):  # noqa: B007 (the count is reported)
        msgs = [nodes[i].message_for(j) for i in nodes for j in sorted(graph[i])]
        for m in msgs:
            nodes[m.receiver].take_message(m)
        move = max((n.update() for n in nodes.values()), default=0.0)
        moves.append(move)
        if move < tol:
            converged = True
            break
    return BPRun({o: n.estimate() for o, n in nodes.items()}, it, converged, moves)


def run_bp(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate], *,
           iterations: int = MAX_ITERATIONS, variant: str = "full") -> dict[int, ClusterEstimate]:
    """The refined estimate of every cluster (owner → estimate); see `run_bp_report`."""
    return run_bp_report(estimates, iterations=iterations, variant=variant).estimates


# ------------------------------------------------------------------------------------------------
# Consistency and accuracy
# ------------------------------------------------------------------------------------------------
def _angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angles (rad) between rotations, from the logarithm (accurate near 0, unlike arccos of the trace)."""
    return np.linalg.norm(_log(R_a @ np.swapaxes(R_b, -1, -2)), axis=1)


def _mean_theta(thetas: list[np.ndarray]) -> np.ndarray:
    th = np.stack(thetas)
    out = np.empty(THETA_DIM)
    out[:3] = _log(so3.project_to_so3(np.sum(_rot(th), axis=0))[None])[0]  # chordal mean
    out[3:6] = th[:, 3:6].mean(axis=0)
    out[6] = th[:, 6].mean()
    return out


def common_frame(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate], *,
                 iterations: int = 3) -> dict[int, Similarity]:
    """owner → the similarity mapping that cluster's frame into one common frame: clusters merged one by one
    (the largest first, then always the one sharing most cameras with those merged, ≥ 2), then `iterations`
    rounds of generalised Procrustes (each cluster re-aligned to the per-camera mean of all)."""
    by = _by_owner(estimates)
    if not by:
        return {}
    order = sorted(by, key=lambda o: (-len(by[o].cameras), o))
    root = order[0]
    ref = {c: by[root].theta[k] for k, c in enumerate(by[root].cameras)}
    sims = {root: Similarity.identity()}
    left = set(order[1:])
    while left:
        o = max(left, key=lambda o: (sum(c in ref for c in by[o].cameras), -o))
        shared = [c for c in by[o].cameras if c in ref]
        if len(shared) < 2:
            raise CalibrationError(f"common frame: the cluster of {o} shares fewer than 2 cameras with the "
                                   "clusters merged before it; the clusters do not form one connected network")
        e = by[o]
        g = align_similarity(e.theta[[e.index(c) for c in shared]], np.stack([ref[c] for c in shared]))
        sims[o] = g
        mapped = g.apply_theta(e.theta)
        for k, c in enumerate(e.cameras):
            ref.setdefault(c, mapped[k])
        left.discard(o)
    for _ in range(iterations):
        per: dict[int, list[np.ndarray]] = {}
        for o, e in by.items():
            for k, c in enumerate(e.cameras):
                per.setdefault(c, []).append(sims[o].apply_theta(e.theta)[k])
        ref = {c: _mean_theta(v) for c, v in per.items()}
        for o, e in by.items():
            sims[o] = align_similarity(e.theta, np.stack([ref[c] for c in e.cameras]))
    return sims


@dataclass(frozen=True)
class Consistency:
    """The spread of several clusters' estimates of the same camera in one common frame: per camera with ≥ 2
    estimates, the RMS deviation of its estimates from their mean — centre (common-frame length), rotation (rad,
    angle from the chordal mean), focal (px) — and their RMS over those cameras. `scene_scale` is the common
    frame's (RMS distance of the mean centres from their centroid), so centre / scene_scale is unitless."""

    per_camera: dict[int, tuple[int, float, float, float]]  # camera -> (estimates, centre, rotation_rad, focal_px)
    centre: float
    rotation_rad: float
    focal_px: float
    scene_scale: float

    @property
    def centre_rel(self) -> float:
        return self.centre / self.scene_scale


def consistency(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate]) -> Consistency:
    """The paper's consistency metric (see `Consistency`), every cluster aligned to one common frame first."""
    by = _by_owner(estimates)
    sims = common_frame(by)
    per: dict[int, list[np.ndarray]] = {}
    for o, e in by.items():
        mapped = sims[o].apply_theta(e.theta)
        for k, c in enumerate(e.cameras):
            per.setdefault(c, []).append(mapped[k])
    out: dict[int, tuple[int, float, float, float]] = {}
    means = []
    for c, v in sorted(per.items()):
        mu = _mean_theta(v)
        means.append(mu)
        if len(v) < 2:
            continue
        th = np.stack(v)
        dc = math.sqrt(float(np.mean(np.sum((th[:, 3:6] - mu[3:6]) ** 2, axis=1))))
        dr = math.sqrt(float(np.mean(_angle(_rot(th), _rot(mu[None])) ** 2)))
        df = math.sqrt(float(np.mean((th[:, 6] - mu[6]) ** 2)))
        out[c] = (len(v), dc, dr, df)
    if not out:
        raise CalibrationError("consistency: no camera is estimated by two clusters")
    arr = np.array([v[1:] for v in out.values()])
    rms = np.sqrt(np.mean(arr**2, axis=0))
    return Consistency(out, float(rms[0]), float(rms[1]), float(rms[2]), scene_scale(np.stack(means)))


def spread_reduction(before: Consistency, after: Consistency) -> tuple[float, float, float]:
    """The factors (centre, rotation, focal) by which the spread shrank: before / after (centres relative to each
    one's scene scale, since the common frames' scales differ)."""
    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else math.inf
    return (ratio(before.centre_rel, after.centre_rel), ratio(before.rotation_rad, after.rotation_rad),
            ratio(before.focal_px, after.focal_px))


@dataclass(frozen=True)
class Comparison:
    """RMS error over every (cluster, camera) estimate against a reference, each cluster aligned to the
    reference by a 7-dof similarity fit on its cameras: centre (reference length unit, and relative to the
    reference's scene scale), rotation (rad), focal (px)."""

    centre: float
    centre_rel: float
    rotation_rad: float
    focal_px: float
    n: int


def compare_to_reference(estimates: Iterable[ClusterEstimate] | Mapping[int, ClusterEstimate],
                         reference: Mapping[int, np.ndarray]) -> Comparison:
    """Errors of the clusters' estimates against `reference` (camera → θ (7,), e.g. the centralised solve's,
    or ground truth), after a 7-dof alignment of each cluster onto it (cameras absent from it are skipped)."""
    by = _by_owner(estimates)
    ref_all = np.stack([np.asarray(reference[c], dtype=float) for c in sorted(reference)])
    errs = []
    for o, e in by.items():
        k = [i for i, c in enumerate(e.cameras) if c in reference]
        if len(k) < 2:
            raise CalibrationError(f"comparison: the cluster of {o} has {len(k)} camera(s) in the reference; "
                                   "a 7-dof alignment needs ≥ 2")
        ref = np.stack([np.asarray(reference[e.cameras[i]], dtype=float) for i in k])
        g = align_similarity(e.theta[k], ref)
        th = g.apply_theta(e.theta[k])
        dc = np.linalg.norm(th[:, 3:6] - ref[:, 3:6], axis=1)
        dr = _angle(_rot(th), _rot(ref))
        df = th[:, 6] - ref[:, 6]
        errs.append(np.stack([dc, dr, df], axis=1))
    e_all = np.concatenate(errs)
    rms = np.sqrt(np.mean(e_all**2, axis=0))
    return Comparison(float(rms[0]), float(rms[0]) / scene_scale(ref_all), float(rms[1]), float(rms[2]),
                      len(e_all))
