"""The pure node: `handle(event) -> list[output]`. No clock, socket, thread, sleep or global RNG inside; the
current time comes in each event, randomness from the seeded Generator given at construction.

Strategies (docs/p2p.md): `p2p` (the statistically sound online peer-to-peer calibration), `faithful` (the
paper's Alg. 1–3 as written), `offline` (collect everything, then calibrate), `centralized` (forward every
measurement to a base station that solves). `make_node` builds one; `Node.restore(node.snapshot())` gives
back an equivalent node (JSON-able snapshot, for daemon restarts).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from camnet import wire
from camnet.errors import ConfigError, WireError
from camnet.geometry.camera import PinholeCamera
from camnet.node.config import NodeConfig
from camnet.node.events import MessageReceived, OwnMeasurement
from camnet.node.outputs import Broadcast

SNAPSHOT_FORMAT = "camnet.node_snapshot/1"


@dataclass
class PoseEstimate:
    """A camera's global pose as a node holds it: T_world_cam in the frame of camera `reference`,
    cov the 6x6 left perturbation [ρ, φ] of T_world_cam."""

    reference: int
    T_world_cam: np.ndarray
    cov: np.ndarray
    hops: int = 0


def camera_to_json(cam: PinholeCamera) -> dict:
    return cam.to_dict()


def camera_from_json(d: dict) -> PinholeCamera:
    return PinholeCamera(
        int(d["width"]),
        int(d["height"]),
        float(d["fx"]),
        float(d["fy"]),
        float(d["cx"]),
        float(d["cy"]),
        tuple(float(x) for x in d["dist"]),
    )


def rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


def rng_from_state(state: dict) -> np.random.Generator:
    bg = getattr(np.random, state["bit_generator"])()
    bg.state = state
    return np.random.Generator(bg)


def mat(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


class Node(abc.ABC):
    approach = "base"

    def __init__(self, node_id: int, camera: PinholeCamera, config: NodeConfig, rng: np.random.Generator):
        if not 0 <= node_id < wire.NO_NODE:
            raise ConfigError(f"node id must be in 0..{wire.NO_NODE - 1}, found {node_id}")
        self.id = int(node_id)
        self.cam = camera
        self.config = config
        self.rng = rng
        self.counters: dict[str, int] = {}
        self.intr: dict[int, PinholeCamera] = {}
        self._intr_announced = False
        self._intr_last_tx = -math.inf
        self._intr_req_tx: dict[int, float] = {}

    # -- bookkeeping ------------------------------------------------------------------------------
    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def encode_own(self, ev: OwnMeasurement) -> tuple[int, np.ndarray, bytes] | None:
        """An own wand measurement as (t_ms, uv (2, 2) px, encoded broadcast), or None — counted — when an LED
        is missing (one LED carries no wand-length constraint) or a pixel is outside the wire's range."""
        uv = np.asarray(ev.uv_px, dtype=float).reshape(2, 2)
        if not np.isfinite(uv).all():
            self.count("own_single_led")
            return None
        t_ms = round(ev.t_capture_s * 1000.0)
        try:
            payload = wire.encode(wire.Measurement(self.id, t_ms, tuple(uv.ravel()), ev.target))
        except WireError:
            self.count("own_out_of_range")
            return None
        return t_ms, uv, payload

    def decode(self, ev: MessageReceived):
        """The neighbour's bytes, or None (counted) when they do not decode or lie about their sender."""
        try:
            msg = wire.decode(ev.payload)
        except WireError:
            self.count("malformed")
            return None
        sender = getattr(msg, "sender", ev.src)
        if sender != ev.src:
            self.count("inconsistent_sender")
            return None
        self.count("received")
        return msg

    # -- intrinsics exchange (pairwise estimation needs the peer's camera model) --------------------
    def announce_intrinsics(self, t_s: float, request: int = wire.NO_NODE) -> list:
        self._intr_announced = True
        self._intr_last_tx = t_s
        msg = wire.IntrinsicsMsg.from_camera(self.id, self.cam, request)
        return [Broadcast(wire.encode(msg), "intrinsics")]

    def on_intrinsics(self, msg: wire.IntrinsicsMsg, t_s: float) -> list:
        self.intr[msg.sender] = msg.camera()
        if msg.request == self.id and t_s - self._intr_last_tx >= 1.0:
            return self.announce_intrinsics(t_s)
        return []

    def request_intrinsics(self, peer: int, t_s: float) -> list:
        if t_s - self._intr_req_tx.get(peer, -math.inf) < 2.0:
            return []
        self._intr_req_tx[peer] = t_s
        return self.announce_intrinsics(t_s, request=peer)

    # -- interface ------------------------------------------------------------------------------
    @abc.abstractmethod
    def handle(self, event) -> list:
        """One event in (with the time inside it), the outputs to carry out back."""

    @abc.abstractmethod
    def estimates(self) -> dict[int, PoseEstimate]:
        """Global poses this node holds (its own for the distributed approaches, all for a base station)."""

    @abc.abstractmethod
    def memory_bytes(self) -> int:
        """Bytes of stored measurements (the paper's Fig. 9 quantity)."""

    def _base_snapshot(self) -> dict:
        return {
            "format": SNAPSHOT_FORMAT,
            "approach": self.approach,
            "id": self.id,
            "camera": camera_to_json(self.cam),
            "config": self.config.to_dict(),
            "rng": rng_state(self.rng),
            "counters": dict(self.counters),
            "intr": {str(k): camera_to_json(c) for k, c in self.intr.items()},
            "intr_announced": self._intr_announced,
            "intr_last_tx": _num(self._intr_last_tx),
            "intr_req_tx": {str(k): v for k, v in self._intr_req_tx.items()},
        }

    def _base_restore(self, d: dict) -> None:
        self.counters = dict(d["counters"])
        self.intr = {int(k): camera_from_json(c) for k, c in d["intr"].items()}
        self._intr_announced = bool(d["intr_announced"])
        self._intr_last_tx = _unnum(d["intr_last_tx"])
        self._intr_req_tx = {int(k): float(v) for k, v in d["intr_req_tx"].items()}

    @abc.abstractmethod
    def snapshot(self) -> dict:
        """The node's whole state as JSON-able data (restored by `Node.restore`)."""

    @staticmethod
    def restore(d: dict) -> Node:
        if not isinstance(d, dict) or d.get("format") != SNAPSHOT_FORMAT:
            raise ConfigError(f"not a node snapshot (expected format {SNAPSHOT_FORMAT!r})")
        cfg = NodeConfig.from_dict(d["config"])
        node = make_node(int(d["id"]), camera_from_json(d["camera"]), cfg, rng_from_state(d["rng"]))
        node._base_restore(d)
        node._restore(d)
        return node

    @abc.abstractmethod
    def _restore(self, d: dict) -> None:
        """The strategy's part of `restore`."""


def _num(x: float):
    return None if not math.isfinite(x) else float(x)


def _unnum(x) -> float:
    return -math.inf if x is None else float(x)


def make_node(
    node_id: int, camera: PinholeCamera, config: NodeConfig, rng: np.random.Generator, **kw
) -> Node:
    if config.approach in ("p2p", "offline"):
        from camnet.node.p2p import P2PNode

        return P2PNode(node_id, camera, config, rng)
    if config.approach == "faithful":
        from camnet.node.faithful import FaithfulNode

        return FaithfulNode(node_id, camera, config, rng)
    if config.approach == "centralized":
        from camnet.node.centralized import CentralizedNode

        return CentralizedNode(node_id, camera, config, rng, **kw)
    if config.approach in ("cluster", "cluster-faithful"):
        from camnet.node.cluster_calib import ClusterFaithfulNode, ClusterNode

        cls = ClusterNode if config.approach == "cluster" else ClusterFaithfulNode
        return cls(node_id, camera, config, rng)
    raise ConfigError(f"unknown approach {config.approach!r}")
