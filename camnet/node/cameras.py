"""The neighbours' camera models: a pairwise or multi-view estimate needs both cameras' intrinsics.

Each node broadcasts its `IntrinsicsMsg` once, at its first event; a node that hears sightings from a camera
whose intrinsics it lacks asks for them (at most every `REQUEST_INTERVAL_S` per camera), which also repairs a
lost announcement. The one writer of the intrinsics table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from camnet import wire
from camnet.brain import Output
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import broadcast

REQUEST_INTERVAL_S = 2.0  # per camera asked
ANSWER_INTERVAL_S = 1.0  # one answer to requests per this interval


@dataclass
class PeerCamerasState:
    cameras: dict[int, PinholeCamera] = field(default_factory=dict)
    announced: bool = False
    last_tx_s: float = -math.inf
    requested_s: dict[int, float] = field(default_factory=dict)


class PeerCameras:
    def __init__(self, node_id: int, own: PinholeCamera, state: PeerCamerasState | None = None) -> None:
        self.node_id = node_id
        self.own = own
        self.state = state or PeerCamerasState()

    def get(self, k: int) -> PinholeCamera | None:
        return self.own if k == self.node_id else self.state.cameras.get(k)

    def __contains__(self, k: int) -> bool:
        return k in self.state.cameras

    def first_event(self, t_s: float) -> list[Output]:
        return [] if self.state.announced else self.announce(t_s)

    def announce(self, t_s: float, request: int = wire.NO_NODE) -> list[Output]:
        self.state.announced = True
        self.state.last_tx_s = t_s
        return [broadcast(wire.IntrinsicsMsg.from_camera(self.node_id, self.own, request), "intrinsics")]

    def on_message(self, msg: wire.IntrinsicsMsg, t_s: float) -> list[Output]:
        self.state.cameras[msg.sender] = msg.camera()
        if msg.request == self.node_id and t_s - self.state.last_tx_s >= ANSWER_INTERVAL_S:
            return self.announce(t_s)
        return []

    def request(self, peer: int, t_s: float) -> list[Output]:
        """Ask for a camera's intrinsics unless already known or asked for recently."""
        if peer in self.state.cameras or t_s - self.state.requested_s.get(peer, -math.inf) < REQUEST_INTERVAL_S:
            return []
        self.state.requested_s[peer] = t_s
        return self.announce(t_s, request=peer)
