"""The tracker brain: a camera's part in tracking every target together with its neighbours (papers/002, the
Extended Kalman-consensus tracker of its Sec. II-A; docs/tracking.md, "The tracker brain").

Per image (a *cycle*, numbered by the capture time over the image period):

1. the tracks' priors are predicted to the capture time;
2. the camera's detections are associated with the tracks (pixel-space Mahalanobis gate, one detection per track,
   the assignment of least total distance, each track's less a bonus that grows with the probability that it is
   in the camera's frame: the detections go to the tracks the camera expects to see); a detection no track
   takes, far from every track that took none and from the detections the others took (`birth_chi2`), starts a
   new track where its ray meets the floor;
3. the node's share of each track's information (the consensus filter of filters.py) goes to its neighbours,
   and K rounds of averaging follow, each round when every neighbour's share of the round is in or after
   `round_timeout_s`;
4. after the last round each track's posterior is the node's; two young tracks that are indistinguishable are
   one target born twice and merge (the lower id stays); a track nobody has measured for long enough to exceed
   `drop_sd_m` ends.

A node that does not see a target still takes part (a naive node): its share is its prior's. A track first heard
from a neighbour joins with a zero share. With a `ControlSetup` the node also takes its camera's turns at choosing
the next settings (turns.py) from its tracks' priors at the next image, each weighted as the body last said
(`TrackWeights`), and commands its head at the image's deadline. Events in, broadcasts and head commands out; the
brain reads no clock but the one its body may give it (``clock``), and that only to end a turn by the deadline.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import ClassVar

import numpy as np
from scipy.optimize import linear_sum_assignment

from camnet import wire
from camnet.brain import (
    Brain,
    BrainStatus,
    Broadcast,
    EndOfData,
    MessageReceived,
    NeighbourDown,
    NeighbourUp,
    Output,
    Tick,
)
from camnet.errors import ConfigError, WireError
from camnet.tracking.control import Ordering
from camnet.tracking.filters import (
    ConsensusShare,
    Gaussian,
    InfoPair,
    consensus_estimate,
    consensus_round,
    consensus_start,
    link_weight,
    pixel_information,
)
from camnet.tracking.messages import ShareEntry, TrackShareMsg, TurnMsg
from camnet.tracking.motion import POS, ConstantVelocity
from camnet.tracking.turns import TURNS, ControlSetup, Turns
from camnet.tracking.value import Target, in_view_probability
from camnet.tracking.views import PtzSetting, TargetCamera

SNAPSHOT_FORMAT = "camnet.tracker/2"
SHARES = "s"


@dataclass(frozen=True)
class TargetDetections:
    """The node's camera took an image: the targets it detected, ``uv_px`` (n, 2) in distorted pixels, at the
    head's setting when the image was taken (what the head reached, not what was commanded); ``t_capture_s`` on
    the clock the cameras share. ``labels`` (n,): each detection's identity where the target shows one (a marker's
    colour index), -1 where not; None: no detection has one. An image with no detection is still an event: the
    node takes part in the round."""

    t_s: float
    t_capture_s: float
    setting: PtzSetting
    uv_px: np.ndarray
    labels: np.ndarray | None = None


@dataclass(frozen=True)
class TrackWeights:
    """The imaging weight of each track (the paper's w^j) from the operator or the body; a track not listed
    weighs ``default``."""

    t_s: float
    weights: dict[int, float]
    default: float = 1.0


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's parameters (docs/tracking.md, "The tracker brain")."""

    image_period_s: float = 1.0
    rounds: int = 10
    epsilon: float = 0.3
    accel_psd_m2_s3: float = 2.0  # a walking person: turns change the velocity by ~1.4 m/s within a second
    gate_chi2: float = 13.8  # χ²(2) at 99.9 %: a detection farther from a track's predicted pixel is not it
    birth_chi2: float = 30.0  # a detection no track takes starts a new one only this far from every free track
    # and from the other detections (in twice the detector's noise): `_ambiguous`
    birth_sd_m: float = 1.0  # a new track's position σ around where its first ray meets the floor
    birth_speed_sd_m_s: float = 1.5
    merge_chi2: float = 9.2  # χ²(2) at 99 %: two young tracks this close (in their joint covariance) ...
    merge_distance_m: float = 0.5  # ... and this close on the floor are one
    merge_age_cycles: int = 3  # tracks this young may be two births of one target; older ones never merge
    drop_sd_m: float = 3.0  # a track whose position σ exceeds this has ended
    round_timeout_s: float = 0.05

    def __post_init__(self) -> None:
        checks = [("image_period_s", self.image_period_s > 0), ("rounds", self.rounds >= 1),
                  ("epsilon", 0 < self.epsilon < 1),
                  ("accel_psd_m2_s3", self.accel_psd_m2_s3 >= 0), ("gate_chi2", self.gate_chi2 > 0),
                  ("birth_chi2", self.birth_chi2 >= self.gate_chi2),
                  ("birth_sd_m", self.birth_sd_m > 0), ("birth_speed_sd_m_s", self.birth_speed_sd_m_s > 0),
                  ("merge_chi2", self.merge_chi2 >= 0), ("merge_age_cycles", self.merge_age_cycles >= 0),
                  ("merge_distance_m", self.merge_distance_m >= 0),
                  ("drop_sd_m", self.drop_sd_m > 0),
                  ("round_timeout_s", self.round_timeout_s > 0)]
        bad = [k for k, ok in checks if not ok]
        if bad:
            found = ", ".join(f"{k} = {getattr(self, k)}" for k in bad)
            raise ConfigError(f"tracker parameter out of range: {found}", where=f"tracker.{bad[0]}")


@dataclass
class Track:
    """A target as this node holds it: its estimate at ``t_s`` (capture time); ``first_cycle`` the image at
    which this node first held it; ``label`` its target's identity (-1: none seen)."""

    track_id: int
    est: Gaussian
    t_s: float
    first_cycle: int
    label: int = -1

    def sd_m(self) -> float:
        """The position's largest standard deviation."""
        return float(np.sqrt(np.linalg.eigvalsh(self.est.P[POS, POS]).max()))

    def to_json(self) -> dict:
        return {"track_id": self.track_id, "x": self.est.x.tolist(), "P": self.est.P.tolist(), "t_s": self.t_s,
                "first_cycle": self.first_cycle, "label": self.label}

    @classmethod
    def from_json(cls, d: dict) -> Track:
        return cls(int(d["track_id"]), Gaussian(np.asarray(d["x"], float), np.asarray(d["P"], float)),
                   float(d["t_s"]), int(d["first_cycle"]), int(d["label"]))


@dataclass
class TrackStatus:
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    sd_m: float


@dataclass
class TrackerStatus(BrainStatus):
    cycle: int = -1
    peers: list[int] = field(default_factory=list)
    tracks: dict[int, TrackStatus] = field(default_factory=dict)
    setting: list[float] | None = None  # this camera's pan, tilt (rad) and zoom for the next image (with control)
    token: dict | None = None  # the newest turn token heard: sender, seq, cycle, turn, next, value, settled


@dataclass
class _Cycle:
    """The consensus on one image in progress."""

    k: int
    t_capture_s: float
    n_nodes: int
    round: int = 0
    shares: dict[int, ConsensusShare] = field(default_factory=dict)
    labels: dict[int, int] = field(default_factory=dict)  # track id → its target's identity, where known
    deadline_s: float = 0.0
    heard: dict[int, dict[int, dict[int, ConsensusShare]]] = field(default_factory=dict)  # round → src → tid
    degrees: dict[int, int] = field(default_factory=dict)  # src → its neighbours, as its shares say


class TrackerNode(Brain):
    name: ClassVar[str] = "track"
    channels: ClassVar[tuple[str, ...]] = (SHARES, TURNS)
    senses: ClassVar[tuple[type, ...]] = (TargetDetections,)

    def __init__(self, node_id: int, camera: TargetCamera, network_size: int,
                 config: TrackerConfig | None = None, control: ControlSetup | None = None,
                 order: Ordering | None = None, clock: Callable[[], float] | None = None) -> None:
        """``network_size``: the number of tracking nodes (the body knows it: the daemons present, the simulated
        network); every node must use the same, it weighs each node's prior in the consensus. ``control``: the
        cameras that take turns at choosing their settings, this one among them (None: the head is not steered);
        ``order`` draws the next camera (default the biased ordering); ``clock``: the body's clock on its events'
        time scale, read only to end a turn's search by the image's deadline (None: a turn takes no time)."""
        if not 0 <= node_id < wire.NO_NODE:
            raise ConfigError(f"node id must be in 0..{wire.NO_NODE - 1}, found {node_id}")
        if network_size < 1:
            raise ConfigError(f"the tracking network has at least this node, found network_size = {network_size}")
        self.network_size = int(network_size)
        self.node_id = int(node_id)
        self.camera = camera
        self.cfg = config or TrackerConfig()
        self.motion = ConstantVelocity(self.cfg.accel_psd_m2_s3)
        self.tracks: dict[int, Track] = {}
        self.peers: set[int] = set()
        self.counters: dict[str, int] = {}
        self.next_serial = 0
        self.cycle: _Cycle | None = None
        self.last_cycle = -1
        self.early: dict[int, list[TrackShareMsg]] = {}  # cycle → shares heard before this node's own image
        self.weights = TrackWeights(0.0, {})
        self.control = control
        self.turns = None
        if control is not None:
            kw = {} if order is None else {"order": order}
            self.turns = Turns(self.node_id, control, np.random.default_rng([self.node_id, 2]),
                               counters=self.counters, clock=clock, **kw)

    # --- the contract ---------------------------------------------------------------------------
    @property
    def tick_s(self) -> float:
        return self.cfg.round_timeout_s

    def status(self) -> TrackerStatus:
        st = TrackerStatus(self.name, self.node_id, dict(self.counters), self.memory_bytes(), self.last_cycle,
                           sorted(self.peers),
                           {t.track_id: TrackStatus(*map(float, t.est.x), t.sd_m()) for t in self.tracks.values()})
        if self.turns is not None:
            s = self.turns.settings[self.node_id]
            st.setting = [s.pan_rad, s.tilt_rad, s.zoom]
            st.token = self.turns.to_json()["token"]
        return st

    def memory_bytes(self) -> int:
        return 8 * 20 * len(self.tracks)

    def snapshot(self) -> dict:
        return {"format": SNAPSHOT_FORMAT, "node_id": self.node_id, "network_size": self.network_size,
                "config": asdict(self.cfg),
                "tracks": [t.to_json() for t in self.tracks.values()], "next_serial": self.next_serial,
                "last_cycle": self.last_cycle, "counters": dict(self.counters),
                "weights": {"weights": {str(k): v for k, v in self.weights.weights.items()},
                            "default": self.weights.default},
                "turns": None if self.turns is None else self.turns.to_json()}

    @classmethod
    def restore(cls, snap: dict, camera: TargetCamera, control: ControlSetup | None = None,
                order: Ordering | None = None, clock: Callable[[], float] | None = None) -> TrackerNode:
        """A node from its snapshot; ``control``, ``order`` and ``clock`` as given to the constructor (they are the
        body's configuration, not the node's state)."""
        if snap.get("format") != SNAPSHOT_FORMAT:
            raise ConfigError(f"not a tracker snapshot: format {snap.get('format')!r}, expected {SNAPSHOT_FORMAT}")
        node = cls(int(snap["node_id"]), camera, int(snap["network_size"]), TrackerConfig(**snap["config"]),
                   control, order, clock)
        node.tracks = {t.track_id: t for t in map(Track.from_json, snap["tracks"])}
        node.next_serial = int(snap["next_serial"])
        node.last_cycle = int(snap["last_cycle"])
        node.counters.update({str(k): int(v) for k, v in snap["counters"].items()})
        w = snap["weights"]
        node.weights = TrackWeights(0.0, {int(k): float(v) for k, v in w["weights"].items()}, float(w["default"]))
        if node.turns is not None and snap.get("turns") is not None:
            node.turns.restore(snap["turns"])
        return node

    def handle(self, event) -> list[Output]:
        if isinstance(event, TargetDetections):
            return self._on_image(event)
        if isinstance(event, MessageReceived):
            return self._on_message(event)
        if isinstance(event, Tick):
            out = []
            if self.cycle is not None and event.t_s >= self.cycle.deadline_s:
                self._count("round_timeouts")
                out += self._advance(event.t_s)
            if self.turns is not None:
                out += self.turns.tick(event.t_s, self.peers)
            return out
        if isinstance(event, TrackWeights):
            self.weights = event
            return []
        if isinstance(event, NeighbourUp):
            self.peers.add(event.peer)
        elif isinstance(event, NeighbourDown):
            self.peers.discard(event.peer)
        elif isinstance(event, EndOfData) and self.cycle is not None:
            while self.cycle is not None:
                self._advance(event.t_s, broadcast=False)
        return []

    # --- one image -----------------------------------------------------------------------------
    def _count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def _cycle_of(self, t_capture_s: float) -> int:
        return round(t_capture_s / self.cfg.image_period_s)

    def _on_image(self, ev: TargetDetections) -> list[Output]:
        k = self._cycle_of(ev.t_capture_s)
        if k <= self.last_cycle or (self.cycle is not None and k <= self.cycle.k):
            self._count("stale_images")
            return []
        while self.cycle is not None:  # the previous image's rounds end here, with what was heard
            self._count("rounds_cut")
            self._advance(ev.t_s, broadcast=False)
        priors = {tid: self._predicted(t, ev.t_capture_s) for tid, t in self.tracks.items()}
        labels = {tid: t.label for tid, t in self.tracks.items() if t.label >= 0}
        own = self._own_information(ev, priors, labels)
        n = self.network_size
        cyc = _Cycle(k, ev.t_capture_s, n, deadline_s=ev.t_s + self.cfg.round_timeout_s, labels=labels)
        cyc.shares = {tid: consensus_start(priors[tid], own.get(tid, InfoPair.zero()), n) for tid in priors}
        self.cycle = cyc
        for msg in self.early.pop(k, []):
            self._store(msg)
        self.early = {c: m for c, m in self.early.items() if c > k}
        out = [self._broadcast()]
        return out + self._maybe_advance(ev.t_s)

    def _predicted(self, t: Track, t_s: float) -> Gaussian:
        return Gaussian(*self.motion.predict(t.est.x, t.est.P, max(t_s - t.t_s, 0.0)))

    def _own_information(self, ev: TargetDetections, priors: dict[int, Gaussian], labels: dict[int, int]
                         ) -> dict[int, InfoPair]:
        """Associate the detections with the tracks (a detection and a track whose targets show different
        identities never); new tracks for the rest. The information pair per track; ``labels`` (track id →
        identity) gains the identities the detections show."""
        uv = np.asarray(ev.uv_px, float).reshape(-1, 2)
        det_labels = (np.full(len(uv), -1) if ev.labels is None else np.asarray(ev.labels, int).reshape(-1))
        keep = np.isfinite(uv).all(axis=1)
        uv, det_labels = uv[keep], det_labels[keep]
        tids = list(priors)
        taken: dict[int, int] = {}
        m2 = np.full((len(tids), len(uv)), np.inf)
        noise2 = np.zeros(len(tids))
        if len(uv) and tids:
            x = np.array([priors[t].x for t in tids])
            P = np.array([priors[t].P for t in tids])
            proj = self.camera.project(ev.setting, x)
            noise2 = self.camera.noise_px(proj) ** 2
            S = np.einsum("nki,nij,nlj->nkl", proj.H, P, proj.H) + noise2[:, None, None] * np.eye(2)
            d = uv[None, :, :] - proj.uv_px[:, None, :]  # (tracks, detections, 2)
            m2 = np.einsum("tdi,tij,tdj->td", d, np.linalg.inv(S), d)
            m2[~proj.in_front] = np.inf
            track_labels = np.array([labels.get(t, -1) for t in tids])
            other = (track_labels[:, None] >= 0) & (det_labels[None, :] >= 0) & (track_labels[:, None]
                                                                                   != det_labels[None, :])
            m2[other] = np.inf  # another target's detection, however close
            # a track this camera expects in its frame is the likelier to have a detection: when fewer detections
            # than tracks are in the gates, the pairings go to the tracks most likely in view
            p_det = -np.expm1(-0.5 * self.cfg.gate_chi2)
            bonus = -2.0 * np.log1p(-p_det * in_view_probability(proj, P))
            cost = np.where(m2 <= self.cfg.gate_chi2, m2 - bonus[:, None], 1e12)
            rows, cols = linear_sum_assignment(cost)
            taken = {tids[r]: c for r, c in zip(rows, cols, strict=True) if cost[r, c] < 1e12}
        own = {tid: pixel_information(self.camera, ev.setting, uv[c], priors[tid].x) for tid, c in taken.items()}
        for tid, c in taken.items():
            if det_labels[c] >= 0:
                labels.setdefault(tid, int(det_labels[c]))
        self._count("detections", len(uv))
        self._count("associated", len(taken))
        by_det = {c: tids.index(t) for t, c in taken.items()}
        for c in sorted(set(range(len(uv))) - set(taken.values())):
            if len(tids) and self._ambiguous(c, m2, by_det, uv, noise2, det_labels):
                self._count("detections_ambiguous")
                continue
            prior = self._birth(ev, uv[c])
            if prior is None:
                self._count("detections_off_the_floor")
                continue
            tid = (self.node_id << 16) | (self.next_serial & 0xFFFF)
            self.next_serial += 1
            priors[tid] = prior
            own[tid] = pixel_information(self.camera, ev.setting, uv[c], prior.x)
            if det_labels[c] >= 0:
                labels[tid] = int(det_labels[c])
            self._count("tracks_born")
        return own

    def _ambiguous(self, c: int, m2: np.ndarray, by_det: dict[int, int], uv: np.ndarray, noise2: np.ndarray,
                   det_labels: np.ndarray) -> bool:
        """Whether detection c, which no track took, may still be a tracked target's rather than a new one: it is
        within ``birth_chi2`` of a track that took no detection, or so close to another detection that a track took
        that the two may be one target seen twice (their difference within ``birth_chi2`` of twice the detector's
        noise, unless their labels differ). A track that took another, distinct detection has its target: c is not
        it, however uncertain the track's prediction (a second's walk spreads it over metres)."""
        free = np.ones(len(m2), bool)
        free[list(by_det.values())] = False
        if np.any(m2[free, c] < self.cfg.birth_chi2):
            return True
        return any(np.sum((uv[c] - uv[d]) ** 2) / (2.0 * noise2[t]) < self.cfg.birth_chi2
                   and not (det_labels[c] >= 0 and det_labels[d] >= 0 and det_labels[c] != det_labels[d])
                   for d, t in by_det.items())

    def _birth(self, ev: TargetDetections, uv: np.ndarray) -> Gaussian | None:
        """A new track where the detection's ray meets the plane of the detected point, or None (it does not)."""
        cam = self.camera.model.camera(ev.setting.zoom)
        xy = cam.undistort_normalized(cam.pixel_to_normalized_distorted(uv))
        T = self.camera.model.T_world_cam(ev.setting.pan_rad, ev.setting.tilt_rad)
        ray = T[:3, :3] @ np.array([xy[0], xy[1], 1.0])
        c = T[:3, 3]
        if ray[2] >= -1e-9 or c[2] <= self.camera.target_height_m:
            return None
        s = (self.camera.target_height_m - c[2]) / ray[2]
        p = c + s * ray
        b, v = self.cfg.birth_sd_m, self.cfg.birth_speed_sd_m_s
        return Gaussian(np.array([p[0], p[1], 0.0, 0.0]), np.diag([b * b, b * b, v * v, v * v]))

    # --- the rounds ----------------------------------------------------------------------------
    def _broadcast(self) -> Broadcast:
        cyc = self.cycle
        entries = tuple(ShareEntry(tid, s.v, s.V, cyc.labels.get(tid, -1)) for tid, s in sorted(cyc.shares.items()))
        msg = TrackShareMsg(self.node_id, cyc.k & 0xFFFFFFFF, cyc.round, entries[: TrackShareMsg.MAX_TRACKS],
                            len(self.peers))
        return Broadcast(wire.encode(msg), "track_share", SHARES)

    def _on_message(self, ev: MessageReceived) -> list[Output]:
        try:
            msg = wire.decode(ev.payload)
        except WireError:
            self._count("malformed")
            return []
        if not isinstance(msg, (TrackShareMsg, TurnMsg)) or msg.sender != ev.src or (
                isinstance(msg, TurnMsg) and self.turns is None):
            self._count("unexpected_messages")
            return []
        self._count("received")
        self.peers.add(ev.src)
        if isinstance(msg, TurnMsg):
            return self.turns.on_token(msg, ev.t_s, self.peers)
        if self.cycle is None or msg.cycle > self.cycle.k:
            if msg.cycle > self.last_cycle:
                self.early.setdefault(msg.cycle, []).append(msg)
            else:
                self._count("stale_shares")
            return []
        if msg.cycle < self.cycle.k or msg.round < self.cycle.round:
            self._count("stale_shares")
            return []
        self._store(msg)
        return self._maybe_advance(ev.t_s)

    def _store(self, msg: TrackShareMsg) -> None:
        self.cycle.heard.setdefault(msg.round, {})[msg.sender] = {e.track_id: ConsensusShare(e.v, e.V)
                                                                  for e in msg.entries}
        self.cycle.degrees[msg.sender] = msg.degree
        for e in msg.entries:  # an identity a neighbour saw; this node's own sighting of one stays
            if e.label >= 0:
                self.cycle.labels.setdefault(e.track_id, e.label)

    def _maybe_advance(self, t_s: float) -> list[Output]:
        out = []
        while self.cycle is not None and self.peers <= set(self.cycle.heard.get(self.cycle.round, {})):
            out += self._advance(t_s)
        return out

    def _advance(self, t_s: float, broadcast: bool = True) -> list[Output]:
        """One consensus round with what was heard of it; after the last, the posteriors."""
        cyc = self.cycle
        heard = cyc.heard.pop(cyc.round, {})
        for shares in heard.values():
            for tid in shares:
                if tid not in cyc.shares:  # a track first heard of: it joins with no information of its own
                    cyc.shares[tid] = ConsensusShare(np.zeros(4), np.zeros((4, 4)))
                    self._count("tracks_joined")
        zero = ConsensusShare(np.zeros(4), np.zeros((4, 4)))
        steps = [link_weight(self.cfg.epsilon, len(self.peers), cyc.degrees.get(src, 0)) for src in heard]
        cyc.shares = {tid: consensus_round(s, [h.get(tid, zero) for h in heard.values()], steps)
                      for tid, s in cyc.shares.items()}
        cyc.round += 1
        cyc.deadline_s = t_s + self.cfg.round_timeout_s
        if cyc.round < self.cfg.rounds:
            return [self._broadcast()] if broadcast else []
        self._finish()
        if self.turns is None:
            return []
        return self.turns.plan(t_s, cyc.k, cyc.t_capture_s, self.cfg.image_period_s,
                               self.planning_targets(cyc.t_capture_s + self.cfg.image_period_s), self.peers)

    def planning_targets(self, t_next_s: float) -> list[Target]:
        """Every track's prior at the next image with its imaging weight: what the turns plan for."""
        w = self.weights
        return [Target(self._predicted(t, t_next_s), float(w.weights.get(tid, w.default)))
                for tid, t in sorted(self.tracks.items())]

    def _finish(self) -> None:
        cyc = self.cycle
        tracks = {}
        for tid, s in cyc.shares.items():
            if np.linalg.cond(s.V[POS, POS]) > 1e12 or np.linalg.eigvalsh(s.V).min() <= 0:
                continue  # no information yet (a track joined in the last round)
            old = self.tracks.get(tid)
            tracks[tid] = Track(tid, consensus_estimate(s, cyc.n_nodes), cyc.t_capture_s,
                                cyc.k if old is None else old.first_cycle, cyc.labels.get(tid, -1))
        self.tracks = self._merge_and_drop(tracks, cyc.k)
        self.last_cycle = cyc.k
        self.cycle = None

    def _merge_and_drop(self, tracks: dict[int, Track], k_now: int) -> dict[int, Track]:
        """Tracks in id order: one that has ended goes; two young ones that are indistinguishable are the same
        target born twice (two cameras saw it first at once): the higher id goes. A young track next to an old one
        is a new target (its detection was not the old track's)."""
        keep: dict[int, Track] = {}
        for tid in sorted(tracks):
            t = tracks[tid]
            if t.sd_m() > self.cfg.drop_sd_m:
                self._count("tracks_ended")
                continue
            same = None
            for k in keep.values():
                if max(k_now - t.first_cycle, k_now - k.first_cycle) > self.cfg.merge_age_cycles:
                    continue
                if t.label >= 0 and k.label >= 0 and t.label != k.label:
                    continue  # two targets that show different identities
                d = t.est.x[POS] - k.est.x[POS]
                if (np.linalg.norm(d) < self.cfg.merge_distance_m
                        and d @ np.linalg.solve(t.est.P[POS, POS] + k.est.P[POS, POS], d) < self.cfg.merge_chi2):
                    same = k
                    break
            if same is None:
                keep[tid] = t
            else:
                self._count("tracks_merged")
        return keep
