"""What every calibration brain is: its sensor event, its estimates, its counters and snapshot format.

The calibration brain (`name = "calib"`) publishes on three channels: `m` its wand sightings, `e` its
estimates (edges, poses, factors) and `c` cluster control. Its sensor event is `WandSighting`. Besides the
generic `Brain` contract it gives `estimates()`, the global poses it holds (its own, or every camera's for a base
station), which the simulator scores and the status reports.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from camnet import wire
from camnet.brain import Brain, BrainStatus, Broadcast, MessageReceived
from camnet.errors import ConfigError, WireError

SNAPSHOT_FORMAT = "camnet.calibration_node/1"
MEASUREMENT, ESTIMATE, CONTROL = "m", "e", "c"


@dataclass(frozen=True)
class WandSighting:
    """The node's own camera saw the wand: uv_px (2, 2) = [LED1 (u, v), LED2 (u, v)] in distorted pixels, NaN
    where an LED was not seen; t_capture_s on the clock shared by the cameras (it identifies the frame across
    cameras); `target` which wand."""

    t_s: float
    t_capture_s: float
    uv_px: np.ndarray
    target: int = 0


@dataclass
class PoseEstimate:
    """A camera's global pose as a node holds it: T_world_cam in the frame of camera `reference`, cov the 6x6
    left perturbation [ρ, φ] of T_world_cam, `hops` its distance from the reference in pose-graph edges."""

    reference: int
    T_world_cam: np.ndarray
    cov: np.ndarray
    hops: int = 0


@dataclass
class EdgeStatus:
    owner: bool  # this node estimates the edge (from its own frames)
    correspondences: int | None  # frames in its pair set
    calibrated: bool
    frames: int | None  # frames behind the edge estimate


@dataclass
class CalibrationStatus(BrainStatus):
    approach: str = ""
    role: str = ""  # reference, peer; cluster head, member, candidate, idle
    pose: PoseEstimate | None = None  # the published pose
    pose_source: str = ""  # pose graph, factors, resection (empty: no pose)
    solver: str = ""  # factors; pose graph; pose graph (radio budget)
    edges: dict[int, EdgeStatus] = field(default_factory=dict)
    wand_length_m: float = 0.0
    clusters_headed: int = 0  # cluster approaches: the clusters (one per wand) this node heads now
    cluster_heads: dict[int, int] = field(default_factory=dict)  # cluster approaches: wand -> its cluster's head
    # the own camera's reprojection residual in the last neighbourhood adjustment: rms_px, sightings, outliers,
    # neighbours, t_s, taken (its edges were used) (None: none since the node started)
    residual: dict | None = None
    # p2p: the watch for a moved camera (camnet/node/moved.py): moves, t_s, t_capture_s, recalibrated_t_s, watched,
    # disagreeing (None: the approach does not watch)
    moved: dict | None = None


class Counters(dict):
    """Event and error counts by name: each part counts its own names into the node's one table."""

    def __call__(self, key: str, n: int = 1) -> None:
        self[key] = self.get(key, 0) + n

    def to_json(self) -> dict:
        return dict(self)

    @classmethod
    def from_json(cls, d: dict) -> Counters:
        return cls({str(k): int(v) for k, v in d.items()})


class CalibrationBrain(Brain):
    name: ClassVar[str] = "calib"
    channels: ClassVar[tuple[str, ...]] = (MEASUREMENT, ESTIMATE, CONTROL)
    senses: ClassVar[tuple[type, ...]] = (WandSighting,)
    approach: ClassVar[str]

    def __init__(self, node_id: int) -> None:
        if not 0 <= node_id < wire.NO_NODE:
            raise ConfigError(f"node id must be in 0..{wire.NO_NODE - 1}, found {node_id}")
        self.node_id = int(node_id)
        self.counters = Counters()

    @property
    def id(self) -> int:
        return self.node_id

    @abc.abstractmethod
    def estimates(self) -> dict[int, PoseEstimate]:
        """Global poses this node holds (its own for the distributed approaches, all for a base station)."""

    def decode(self, ev: MessageReceived):
        """The neighbour's message, or None (counted) when its bytes do not decode or lie about their sender."""
        try:
            msg = wire.decode(ev.payload)
        except WireError:
            self.counters("malformed")
            return None
        sender = getattr(msg, "sender", getattr(msg, "src_id", ev.src))
        if sender != ev.src:
            self.counters("inconsistent_sender")
            return None
        self.counters("received")
        return msg


def broadcast(msg, kind: str, channel: str = ESTIMATE) -> Broadcast:
    return Broadcast(wire.encode(msg), kind, channel)


def sighting_message(node_id: int, ev: WandSighting, counters: Counters) -> tuple[wire.Measurement, bytes] | None:
    """The own sighting as the wire's measurement tuple and its bytes, or None (counted) when an LED is missing
    (one LED carries no wand-length constraint) or a pixel is outside the wire's range."""
    uv = np.asarray(ev.uv_px, dtype=float).reshape(2, 2)
    if not np.isfinite(uv).all():
        counters("own_single_led")
        return None
    msg = wire.Measurement(node_id, round(ev.t_capture_s * 1000.0), tuple(float(x) for x in uv.ravel()), ev.target)
    try:
        return msg, wire.encode(msg)
    except WireError:
        counters("own_out_of_range")
        return None
