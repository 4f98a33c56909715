"""Lock-step harness for the clustering protocol: a unit-disk radio with seeded loss and invariant checks.

Pure and deterministic (a seeded ``random.Random``), no threads or clocks: each ``step`` delivers what
was sent in the previous step (one step of latency), then feeds the detections, then ticks every node.
Frames go through ``encode``/``on_bytes``, so the codec and the bit counts are exercised too.

The checks (``violations``, ``clusters``, ``components``) read only the protocols' public views, so a
simulator can run them on its own networks.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field

from camnet.node.clustering import (
    SEEING_STATES,
    ClusterParams,
    ClusterProtocol,
    Output,
    RoleChanged,
    Send,
    State,
    StateReceived,
    StateTransferDone,
    TargetView,
)

Neighbours = Mapping[int, Collection[int]]


def unit_disk_graph(points: Mapping[int, tuple[float, float]] | Sequence[tuple[float, float]],
                    radius: float) -> dict[int, frozenset[int]]:
    """Nodes within ``radius`` (same unit as the points) of each other are neighbours (symmetric links)."""
    pts = dict(points) if isinstance(points, Mapping) else dict(enumerate(points))
    r2 = radius * radius
    return {i: frozenset(j for j, q in pts.items()
                         if j != i and (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 <= r2)
            for i, p in pts.items()}


def components(nodes: Collection[int], neighbours: Neighbours) -> list[frozenset[int]]:
    """Connected components of the subgraph induced by ``nodes``, sorted by their smallest id."""
    todo, out = set(nodes), []
    while todo:
        seed = min(todo)
        comp, stack = {seed}, [seed]
        while stack:
            for j in neighbours.get(stack.pop(), ()):
                if j in todo and j not in comp:
                    comp.add(j)
                    stack.append(j)
        todo -= comp
        out.append(frozenset(comp))
    return sorted(out, key=min)


def clusters(nodes: Mapping[int, ClusterProtocol], target_id: int) -> dict[int, frozenset[int]]:
    """head id → the members that follow it (as the nodes see themselves), for every node that is HEAD."""
    out: dict[int, set[int]] = {i: set() for i, p in nodes.items() if p.state(target_id) is State.HEAD}
    for i, p in nodes.items():
        h = p.head_of(target_id)
        if p.state(target_id) is State.MEMBER and h in out:
            out[h].add(i)
    return {h: frozenset(m) for h, m in out.items()}


def orphans(nodes: Mapping[int, ClusterProtocol], target_id: int) -> frozenset[int]:
    """Members whose head is no longer HEAD (they missed its HANDOFF/MERGE): in no cluster until their
    head_silent_s timer (or a JOIN retry) moves them on."""
    return frozenset(i for i, p in nodes.items() if p.state(target_id) is State.MEMBER
                     and nodes[p.head_of(target_id)].state(target_id) is not State.HEAD)  # type: ignore[index]


def stale_listings(nodes: Mapping[int, ClusterProtocol], target_id: int) -> frozenset[tuple[int, int]]:
    """(head, node) pairs where a head lists a node that does not follow it (a lost LEAVE or a move):
    cleared by the node's LEAVE when it hears the list, or by member_timeout_s."""
    out = set()
    for h, p in nodes.items():
        if p.state(target_id) is State.HEAD:
            for m in p.view(target_id).members:
                q = nodes.get(m)
                if q is None or q.state(target_id) is not State.MEMBER or q.head_of(target_id) != h:
                    out.add((h, m))
    return frozenset(out)


def violations(nodes: Mapping[int, ClusterProtocol], neighbours: Neighbours, target_id: int,
               seeing: Collection[int]) -> list[str]:
    """Safety invariants that must hold after every step, with or without loss:

    * single hop: every member's head is its radio neighbour (heads are only followed once heard);
    * one cluster per node per target: a node has one state per target, so it is a head, a member
      of one head, or neither; no head follows another head;
    * a node is in CANDIDATE/JOINING/MEMBER/HEAD/MERGING for a target only while it sees it.
    """
    bad = []
    for i, p in nodes.items():
        st = p.state(target_id)
        if st is State.MEMBER:
            h = p.head_of(target_id)
            if h not in neighbours.get(i, ()):
                bad.append(f"target {target_id}: member {i} follows head {h}, not a one-hop neighbour")
        if st in SEEING_STATES and i not in seeing:
            bad.append(f"target {target_id}: node {i} is {st.value} but does not see the target")
    seen: Counter[int] = Counter()
    for h, members in clusters(nodes, target_id).items():
        seen.update(members | {h})
    bad += [f"target {target_id}: node {i} is in {n} clusters" for i, n in seen.items() if n > 1]
    return bad


@dataclass
class StepLog:
    """What happened in one step: frames sent (by message name), outputs per node."""

    t_s: float
    sent: Counter[str] = field(default_factory=Counter)
    sent_bits: int = 0
    received_bits: int = 0
    outputs: dict[int, list[Output]] = field(default_factory=dict)
    lost: dict[tuple[int, int], TargetView] = field(default_factory=dict)  # (target, node): view before LOST


class LockstepNetwork:
    """Every node runs a ClusterProtocol; frames reach one-hop neighbours one step later unless lost.

    ``loss``: probability that one receiver misses one frame (independent, seeded by ``seed``).
    ``max_extra_delay_steps``: each delivery is late by U{0..this} more steps, which reorders frames.
    Links are judged when a frame is sent.
    """

    def __init__(self, neighbours: Neighbours, params: ClusterParams | None = None, *, loss: float = 0.0,
                 seed: int = 0, dt_s: float = 0.05, t0_s: float = 0.0, max_extra_delay_steps: int = 0,
                 state_provider: Callable[[int, int], bytes] | None = None) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {loss}")
        if max_extra_delay_steps < 0:
            raise ValueError(f"max_extra_delay_steps must be >= 0, got {max_extra_delay_steps}")
        self.max_extra_delay_steps = max_extra_delay_steps
        self.neighbours = {i: frozenset(n) for i, n in neighbours.items()}
        self.loss = loss
        self.dt_s = dt_s
        self.t_s = t0_s
        self._rng = random.Random(seed)
        self.nodes: dict[int, ClusterProtocol] = {}
        for i in sorted(self.neighbours):
            provider = (lambda tid, i=i: state_provider(i, tid)) if state_provider else None
            self.nodes[i] = ClusterProtocol(i, params, rng=random.Random(seed * 1_000_003 + i),
                                            state_provider=provider)
        self._in_flight: list[tuple[int, int, int, int, bytes]] = []  # (due step, order, receiver, src, frame)
        self._step_no = 0
        self._order = 0
        self._seeing: dict[int, set[int]] = {}
        self.log: list[StepLog] = []

    def step(self, seeing: Mapping[int, Mapping[int, float]]) -> StepLog:
        """Advance one step. ``seeing[target_id][node_id] = criterion`` for every node that sees it now."""
        now = self.t_s
        rec = StepLog(now)
        outs: dict[int, list[Output]] = {i: [] for i in self.nodes}
        due = sorted(f for f in self._in_flight if f[0] <= self._step_no)
        self._in_flight = [f for f in self._in_flight if f[0] > self._step_no]
        for _, _, r, _, data in due:
            rec.received_bits += 8 * len(data)
            outs[r] += self.nodes[r].on_bytes(data, now)
        for tid in sorted(set(seeing) | set(self._seeing)):
            now_seeing = seeing.get(tid, {})
            for i in sorted(self.nodes):
                if i in now_seeing:
                    outs[i] += self.nodes[i].on_detect(tid, now_seeing[i], now)
                elif i in self._seeing.get(tid, ()):
                    rec.lost[(tid, i)] = self.nodes[i].view(tid)
                    outs[i] += self.nodes[i].on_lost(tid, now)
            self._seeing[tid] = set(now_seeing)
        for i in sorted(self.nodes):
            outs[i] += self.nodes[i].on_tick(now)
        for i in sorted(self.nodes):
            for o in outs[i]:
                if isinstance(o, Send):
                    data = o.msg.encode()
                    rec.sent[o.msg.NAME] += 1
                    rec.sent_bits += 8 * len(data)
                    self._transmit(i, o.to, data)
        rec.outputs = {i: o for i, o in outs.items() if o}
        self.log.append(rec)
        self.t_s = now + self.dt_s
        self._step_no += 1
        return rec

    def _transmit(self, src: int, to: int | None, data: bytes) -> None:
        # a unicast reaches its addressee only if it is in range
        receivers = self.neighbours[src] if to is None else {to} & self.neighbours[src]
        for r in sorted(receivers):
            if self.loss and self._rng.random() < self.loss:
                continue
            delay = 1 + (self._rng.randint(0, self.max_extra_delay_steps) if self.max_extra_delay_steps else 0)
            self._in_flight.append((self._step_no + delay, self._order, r, src, data))
            self._order += 1

    def set_neighbours(self, neighbours: Neighbours) -> None:
        """Change the radio links (a link comes up or goes down); same node set."""
        if set(neighbours) != set(self.nodes):
            raise ValueError("set_neighbours: the node set cannot change")
        self.neighbours = {i: frozenset(n) for i, n in neighbours.items()}

    def seeing(self, target_id: int) -> frozenset[int]:
        return frozenset(self._seeing.get(target_id, ()))

    def violations(self, target_id: int) -> list[str]:
        return violations(self.nodes, self.neighbours, target_id, self.seeing(target_id))

    def clusters(self, target_id: int) -> dict[int, frozenset[int]]:
        return clusters(self.nodes, target_id)

    def orphans(self, target_id: int) -> frozenset[int]:
        return orphans(self.nodes, target_id)

    def stale_listings(self, target_id: int) -> frozenset[tuple[int, int]]:
        return stale_listings(self.nodes, target_id)

    def unclustered(self, target_id: int) -> frozenset[int]:
        """Nodes that see the target but are neither a head nor a member of a head."""
        inside = set()
        for h, members in self.clusters(target_id).items():
            inside |= members | {h}
        return self.seeing(target_id) - inside


def role_events(log: Sequence[StepLog], node_id: int) -> list[RoleChanged]:
    return [o for rec in log for o in rec.outputs.get(node_id, ()) if isinstance(o, RoleChanged)]


def transfers(log: Sequence[StepLog]) -> list[tuple[float, int, StateReceived | StateTransferDone]]:
    """(time, node, output) for every StateReceived / StateTransferDone, in order."""
    return [(rec.t_s, i, o) for rec in log for i, outs in rec.outputs.items() for o in outs
            if isinstance(o, StateReceived | StateTransferDone)]


def steps_for(seconds: float, dt_s: float) -> int:
    return math.ceil(seconds / dt_s - 1e-9)
