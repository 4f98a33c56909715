"""The watch for a moved camera (p2p): has this node's camera been bumped since it found its pose?

Each multi-view frame that joins (`frames.MultiView.mature`) is scored per neighbour k that saw it and is
posed in this node's reference: the wand's two LEDs are triangulated from the own sighting and k's with the poses
held (the own published pose, k's as heard), and the frame's squared residual e² (px²) is the reprojection error in
both images plus the wand-length error (relative length error × half the wand's mean length in px). Two views
leave one degree of freedom per LED; the length adds the one along the epipolar lines, which a turn about an axis
near the baseline shows only there.

Per neighbour, a one-sided CUSUM (Page 1954) watches z = min(e² / b², `clip`) against the allowance `drift`:
S ← max(0, S + z − drift), alarm at S ≥ `threshold`. The baseline b² is the mean square the pair's frames had
while quiet: learnt from its first `init_frames` frames (their median e² × 1.44, the mean of a χ² of two
degrees of freedom over its median, robust to a wrong LED), floored at `min_sigma_px`², then an exponential mean
(1/50 a frame) of the frames that leave the sum at zero. The baseline is of the two held poses it was learnt at:
when either leaves that pose by more than its covariance (squared Mahalanobis distance above `pose_gate_chi2`: a
pose graph update, a factor epoch, a heard pose), the pair starts again, since its residual then measures the
poses' change (early in a run they move by centimetres), not the camera's. A pair's residual grows when either
end moved; which end did is told by the neighbours: the own camera moved when, within `window_s` of capture time,
at least two pairs and more than half of those with a running CUSUM alarmed (a neighbour's move alarms only its
own pair here).

The one writer of the watch's state; the node acts on `score`'s verdict (online.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera
from camnet.geometry.triangulation import triangulate_two_view
from camnet.node import fusion
from camnet.node.config import MovedConfig

CHI2_2_MEAN_OVER_MEDIAN = 1.0 / np.log(2.0)  # 2 / (2 ln 2): a χ²₂'s mean over its median
BASELINE_RATE = 0.02  # the quiet baseline's exponential mean, per frame


@dataclass
class PairWatch:
    reference: int  # the frame both poses were in when the watch started
    T_world_own: np.ndarray  # the held poses the baseline is of (own, neighbour's)
    T_world_nbr: np.ndarray
    init_e2: list[float] = field(default_factory=list)  # the first frames' e² (px²), until the baseline is set
    base2_px2: float = 0.0  # the baseline mean square (0: still learning)
    cusum: float = 0.0
    frames: int = 0
    alarm_t_ms: int | None = None  # capture time of its alarm (latched until the window passes)


@dataclass
class MovedState:
    pairs: dict[int, PairWatch] = field(default_factory=dict)
    moves: int = 0  # moves of the own camera detected
    t_detected_s: float | None = None  # the last one, on the node's clock
    t_detected_capture_ms: int | None = None  # ... and the capture time of the frame that decided it
    t_recalibrated_s: float | None = None  # when the node held a pose again after it
    heard: dict[int, int] = field(default_factory=dict)  # neighbour -> its move count last acted on
    pose_seq_floor: dict[int, int] = field(default_factory=dict)  # neighbour -> its pose message's seq at its move
    announce_left: int = 0  # MovedMsg repeats still due
    t_announced_s: float = -1e300


class MoveWatch:
    def __init__(self, node_id: int, cam: PinholeCamera, config: MovedConfig, wand_length_m: float,
                 state: MovedState | None = None) -> None:
        self.node_id = node_id
        self.cam = cam
        self.mc = config
        self.wand_length_m = wand_length_m
        self.state = state or MovedState()

    def reset_pair(self, k: int) -> None:
        self.state.pairs.pop(k, None)

    def score(self, frames: list[tuple[int, np.ndarray, dict[int, np.ndarray]]], T_world_own: np.ndarray,
              cov_own: np.ndarray, reference: int, posed: dict, cams: dict[int, PinholeCamera]) -> int | None:
        """Score frames (capture ms, own uv (2, 2), neighbour -> uv), in order, against every posed neighbour that
        saw them (`posed`: neighbour -> NeighbourPose, in `reference`; `cov_own`: the own held pose's covariance);
        the capture time of the frame at which the own camera moved, else None. The residuals of one neighbour's
        frames are computed together: the poses are held for the call."""
        st = self.state
        T_own_world = se3.inverse(T_world_own)
        e2: dict[int, dict[int, float]] = {}  # neighbour -> frame index -> e² (absent: not scored)
        for k in sorted({k for _, _, d in frames for k in d}):
            g = posed.get(k)
            cam_k = cams.get(k)
            if g is None or cam_k is None or g.reference != reference:
                continue
            idx = [j for j, (_, _, d) in enumerate(frames) if k in d]
            r = self._residual2(np.stack([frames[j][1] for j in idx]), np.stack([frames[j][2][k] for j in idx]),
                                T_own_world, se3.inverse(g.T_world), cam_k)
            e2[k] = {j: float(v) for j, v in zip(idx, r, strict=True) if np.isfinite(v)}
        checked: set[int] = set()  # pairs whose baseline poses were compared with the held ones in this call
        for j, (t_ms, _, d) in enumerate(frames):
            alarmed = False
            for k in d:
                v = e2.get(k, {}).get(j)
                if v is None:
                    continue
                w = st.pairs.get(k)
                if k not in checked:
                    g = posed[k]
                    if w is None or w.reference != reference or self._poses_moved(w, T_world_own, cov_own, g):
                        w = st.pairs[k] = PairWatch(reference, T_world_own.copy(), g.T_world.copy())
                    checked.add(k)
                alarmed |= self._update(w, v, t_ms)
            if alarmed and self._own_moved(t_ms):
                return t_ms
        return None

    def _poses_moved(self, w: PairWatch, T_world_own: np.ndarray, cov_own: np.ndarray, g) -> bool:
        """Either held pose left the one the pair's baseline is of by more than its uncertainty (a pose graph
        update, a factor epoch, a heard pose): the residual then measures the poses' change, not the camera's."""
        gate = self.mc.pose_gate_chi2
        return (fusion.mahalanobis2(T_world_own, w.T_world_own, cov_own) > gate
                or fusion.mahalanobis2(g.T_world, w.T_world_nbr, g.cov) > gate)

    def _residual2(self, uv_i, uv_k, T_i_w, T_k_w, cam_k) -> np.ndarray:
        """e² (px²) of n frames (uv_i, uv_k: (n, 2, 2)); NaN where a wand lands behind a camera (the held poses
        cannot explain that frame at all)."""
        n = len(uv_i)
        xy_i = self.cam.undistort_pixels(uv_i.reshape(-1, 2))
        xy_k = cam_k.undistort_pixels(uv_k.reshape(-1, 2))
        X = triangulate_two_view(T_i_w, T_k_w, xy_i, xy_k)  # (2n, 3): the frames' LEDs in order
        p_i = X @ T_i_w[:3, :3].T + T_i_w[:3, 3]
        p_k = X @ T_k_w[:3, :3].T + T_k_w[:3, 3]
        ok = (np.isfinite(X).all(axis=1) & (p_i[:, 2] > 1e-3) & (p_k[:, 2] > 1e-3)).reshape(n, 2).all(axis=1)
        safe = np.array([0.0, 0.0, 1.0])
        p_i = np.where(np.repeat(ok, 2)[:, None], p_i, safe)
        p_k = np.where(np.repeat(ok, 2)[:, None], p_k, safe)
        e = (np.sum(((self.cam.project(p_i) - uv_i.reshape(-1, 2)) ** 2).reshape(n, 4), axis=1)
             + np.sum(((cam_k.project(p_k) - uv_k.reshape(-1, 2)) ** 2).reshape(n, 4), axis=1))
        half_px = 0.25 * (np.linalg.norm(uv_i[:, 0] - uv_i[:, 1], axis=1) + np.linalg.norm(uv_k[:, 0] - uv_k[:, 1],
                                                                                            axis=1))
        Xf = X.reshape(n, 2, 3)
        rel = (np.linalg.norm(Xf[:, 0] - Xf[:, 1], axis=1) - self.wand_length_m) / self.wand_length_m
        return np.where(ok, e + (rel * half_px) ** 2, np.nan)

    def _update(self, w: PairWatch, e2: float, t_ms: int) -> bool:
        """One frame into a pair's watch; True when its CUSUM alarmed at this frame."""
        mc = self.mc
        w.frames += 1
        if w.base2_px2 == 0.0:
            w.init_e2.append(e2)
            if len(w.init_e2) >= mc.init_frames:
                w.base2_px2 = max(float(np.median(w.init_e2)) * CHI2_2_MEAN_OVER_MEDIAN, mc.min_sigma_px**2)
                w.init_e2 = []
            return False
        if w.alarm_t_ms is not None and t_ms - w.alarm_t_ms > 1000.0 * mc.window_s:
            w.alarm_t_ms, w.cusum = None, 0.0  # an alarm no move followed: the pair starts again from quiet
        z = min(e2 / w.base2_px2, mc.clip)
        w.cusum = max(0.0, w.cusum + z - mc.drift)
        if w.cusum == 0.0:
            w.base2_px2 = max((1 - BASELINE_RATE) * w.base2_px2 + BASELINE_RATE * min(e2, mc.clip * w.base2_px2),
                              mc.min_sigma_px**2)
        if w.cusum >= mc.threshold and w.alarm_t_ms is None:
            w.alarm_t_ms = t_ms
            return True
        return False

    def _own_moved(self, t_ms: int) -> bool:
        """At least two pairs, and more than half of the running ones, alarmed within the window."""
        horizon = t_ms - 1000.0 * self.mc.window_s
        running = [w for w in self.state.pairs.values() if w.base2_px2 > 0.0]
        n_alarm = sum(1 for w in running if w.alarm_t_ms is not None and w.alarm_t_ms >= horizon)
        return n_alarm >= 2 and 2 * n_alarm > len(running)

    def moved(self, t_s: float, t_ms: int, repeats: int) -> int:
        """The own camera moved: the watch starts afresh; returns the move count to announce."""
        st = self.state
        st.pairs.clear()
        st.moves = (st.moves + 1) & 0xFFFF
        st.t_detected_s, st.t_detected_capture_ms, st.t_recalibrated_s = t_s, t_ms, None
        st.announce_left = repeats
        return st.moves

    def disagreeing(self) -> list[int]:
        """Neighbours whose pair alarmed and whose alarm still counts."""
        return sorted(k for k, w in self.state.pairs.items() if w.alarm_t_ms is not None)

    def status(self) -> dict:
        st = self.state
        return {"moves": st.moves, "t_s": st.t_detected_s,
                "t_capture_s": None if st.t_detected_capture_ms is None else st.t_detected_capture_ms / 1000.0,
                "recalibrated_t_s": st.t_recalibrated_s,
                "watched": sum(1 for w in st.pairs.values() if w.base2_px2 > 0.0),
                "disagreeing": self.disagreeing()}
