"""`cluster-faithful`: the paper's cluster-based approach (Alg. 4-5) with its own local calibration and WRLS fusion.

The clustering and the radio behaviour are the product's (`camnet.node.cluster.ClusterCollection`); what the head
collects is kept raw per member for the session, and when the head leaves the role it runs the paper's local
calibration (8-point, Eqs. 7-8, in batches of `baseline.faithful_batch`) and WRLS fusion (`faithful.FaithfulNode`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from camnet.brain import Output
from camnet.node.base import WandSighting
from camnet.node.cluster import ClusterCollection
from camnet.node.correspondences import MEAS_BYTES
from camnet.sim.baselines.faithful import FaithfulNode, FaithfulState


@dataclass
class ClusterFaithfulState(FaithfulState):
    stored: dict[int, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)  # this session's pairs


class ClusterFaithfulNode(FaithfulNode):
    approach: ClassVar[str] = "cluster-faithful"
    state_class: ClassVar[type] = ClusterFaithfulState
    EPHEMERAL: ClassVar[tuple[str, ...]] = ("collection",)

    def __init__(self, node_id, camera, config, baseline, rng, state=None) -> None:
        super().__init__(node_id, camera, config, baseline, rng, state)
        self.collection = ClusterCollection(node_id, camera, self.counters, self.cameras, rng, self)

    @property
    def tick_s(self) -> float:
        return 0.05  # the protocol's timers are 0.1-0.7 s

    def wants(self, peer: int, channel: str) -> bool:
        return self.collection.wants(peer, channel)

    def handle(self, event) -> list[Output]:
        out = self.collection.on_event(event)
        self.collection.expire(int((event.t_s - self.config.match_window_s) * 1000.0))
        return out + super().handle(event)

    def _on_sighting(self, ev: WandSighting) -> list[Output]:
        return self.collection.on_sighting(ev)

    def _on_message(self, msg, t_s: float) -> list[Output]:
        res = self.collection.on_message(msg, t_s)
        return super()._on_message(msg, t_s) if res is None else res

    # -- Collector ------------------------------------------------------------------------------------
    def captured(self, t_ms: int) -> None:
        """(no capture clock: the windows expire by the event clock)"""

    def head_sighting(self, t_ms: int, target: int, uv: np.ndarray) -> None:
        """(no multi-view frames)"""

    def member_sighting(self, k: int, t_ms: int, target: int, uv_head: np.ndarray, uv_k: np.ndarray) -> None:
        self.state.stored.setdefault(k, []).append((np.asarray(uv_head, float), np.asarray(uv_k, float)))

    def session_done(self, peers: list[int], t_s: float) -> None:
        b = self.baseline.faithful_batch
        st = self.state
        for k in peers:
            lst = st.unused.setdefault(k, [])
            for pair in st.stored.pop(k, []):
                lst.append(pair)
                if len(lst) >= b:
                    self._calibrate_one(k)
            del lst[: max(0, len(lst) - 4 * b)]  # as faithful: a failing pair keeps its newest batches

    def _calibrate_one(self, k: int) -> None:
        """The paper's local calibration on this member's batch only."""
        try:
            self._local_calibration(only=k)
        except np.linalg.LinAlgError:
            # the paper's Eq. 8 normal matrix can be singular on a degenerate batch: a failed estimate, the batch
            # is dropped
            self.counters("pair_failures")
            self.state.unused[k].clear()

    def _role(self) -> str:
        return self.collection.role()

    def status(self):
        st = super().status()
        st.clusters_headed = self.collection.heads()
        st.cluster_heads = self.collection.cluster_heads()
        return st

    def memory_bytes(self) -> int:
        n = 2 * sum(len(v) for v in self.state.stored.values()) + self.collection.n_measurements()
        return super().memory_bytes() + n * MEAS_BYTES
