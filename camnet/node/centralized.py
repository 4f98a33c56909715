"""The centralized baseline: every measurement travels hop by hop to a base station that solves.

Routing is a tree built by a beacon flood from the base station (`RouteBeacon`): a node's parent is the
neighbour it heard with the fewest hops; measurements go up the tree by unicast, each hop's bits counted.
There is no retransmission: a message lost on a link is lost (docs/p2p.md). The base station (node
`config.sink`, co-located with that camera) knows every camera's intrinsics (given at deployment) and runs the
central solve (camnet.calib.solve) every `solve_interval_s` and once more at EndOfData.
"""

from __future__ import annotations

import math

import numpy as np

from camnet import wire
from camnet.errors import CalibrationError, WireError
from camnet.geometry import se3
from camnet.node.correspondences import MEAS_BYTES
from camnet.node.events import EndOfData, MessageReceived, OwnMeasurement, Tick
from camnet.node.node import Node, PoseEstimate, _num, _unnum, camera_from_json, camera_to_json
from camnet.node.outputs import Broadcast, Unicast


class CentralizedNode(Node):
    approach = "centralized"

    def __init__(self, node_id, camera, config, rng, intrinsics=None, ids=None):
        super().__init__(node_id, camera, config, rng)
        self.is_sink = node_id == config.sink
        self.intrinsics = dict(intrinsics or {}) if self.is_sink else {}
        self.ids = list(ids) if ids is not None else None
        self.parent: int | None = None
        self.hops = 0 if self.is_sink else 10**6
        self.last_beacon_tx = -math.inf
        self.buffer: list[tuple[int, int, tuple]] = []  # (origin, t_ms, uv) waiting for a route
        self.store: list[tuple[int, int, tuple]] = []  # base station: everything received
        self.last_solve_s = -math.inf
        self.solved_n = 0
        self.result: dict[int, PoseEstimate] = {}

    def handle(self, event) -> list:
        out: list = []
        t = event.t_s
        if self.is_sink and t - self.last_beacon_tx >= self.config.beacon_interval_s:
            out.append(self._beacon(t))
        if isinstance(event, OwnMeasurement):
            uv = np.asarray(event.uv_px, dtype=float).reshape(2, 2)
            if not np.isfinite(uv).all():
                self.count("own_single_led")
                return out
            out += self._route(self.id, round(event.t_capture_s * 1000.0), tuple(uv.ravel()))
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if isinstance(msg, wire.RouteBeacon):
                out += self._on_beacon(msg, t)
            elif isinstance(msg, wire.RoutedMeasurement):
                out += self._route(msg.origin, msg.t_ms, msg.uv_px)
            elif msg is not None:
                self.count("ignored_type")
        elif isinstance(event, Tick):
            if (
                self.is_sink
                and len(self.store) > self.solved_n
                and t - self.last_solve_s >= self.config.solve_interval_s
            ):
                self._solve(t)
        elif isinstance(event, EndOfData) and self.is_sink:
            self._solve(t)
        return out

    def _beacon(self, t: float) -> Broadcast:
        self.last_beacon_tx = t
        return Broadcast(wire.encode(wire.RouteBeacon(self.id, self.config.sink, self.hops)), "route_beacon")

    def _on_beacon(self, msg: wire.RouteBeacon, t: float) -> list:
        if self.is_sink:
            return []
        better = msg.hops + 1 < self.hops
        refresh = msg.sender == self.parent and t - self.last_beacon_tx >= 0.5 * self.config.beacon_interval_s
        if not (better or refresh):
            return []
        self.parent, self.hops = msg.sender, msg.hops + 1
        out: list = [self._beacon(t)]
        pending, self.buffer = self.buffer, []
        for origin, t_ms, uv in pending:
            out += self._route(origin, t_ms, uv)
        return out

    def _route(self, origin: int, t_ms: int, uv: tuple) -> list:
        if self.is_sink:
            self.store.append((origin, t_ms, uv))
            return []
        if self.parent is None:
            self.buffer.append((origin, t_ms, uv))
            if len(self.buffer) > self.config.forward_buffer:
                del self.buffer[0]
                self.count("buffer_overflow")
            return []
        try:
            payload = wire.encode(wire.RoutedMeasurement(self.config.sink, origin, t_ms, uv))
        except WireError:
            self.count("out_of_range")
            return []
        return [Unicast(self.parent, payload, "measurement")]

    def _solve(self, t: float) -> None:
        from camnet.calib.formats import Observations
        from camnet.calib.solve import SolveOptions, solve

        self.last_solve_s = t
        if len(self.store) < 8:
            return
        ids = self.ids or [str(i) for i in sorted(self.intrinsics)]
        arr = np.array([uv for _, _, uv in self.store], dtype=float)
        cam = np.array([ids[o] for o, _, _ in self.store], dtype=object)
        ts = np.array([t_ms / 1000.0 for _, t_ms, _ in self.store])
        obs = Observations(cam, ts, arr[:, :2].copy(), arr[:, 2:].copy()).sorted_by_time()
        intr = {ids[i]: c for i, c in self.intrinsics.items() if ids[i] in set(cam)}
        try:
            res = solve(
                obs,
                intr,
                self.config.wand_length_m,
                SolveOptions(sigma_px=self.config.sigma_px, seed=int(self.rng.integers(1 << 30))),
            )
        except CalibrationError:
            self.count("solve_failures")
            return
        self.solved_n = len(self.store)
        self.count("solves")
        cal = res.calibration
        pos = {c: i for i, c in enumerate(ids)}
        ref = pos[cal.reference_camera]
        out = {}
        for cid, p in cal.cameras.items():
            T = p.T_world_camera
            cov = np.zeros((6, 6)) if p.covariance is None else se3.cov_center_rot_to_left(T, p.covariance)
            out[pos[cid]] = PoseEstimate(ref, T, cov)
        self.result = out

    def estimates(self) -> dict[int, PoseEstimate]:
        return dict(self.result)

    def memory_bytes(self) -> int:
        return (len(self.store) + len(self.buffer)) * MEAS_BYTES

    def snapshot(self) -> dict:
        d = self._base_snapshot()
        d.update(
            {
                "intrinsics": {str(k): camera_to_json(c) for k, c in self.intrinsics.items()},
                "ids": self.ids,
                "parent": self.parent,
                "hops": self.hops,
                "last_beacon_tx": _num(self.last_beacon_tx),
                "buffer": [[o, t, list(uv)] for o, t, uv in self.buffer],
                "store": [[o, t, list(uv)] for o, t, uv in self.store],
                "last_solve_s": _num(self.last_solve_s),
                "solved_n": self.solved_n,
                "result": {
                    str(k): {"ref": e.reference, "T": e.T_world_cam.tolist(), "cov": e.cov.tolist()}
                    for k, e in self.result.items()
                },
            }
        )
        return d

    def _restore(self, d: dict) -> None:
        self.intrinsics = {int(k): camera_from_json(c) for k, c in d["intrinsics"].items()}
        self.ids = d["ids"]
        self.parent = d["parent"]
        self.hops = int(d["hops"])
        self.last_beacon_tx = _unnum(d["last_beacon_tx"])
        self.buffer = [(int(o), int(t), tuple(uv)) for o, t, uv in d["buffer"]]
        self.store = [(int(o), int(t), tuple(uv)) for o, t, uv in d["store"]]
        self.last_solve_s = _unnum(d["last_solve_s"])
        self.solved_n = int(d["solved_n"])
        self.result = {
            int(k): PoseEstimate(int(e["ref"]), np.asarray(e["T"]), np.asarray(e["cov"]))
            for k, e in d["result"].items()
        }
