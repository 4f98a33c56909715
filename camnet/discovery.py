"""Neighbours on a LAN: the cameras this one actually shares the wand with, learnt from sighting digests.

On a LAN every daemon can reach every other, so "every node present" does not scale: at hundreds of cameras each
would subscribe to everyone's sightings. Instead each daemon publishes, every `digest_interval_s` while its camera
sees the wand, a digest of the capture slots in which it saw it (`wire.SightingDigestMsg`, 100 ms slots, a few
bytes), and hears everyone's digests on one wildcard subscription. Only cameras that see the wand publish, so
what a daemon hears grows with how many cameras see the wand at once, not with the network. A peer's score is the
number of slots both saw, counted when the later of the two is known here (the own sighting, or the peer's digest,
which a busy peer may publish seconds late), within `KEEP_S`, and decayed with `half_life_s` so that the neighbours
follow where the wand goes; the neighbours are the present peers with score ≥ `min_shared`, at most
`max_neighbours` of them, with hysteresis (a neighbour leaves below half the threshold or beyond
`max_neighbours` + `HYSTERESIS_RANKS` in rank). Pure: times come in, the digest to publish and the neighbour set
come out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from camnet import wire
from camnet.errors import ConfigError

HYSTERESIS_RANKS = 2
KEEP_S = 30.0  # own and peers' slots are kept this long: a digest later than this counts nothing


@dataclass(frozen=True)
class DiscoveryConfig:
    max_neighbours: int = 12  # bounds a node's subscriptions whatever the network's size
    min_shared: float = 20.0  # slots (100 ms) both saw, decayed: 2 s of wand in common makes a neighbour
    half_life_s: float = 600.0  # shared slots count half after this long
    digest_interval_s: float = 2.0

    def __post_init__(self) -> None:
        if not (self.max_neighbours >= 1 and self.min_shared > 0 and self.half_life_s > 0
                and self.digest_interval_s > 0):
            raise ConfigError("discovery.max_neighbours must be ≥ 1 and min_shared, half_life_s, digest_interval_s "
                              f"> 0, found {self.max_neighbours}, {self.min_shared}, {self.half_life_s}, "
                              f"{self.digest_interval_s}", where="[discovery]")


@dataclass
class DiscoveryState:
    own_pending: list[int] = field(default_factory=list)  # own slots not yet in a digest
    own_recent: list[int] = field(default_factory=list)  # own slots of the last KEEP_S
    peer_slots: dict[int, list[int]] = field(default_factory=dict)  # recent slots of each peer
    scores: dict[int, float] = field(default_factory=dict)
    neighbours: list[int] = field(default_factory=list)
    t_scores_s: float = -math.inf  # when the scores were last decayed
    t_sent_s: float = -math.inf


def slot_of(t_capture_s: float) -> int:
    return math.floor(t_capture_s * 1000.0 / wire.SightingDigestMsg.SLOT_MS)


class Discovery:
    def __init__(self, node_id: int, config: DiscoveryConfig, state: DiscoveryState | None = None) -> None:
        self.node_id = node_id
        self.config = config
        self.state = state or DiscoveryState()

    def own(self, t_capture_s: float) -> None:
        """The own camera saw the wand at this capture time."""
        s = slot_of(t_capture_s)
        st = self.state
        if st.own_recent and st.own_recent[-1] >= s:
            return  # this slot is counted already
        st.own_pending.append(s)
        st.own_recent.append(s)
        for k, slots in st.peer_slots.items():  # peers whose digest of this slot came first
            if s in slots:
                st.scores[k] = st.scores.get(k, 0.0) + 1.0

    def heard(self, msg: wire.SightingDigestMsg) -> None:
        if msg.sender == self.node_id:
            return
        st = self.state
        slots = msg.slots()
        mine = set(st.own_recent)
        shared = sum(1 for s in slots if s in mine)  # own sightings of these slots that came first
        if shared:
            st.scores[msg.sender] = st.scores.get(msg.sender, 0.0) + shared
        st.peer_slots.setdefault(msg.sender, []).extend(slots)

    def tick(self, t_s: float) -> wire.SightingDigestMsg | None:
        """Decay the scores, forget old slots; the digest to publish now, if one is due."""
        st = self.state
        c = self.config
        if math.isfinite(st.t_scores_s):
            f = 0.5 ** ((t_s - st.t_scores_s) / c.half_life_s)
            st.scores = {k: v * f for k, v in st.scores.items() if v * f > 1e-3}
        st.t_scores_s = t_s
        oldest = slot_of(t_s) - KEEP_S * 10
        st.own_recent = [s for s in st.own_recent if s >= oldest]
        st.peer_slots = {k: kept for k, v in st.peer_slots.items() if (kept := [s for s in v if s >= oldest])}
        if st.own_pending and t_s - st.t_sent_s >= c.digest_interval_s:
            st.t_sent_s = t_s
            slots = st.own_pending[-8 * wire.SightingDigestMsg.MAX_BYTES:]
            st.own_pending = []
            return wire.SightingDigestMsg.from_slots(self.node_id, [s for s in slots if s >= slots[-1] - 2039])
        return None

    def neighbours(self, present: set[int]) -> set[int]:
        """The neighbours now, among the present peers."""
        st = self.state
        c = self.config
        ranked = sorted((k for k in st.scores if k in present), key=lambda k: (-st.scores[k], k))
        rank = {k: r for r, k in enumerate(ranked)}
        keep = [k for k in st.neighbours if k in rank and st.scores[k] >= 0.5 * c.min_shared
                and rank[k] < c.max_neighbours + HYSTERESIS_RANKS]
        for k in ranked:
            if len(keep) >= c.max_neighbours:
                break
            if k not in keep and st.scores[k] >= c.min_shared:
                keep.append(k)
        st.neighbours = sorted(keep)
        return set(st.neighbours)
