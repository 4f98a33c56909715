"""A bumped camera in the simulated network: time to detection, time to recalibrate, and how far the others moved.

`run_bumped` runs the p2p nodes on a scenario whose camera `bump.camera` turns at `bump.t_s`
(camnet/world/bump.py) and samples every node at every `sample_s`; `bump=None` runs the same world unbumped (the
false alarms, and the others' drift without a bump over the same interval). Figures (docs/p2p.md, "A moved
camera"):

* `t_detect_s` — from the bump to the bumped node's detection (its `moved.t_s`), on the shared clock;
* `t_recalibrate_s` — from the bump to the first sample at which the bumped camera's pose is within
  `tol_m` and `tol_deg` of its moved pose, in the reference camera's frame;
* `others_sigma` — per other camera, the Mahalanobis distance (6 dof, its covariance before the bump) of its pose
  change from the sample before the bump to the end; `others_max_sigma` their largest. Early in a run the poses
  still converge by more than their σ, with or without a bump, so `against_unbumped` compares the others' final
  poses with the same world's unbumped run's, under that run's covariances; `others_status_sigma` the change as the
  operator's status gives it: the larger of the centre's move over `pose.sigma_position_m` and the turn over
  `pose.sigma_rotation_deg` (the norms of the 1-σ vectors, docs/daemon.md), before the bump;
* `false_alarms` — detections by nodes that were not bumped (on an unbumped run: every detection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from camnet.geometry import se3, so3
from camnet.node.base import CalibrationBrain
from camnet.sim.network import Observer, RunOptions, dataset_from_scenario, run_network
from camnet.world.bump import Bump, bumped_observations
from camnet.world.scenarios import build_scenario


@dataclass
class BumpedRun:
    scenario: str
    seed: int
    bump: Bump | None
    t_end_s: float
    bumped_index: int | None = None  # the bumped camera's node id
    t_detect_s: float | None = None
    t_recalibrate_s: float | None = None
    bumped_error_m: float = math.nan  # the bumped camera's error against its moved pose at the end
    bumped_error_deg: float = math.nan
    others_sigma: dict[int, float] = field(default_factory=dict)
    others_status_sigma: dict[int, float] = field(default_factory=dict)
    false_alarms: int = 0
    camera_hours: float = 0.0  # the other cameras' watched time, for a false-alarm rate
    final: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)  # i -> (T, cov)

    @property
    def others_max_sigma(self) -> float:
        return max(self.others_sigma.values(), default=math.nan)


class _Watch(Observer):
    def __init__(self, truth_at, ref_truth: np.ndarray, bumped: int | None, t_bump: float, t_mark: float) -> None:
        self.truth_at, self.T_ref = truth_at, ref_truth
        self.bumped, self.t_bump, self.t_mark = bumped, t_bump, t_mark
        self.before: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.last: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.t_recal: float | None = None
        self.errors: tuple[float, float] = (math.nan, math.nan)
        self.tol = (0.01, 0.1)
        self.moved: dict[int, tuple[dict, int]] = {}  # node -> (status moved, detections) at the last sample

    def sampled(self, t_s: float, nodes: dict[int, CalibrationBrain]) -> None:
        for i, n in nodes.items():
            st = n.status()
            self.moved[i] = (st.moved or {}, int(st.counters.get("moved_detected", 0)))
            est = n.estimates().get(i)
            if est is None or est.reference != 0:
                continue
            if t_s < self.t_mark:
                self.before[i] = (est.T_world_cam.copy(), est.cov.copy())
            self.last[i] = (est.T_world_cam.copy(), est.cov.copy())
            if i == self.bumped and t_s >= self.t_bump:
                T_true = se3.inverse(self.T_ref) @ self.truth_at(i, t_s)
                err_m = float(np.linalg.norm(est.T_world_cam[:3, 3] - T_true[:3, 3]))
                err_deg = math.degrees(float(np.linalg.norm(so3.log(est.T_world_cam[:3, :3] @ T_true[:3, :3].T))))
                self.errors = (err_m, err_deg)
                if self.t_recal is None and err_m <= self.tol[0] and err_deg <= self.tol[1]:
                    self.t_recal = t_s


def run_bumped(scenario: str, seed: int, bump: Bump | None, *, t_end_s: float, t_mark_s: float | None = None,
               node: dict | None = None, sample_s: float = 1.0, tol_m: float = 0.01,
               tol_deg: float = 0.1) -> BumpedRun:
    """The p2p network on `scenario` until `t_end_s` of its clock, with `bump` (or none). The others' pose changes
    are from the last sample before `t_mark_s` (default: the bump's time) to the end."""
    sc = build_scenario(scenario, seed)
    ds = dataset_from_scenario(scenario, seed)
    if bump is not None:
        ds.obs = bumped_observations(sc, bump)
    ids = ds.camera_ids
    bumped = None if bump is None else ids.index(bump.camera)
    t_bump = math.inf if bump is None else bump.t_s
    t_mark = t_bump if t_mark_s is None else t_mark_s

    def truth_at(i: int, t_s: float) -> np.ndarray:
        T = sc.T_world_cam[ids[i]]
        return bump.pose_at(T, t_s) if i == bumped else T

    w = _Watch(truth_at, sc.T_world_cam[ids[0]], bumped, t_bump, t_mark)
    w.tol = (tol_m, tol_deg)
    steps = int(np.searchsorted(np.sort(np.unique(ds.obs.timestamp)), t_end_s))
    run_network(ds, RunOptions(approach="p2p", steps=steps, sample_s=sample_s, settle_s=0.0, node=dict(node or {})),
                observer=w)
    out = BumpedRun(scenario, seed, bump, t_end_s, bumped)
    t_first = float(np.min(ds.obs.timestamp))
    for i, (mv, detections) in w.moved.items():
        if i == bumped and mv.get("t_s") is not None:
            out.t_detect_s = mv["t_s"] - t_bump
        elif i != bumped:
            out.false_alarms += detections
            out.camera_hours += (t_end_s - t_first) / 3600.0
    if w.t_recal is not None:
        out.t_recalibrate_s = w.t_recal - t_bump
    out.bumped_error_m, out.bumped_error_deg = w.errors
    for i, (T_b, cov_b) in w.before.items():
        if i in (bumped, 0) or i not in w.last:
            continue  # the reference's pose is the frame itself
        out.others_sigma[i] = _sigmas(w.last[i][0], T_b, cov_b)
        sd = np.sqrt(np.clip(np.diag(se3.cov_left_to_center_rot(T_b, cov_b)), 0.0, None))
        T_e = w.last[i][0]
        turn = float(np.linalg.norm(so3.log(T_e[:3, :3] @ T_b[:3, :3].T)))
        out.others_status_sigma[i] = max(float(np.linalg.norm(T_e[:3, 3] - T_b[:3, 3])) / np.linalg.norm(sd[:3]),
                                         turn / np.linalg.norm(sd[3:]))
    out.final = w.last
    return out


def _sigmas(T_a: np.ndarray, T_b: np.ndarray, cov: np.ndarray) -> float:
    """The Mahalanobis distance of log(T_a T_b⁻¹) under cov (left perturbation, 6 dof)."""
    d = se3.log(T_a @ se3.inverse(T_b))
    return float(math.sqrt(max(d @ np.linalg.solve(cov, d), 0.0)))


def against_unbumped(bumped: BumpedRun, clean: BumpedRun) -> dict[int, float]:
    """Per camera neither bumped nor the reference: its final pose in the bumped run against the unbumped run's,
    in σ of the unbumped run's final covariance."""
    skip = {0, bumped.bumped_index}
    return {i: _sigmas(bumped.final[i][0], T, cov) for i, (T, cov) in sorted(clean.final.items())
            if i not in skip and i in bumped.final}
