"""The paper's peer-to-peer online calibration as written (Alg. 1-3, Eqs. 7, 8, 11-13), for side-by-side
comparison with the product's `p2p` (camnet.node). docs/p2p.md lists where the paper is silent and what was chosen.

* Every node keeps its own and its neighbours' sightings; when |C^{i,k}| > faithful_batch − 1 unused
  correspondences exist, it computes p^{i,k} from those alone (8-point, mean scale of Eq. 7, covariance of
  Eq. 8: `estimate_pair(method="faithful")`) and removes them (Alg. 1 "remove used measurements").
* Estimates are the paper's 6-vector p = [q_x, q_y, q_z, t] (q_w = +√(1 − |q|²) implied) and fused with Eqs.
  11-13 on that vector, including the neighbour's inverse estimate built from the same correspondences.
* The global pose is chained (Alg. 2): from a neighbour with a lower reference index, or the same reference
  and a lower id, p^{w,i} ← H(p^{w,k}) H(p^{i,k})⁻¹, replacing the previous one; never fused across paths.
* After each recursive estimation the node broadcasts m1 = (i, P^i). Alg. 2 broadcasts unconditionally, which
  on a network is an endless storm; here a pending m1 goes out at most every `broadcast.min_interval_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from camnet import wire
from camnet.brain import Broadcast, MessageReceived, NeighbourDown, NeighbourUp, Output, Tick
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import (
    MEASUREMENT,
    CalibrationBrain,
    CalibrationStatus,
    Counters,
    PoseEstimate,
    WandSighting,
    broadcast,
    sighting_message,
)
from camnet.node.cameras import PeerCameras, PeerCamerasState
from camnet.node.config import NodeConfig
from camnet.node.correspondences import MEAS_BYTES, MeasurementWindow
from camnet.sim.baselines import BaselineConfig
from camnet.sim.baselines import paper_pose as pp
from camnet.state import from_json, to_json


@dataclass
class FaithfulState:
    counters: Counters = field(default_factory=Counters)
    cameras: PeerCamerasState = field(default_factory=PeerCamerasState)
    own: MeasurementWindow = field(default_factory=MeasurementWindow)
    nbr: dict[int, MeasurementWindow] = field(default_factory=dict)
    unused: dict[int, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)  # C^{i,k} not yet used
    rel: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # p^{i,k} of T_cam_i_cam_k, Σ
    last_inverse: dict[int, np.ndarray] = field(default_factory=dict)  # the neighbour's p^{k,i} last fused
    reference: int = -1
    p_world: np.ndarray = field(default_factory=lambda: pp.p_from_T(np.eye(4)))
    cov_world: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    pending: bool = False
    last_tx_s: float = -math.inf


class FaithfulNode(CalibrationBrain):
    approach: ClassVar[str] = "faithful"
    state_class: ClassVar[type] = FaithfulState

    def __init__(self, node_id: int, camera: PinholeCamera, config: NodeConfig, baseline: BaselineConfig,
                 rng: np.random.Generator, state=None) -> None:
        super().__init__(node_id)
        self.cam, self.config, self.baseline, self.rng = camera, config, baseline, rng
        self.state = state or self.state_class()
        if self.state.reference < 0:
            self.state.reference = node_id
        self.counters = self.state.counters
        self.cameras = PeerCameras(node_id, camera, self.state.cameras)

    def handle(self, event) -> list[Output]:
        st = self.state
        out = self.cameras.first_event(event.t_s)
        if isinstance(event, WandSighting):
            out += self._on_sighting(event)
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if msg is not None:
                out += self._on_message(msg, event.t_s)
        elif isinstance(event, Tick):
            horizon_ms = int((event.t_s - self.config.match_window_s) * 1000.0)
            st.own.expire(horizon_ms)  # an unmatched sighting past the window can never be matched
            for w in st.nbr.values():
                w.expire(horizon_ms)
        elif isinstance(event, NeighbourUp):
            st.nbr.setdefault(event.peer, MeasurementWindow())
        elif isinstance(event, NeighbourDown):
            st.nbr.pop(event.peer, None)
        if st.pending and event.t_s - st.last_tx_s >= self.config.broadcast.min_interval_s:
            out.append(self._m1(event.t_s))
        return out

    # -- Alg. 3: data collection --------------------------------------------------------------------
    def _on_sighting(self, ev: WandSighting) -> list[Output]:
        got = sighting_message(self.id, ev, self.counters)
        if got is None:
            return []
        msg, payload = got
        uv = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
        self.state.own.add(msg.t_ms, uv)
        for k, w in self.state.nbr.items():
            hit = w.get(msg.t_ms)
            if hit is not None:
                w.pop(hit[0])
                self._corresponding(k, uv, hit[1])
        self._local_calibration()
        return [Broadcast(payload, "measurement", MEASUREMENT)]

    def _corresponding(self, k: int, uv_i, uv_k) -> None:
        lst = self.state.unused.setdefault(k, [])
        lst.append((uv_i, uv_k))
        if len(lst) > 4 * self.baseline.faithful_batch:  # estimates keep failing here: keep the newest only
            del lst[0]

    def _on_message(self, msg, t_s: float) -> list[Output]:
        if isinstance(msg, wire.Measurement):
            k = msg.sender
            out = self.cameras.request(k, t_s)
            uv_k = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
            if not np.isfinite(uv_k).all():
                return out
            hit = self.state.own.get(msg.t_ms)
            if hit is not None:
                self._corresponding(k, hit[1], uv_k)
                self._local_calibration()
            else:
                self.state.nbr.setdefault(k, MeasurementWindow()).add(msg.t_ms, uv_k)
            return out
        if isinstance(msg, wire.IntrinsicsMsg):
            return self.cameras.on_message(msg, t_s)
        if isinstance(msg, wire.FaithfulState):
            self._recursive_from_neighbour(msg)
            return []
        self.counters("ignored_type")
        return []

    # -- Alg. 1: local calibration --------------------------------------------------------------------
    def _local_calibration(self, only: int | None = None) -> None:
        from camnet.calib.twoview import PairFailure, estimate_pair

        st = self.state
        for k, lst in st.unused.items():
            cam_k = self.cameras.get(k)
            if (only is not None and k != only) or len(lst) < self.baseline.faithful_batch or cam_k is None:
                continue
            uv_i = np.stack([a for a, _ in lst])
            uv_k = np.stack([b for _, b in lst])
            try:
                est = estimate_pair(self.cam, cam_k, uv_i, uv_k, self.config.wand_length_m, method="faithful",
                                    sigma_px=self.config.sigma_px, min_frames=5, rng=self.rng)
            except (PairFailure, np.linalg.LinAlgError):  # the Eq. 8 path can hit a singular block
                self.counters("pair_failures")
                continue
            lst.clear()  # Alg. 1: remove used measurements
            p_new = pp.p_from_T(est.T_cam_i_cam_k)
            cov_new = pp.cov_tangent_to_p(est.T_cam_i_cam_k, est.cov)
            self.counters("pair_estimates")
            st.rel[k] = (p_new, cov_new) if k not in st.rel else pp.wrls_update(*st.rel[k], p_new, cov_new)
            st.pending = True

    # -- Alg. 2: recursive estimation from a neighbour's m1 -----------------------------------------
    def _recursive_from_neighbour(self, msg: wire.FaithfulState) -> None:
        st = self.state
        k = msg.sender
        for pr in msg.pairs:
            if pr.peer != self.id:
                continue
            p_ki = np.asarray(pr.p, dtype=float)
            last = st.last_inverse.get(k)
            if last is not None and np.array_equal(last, p_ki):
                continue  # not a new estimate
            st.last_inverse[k] = p_ki
            p_ik, cov_ik = pp.p_inverse(p_ki, pr.cov)
            st.rel[k] = (p_ik, cov_ik) if k not in st.rel else pp.wrls_update(*st.rel[k], p_ik, cov_ik)
            st.pending = True
        if k in st.rel and (msg.reference < st.reference or (msg.reference == st.reference and k < self.id)):
            p_ki, cov_ki = pp.p_inverse(*st.rel[k])
            p_w, cov_w = pp.p_compose(np.asarray(msg.p_world), msg.cov_world, p_ki, cov_ki)
            if msg.reference != st.reference:
                self.counters("reference_changes")
            st.reference, st.p_world, st.cov_world = msg.reference, p_w, cov_w
            st.pending = True

    def _m1(self, t_s: float) -> Broadcast:
        st = self.state
        st.pending = False
        st.last_tx_s = t_s
        pairs = tuple(wire.FaithfulPair(k, tuple(map(float, p)), c) for k, (p, c) in sorted(st.rel.items()))
        msg = wire.FaithfulState(self.id, st.reference, True, tuple(map(float, st.p_world)), st.cov_world,
                                 pairs[:255])
        return broadcast(msg, "faithful_state")

    # -- reporting ----------------------------------------------------------------------------------
    def estimates(self) -> dict[int, PoseEstimate]:
        st = self.state
        if not st.rel:
            return {}
        T = pp.T_from_p(st.p_world)
        return {self.id: PoseEstimate(st.reference, T, pp.p_cov_to_tangent(st.p_world, st.cov_world))}

    def status(self) -> CalibrationStatus:
        est = self.estimates().get(self.id)
        return CalibrationStatus(self.name, self.id, dict(self.counters), self.memory_bytes(), self.approach,
                                 self._role(), est, "" if est is None else "paper chain", "paper WRLS", {},
                                 self.config.wand_length_m)

    def _role(self) -> str:
        return "peer"

    def memory_bytes(self) -> int:
        st = self.state
        n = len(st.own) + sum(len(w) for w in st.nbr.values()) + 2 * sum(len(v) for v in st.unused.values())
        return n * MEAS_BYTES

    def snapshot(self) -> dict:
        return {"approach": self.approach, "id": self.id, "camera": to_json(self.cam),
                "config": self.config.to_dict(), "baseline": to_json(self.baseline),
                "rng": self.rng.bit_generator.state, "state": to_json(self.state)}

    @classmethod
    def restore(cls, d: dict):
        from camnet.node.online import rng_from_state

        return cls(int(d["id"]), from_json(PinholeCamera, d["camera"]), NodeConfig.from_dict(d["config"]),
                   BaselineConfig(**d["baseline"]), rng_from_state(d["rng"]), from_json(cls.state_class, d["state"]))
