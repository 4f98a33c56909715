"""`offline`: the paper's distributed offline baseline. Every node keeps all its own sightings and those of its
higher-id neighbours until the end of the data, then estimates each edge it owns once from all their shared frames
(the product's two-view fit, `pairs.EdgeEstimator` unbounded) and runs the product's pose graph
(`pose.GlobalPose`, without multi-view frames). Its memory grows with the data; the online approaches' is bounded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from camnet import wire
from camnet.brain import Broadcast, EndOfData, MessageReceived, NeighbourDown, NeighbourUp, Output, Tick
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import (
    ESTIMATE,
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
from camnet.node.correspondences import MEAS_BYTES
from camnet.node.edges import EdgesState, EdgeTable
from camnet.node.pairs import EdgeEstimator, PairsState
from camnet.node.pose import GlobalPose, PoseState
from camnet.node.publish import Publisher, PublishState
from camnet.node.windows import SightingWindows, WindowsState
from camnet.sim.baselines import BaselineConfig
from camnet.state import from_json, to_json


@dataclass
class OfflineState:
    counters: Counters = field(default_factory=Counters)
    cameras: PeerCamerasState = field(default_factory=PeerCamerasState)
    windows: WindowsState = field(default_factory=WindowsState)
    pairs: PairsState = field(default_factory=PairsState)
    edges: EdgesState = field(default_factory=EdgesState)
    pose: PoseState | None = None
    publish: PublishState = field(default_factory=PublishState)
    ended: bool = False


class OfflineNode(CalibrationBrain):
    approach: ClassVar[str] = "offline"

    def __init__(self, node_id: int, camera: PinholeCamera, config: NodeConfig, baseline: BaselineConfig,
                 rng: np.random.Generator, state: OfflineState | None = None) -> None:
        super().__init__(node_id)
        self.cam, self.config, self.baseline, self.rng = camera, config, baseline, rng
        self.state = st = state or OfflineState()
        if st.pose is None:
            st.pose = PoseState(node_id)
        self.counters = c = st.counters
        self.cameras = PeerCameras(node_id, camera, st.cameras)
        self.windows = SightingWindows(st.windows, keep=True)
        self.pairs = EdgeEstimator(camera, config, rng, c, st.pairs, unbounded=True)
        self.edges = EdgeTable(node_id, c, lambda k: self.pose.mark_dirty(), st.edges)
        self.pose = GlobalPose(node_id, c, self.edges, self.cameras, None, lambda: None,
                               config.broadcast.heartbeat_s, st.pose)
        self.publisher = Publisher(node_id, config.broadcast, self.edges, self.pose, st.publish)

    def handle(self, event) -> list[Output]:
        out = self.cameras.first_event(event.t_s)
        if isinstance(event, WandSighting):
            got = sighting_message(self.id, event, self.counters)
            if got is not None:
                msg, payload = got
                uv = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
                for k, uv_k in self.windows.own(msg.t_ms, uv):
                    self._collect(k, msg.t_ms, uv, uv_k)
                out.append(Broadcast(payload, "measurement", MEASUREMENT))
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if msg is not None:
                out += self._on_message(msg, event.t_s)
        elif isinstance(event, Tick):
            if self.pose.state.dirty:
                if self.state.ended:
                    self._recompute(event.t_s)
                else:
                    self.pose.state.dirty = False  # nothing is estimated before the end of the data
            self.publisher.heartbeat(event.t_s)
        elif isinstance(event, NeighbourUp):
            self.windows.add_neighbour(event.peer)
        elif isinstance(event, NeighbourDown):
            self.windows.drop_neighbour(event.peer)
            self.pose.drop_neighbour(event.peer)
            self.edges.drop(event.peer)
        elif isinstance(event, EndOfData):
            self.state.ended = True
            for k, est in self.pairs.estimate_all(self.cameras.get).items():
                if self.edges.set_two_view(k, est.T_i_k, est.cov, est.n_frames):
                    self.publisher.consider_edge(k)
            self._recompute(event.t_s)
        edges, pose = self.publisher.flush(event.t_s)
        out += [Broadcast(wire.encode(m), "pair_estimate", ESTIMATE) for m in edges]
        if pose is not None:
            out.append(broadcast(pose, "global_pose"))
        return out

    def _collect(self, k: int, t_ms: int, uv_i, uv_k) -> None:
        cam_k = self.cameras.get(k)
        if cam_k is None:
            self.counters("correspondence_without_intrinsics")
            return
        self.pairs.add(k, t_ms, uv_i, uv_k, cam_k, self.edges.T_now)

    def _on_message(self, msg, t_s: float) -> list[Output]:
        if isinstance(msg, wire.Measurement):
            k = msg.sender
            if k < self.id:
                return []  # the lower id owns the edge and keeps the frames
            out = self.cameras.request(k, t_s)
            uv_k = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
            if np.isfinite(uv_k).all():
                uv_i = self.windows.neighbour(k, msg.t_ms, uv_k)
                if uv_i is not None:
                    self._collect(k, msg.t_ms, uv_i, uv_k)
            return out
        if isinstance(msg, wire.IntrinsicsMsg):
            return self.cameras.on_message(msg, t_s)
        if isinstance(msg, wire.PairEstimateMsg):
            if msg.peer == self.id:
                if msg.sender > self.id:
                    self.counters("pair_from_non_owner")
                else:
                    self.edges.set_peer(msg.sender, msg.seq, msg.n_frames, msg.T_sender_peer, msg.cov)
        elif isinstance(msg, wire.GlobalPoseMsg):
            self.pose.on_neighbour_pose(msg, t_s)
        else:
            self.counters("ignored_type")
        return []

    def _recompute(self, t_s: float) -> None:
        self.pose.recompute(t_s)
        self.publisher.consider_pose()

    def estimates(self) -> dict[int, PoseEstimate]:
        e = self.pose.estimate()
        return {} if e is None else {self.id: e}

    def status(self) -> CalibrationStatus:
        est = self.pose.estimate()
        return CalibrationStatus(self.name, self.id, dict(self.counters), self.memory_bytes(), self.approach,
                                 "reference" if self.pose.is_reference else "peer", est,
                                 "" if est is None else "pose graph", "pose graph", {}, self.config.wand_length_m)

    def memory_bytes(self) -> int:
        return self.windows.n_measurements() * MEAS_BYTES  # every sighting (the pair sets hold the same frames)

    def snapshot(self) -> dict:
        return {"approach": self.approach, "id": self.id, "camera": to_json(self.cam),
                "config": self.config.to_dict(), "baseline": to_json(self.baseline),
                "rng": self.rng.bit_generator.state, "state": to_json(self.state)}

    @classmethod
    def restore(cls, d: dict) -> OfflineNode:
        from camnet.node.online import rng_from_state

        return cls(int(d["id"]), from_json(PinholeCamera, d["camera"]), NodeConfig.from_dict(d["config"]),
                   BaselineConfig(**d["baseline"]), rng_from_state(d["rng"]), from_json(OfflineState, d["state"]))
