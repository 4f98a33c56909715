"""The targets' motion: constant velocity on the ground plane (papers/002, Sec. III-A, Eqs. 1-4).

State ``x = [x_m, y_m, vx_m_s, vy_m_s]`` in the world frame's ground plane (z = 0 is the floor). The acceleration is
white noise of power spectral density ``accel_psd_m2_s3`` per axis (the paper's Q), discretised exactly over a
sampling period T: ``Φ = e^{FT}`` and ``Q_d = q [[T³/3, T²/2], [T²/2, T]] ⊗ I₂``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STATE_DIM = 4
POS = slice(0, 2)  # the position block of the state


@dataclass(frozen=True)
class ConstantVelocity:
    accel_psd_m2_s3: float

    def phi(self, dt_s: float) -> np.ndarray:
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt_s
        return F

    def q(self, dt_s: float) -> np.ndarray:
        q = self.accel_psd_m2_s3
        a, b, c = dt_s**3 / 3.0, dt_s**2 / 2.0, dt_s
        Q = np.zeros((4, 4))
        Q[0, 0] = Q[1, 1] = q * a
        Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * b
        Q[2, 2] = Q[3, 3] = q * c
        return Q

    def predict(self, x: np.ndarray, P: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Eqs. 3-4: the prior at the next sample from the posterior at this one."""
        Phi = self.phi(dt_s)
        return Phi @ x, Phi @ P @ Phi.T + self.q(dt_s)
