"""`centralized`: every sighting travels hop by hop to a base station that solves.

Routing is a tree built by a beacon flood from the base station (`RouteBeacon`): a node's parent is the neighbour
it heard with the fewest hops; sightings go up the tree by unicast, each hop's bits counted. There is no
retransmission: a message lost on a link is lost (docs/p2p.md). The base station (node `baseline.sink`,
co-located with that camera) knows every camera's intrinsics (given at deployment, not counted) and runs the
central solve (camnet.calib.solve) every `baseline.solve_interval_s` and once more at EndOfData.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from camnet import wire
from camnet.brain import EndOfData, MessageReceived, Output, Tick, Unicast
from camnet.errors import CalibrationError, WireError
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import CalibrationBrain, CalibrationStatus, Counters, PoseEstimate, WandSighting, broadcast
from camnet.node.config import NodeConfig
from camnet.node.correspondences import MEAS_BYTES
from camnet.sim.baselines import BaselineConfig
from camnet.state import from_json, to_json


@dataclass
class CentralizedState:
    counters: Counters = field(default_factory=Counters)
    parent: int | None = None
    hops: int = 10**6
    last_beacon_tx_s: float = -math.inf
    buffer: list[tuple[int, int, tuple[float, float, float, float]]] = field(default_factory=list)  # no route yet
    store: list[tuple[int, int, tuple[float, float, float, float]]] = field(default_factory=list)  # base station
    last_solve_s: float = -math.inf
    solved_n: int = 0
    result: dict[int, PoseEstimate] = field(default_factory=dict)


class CentralizedNode(CalibrationBrain):
    approach: ClassVar[str] = "centralized"

    def __init__(self, node_id: int, camera: PinholeCamera, config: NodeConfig, baseline: BaselineConfig,
                 rng: np.random.Generator, state: CentralizedState | None = None,
                 intrinsics: dict[int, PinholeCamera] | None = None, ids: list[str] | None = None) -> None:
        super().__init__(node_id)
        self.cam, self.config, self.baseline, self.rng = camera, config, baseline, rng
        self.is_sink = node_id == baseline.sink
        self.intrinsics = dict(intrinsics or {}) if self.is_sink else {}
        self.ids = list(ids) if ids is not None else None
        self.state = state or CentralizedState(hops=0 if self.is_sink else 10**6)
        self.counters = self.state.counters

    def handle(self, event) -> list[Output]:
        st = self.state
        out: list[Output] = []
        t = event.t_s
        if self.is_sink and t - st.last_beacon_tx_s >= self.baseline.beacon_interval_s:
            out.append(self._beacon(t))
        if isinstance(event, WandSighting):
            uv = np.asarray(event.uv_px, dtype=float).reshape(2, 2)
            if not np.isfinite(uv).all():
                self.counters("own_single_led")
                return out
            out += self._route(self.id, round(event.t_capture_s * 1000.0), tuple(float(x) for x in uv.ravel()))
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if isinstance(msg, wire.RouteBeacon):
                out += self._on_beacon(msg, t)
            elif isinstance(msg, wire.RoutedMeasurement):
                out += self._route(msg.origin, msg.t_ms, msg.uv_px)
            elif msg is not None:
                self.counters("ignored_type")
        elif isinstance(event, Tick):
            if (self.is_sink and len(st.store) > st.solved_n
                    and t - st.last_solve_s >= self.baseline.solve_interval_s):
                self._solve(t)
        elif isinstance(event, EndOfData) and self.is_sink:
            self._solve(t)
        return out

    def _beacon(self, t: float):
        self.state.last_beacon_tx_s = t
        return broadcast(wire.RouteBeacon(self.id, self.baseline.sink, self.state.hops), "route_beacon")

    def _on_beacon(self, msg: wire.RouteBeacon, t: float) -> list[Output]:
        st = self.state
        if self.is_sink:
            return []
        better = msg.hops + 1 < st.hops
        refresh = msg.sender == st.parent and t - st.last_beacon_tx_s >= 0.5 * self.baseline.beacon_interval_s
        if not (better or refresh):
            return []
        st.parent, st.hops = msg.sender, msg.hops + 1
        out: list[Output] = [self._beacon(t)]
        pending, st.buffer = st.buffer, []
        for origin, t_ms, uv in pending:
            out += self._route(origin, t_ms, uv)
        return out

    def _route(self, origin: int, t_ms: int, uv: tuple) -> list[Output]:
        st = self.state
        if self.is_sink:
            st.store.append((origin, t_ms, uv))
            return []
        if st.parent is None:
            st.buffer.append((origin, t_ms, uv))
            if len(st.buffer) > self.baseline.forward_buffer:
                del st.buffer[0]
                self.counters("buffer_overflow")
            return []
        try:
            payload = wire.encode(wire.RoutedMeasurement(self.baseline.sink, origin, t_ms, uv))
        except WireError:
            self.counters("out_of_range")
            return []
        return [Unicast(st.parent, payload, "measurement")]

    def _solve(self, t: float) -> None:
        from camnet.calib.formats import Observations
        from camnet.calib.solve import SolveOptions, solve

        st = self.state
        st.last_solve_s = t
        if len(st.store) < 8:
            return
        ids = self.ids or [str(i) for i in sorted(self.intrinsics)]
        arr = np.array([uv for _, _, uv in st.store], dtype=float)
        cam = np.array([ids[o] for o, _, _ in st.store], dtype=object)
        ts = np.array([t_ms / 1000.0 for _, t_ms, _ in st.store])
        obs = Observations(cam, ts, arr[:, :2].copy(), arr[:, 2:].copy()).sorted_by_time()
        intr = {ids[i]: c for i, c in self.intrinsics.items() if ids[i] in set(cam)}
        try:
            res = solve(obs, intr, self.config.wand_length_m,
                        SolveOptions(sigma_px=self.config.sigma_px, seed=int(self.rng.integers(1 << 30))))
        except CalibrationError:
            self.counters("solve_failures")
            return
        st.solved_n = len(st.store)
        self.counters("solves")
        cal = res.calibration
        pos = {c: i for i, c in enumerate(ids)}
        ref = pos[cal.reference_camera]
        out = {}
        for cid, p in cal.cameras.items():
            T = p.T_world_camera
            cov = np.zeros((6, 6)) if p.covariance is None else se3.cov_center_rot_to_left(T, p.covariance)
            out[pos[cid]] = PoseEstimate(ref, T, cov)
        st.result = out

    def estimates(self) -> dict[int, PoseEstimate]:
        return dict(self.state.result)

    def status(self) -> CalibrationStatus:
        return CalibrationStatus(self.name, self.id, dict(self.counters), self.memory_bytes(), self.approach,
                                 "base station" if self.is_sink else "relay", self.state.result.get(self.id),
                                 "central solve", "central solve", {}, self.config.wand_length_m)

    def memory_bytes(self) -> int:
        return (len(self.state.store) + len(self.state.buffer)) * MEAS_BYTES

    def snapshot(self) -> dict:
        return {"approach": self.approach, "id": self.id, "camera": to_json(self.cam),
                "config": self.config.to_dict(), "baseline": to_json(self.baseline),
                "rng": self.rng.bit_generator.state, "state": to_json(self.state),
                "intrinsics": to_json(self.intrinsics), "ids": self.ids}

    @classmethod
    def restore(cls, d: dict) -> CentralizedNode:
        from camnet.node.online import rng_from_state

        return cls(int(d["id"]), from_json(PinholeCamera, d["camera"]), NodeConfig.from_dict(d["config"]),
                   BaselineConfig(**d["baseline"]), rng_from_state(d["rng"]),
                   from_json(CentralizedState, d["state"]), from_json(dict[int, PinholeCamera], d["intrinsics"]),
                   d["ids"])
