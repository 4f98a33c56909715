"""Online peer-to-peer calibration (paper 000, Alg. 1-3, each step made statistically sound; docs/p2p.md).

Every camera broadcasts each sighting with both LEDs (`Measurement`, channel `m`) and hears its radio
neighbours'. The lower id of a pair owns the edge: it pairs its own sightings with the higher id's into the
edge's set, estimates the edge (two-view fits, then the neighbourhood adjustment on its multi-view frames) and
broadcasts it; the other end adopts the inverse, so no correspondence is counted twice. Every node keeps
multi-view frames from all its neighbours' sightings, owns the frames it holds most sightings of (the census),
and takes part in the factor solve. The parts and their flow are `online.OnlineNode`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from camnet import wire
from camnet.brain import Broadcast, Output
from camnet.node.base import ESTIMATE, MEASUREMENT, WandSighting, sighting_message
from camnet.node.online import NodeState, OnlineNode
from camnet.node.windows import SightingWindows, WindowsState

FUTURE_CAPTURE_MS = 60_000  # a neighbour's capture time moves the horizon at most this far past the own clock


@dataclass
class P2PState(NodeState):
    windows: WindowsState = field(default_factory=WindowsState)


class P2PNode(OnlineNode):
    approach: ClassVar[str] = "p2p"
    state_class: ClassVar[type] = P2PState
    uses_census: ClassVar[bool] = True
    watches_moves: ClassVar[bool] = True

    def __init__(self, node_id, camera, config, rng, state: P2PState | None = None) -> None:
        super().__init__(node_id, camera, config, rng, state)
        self.windows = SightingWindows(self.state.windows)

    def wants(self, peer: int, channel: str) -> bool:
        b = self.state.budget
        if not b.receivers_on:
            return False
        # under a radio budget the multi-view frames, which need every neighbour's sightings, are given up first:
        # only the higher ids' sightings, whose edges this node estimates
        return channel != MEASUREMENT or not b.limited or peer > self.id

    # -- collection -----------------------------------------------------------------------------------
    def _on_sighting(self, ev: WandSighting) -> list[Output]:
        got = sighting_message(self.id, ev, self.counters)
        if got is None:
            return []
        msg, payload = got
        uv = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
        self.note_capture(msg.t_ms)
        matches = self.windows.own(msg.t_ms, uv)
        self.frames.add(msg.t_ms, 0, self.id, uv)  # p2p: one wand (target 0)
        for k, uv_k in matches:
            self._collect(k, msg.t_ms, uv, uv_k, estimate=True)
        return [Broadcast(payload, "measurement", MEASUREMENT)]

    def _on_collection(self, msg, t_s: float) -> list[Output] | None:
        if not isinstance(msg, wire.Measurement):
            return None
        k = msg.sender
        # a neighbour's capture time moves the horizon too (a node that does not see the wand must still expire
        # what it holds), but never far past this node's clock (a garbled time stamp)
        self.note_capture(min(msg.t_ms, int(1000.0 * t_s) + FUTURE_CAPTURE_MS))
        out = self.cameras.request(k, t_s)
        if not math.isfinite(sum(msg.uv_px)):  # an LED not seen (NaN): the sum of four floats says so at once
            return out
        uv_k = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
        if msg.t_ms >= self.horizon_ms():
            self.frames.add(msg.t_ms, 0, k, uv_k)
        if k > self.id:  # the lower id estimates the edge
            uv_i = self.windows.neighbour(k, msg.t_ms, uv_k)
            if uv_i is not None:
                self._collect(k, msg.t_ms, uv_i, uv_k, estimate=True)
        return out

    def _expire(self, t_s: float) -> None:
        self.windows.expire(self.horizon_ms())

    def _neighbour_up(self, peer: int) -> None:
        """A new neighbour has heard none of this node's messages (it joined, or came back after a partition longer
        than the grace): the pose, and the edge with it, go out at the next flush the rate limit allows, not at the
        next heartbeat (broadcast.heartbeat_s)."""
        self.windows.add_neighbour(peer)
        self.publisher.owe(peer)

    def _forget_own_collection(self) -> None:
        self.windows.forget_own()

    def _neighbour_down(self, k: int) -> None:
        self.windows.drop_neighbour(k)
        super()._neighbour_down(k)

    # -- ownership ------------------------------------------------------------------------------------
    def _owns_adjusted(self, k: int) -> bool:
        return k > self.id

    def _peer_estimate_allowed(self, k: int) -> bool:
        return k < self.id

    def _estimates_edge(self, k: int) -> bool:
        return k > self.id

    def _send_edges(self, msgs: list[wire.PairEstimateMsg]) -> list[Output]:
        return [Broadcast(wire.encode(m), "pair_estimate", ESTIMATE) for m in msgs]

    def _collection_measurements(self) -> int:
        return self.windows.n_measurements()
