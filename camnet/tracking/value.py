"""The value of a network's camera settings (papers/002, Sec. IV): posterior Fisher information (Eq. 14), the
tracking utility and its gate (Eqs. 15-18), the imaging utility (Eq. 25, or pixels on target) and the Bayesian
value over the predicted target positions (Eq. 19).

Choices the paper leaves open (docs/tracking.md has the reasons):

* **Field of view in the expectation.** A target's image counts with the probability that it falls in the frame:
  the predicted position's Gaussian projected to the image (``H P⁻ Hᵀ``) and integrated over the frame, axis by
  axis (``in_view_probability``). This keeps the value smooth in pan, tilt and zoom, so a one-dimensional search
  climbs towards a target it does not yet see, and it is the reward-versus-risk trade the paper names: zooming
  in raises the information ∝ F² but narrows the frame around an uncertain target.
* **Information where the target is predicted.** ``H`` at the predicted mean; the probability carries the spread.
* **The tracking specification in information units.** The paper gates on θ against P̄ (a length); the
  information that meets a standard deviation P̄ is 1/P̄², which is what ``g`` compares θ with.
* **Tracking information a target does not need is worth little.** Eq. 18 sums U_T (1/m², unbounded) with
  w U_I (at most w): three wide cameras give each target U_T ≈ 50-100, so no imaging weight could pay for a
  close view. The tracking term saturates at 1/saturation_sd_m² (``tracking_term``); 0 keeps Eq. 18.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from camnet.errors import ConfigError
from camnet.tracking.filters import Gaussian
from camnet.tracking.motion import POS
from camnet.tracking.views import Projection, Projections, PtzSetting, TargetCamera


@dataclass(frozen=True)
class ValueParams:
    """The value function's parameters (docs/tracking.md, "Value function")."""

    P_bar_m: float = 1.0  # tracking specification: every target's horizontal standard deviation below this
    gate_steepness_m2: float = 20.0  # λ of g(θ) = 1 / (1 + exp(λ (1/P̄² − θ))), per unit of information (1/m²)
    imaging: str = "pixels"  # "pixels" (pixels on target) or "information" (Eq. 25 as the paper has it)
    saturation_sd_m: float = 0.2  # tracking better than this standard deviation is worth little; 0: Eq. 18's Σ U_T
    r_bar: float = 25.0  # Eq. 25: the information (1/m²) of a good image of the target
    sigma_r: float = 10.0  # Eq. 25: the width of the acceptable band around r_bar
    r_bar_px: float = 240.0  # pixels version: the target's height in pixels of a good image
    sigma_r_px: float = 80.0
    margin_px: float = 0.0  # the frame's border that does not count as in view

    def __post_init__(self) -> None:
        if self.imaging not in ("information", "pixels"):
            raise ConfigError(f"imaging must be 'information' or 'pixels', got {self.imaging!r}", where="imaging")
        if not self.saturation_sd_m >= 0:
            raise ConfigError(f"saturation_sd_m must be ≥ 0, got {self.saturation_sd_m!r}", where="saturation_sd_m")


@dataclass(frozen=True)
class Target:
    """A target's predicted state at the next image and the weight of imaging it (the paper's w^j)."""

    prior: Gaussian
    weight: float = 1.0


def in_view_probability(proj: Projection, P: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
    """Pr[the target is in the frame] per target (N,), from its position covariance ``P`` (N, 4, 4) projected to
    the image (first order), the two image axes taken as independent."""
    S = np.einsum("nki,nij,nlj->nkl", proj.H, P, proj.H)
    sd = np.sqrt(np.maximum(np.stack([S[:, 0, 0], S[:, 1, 1]], axis=1), 1e-12))
    lo = -0.5 + margin_px
    hi = np.array([proj.camera.width, proj.camera.height]) - 0.5 - margin_px
    p = ndtr((hi - proj.uv_px) / sd) - ndtr((lo - proj.uv_px) / sd)
    return np.where(proj.in_front, p[:, 0] * p[:, 1], 0.0)


def in_view_probability_many(proj: Projections, P: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
    """`in_view_probability` for S settings at once: (S, N). H's velocity columns are zero, so the image's
    variances need only the position block of H and of ``P``, elementwise: each image axis' row (a, b) of H has
    the variance a² P_xx + 2ab P_xy + b² P_yy."""
    a, b = proj.H_pos[..., 0], proj.H_pos[..., 1]  # (S, N, 2): each image axis' d/dx and d/dy
    Pxx, Pxy, Pyy = (P[:, i, j][:, None] for i, j in ((0, 0), (0, 1), (1, 1)))
    var = a * a * Pxx + 2.0 * a * b * Pxy + b * b * Pyy
    sd = np.sqrt(np.maximum(var, 1e-12))
    lo = -0.5 + margin_px
    hi = np.array([proj.width, proj.height]) - 0.5 - margin_px
    p = ndtr((hi - proj.uv_px) / sd) - ndtr((lo - proj.uv_px) / sd)
    return np.where(proj.in_front, p[..., 0] * p[..., 1], 0.0)


@dataclass(frozen=True)
class CameraTerm:
    """What one camera's setting adds for every target: the expected information and the imaging quality."""

    info: np.ndarray  # (N, 4, 4): Pr[in view] · Hᵀ C⁻¹ H
    p_view: np.ndarray  # (N,)
    pixels: np.ndarray  # (N,) target height in pixels (0 where behind the camera)
    proj: Projection


@dataclass(frozen=True)
class CameraTerms:
    """`CameraTerm`s of S candidate settings of one camera (leading axis S), with as much of the information as
    V reads: the diagonal of its position block (Eq. 15 is the least of the posterior's two diagonal entries)."""

    info_pos_diag: np.ndarray  # (S, N, 2): Pr[in view] · (Hᵀ C⁻¹ H)_xx, (Hᵀ C⁻¹ H)_yy
    p_view: np.ndarray  # (S, N)
    pixels: np.ndarray  # (S, N)


@dataclass(frozen=True)
class HeldTerms:
    """What the cameras a turn holds fixed give V, summed once for all the candidate settings it evaluates."""

    J_pos_diag: np.ndarray  # (N, 2): the prior's and the held cameras' information on x and y (Eq. 14)
    miss: np.ndarray  # (N,): Pr[no held camera gets a good image of the target] (the pixels imaging)


class ValueModel:
    """V(a) for a set of targets and cameras; each camera's term is computed once per setting it tries."""

    def __init__(self, cameras: list[TargetCamera], targets: list[Target], params: ValueParams) -> None:
        self.cameras = cameras
        self.targets = targets
        self.params = params
        self.x = np.array([t.prior.x for t in targets]).reshape(-1, 4)
        self.P = np.array([t.prior.P for t in targets]).reshape(-1, 4, 4)
        self.J_prior = np.linalg.inv(self.P) if len(targets) else np.zeros((0, 4, 4))
        self.w = np.array([t.weight for t in targets], float)

    def term(self, i: int, setting: PtzSetting) -> CameraTerm:
        cam = self.cameras[i]
        proj = cam.project(setting, self.x)
        p_view = in_view_probability(proj, self.P, self.params.margin_px)
        info = p_view[:, None, None] * cam.information(proj)
        return CameraTerm(info, p_view, cam.size_px(proj), proj)

    def terms_many(self, i: int, pan_rad: np.ndarray, tilt_rad: np.ndarray, zoom: np.ndarray) -> CameraTerms:
        """Camera i's terms for S candidate settings at once."""
        cam = self.cameras[i]
        proj = cam.project_many(pan_rad, tilt_rad, zoom, self.x)
        pixels = np.where(proj.in_front, proj.focal_px[:, None] * cam.target_size_m
                          / np.maximum(proj.depth_m, 1e-6), 0.0)
        noise2 = cam.sigma_px**2 + (cam.size_fraction * pixels) ** 2
        p_view = in_view_probability_many(proj, self.P, self.params.margin_px)
        H2 = proj.H_pos * proj.H_pos
        info = (H2[..., 0, :] + H2[..., 1, :]) * (p_view / noise2)[..., None]  # diag(HᵀH) / σ² (S, N, 2)
        return CameraTerms(info, p_view, pixels)

    def held(self, others: list[CameraTerm]) -> HeldTerms:
        """The fixed cameras' share of V (`values_many`)."""
        J = self.J_prior + sum((t.info for t in others), np.zeros_like(self.J_prior))
        miss = np.ones(len(self.targets))
        if self.params.imaging == "pixels":
            for t in others:
                miss = miss * (1.0 - t.p_view * self._good_image(t.pixels))
        return HeldTerms(np.diagonal(J[:, POS, POS], axis1=-2, axis2=-1), miss)

    def values_many(self, others: list[CameraTerm] | HeldTerms, cand: CameraTerms) -> np.ndarray:
        """V (S,) with one camera at each candidate setting and the others' terms fixed (Eq. 18), in one pass
        over the candidates: ``others`` as terms, or as `held` sums them once for many calls."""
        if not len(self.targets):
            return np.zeros(len(cand.p_view))
        fixed = others if isinstance(others, HeldTerms) else self.held(others)
        U_T = np.min(fixed.J_pos_diag + cand.info_pos_diag, axis=-1)  # Eq. 15 (S, N)
        g = self.gate(U_T.min(axis=1))
        if self.params.imaging == "pixels":
            U_I = 1.0 - fixed.miss * (1.0 - cand.p_view * self._good_image(cand.pixels))
        else:
            U_I = self.imaging_utility(U_T, [])
        return np.sum(self.tracking_term(U_T) + g[:, None] * self.w[None] * U_I, axis=1)

    def posterior_information(self, terms: list[CameraTerm]) -> np.ndarray:
        """Eq. 14 in expectation: J⁺ (N, 4, 4)."""
        return self.J_prior + sum(t.info for t in terms)

    def tracking_utility(self, J_post: np.ndarray) -> np.ndarray:
        """Eq. 15: the information about each target's least-known horizontal coordinate (..., N)."""
        return np.min(np.diagonal(J_post[..., POS, POS], axis1=-2, axis2=-1), axis=-1)

    def tracking_term(self, U_T: np.ndarray) -> np.ndarray:
        """Each target's tracking share of V (..., N): U_T (Eq. 18) when ``saturation_sd_m`` is 0, else
        ``u (1 − exp(−U_T / u))`` with u = 1/saturation_sd_m²: U_T where it is small, u at most, so that
        information a target does not need no longer outweighs imaging it."""
        if self.params.saturation_sd_m <= 0:
            return U_T
        u = 1.0 / self.params.saturation_sd_m**2
        return u * -np.expm1(-np.maximum(U_T, 0.0) / u)

    def gate(self, theta):
        """g(θ): near 0 until the worst-tracked coordinate has the information 1/P̄², then near 1."""
        z = self.params.gate_steepness_m2 * (1.0 / self.params.P_bar_m**2 - np.asarray(theta, float))
        g = 0.5 * (1.0 - np.tanh(0.5 * z))  # the logistic 1/(1+e^z), without overflow
        return float(g) if g.ndim == 0 else g

    def imaging_utility(self, U_T: np.ndarray, terms: list[CameraTerm]) -> np.ndarray:
        """Eq. 25, or the pixels version, per target (N,)."""
        p = self.params
        if p.imaging == "information":
            return np.exp(-(((U_T - p.r_bar) / p.sigma_r) ** 2))
        # pixels on target: the probability that at least one camera gets a good image of it
        miss = np.ones(len(self.targets))
        for t in terms:
            miss = miss * (1.0 - t.p_view * self._good_image(t.pixels))
        return 1.0 - miss

    def _good_image(self, pixels: np.ndarray) -> np.ndarray:
        """How good an image of ``pixels`` rows on the target is (1 at r̄_px)."""
        return np.exp(-(((pixels - self.params.r_bar_px) / self.params.sigma_r_px) ** 2))

    def value(self, terms: list[CameraTerm]) -> float:
        """Eq. 18 with Eq. 14 in expectation: Σ_j U_T^j + g(θ) w^j U_I^j."""
        if not len(self.targets):
            return 0.0
        U_T = self.tracking_utility(self.posterior_information(terms))
        g = self.gate(float(U_T.min()))
        return float(np.sum(self.tracking_term(U_T) + g * self.w * self.imaging_utility(U_T, terms)))

    def worst_target(self, terms: list[CameraTerm]) -> int:
        """Eq. 17: the target whose least-known coordinate has the least information."""
        return int(np.argmin(self.tracking_utility(self.posterior_information(terms))))
