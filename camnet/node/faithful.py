"""The paper's peer-to-peer online calibration as written (Alg. 1–3, Eqs. 7, 8, 11–13), for side-by-side
comparison with the sound `p2p` strategy. docs/p2p.md lists where the paper is silent and what was chosen.

* Every node keeps its own and its neighbours' measurements; when |C^{i,k}| > faithful_batch − 1 unused
  correspondences exist, it computes p^{i,k} from those alone (8-point, mean scale of Eq. 7, covariance of
  Eq. 8: `estimate_pair(method="faithful")`) and removes them (Alg. 1 "remove used measurements").
* Estimates are the paper's 6-vector p = [q_x, q_y, q_z, t] (q_w = +√(1 − |q|²) implied) and fused with Eqs.
  11–13 on that vector, including the neighbour's inverse estimate built from the same correspondences.
* The global pose is chained (Alg. 2): from a neighbour with a lower reference index, or the same reference
  and a lower ID, p^{w,i} ← H(p^{w,k}) H(p^{i,k})⁻¹, replacing the previous one; never fused across paths.
* After each recursive estimation the node broadcasts m1 = (i, P^i). Alg. 2 broadcasts unconditionally, which
  on a network is an endless storm; here a pending m1 goes out at most every `min_interval_s`.
"""

from __future__ import annotations

import math

import numpy as np

from camnet import wire
from camnet.node import fusion
from camnet.node.correspondences import MEAS_BYTES, MeasurementWindow
from camnet.node.events import EndOfData, MessageReceived, NeighbourDown, NeighbourUp, OwnMeasurement, Tick
from camnet.node.node import Node, PoseEstimate, _num, _unnum, mat
from camnet.node.outputs import Broadcast


class FaithfulNode(Node):
    approach = "faithful"

    def __init__(self, node_id, camera, config, rng):
        super().__init__(node_id, camera, config, rng)
        self.own = MeasurementWindow()
        self.nbr: dict[int, MeasurementWindow] = {}
        self.unused: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # C^{i,k} not yet used
        self.rel: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # p^{i,k} of T_cam_i_cam_k, Σ over p
        self.last_inverse: dict[int, np.ndarray] = {}  # the neighbour's p^{k,i} last fused (P' = new ones)
        self.ref = self.id
        self.p_world = fusion.p_from_T(np.eye(4))
        self.cov_world = np.zeros((6, 6))
        self.pending = False
        self.last_tx = -math.inf

    def handle(self, event) -> list:
        out: list = []
        if not self._intr_announced:
            out += self.announce_intrinsics(event.t_s)
        if isinstance(event, OwnMeasurement):
            out += self._on_own(event)
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if msg is not None:
                out += self._on_message(msg, event.t_s)
        elif isinstance(event, Tick):
            horizon_ms = int((event.t_s - self.config.match_window_s) * 1000.0)
            self.own.expire(horizon_ms)  # an unmatched measurement past the window can never be matched
            for w in self.nbr.values():
                w.expire(horizon_ms)
        elif isinstance(event, NeighbourUp):
            self.nbr.setdefault(event.peer, MeasurementWindow())
        elif isinstance(event, NeighbourDown):
            self.nbr.pop(event.peer, None)
        elif isinstance(event, EndOfData):
            pass
        if self.pending and event.t_s - self.last_tx >= self.config.min_interval_s:
            out.append(self._m1(event.t_s))
        return out

    # -- Alg. 3: data collection --------------------------------------------------------------------
    def _on_own(self, ev: OwnMeasurement) -> list:
        own = self.encode_own(ev)
        if own is None:
            return []
        t_ms, uv, payload = own
        self.own.add(t_ms, uv)
        for k, w in self.nbr.items():
            hit = w.get(t_ms)
            if hit is not None:
                w.pop(hit[0])
                self._corresponding(k, uv, hit[1])
        self._local_calibration()
        return [Broadcast(payload, "measurement")]

    def _corresponding(self, k: int, uv_i, uv_k) -> None:
        lst = self.unused.setdefault(k, [])
        lst.append((uv_i, uv_k))
        if len(lst) > 4 * self.config.faithful_batch:  # estimates keep failing here: keep the newest only
            del lst[0]

    def _on_message(self, msg, t_s: float) -> list:
        if isinstance(msg, wire.Measurement):
            k = msg.sender
            out = [] if k in self.intr else self.request_intrinsics(k, t_s)
            uv_k = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
            if not np.isfinite(uv_k).all():
                return out
            hit = self.own.get(msg.t_ms)
            if hit is not None:
                self._corresponding(k, hit[1], uv_k)
                self._local_calibration()
            else:
                self.nbr.setdefault(k, MeasurementWindow()).add(msg.t_ms, uv_k)
            return out
        if isinstance(msg, wire.IntrinsicsMsg):
            return self.on_intrinsics(msg, t_s)
        if isinstance(msg, wire.FaithfulState):
            self._recursive_from_neighbour(msg)
            return []
        self.count("ignored_type")
        return []

    # -- Alg. 1: local calibration --------------------------------------------------------------------
    def _local_calibration(self) -> None:
        from camnet.calib.twoview import PairFailure, estimate_pair

        for k, lst in self.unused.items():
            if len(lst) < self.config.faithful_batch or k not in self.intr:
                continue
            uv_i = np.stack([a for a, _ in lst])
            uv_k = np.stack([b for _, b in lst])
            try:
                est = estimate_pair(
                    self.cam,
                    self.intr[k],
                    uv_i,
                    uv_k,
                    self.config.wand_length_m,
                    method="faithful",
                    sigma_px=self.config.sigma_px,
                    min_frames=5,
                    rng=self.rng,
                )
            except (PairFailure, np.linalg.LinAlgError):  # twoview's Eq. 8 path can hit a singular block
                self.count("pair_failures")
                continue
            lst.clear()  # Alg. 1: remove used measurements
            p_new = fusion.p_from_T(est.T_cam_i_cam_k)
            cov_new = fusion.cov_tangent_to_p(est.T_cam_i_cam_k, est.cov)
            self.count("pair_estimates")
            if k not in self.rel:
                self.rel[k] = (p_new, cov_new)
            else:  # Alg. 2, local update: Eqs. 11–13
                self.rel[k] = fusion.wrls_update(*self.rel[k], p_new, cov_new)
            self.pending = True

    # -- Alg. 2: recursive estimation from a neighbour's m1 -----------------------------------------
    def _recursive_from_neighbour(self, msg: wire.FaithfulState) -> None:
        k = msg.sender
        for pr in msg.pairs:
            if pr.peer != self.id:
                continue
            p_ki = np.asarray(pr.p, dtype=float)
            last = self.last_inverse.get(k)
            if last is not None and np.array_equal(last, p_ki):
                continue  # not a new estimate
            self.last_inverse[k] = p_ki
            p_ik, cov_ik = fusion.p_inverse(p_ki, pr.cov)
            if k not in self.rel:
                self.rel[k] = (p_ik, cov_ik)
            else:
                self.rel[k] = fusion.wrls_update(*self.rel[k], p_ik, cov_ik)
            self.pending = True
        if k in self.rel and (msg.reference < self.ref or (msg.reference == self.ref and k < self.id)):
            p_ki, cov_ki = fusion.p_inverse(*self.rel[k])
            p_w, cov_w = fusion.p_compose(np.asarray(msg.p_world), msg.cov_world, p_ki, cov_ki)
            if msg.reference != self.ref:
                self.count("reference_changes")
            self.ref, self.p_world, self.cov_world = msg.reference, p_w, cov_w
            self.pending = True

    def _m1(self, t_s: float) -> Broadcast:
        self.pending = False
        self.last_tx = t_s
        pairs = tuple(wire.FaithfulPair(k, tuple(map(float, p)), c) for k, (p, c) in sorted(self.rel.items()))
        msg = wire.FaithfulState(
            self.id, self.ref, True, tuple(map(float, self.p_world)), self.cov_world, pairs[:255]
        )
        return Broadcast(wire.encode(msg), "faithful_state")

    # -- reporting ----------------------------------------------------------------------------------
    def estimates(self) -> dict[int, PoseEstimate]:
        if not self.rel:
            return {}
        T = fusion.T_from_p(self.p_world)
        return {self.id: PoseEstimate(self.ref, T, fusion.p_cov_to_tangent(self.p_world, self.cov_world))}

    def memory_bytes(self) -> int:
        n = (
            len(self.own)
            + sum(len(w) for w in self.nbr.values())
            + 2 * sum(len(v) for v in self.unused.values())
        )
        return n * MEAS_BYTES

    def snapshot(self) -> dict:
        d = self._base_snapshot()
        d.update(
            {
                "own": self.own.to_json(),
                "nbr": {str(k): w.to_json() for k, w in self.nbr.items()},
                "unused": {
                    str(k): [[a.ravel().tolist(), b.ravel().tolist()] for a, b in v]
                    for k, v in self.unused.items()
                },
                "rel": {str(k): [p.tolist(), c.tolist()] for k, (p, c) in self.rel.items()},
                "last_inverse": {str(k): v.tolist() for k, v in self.last_inverse.items()},
                "ref": self.ref,
                "p_world": self.p_world.tolist(),
                "cov_world": self.cov_world.tolist(),
                "pending": self.pending,
                "last_tx": _num(self.last_tx),
            }
        )
        return d

    def _restore(self, d: dict) -> None:
        self.own = MeasurementWindow.from_json(d["own"])
        self.nbr = {int(k): MeasurementWindow.from_json(w) for k, w in d["nbr"].items()}
        self.unused = {
            int(k): [(mat(a).reshape(2, 2), mat(b).reshape(2, 2)) for a, b in v]
            for k, v in d["unused"].items()
        }
        self.rel = {int(k): (mat(p), mat(c)) for k, (p, c) in d["rel"].items()}
        self.last_inverse = {int(k): mat(v) for k, v in d["last_inverse"].items()}
        self.ref = int(d["ref"])
        self.p_world = mat(d["p_world"])
        self.cov_world = mat(d["cov_world"])
        self.pending = bool(d["pending"])
        self.last_tx = _unnum(d["last_tx"])
