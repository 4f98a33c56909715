"""Target state estimation: the information-form Kalman update of one camera's measurement, the centralised filter
over all cameras' measurements, and the information-weighted consensus filter the cameras run over their
neighbours (papers/002 tracks with a Kalman-consensus filter, its refs. [1], [2]; docs/tracking.md has the
equations and why this form).

A camera that sees target j contributes ``u = Hᵀ C⁻¹ z̃`` and ``U = Hᵀ C⁻¹ H``, with the pixel model linearised at
its own prior ``x̄`` and the pseudo-measurement ``z̃ = z − h(x̄) + H x̄`` (exact for a linear model); a camera that
does not see it contributes zeros (a naive node). The centralised filter sums every camera's pair. A consensus
node starts from its share of the network's information, ``v = J̄ x̄ / N + u`` and ``V = J̄ / N + U`` (N nodes),
averages (v, V) with the neighbours it hears for K rounds, ``q ← q + ε Σ_j (q_j − q)``, and takes
``x̂ = V⁻¹ v``, ``P̂ = (N V)⁻¹`` (Kamal, Farrell, Roy-Chowdhury, IEEE TAC 2013). The prior's 1/N share is what
lets a naive node, which has only its prior, follow the network instead of pulling it back; as K grows every
node's estimate becomes the centralised one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.tracking.motion import ConstantVelocity
from camnet.tracking.views import PtzSetting, TargetCamera


@dataclass(frozen=True)
class Gaussian:
    """A target's state estimate: mean ``x`` (4,) and covariance ``P`` (4, 4)."""

    x: np.ndarray
    P: np.ndarray

    def predict(self, motion: ConstantVelocity, dt_s: float) -> Gaussian:
        return Gaussian(*motion.predict(self.x, self.P, dt_s))


@dataclass(frozen=True)
class InfoPair:
    """One camera's (or a sum of cameras') measurement information about one target: ``u`` (4,), ``U`` (4, 4)."""

    u: np.ndarray
    U: np.ndarray

    @staticmethod
    def zero() -> InfoPair:
        return InfoPair(np.zeros(4), np.zeros((4, 4)))

    def __add__(self, other: InfoPair) -> InfoPair:
        return InfoPair(self.u + other.u, self.U + other.U)


def pixel_information(cam: TargetCamera, setting: PtzSetting, z_px: np.ndarray, x_lin: np.ndarray) -> InfoPair:
    """The information pair of one pixel measurement ``z_px`` (2,), linearised at the state ``x_lin``."""
    proj = cam.project(setting, x_lin[None])
    H, h = proj.H[0], proj.uv_px[0]
    z_tilde = np.asarray(z_px, float) - h + H @ x_lin
    w = 1.0 / float(cam.noise_px(proj)[0]) ** 2
    return InfoPair(w * H.T @ z_tilde, w * H.T @ H)


def information_update(prior: Gaussian, info: InfoPair) -> Gaussian:
    """The Kalman update in information form: the centralised filter, given the sum of all cameras' pairs."""
    J = np.linalg.inv(prior.P) + info.U
    M = np.linalg.inv(J)
    M = 0.5 * (M + M.T)
    return Gaussian(prior.x + M @ (info.u - info.U @ prior.x), M)


@dataclass(frozen=True)
class ConsensusShare:
    """A node's share of the network's information about one target during the consensus rounds of one image."""

    v: np.ndarray  # (4,)
    V: np.ndarray  # (4, 4)


def consensus_start(prior: Gaussian, own: InfoPair, n_nodes: int) -> ConsensusShare:
    J = np.linalg.inv(prior.P)
    return ConsensusShare(J @ prior.x / n_nodes + own.u, J / n_nodes + own.U)


def consensus_round(mine: ConsensusShare, heard: list[ConsensusShare], epsilon) -> ConsensusShare:
    """One round of average consensus with the neighbours heard in it, ``epsilon`` the step on every link or one
    per neighbour heard (`link_weight`); stable when each node's steps sum to less than 1."""
    if not heard:
        return mine
    w = np.broadcast_to(np.asarray(epsilon, float), (len(heard),))
    dv = np.sum([wi * (h.v - mine.v) for wi, h in zip(w, heard, strict=True)], axis=0)
    dV = np.sum([wi * (h.V - mine.V) for wi, h in zip(w, heard, strict=True)], axis=0)
    return ConsensusShare(mine.v + dv, mine.V + dV)


def link_weight(epsilon: float, degree_i: int, degree_j: int) -> float:
    """The step on the link between nodes of these degrees: ε, at most the Metropolis weight 1/(1 + max degree),
    so the steps of a node with many neighbours still sum to less than 1, and both ends use the same."""
    return min(epsilon, 1.0 / (1.0 + max(degree_i, degree_j)))


def consensus_estimate(share: ConsensusShare, n_nodes: int) -> Gaussian:
    """The node's posterior after the rounds."""
    P = np.linalg.inv(n_nodes * share.V)
    return Gaussian(np.linalg.solve(share.V, share.v), 0.5 * (P + P.T))
