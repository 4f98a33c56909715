"""Event-driven clustering protocol (after Medeiros–Park–Kak, ICDSC 2007) as a pure state machine.

One ``ClusterProtocol`` per node handles every target (wand) id separately: one state per target,
nothing shared between targets. It never reads a clock, sleeps or opens a socket: callers pass the
current time into each event and send the returned messages.

Inputs: ``on_detect(target_id, criterion, now_s)`` every frame the node sees the target,
``on_lost(target_id, now_s)``, ``on_message(msg, now_s, link_ok=True)`` (or ``on_bytes``), and
``on_tick(now_s)`` for timers. Outputs (lists returned by each call): ``Send`` (a message, to one
node or broadcast), ``RoleChanged``, ``StateReceived`` (a handoff/merge payload for the new head)
and ``StateTransferDone`` (whether the old head's handoff/merge was confirmed).

The behaviour is the table ``TRANSITIONS`` of (state, event, guard) → (action, next state): the
engine looks up the rows of the current state and event, runs the first whose guard holds, and
ignores the event if none does. ``transition_diagram()`` and ``transition_table_markdown()`` render
the same table for docs/clustering.md (a test checks the doc is up to date; regenerate it with
``python -m camnet.node.clustering --write docs/clustering.md``).
"""

from __future__ import annotations

import enum
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

from camnet.errors import ConfigError, InputError, WireError
from camnet.node.cluster_messages import (
    MAX_EPOCH,
    MAX_MEMBERS_LISTED,
    MAX_NODE_ID,
    MAX_TARGET_ID,
    NACK_FULL,
    ClusterMessage,
    Elect,
    Handoff,
    HandoffAck,
    HeadAnnounce,
    Heartbeat,
    Join,
    JoinAck,
    JoinNack,
    Leave,
    Merge,
    decode_cluster_message,
    quantize_criterion,
)

# ---------------------------------------------------------------------------------------------------
# Parameters


@dataclass(frozen=True)
class ClusterParams:
    """Timers (seconds of the caller's clock) and limits. Defaults suit 10–30 fps and ~10 ms hops."""

    elect_s: float = 0.10  # election round: how long a candidate collects ELECTs
    elect_jitter_s: float = 0.03  # + U(0, jitter) per round, so neighbours do not decide in lock-step
    join_retry_s: float = 0.15  # JOIN resent after this without JOIN_ACK
    join_retries: int = 3  # JOINs sent before giving up and starting an election
    heartbeat_s: float = 0.20  # head beacon period
    head_silent_s: float = 0.70  # a member with no beacon from its head this long re-elects (fragmentation)
    member_refresh_s: float = 1.0  # a member renews its lease (JOIN refresh) this often
    member_timeout_s: float = 3.5  # a head drops a member not heard from this long
    handoff_retry_s: float = 0.15  # HANDOFF resent after this without HANDOFF_ACK
    handoff_retries: int = 3  # HANDOFFs sent to one successor before trying the next member
    merge_retry_s: float = 0.15  # MERGE resent after this without HANDOFF_ACK from the winner
    merge_retries: int = 3  # MERGEs sent before giving up and starting an election
    lost_after_s: float | None = 0.35  # no on_detect this long counts as on_lost (None: only on_lost)
    beacon_min_interval_s: float = 0.05  # answers to ELECTs / rival beacons at most this often
    max_members: int = 64  # JOIN_NACK(full) beyond this (HEARTBEAT lists at most 255)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            where = f"clustering.{f.name}"
            if f.name == "lost_after_s" and value is None:
                continue
            if f.name in ("join_retries", "handoff_retries", "merge_retries", "max_members"):
                if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                    raise ConfigError(f"expected an integer ≥ 1, got {value!r}", where=where)
                continue
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                raise ConfigError(f"expected a finite number of seconds, got {value!r}", where=where)
            if value < 0 or (value == 0 and f.name != "elect_jitter_s" and f.name != "beacon_min_interval_s"):
                raise ConfigError(f"expected a positive number of seconds, got {value!r}", where=where)
        if self.max_members > MAX_MEMBERS_LISTED:
            raise ConfigError(f"expected at most {MAX_MEMBERS_LISTED} (HEARTBEAT counts members in a u8), "
                              f"got {self.max_members}", where="clustering.max_members")
        if self.head_silent_s <= self.heartbeat_s:
            raise ConfigError(f"expected head_silent_s > heartbeat_s ({self.heartbeat_s}), got "
                              f"{self.head_silent_s}: members would re-elect between beacons",
                              where="clustering.head_silent_s")
        if self.member_timeout_s <= self.member_refresh_s:
            raise ConfigError(f"expected member_timeout_s > member_refresh_s ({self.member_refresh_s}), got "
                              f"{self.member_timeout_s}: heads would drop live members",
                              where="clustering.member_timeout_s")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], *, where: str = "clustering") -> ClusterParams:
        """Build from a TOML table; an unknown key is a ConfigError listing the known ones."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown}; known: {sorted(known)}", where=where)
        return cls(**dict(values))


# ---------------------------------------------------------------------------------------------------
# States, events, outputs


class State(enum.Enum):
    IDLE = "idle"  # not in a cluster for this target (sees it or not)
    CANDIDATE = "candidate"  # sees the target, knows no head: election rounds
    JOINING = "joining"  # sees the target, asked a head it heard for membership
    MEMBER = "member"  # in the cluster of head_id (one hop)
    HEAD = "head"  # cluster head: collects its members' data
    HANDING_OFF = "handing_off"  # was head, lost the target, passing role + state to a member
    MERGING = "merging"  # was head, yields to a better head it hears, joining it with its state


# States in which a node must itself see the target (a node joins and stays only while it sees it).
SEEING_STATES = frozenset({State.CANDIDATE, State.JOINING, State.MEMBER, State.HEAD, State.MERGING})


class Event(enum.Enum):
    DETECT = "DETECT"
    LOST = "LOST"
    ELECT_TIMEOUT = "ELECT_TIMEOUT"
    JOIN_TIMEOUT = "JOIN_TIMEOUT"
    HEARTBEAT_DUE = "HEARTBEAT_DUE"
    HEAD_SILENT = "HEAD_SILENT"
    REFRESH_DUE = "REFRESH_DUE"
    HANDOFF_TIMEOUT = "HANDOFF_TIMEOUT"
    MERGE_TIMEOUT = "MERGE_TIMEOUT"
    RX_ELECT = "RX_ELECT"
    RX_BEACON = "RX_BEACON"  # HEAD_ANNOUNCE or HEARTBEAT
    RX_JOIN = "RX_JOIN"
    RX_JOIN_ACK = "RX_JOIN_ACK"
    RX_JOIN_NACK = "RX_JOIN_NACK"
    RX_LEAVE = "RX_LEAVE"
    RX_HANDOFF = "RX_HANDOFF"
    RX_HANDOFF_ACK = "RX_HANDOFF_ACK"
    RX_MERGE = "RX_MERGE"


_RX_EVENT: dict[type[ClusterMessage], Event] = {
    Elect: Event.RX_ELECT, HeadAnnounce: Event.RX_BEACON, Heartbeat: Event.RX_BEACON,
    Join: Event.RX_JOIN, JoinAck: Event.RX_JOIN_ACK, JoinNack: Event.RX_JOIN_NACK, Leave: Event.RX_LEAVE,
    Handoff: Event.RX_HANDOFF, HandoffAck: Event.RX_HANDOFF_ACK, Merge: Event.RX_MERGE,
}

# Timer events: at most one deadline each per target; all but LOST are cleared on a state change.
_TIMER_EVENTS = (Event.LOST, Event.ELECT_TIMEOUT, Event.JOIN_TIMEOUT, Event.HEARTBEAT_DUE, Event.HEAD_SILENT,
                 Event.REFRESH_DUE, Event.HANDOFF_TIMEOUT, Event.MERGE_TIMEOUT)


@dataclass(frozen=True)
class Send:
    """Send ``msg`` to node ``to``, or broadcast it to every one-hop neighbour when ``to`` is None."""

    msg: ClusterMessage
    to: int | None = None


@dataclass(frozen=True)
class RoleChanged:
    """This node's role for ``target_id`` changed (``head_id``: its head, itself when head, else None).

    Integration: entering HEAD starts collecting; entering MEMBER starts sending measurements to
    ``head_id``; leaving HEAD (to HANDING_OFF, MERGING or IDLE) is when the old head runs its local
    calibration on what it collected (paper §4.2).
    """

    target_id: int
    old: State
    new: State
    head_id: int | None
    t_s: float


@dataclass(frozen=True)
class StateReceived:
    """This node became (or stays) head and received the opaque state of ``from_id``'s cluster."""

    target_id: int
    from_id: int
    kind: str  # "handoff" or "merge"
    payload: bytes


@dataclass(frozen=True)
class StateTransferDone:
    """This node's handoff/merge to ``to_id`` ended: ``confirmed`` tells whether the receiver acknowledged."""

    target_id: int
    kind: str  # "handoff" or "merge"
    to_id: int | None
    confirmed: bool


Output = Send | RoleChanged | StateReceived | StateTransferDone


class _Rng(Protocol):
    def random(self) -> float: ...


@dataclass(frozen=True)
class TargetView:
    """Read-only snapshot of one node's clustering state for one target.

    ``head_id``: itself when head; the head it joined / is joining / merges into; else None.
    ``epoch``: its cluster's epoch (a member's as last heard from its head). ``members``: a head's list.
    """

    state: State
    head_id: int | None
    epoch: int
    members: frozenset[int]
    criterion: float


# ---------------------------------------------------------------------------------------------------
# The transition table (data). Guards and actions are method names: ``_g_<guard>``, ``_a_<action>``.


@dataclass(frozen=True)
class Transition:
    state: State
    event: Event
    guard: str | None
    action: str | None
    next: State


S, E = State, Event
TRANSITIONS: tuple[Transition, ...] = (
    # idle: formation is triggered by detecting the target
    Transition(S.IDLE, E.DETECT, "fresh_head_known", "join_known_head", S.JOINING),
    Transition(S.IDLE, E.DETECT, None, "start_election", S.CANDIDATE),
    Transition(S.IDLE, E.RX_BEACON, "lists_me", "refuse_membership", S.IDLE),
    Transition(S.IDLE, E.RX_HANDOFF, "names_me", "refuse_handoff", S.IDLE),
    # candidate: election rounds among the one-hop nodes that see the target
    Transition(S.CANDIDATE, E.LOST, None, None, S.IDLE),
    Transition(S.CANDIDATE, E.RX_BEACON, "sender_has_room", "join_sender", S.JOINING),
    Transition(S.CANDIDATE, E.RX_BEACON, "lists_me", "refuse_membership", S.CANDIDATE),
    Transition(S.CANDIDATE, E.RX_HANDOFF, "names_me", "take_over", S.HEAD),
    Transition(S.CANDIDATE, E.RX_ELECT, "sender_outranks_me", "note_rival", S.CANDIDATE),
    Transition(S.CANDIDATE, E.RX_ELECT, None, "reassert", S.CANDIDATE),
    Transition(S.CANDIDATE, E.ELECT_TIMEOUT, "i_rank_first", "become_head", S.HEAD),
    Transition(S.CANDIDATE, E.ELECT_TIMEOUT, None, "new_round", S.CANDIDATE),
    # joining: waiting for the head's JOIN_ACK
    Transition(S.JOINING, E.LOST, None, "leave_head", S.IDLE),
    Transition(S.JOINING, E.RX_JOIN_ACK, "from_head", "become_member", S.MEMBER),
    Transition(S.JOINING, E.RX_BEACON, "from_head_lists_me", "become_member", S.MEMBER),
    Transition(S.JOINING, E.RX_BEACON, "lists_me", "refuse_membership", S.JOINING),
    Transition(S.JOINING, E.RX_JOIN_NACK, "from_head", "start_election", S.CANDIDATE),
    Transition(S.JOINING, E.RX_HANDOFF, "names_me", "take_over", S.HEAD),
    Transition(S.JOINING, E.RX_HANDOFF, "from_head", "follow_successor", S.JOINING),
    Transition(S.JOINING, E.RX_MERGE, "from_head_to_other", "follow_successor", S.JOINING),
    Transition(S.JOINING, E.JOIN_TIMEOUT, "join_retries_left", "resend_join", S.JOINING),
    Transition(S.JOINING, E.JOIN_TIMEOUT, None, "start_election", S.CANDIDATE),
    # member: stays while it sees the target and hears its head
    Transition(S.MEMBER, E.LOST, None, "leave_head", S.IDLE),
    Transition(S.MEMBER, E.HEAD_SILENT, None, "start_election", S.CANDIDATE),
    Transition(S.MEMBER, E.RX_BEACON, "from_head_not_dropping_me", "heard_head", S.MEMBER),
    Transition(S.MEMBER, E.RX_BEACON, "from_head", "rejoin", S.JOINING),
    Transition(S.MEMBER, E.RX_BEACON, "lists_me", "refuse_membership", S.MEMBER),
    Transition(S.MEMBER, E.RX_JOIN_ACK, "from_head", "heard_head", S.MEMBER),
    Transition(S.MEMBER, E.RX_JOIN_NACK, "from_head", "start_election", S.CANDIDATE),
    Transition(S.MEMBER, E.RX_HANDOFF, "from_head_names_me", "take_over", S.HEAD),
    Transition(S.MEMBER, E.RX_HANDOFF, "from_head", "follow_successor", S.JOINING),
    Transition(S.MEMBER, E.RX_HANDOFF, "names_me", "refuse_handoff", S.MEMBER),
    Transition(S.MEMBER, E.RX_MERGE, "from_head_to_other", "follow_successor", S.JOINING),
    Transition(S.MEMBER, E.REFRESH_DUE, None, "refresh_lease", S.MEMBER),
    # head: beacons, membership, handoff when it loses the target, merge with a better head it hears
    Transition(S.HEAD, E.LOST, "has_members", "hand_off", S.HANDING_OFF),
    Transition(S.HEAD, E.LOST, None, "dissolve", S.IDLE),
    Transition(S.HEAD, E.HEARTBEAT_DUE, None, "send_heartbeat", S.HEAD),
    Transition(S.HEAD, E.RX_JOIN, "member_or_room", "accept_member", S.HEAD),
    Transition(S.HEAD, E.RX_JOIN, None, "refuse_join", S.HEAD),
    Transition(S.HEAD, E.RX_LEAVE, None, "remove_member", S.HEAD),
    Transition(S.HEAD, E.RX_ELECT, None, "answer_beacon", S.HEAD),
    Transition(S.HEAD, E.RX_BEACON, "better_head_with_room", "yield_to_sender", S.MERGING),
    Transition(S.HEAD, E.RX_BEACON, "lists_me", "refuse_and_answer", S.HEAD),
    Transition(S.HEAD, E.RX_BEACON, None, "answer_beacon", S.HEAD),
    Transition(S.HEAD, E.RX_MERGE, "names_me_with_room", "absorb_merge", S.HEAD),
    Transition(S.HEAD, E.RX_MERGE, "names_me", "refuse_join", S.HEAD),
    Transition(S.HEAD, E.RX_HANDOFF, "names_me", "absorb_handoff", S.HEAD),
    # handing off: the old head no longer sees the target and waits for its successor's confirmation
    Transition(S.HANDING_OFF, E.RX_HANDOFF_ACK, "acks_my_transfer", "handoff_confirmed", S.IDLE),
    Transition(S.HANDING_OFF, E.RX_LEAVE, "from_successor_others_left", "hand_off_next", S.HANDING_OFF),
    Transition(S.HANDING_OFF, E.RX_LEAVE, "from_successor", "handoff_failed", S.IDLE),
    Transition(S.HANDING_OFF, E.RX_LEAVE, None, "remove_member", S.HANDING_OFF),
    Transition(S.HANDING_OFF, E.HANDOFF_TIMEOUT, "handoff_retries_left", "resend_handoff", S.HANDING_OFF),
    Transition(S.HANDING_OFF, E.HANDOFF_TIMEOUT, "others_left", "hand_off_next", S.HANDING_OFF),
    Transition(S.HANDING_OFF, E.HANDOFF_TIMEOUT, None, "handoff_failed", S.IDLE),
    # merging: the yielding head joins the winner; its HANDOFF_ACK confirms the merge and the membership
    Transition(S.MERGING, E.LOST, None, "abandon_merge", S.IDLE),
    Transition(S.MERGING, E.RX_HANDOFF_ACK, "acks_my_transfer", "merge_confirmed", S.MEMBER),
    Transition(S.MERGING, E.RX_JOIN_NACK, "from_head", "resume_head", S.HEAD),
    Transition(S.MERGING, E.RX_HANDOFF, "names_me", "refuse_handoff", S.MERGING),
    Transition(S.MERGING, E.MERGE_TIMEOUT, "merge_retries_left", "resend_merge", S.MERGING),
    Transition(S.MERGING, E.MERGE_TIMEOUT, None, "merge_failed", S.CANDIDATE),
)
del S, E

GUARDS: dict[str, str] = {
    "fresh_head_known": "a head beacon for this target was heard within head_silent_s",
    "lists_me": "the HEARTBEAT lists me although I am not that head's member (stale list)",
    "names_me": "the message's dst_id is me",
    "names_me_with_room": "names me, and I have fewer than max_members members (or the sender is one)",
    "sender_outranks_me": "(criterion, -id) of the ELECT's sender > mine",
    "i_rank_first": "no ELECT heard this round ranks above my (criterion, -id)",
    "from_head": "the sender is the head I joined / am joining",
    "from_head_lists_me": "from my head, and its HEARTBEAT lists me",
    "from_head_to_other": "from my head, naming another node as the new head",
    "from_head_names_me": "from my head, naming me",
    "from_head_not_dropping_me": "from my head: a HEAD_ANNOUNCE, or a HEARTBEAT that lists me",
    "join_retries_left": "fewer than join_retries JOINs sent",
    "has_members": "the cluster has at least one member",
    "member_or_room": "the sender is a member already or there are fewer than max_members",
    "better_head_with_room": "the other head's (rank criterion, -id) > mine and it has room for me",
    "sender_has_room": "the beacon's head has fewer than max_members members, or lists me",
    "from_successor": "the sender is the member I am handing off to",
    "acks_my_transfer": "from the node I am handing off / merging to, for my current transfer_id",
    "from_successor_others_left": "from my successor (refusing), and untried members remain",
    "handoff_retries_left": "fewer than handoff_retries HANDOFFs sent to this successor",
    "others_left": "members not tried yet remain",
    "merge_retries_left": "fewer than merge_retries MERGEs sent",
}

ACTIONS: dict[str, str] = {
    "join_known_head": "send JOIN to the most recently heard head",
    "start_election": "round 1: broadcast ELECT(criterion), wait elect_s + jitter",
    "refuse_membership": "send LEAVE to that head (I am not its member)",
    "refuse_handoff": "send LEAVE to the old head (cannot take the role)",
    "join_sender": "send JOIN to the beacon's head",
    "take_over": "epoch := HANDOFF's, rank := my criterion; HANDOFF_ACK, HEAD_ANNOUNCE; emit StateReceived",
    "note_rival": "remember the sender's rank for this round",
    "reassert": "rebroadcast my ELECT (once per round) so a later candidate hears it",
    "become_head": "epoch 0, rank := my criterion; broadcast HEAD_ANNOUNCE",
    "new_round": "forget rivals, broadcast ELECT again, wait elect_s + jitter",
    "leave_head": "send LEAVE to the head",
    "become_member": "start head_silent_s and member_refresh_s timers",
    "follow_successor": "send JOIN to the new head named in the HANDOFF/MERGE",
    "resend_join": "send JOIN again",
    "rejoin": "my head's HEARTBEAT dropped me: send JOIN to it again",
    "heard_head": "restart the head_silent_s timer",
    "refresh_lease": "send JOIN(refresh) with my criterion",
    "hand_off": "pick the best member by (criterion, -id); broadcast HANDOFF(epoch+1, payload)",
    "dissolve": "nothing to hand over: the cluster ends",
    "send_heartbeat": "drop members silent for member_timeout_s; broadcast HEARTBEAT(members)",
    "accept_member": "add/refresh the member; JOIN_ACK unless it is a refresh",
    "refuse_join": "send JOIN_NACK(full) to the sender",
    "remove_member": "drop the sender from the members",
    "answer_beacon": "broadcast HEAD_ANNOUNCE (at most once per beacon_min_interval_s)",
    "refuse_and_answer": "send LEAVE to that head (I am a head, not its member), then answer_beacon",
    "yield_to_sender": "broadcast MERGE(payload) to the better head",
    "absorb_merge": "add the yielding head as a member, HANDOFF_ACK; emit StateReceived once",
    "absorb_handoff": "HANDOFF_ACK; emit StateReceived once (my cluster stays)",
    "handoff_confirmed": "emit StateTransferDone(confirmed)",
    "hand_off_next": "broadcast HANDOFF to the next best untried member",
    "resend_handoff": "broadcast HANDOFF again",
    "handoff_failed": "emit StateTransferDone(not confirmed)",
    "abandon_merge": "send LEAVE to the winner; emit StateTransferDone(not confirmed)",
    "merge_confirmed": "emit StateTransferDone(confirmed)",
    "merge_failed": "emit StateTransferDone(not confirmed); start an election",
    "resume_head": "the winner is full: emit StateTransferDone(not confirmed); head again, same epoch and rank",
    "resend_merge": "broadcast MERGE again",
}


def _index(table: tuple[Transition, ...]) -> dict[tuple[State, Event], tuple[Transition, ...]]:
    out: dict[tuple[State, Event], list[Transition]] = {}
    for row in table:
        out.setdefault((row.state, row.event), []).append(row)
    return {k: tuple(v) for k, v in out.items()}


_TABLE = _index(TRANSITIONS)


# ---------------------------------------------------------------------------------------------------
# Per-target state


@dataclass
class _Member:
    criterion: float
    last_heard_s: float


@dataclass
class _Target:
    target_id: int
    state: State = State.IDLE
    criterion: float = 0.0
    seeing: bool = False
    timers: dict[Event, float] = field(default_factory=dict)
    known_heads: dict[int, float] = field(default_factory=dict)  # head id -> last beacon heard (s)
    # candidate
    rivals: dict[int, float] = field(default_factory=dict)
    reasserted: bool = False
    # joining / member / merging: the head
    head_id: int | None = None
    attempts: int = 0
    # head
    epoch: int = 0
    rank: float = 0.0
    members: dict[int, _Member] = field(default_factory=dict)
    absorbed: set[tuple[int, int, str]] = field(default_factory=set)  # (src, transfer_id, kind) taken
    last_beacon_s: float = -math.inf
    # handing off / merging
    successor: int | None = None
    tried: set[int] = field(default_factory=set)
    payload: bytes = b""
    transfer_id: int = 0


def _rank(criterion: float, node_id: int) -> tuple[float, int]:
    """Election order: higher criterion first; on a tie the lower node id wins."""
    return (criterion, -node_id)


def wand_criterion(u1_px: float, v1_px: float, u2_px: float, v2_px: float, width_px: int,
                   height_px: int) -> float:
    """Suggested election criterion for the LED wand: how central its midpoint is, in [0, 1].

    1 at the image centre, 0 on the border: the camera that sees the wand most centrally is likely
    to keep it longest, so clusters hand off less often.
    """
    if width_px <= 0 or height_px <= 0:
        raise InputError(f"expected a positive image size, got {width_px}x{height_px}")
    u = 0.5 * (u1_px + u2_px)
    v = 0.5 * (v1_px + v2_px)
    margin = min(u + 0.5, width_px - 0.5 - u, v + 0.5, height_px - 0.5 - v)
    return max(0.0, min(1.0, margin / (0.5 * min(width_px, height_px))))


# ---------------------------------------------------------------------------------------------------
# The engine


class ClusterProtocol:
    """Clustering state machine of node ``node_id`` for any number of target ids.

    ``rng``: anything with ``random() -> [0, 1)`` (``random.Random``, ``numpy.random.Generator``) for the
    election jitter; default ``random.Random(node_id)``. ``state_provider(target_id) -> bytes`` gives the
    opaque payload a head hands over in HANDOFF / MERGE (default: empty).
    """

    def __init__(self, node_id: int, params: ClusterParams | None = None, *, rng: _Rng | None = None,
                 state_provider: Callable[[int], bytes] | None = None) -> None:
        if not isinstance(node_id, int) or isinstance(node_id, bool) or not 0 <= node_id <= MAX_NODE_ID:
            raise InputError(f"node_id: expected an integer in 0..{MAX_NODE_ID}, got {node_id!r}")
        self.node_id = node_id
        self.params = params if params is not None else ClusterParams()
        self._rng: _Rng = rng if rng is not None else random.Random(node_id)
        self._state_provider = state_provider
        self._targets: dict[int, _Target] = {}
        self._out: list[Output] = []
        self._now_s = -math.inf
        self._transfers = 0  # numbers this node's HANDOFF/MERGE transfers (wraps at 16 bits)
        self.dropped: dict[str, int] = {"malformed": 0, "weak_link": 0, "ignored": 0}

    # ---- inputs ---------------------------------------------------------------------------------
    def on_detect(self, target_id: int, criterion: float, now_s: float) -> list[Output]:
        """The node sees ``target_id`` in this frame; ``criterion`` ranks it for the head election."""
        self._clock(now_s)
        try:
            crit = quantize_criterion(criterion)
        except WireError as exc:
            raise InputError(f"on_detect(target {target_id}): {exc}") from None
        ts = self._target(target_id)
        ts.criterion = crit
        ts.seeing = True
        if self.params.lost_after_s is not None:
            ts.timers[Event.LOST] = now_s + self.params.lost_after_s
        self._dispatch(ts, Event.DETECT, None, now_s)
        return self._flush()

    def on_lost(self, target_id: int, now_s: float) -> list[Output]:
        """The node no longer sees ``target_id`` (its detector decided so)."""
        self._clock(now_s)
        ts = self._target(target_id)
        self._lose(ts, now_s)
        return self._flush()

    def on_message(self, msg: ClusterMessage, now_s: float, link_ok: bool = True) -> list[Output]:
        """A message heard from a neighbour. ``link_ok=False`` (weak or one-way link): only LEAVE is honoured,
        so no membership is built over a link that may not carry the way back."""
        self._clock(now_s)
        event = _RX_EVENT.get(type(msg))
        if event is None or msg.src_id == self.node_id:
            self.dropped["ignored"] += 1
            return []
        if not link_ok and event is not Event.RX_LEAVE:
            self.dropped["weak_link"] += 1
            return []
        if not msg.BROADCAST and msg.dst_id != self.node_id:  # overheard unicast
            self.dropped["ignored"] += 1
            return []
        ts = self._target(msg.target_id)
        if event is Event.RX_BEACON:
            ts.known_heads[msg.src_id] = now_s
        elif event in (Event.RX_HANDOFF, Event.RX_MERGE):
            ts.known_heads.pop(msg.src_id, None)  # it stopped being head
        self._dispatch(ts, event, msg, now_s)
        return self._flush()

    def on_bytes(self, data: bytes, now_s: float, link_ok: bool = True) -> list[Output]:
        """Decode and handle a frame; a malformed one is counted in ``dropped`` and ignored."""
        try:
            msg = decode_cluster_message(data)
        except WireError:
            self.dropped["malformed"] += 1
            return []
        return self.on_message(msg, now_s, link_ok)

    def on_tick(self, now_s: float) -> list[Output]:
        """Fire every timer due at ``now_s`` (call at least every few tens of ms, or at next_deadline_s())."""
        self._clock(now_s)
        for tid in sorted(self._targets):
            ts = self._targets[tid]
            for _ in range(4 * len(_TIMER_EVENTS)):  # a fired timer is re-armed in the future: bounded
                due = [(t, ev.value, ev) for ev, t in ts.timers.items() if t <= now_s]
                if not due:
                    break
                _, _, ev = min(due)
                del ts.timers[ev]
                if ev is Event.LOST:
                    self._lose(ts, now_s)
                else:
                    self._dispatch(ts, ev, None, now_s)
        return self._flush()

    def note_member_alive(self, target_id: int, member_id: int, now_s: float) -> None:
        """The head heard from a member some other way (e.g. its measurement): renew its lease."""
        ts = self._targets.get(target_id)
        if ts is not None and ts.state is State.HEAD and member_id in ts.members:
            ts.members[member_id].last_heard_s = max(ts.members[member_id].last_heard_s, now_s)

    # ---- queries ---------------------------------------------------------------------------------
    def targets(self) -> list[int]:
        return sorted(self._targets)

    def state(self, target_id: int) -> State:
        ts = self._targets.get(target_id)
        return ts.state if ts is not None else State.IDLE

    def head_of(self, target_id: int) -> int | None:
        """The head this node follows for ``target_id`` (itself when head), or None."""
        ts = self._targets.get(target_id)
        if ts is None:
            return None
        if ts.state is State.HEAD:
            return self.node_id
        if ts.state is State.MEMBER:
            return ts.head_id
        return None

    def view(self, target_id: int) -> TargetView:
        ts = self._targets.get(target_id)
        if ts is None:
            return TargetView(State.IDLE, None, 0, frozenset(), 0.0)
        members = frozenset(ts.members) if ts.state in (State.HEAD, State.HANDING_OFF) else frozenset()
        target_head = ts.head_id if ts.state in (State.JOINING, State.MEMBER, State.MERGING) else None
        return TargetView(ts.state, self.node_id if ts.state is State.HEAD else target_head, ts.epoch,
                          members, ts.criterion)

    def next_deadline_s(self) -> float | None:
        """Earliest pending timer over all targets (for event-driven callers), or None."""
        deadlines = [t for ts in self._targets.values() for t in ts.timers.values()]
        return min(deadlines) if deadlines else None

    # ---- engine ----------------------------------------------------------------------------------
    def _clock(self, now_s: float) -> None:
        if not isinstance(now_s, int | float) or not math.isfinite(now_s):
            raise InputError(f"now_s: expected a finite time in seconds, got {now_s!r}")
        if now_s < self._now_s:
            raise InputError(f"now_s went backwards: {now_s} after {self._now_s} (node {self.node_id})")
        self._now_s = now_s

    def _target(self, target_id: int) -> _Target:
        ts = self._targets.get(target_id)
        if ts is None:
            ok = isinstance(target_id, int) and not isinstance(target_id, bool)
            if not ok or not 0 <= target_id <= MAX_TARGET_ID:
                raise InputError(f"target_id: expected an integer in 0..{MAX_TARGET_ID}, got {target_id!r}")
            ts = self._targets[target_id] = _Target(target_id)
        return ts

    def _lose(self, ts: _Target, now_s: float) -> None:
        ts.seeing = False
        ts.timers.pop(Event.LOST, None)
        self._dispatch(ts, Event.LOST, None, now_s)

    def _flush(self) -> list[Output]:
        out, self._out = self._out, []
        return out

    def _dispatch(self, ts: _Target, event: Event, msg: ClusterMessage | None, now_s: float) -> None:
        for row in _TABLE.get((ts.state, event), ()):
            if row.guard is None or getattr(self, "_g_" + row.guard)(ts, msg, now_s):
                old_state, old_head = ts.state, self.head_of(ts.target_id)
                if row.next is not ts.state:
                    lost = ts.timers.get(Event.LOST)
                    ts.timers.clear()
                    if lost is not None:
                        ts.timers[Event.LOST] = lost
                    ts.state = row.next
                if row.action is not None:
                    getattr(self, "_a_" + row.action)(ts, msg, now_s)
                new_head = self.head_of(ts.target_id)
                if ts.state is not old_state or new_head != old_head:
                    self._out.append(RoleChanged(ts.target_id, old_state, ts.state, new_head, now_s))
                return
        if event not in (Event.DETECT, Event.LOST):
            self.dropped["ignored"] += 1

    # ---- helpers ---------------------------------------------------------------------------------
    def _send(self, msg: ClusterMessage, to: int | None = None) -> None:
        self._out.append(Send(msg, to))

    def _beacon(self, ts: _Target, now_s: float) -> None:
        ts.last_beacon_s = now_s
        self._send(HeadAnnounce(self.node_id, ts.target_id, ts.epoch, ts.rank, min(len(ts.members), 255)))

    def _elect(self, ts: _Target, now_s: float) -> None:
        ts.rivals.clear()
        ts.reasserted = False
        self._send(Elect(self.node_id, ts.target_id, ts.criterion))
        jitter = self.params.elect_jitter_s * self._rng.random()
        ts.timers[Event.ELECT_TIMEOUT] = now_s + self.params.elect_s + jitter

    def _join(self, ts: _Target, head_id: int, now_s: float, *, first: bool) -> None:
        if first or head_id != ts.head_id:
            ts.attempts = 0
        ts.head_id = head_id
        ts.attempts += 1
        self._send(Join(self.node_id, ts.target_id, head_id, ts.criterion), to=head_id)
        ts.timers[Event.JOIN_TIMEOUT] = now_s + self.params.join_retry_s

    def _start_head(self, ts: _Target, epoch: int, now_s: float) -> None:
        ts.epoch = epoch % (MAX_EPOCH + 1)
        ts.rank = ts.criterion
        ts.members = {}
        ts.absorbed = set()
        ts.head_id = None
        self._beacon(ts, now_s)
        ts.timers[Event.HEARTBEAT_DUE] = now_s + self.params.heartbeat_s

    def _pick_successor(self, ts: _Target) -> int | None:
        options = [(_rank(m.criterion, mid), mid) for mid, m in ts.members.items() if mid not in ts.tried]
        return max(options)[1] if options else None

    def _new_transfer(self, ts: _Target) -> None:
        self._transfers = (self._transfers + 1) & 0xFFFF
        ts.transfer_id = self._transfers
        ts.attempts = 0

    def _send_handoff(self, ts: _Target, now_s: float) -> None:
        assert ts.successor is not None
        ts.attempts += 1
        self._send(Handoff(self.node_id, ts.target_id, ts.successor, (ts.epoch + 1) % (MAX_EPOCH + 1),
                           ts.transfer_id, ts.payload))
        ts.timers[Event.HANDOFF_TIMEOUT] = now_s + self.params.handoff_retry_s

    def _next_successor(self, ts: _Target, now_s: float) -> None:
        ts.successor = self._pick_successor(ts)
        ts.tried.add(ts.successor)  # type: ignore[arg-type]
        self._new_transfer(ts)  # a late ack from an earlier successor no longer matches
        self._send_handoff(ts, now_s)

    def _send_merge(self, ts: _Target, now_s: float) -> None:
        assert ts.head_id is not None
        ts.attempts += 1
        self._send(Merge(self.node_id, ts.target_id, ts.head_id, ts.transfer_id, ts.criterion, ts.payload))
        ts.timers[Event.MERGE_TIMEOUT] = now_s + self.params.merge_retry_s

    def _payload(self, ts: _Target) -> bytes:
        return bytes(self._state_provider(ts.target_id)) if self._state_provider is not None else b""

    def _lists(self, msg: ClusterMessage | None) -> bool:
        return isinstance(msg, Heartbeat) and self.node_id in msg.members

    # ---- guards ----------------------------------------------------------------------------------
    def _g_fresh_head_known(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return any(now_s - t <= self.params.head_silent_s for t in ts.known_heads.values())

    def _g_lists_me(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return self._lists(msg)

    def _g_names_me(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.dst_id == self.node_id

    def _g_sender_outranks_me(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return _rank(msg.criterion, msg.src_id) > _rank(ts.criterion, self.node_id)

    def _g_i_rank_first(self, ts: _Target, msg: Any, now_s: float) -> bool:
        mine = _rank(ts.criterion, self.node_id)
        return all(_rank(c, nid) < mine for nid, c in ts.rivals.items())

    def _g_from_head(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.head_id

    def _g_from_head_lists_me(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.head_id and self._lists(msg)

    def _g_from_head_to_other(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.head_id and msg.dst_id != self.node_id

    def _g_from_head_names_me(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.head_id and msg.dst_id == self.node_id

    def _g_from_head_not_dropping_me(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.head_id and (isinstance(msg, HeadAnnounce) or self._lists(msg))

    def _g_names_me_with_room(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.dst_id == self.node_id and (msg.src_id in ts.members
                                               or len(ts.members) < self.params.max_members)

    def _g_join_retries_left(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return ts.attempts < self.params.join_retries

    def _g_has_members(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return bool(ts.members)

    def _g_member_or_room(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id in ts.members or len(ts.members) < self.params.max_members

    def _g_better_head_with_room(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return (_rank(msg.criterion, msg.src_id) > _rank(ts.rank, self.node_id)
                and self._g_sender_has_room(ts, msg, now_s))

    def _g_sender_has_room(self, ts: _Target, msg: Any, now_s: float) -> bool:
        n = msg.n_members if isinstance(msg, HeadAnnounce) else len(msg.members)
        return n < self.params.max_members or self._lists(msg)  # a full head would refuse: do not ask it

    def _g_from_successor(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.successor

    def _g_acks_my_transfer(self, ts: _Target, msg: Any, now_s: float) -> bool:
        peer = ts.successor if ts.state is State.HANDING_OFF else ts.head_id
        return msg.src_id == peer and msg.transfer_id == ts.transfer_id

    def _g_from_successor_others_left(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return msg.src_id == ts.successor and self._g_others_left(ts, msg, now_s)

    def _g_handoff_retries_left(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return ts.attempts < self.params.handoff_retries

    def _g_others_left(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return any(mid not in ts.tried for mid in ts.members)

    def _g_merge_retries_left(self, ts: _Target, msg: Any, now_s: float) -> bool:
        return ts.attempts < self.params.merge_retries

    # ---- actions ---------------------------------------------------------------------------------
    def _a_join_known_head(self, ts: _Target, msg: Any, now_s: float) -> None:
        head = max(ts.known_heads, key=lambda h: (ts.known_heads[h], -h))
        self._join(ts, head, now_s, first=True)

    def _a_start_election(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.head_id = None
        self._elect(ts, now_s)

    def _a_refuse_membership(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send(Leave(self.node_id, ts.target_id, msg.src_id), to=msg.src_id)

    def _a_refuse_handoff(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send(Leave(self.node_id, ts.target_id, msg.src_id), to=msg.src_id)

    def _a_join_sender(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._join(ts, msg.src_id, now_s, first=True)

    def _a_take_over(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send(HandoffAck(self.node_id, ts.target_id, msg.src_id, msg.transfer_id), to=msg.src_id)
        self._start_head(ts, msg.epoch, now_s)
        ts.absorbed.add((msg.src_id, msg.transfer_id, "handoff"))
        self._out.append(StateReceived(ts.target_id, msg.src_id, "handoff", msg.payload))

    def _a_note_rival(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.rivals[msg.src_id] = msg.criterion

    def _a_reassert(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.rivals[msg.src_id] = msg.criterion
        if not ts.reasserted:
            ts.reasserted = True
            self._send(Elect(self.node_id, ts.target_id, ts.criterion))

    def _a_become_head(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._start_head(ts, 0, now_s)

    def _a_new_round(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._elect(ts, now_s)

    def _a_leave_head(self, ts: _Target, msg: Any, now_s: float) -> None:
        if ts.head_id is not None:
            self._send(Leave(self.node_id, ts.target_id, ts.head_id), to=ts.head_id)
        ts.head_id = None

    def _a_become_member(self, ts: _Target, msg: Any, now_s: float) -> None:
        if isinstance(msg, JoinAck | Heartbeat):
            ts.epoch = msg.epoch  # the cluster's epoch, as the head tells it
        ts.timers[Event.HEAD_SILENT] = now_s + self.params.head_silent_s
        ts.timers[Event.REFRESH_DUE] = now_s + self.params.member_refresh_s

    def _a_follow_successor(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._join(ts, msg.dst_id, now_s, first=True)

    def _a_resend_join(self, ts: _Target, msg: Any, now_s: float) -> None:
        assert ts.head_id is not None
        self._join(ts, ts.head_id, now_s, first=False)

    def _a_rejoin(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._join(ts, msg.src_id, now_s, first=True)

    def _a_heard_head(self, ts: _Target, msg: Any, now_s: float) -> None:
        if isinstance(msg, JoinAck | Heartbeat | HeadAnnounce):
            ts.epoch = msg.epoch
        ts.timers[Event.HEAD_SILENT] = now_s + self.params.head_silent_s

    def _a_refresh_lease(self, ts: _Target, msg: Any, now_s: float) -> None:
        assert ts.head_id is not None
        self._send(Join(self.node_id, ts.target_id, ts.head_id, ts.criterion, refresh=True), to=ts.head_id)
        ts.timers[Event.REFRESH_DUE] = now_s + self.params.member_refresh_s

    def _a_hand_off(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.payload = self._payload(ts)
        ts.tried = set()
        self._next_successor(ts, now_s)

    def _a_dissolve(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.members = {}

    def _a_send_heartbeat(self, ts: _Target, msg: Any, now_s: float) -> None:
        horizon = now_s - self.params.member_timeout_s
        ts.members = {mid: m for mid, m in ts.members.items() if m.last_heard_s >= horizon}
        ts.last_beacon_s = now_s
        self._send(Heartbeat(self.node_id, ts.target_id, ts.epoch, ts.rank, tuple(sorted(ts.members))))
        ts.timers[Event.HEARTBEAT_DUE] = now_s + self.params.heartbeat_s

    def _a_accept_member(self, ts: _Target, msg: Any, now_s: float) -> None:
        known = msg.src_id in ts.members
        ts.members[msg.src_id] = _Member(msg.criterion, now_s)
        if not (known and msg.refresh):
            self._send(JoinAck(self.node_id, ts.target_id, msg.src_id, ts.epoch), to=msg.src_id)

    def _a_refuse_join(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send(JoinNack(self.node_id, ts.target_id, msg.src_id, NACK_FULL), to=msg.src_id)

    def _a_remove_member(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.members.pop(msg.src_id, None)

    def _a_answer_beacon(self, ts: _Target, msg: Any, now_s: float) -> None:
        if now_s - ts.last_beacon_s >= self.params.beacon_min_interval_s:
            self._beacon(ts, now_s)

    def _a_refuse_and_answer(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._a_refuse_membership(ts, msg, now_s)
        self._a_answer_beacon(ts, msg, now_s)

    def _a_yield_to_sender(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.payload = self._payload(ts)
        ts.members = {}
        ts.head_id = msg.src_id
        self._new_transfer(ts)
        self._send_merge(ts, now_s)

    def _a_absorb_merge(self, ts: _Target, msg: Any, now_s: float) -> None:
        ts.members[msg.src_id] = _Member(msg.criterion, now_s)
        self._send(HandoffAck(self.node_id, ts.target_id, msg.src_id, msg.transfer_id), to=msg.src_id)
        key = (msg.src_id, msg.transfer_id, "merge")
        if key not in ts.absorbed:
            ts.absorbed.add(key)
            self._out.append(StateReceived(ts.target_id, msg.src_id, "merge", msg.payload))

    def _a_absorb_handoff(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send(HandoffAck(self.node_id, ts.target_id, msg.src_id, msg.transfer_id), to=msg.src_id)
        key = (msg.src_id, msg.transfer_id, "handoff")
        if key not in ts.absorbed:
            ts.absorbed.add(key)
            self._out.append(StateReceived(ts.target_id, msg.src_id, "handoff", msg.payload))

    def _a_handoff_confirmed(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._out.append(StateTransferDone(ts.target_id, "handoff", ts.successor, True))
        self._end_transfer(ts)

    def _a_hand_off_next(self, ts: _Target, msg: Any, now_s: float) -> None:
        if msg is not None:  # the successor refused (LEAVE): it is no member
            ts.members.pop(msg.src_id, None)
        self._next_successor(ts, now_s)

    def _a_resend_handoff(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send_handoff(ts, now_s)

    def _a_handoff_failed(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._out.append(StateTransferDone(ts.target_id, "handoff", ts.successor, False))
        self._end_transfer(ts)

    def _a_abandon_merge(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._out.append(StateTransferDone(ts.target_id, "merge", ts.head_id, False))
        self._a_leave_head(ts, msg, now_s)
        self._end_transfer(ts)

    def _a_merge_confirmed(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._out.append(StateTransferDone(ts.target_id, "merge", ts.head_id, True))
        ts.payload = b""
        self._a_become_member(ts, msg, now_s)

    def _a_merge_failed(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._out.append(StateTransferDone(ts.target_id, "merge", ts.head_id, False))
        ts.payload = b""
        self._a_start_election(ts, msg, now_s)

    def _a_resume_head(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._out.append(StateTransferDone(ts.target_id, "merge", ts.head_id, False))
        ts.payload = b""
        ts.head_id = None
        ts.absorbed = set()
        self._beacon(ts, now_s)  # its former members, refused by the winner too, find it again
        ts.timers[Event.HEARTBEAT_DUE] = now_s + self.params.heartbeat_s

    def _a_resend_merge(self, ts: _Target, msg: Any, now_s: float) -> None:
        self._send_merge(ts, now_s)

    def _end_transfer(self, ts: _Target) -> None:
        ts.payload = b""
        ts.successor = None
        ts.tried = set()
        ts.members = {}


# ---------------------------------------------------------------------------------------------------
# Docs generated from the table


def _label(row: Transition) -> str:
    text = row.event.value
    if row.guard:
        text += f" [{row.guard}]"
    if row.action:
        text += f" / {row.action}"
    return text


def transition_diagram(*, compact: bool = False) -> str:
    """Mermaid ``stateDiagram-v2`` text of TRANSITIONS: one edge per row, self-loops included; or, with
    ``compact``, one edge per pair of different states labelled with the events that take it."""
    lines = ["stateDiagram-v2", f"    [*] --> {State.IDLE.value}"]
    if not compact:
        for row in TRANSITIONS:
            lines.append(f"    {row.state.value} --> {row.next.value}: {_label(row)}")
        return "\n".join(lines) + "\n"
    edges: dict[tuple[State, State], list[str]] = {}
    for row in TRANSITIONS:
        if row.next is not row.state:
            events = edges.setdefault((row.state, row.next), [])
            if row.event.value not in events:
                events.append(row.event.value)
    for (a, b), events in edges.items():
        lines.append(f"    {a.value} --> {b.value}: {', '.join(events)}")
    return "\n".join(lines) + "\n"


def transition_table_markdown() -> str:
    """The full table as Markdown, rows in the order the engine tries them, with guard/action meanings."""
    out = ["| state | event | guard | action | next |", "|---|---|---|---|---|"]
    for row in TRANSITIONS:
        guard = f"`{row.guard}`: {GUARDS[row.guard]}" if row.guard else "—"
        action = f"`{row.action}`: {ACTIONS[row.action]}" if row.action else "—"
        out.append(f"| {row.state.value} | {row.event.value} | {guard} | {action} | {row.next.value} |")
    return "\n".join(out) + "\n"


OVERVIEW_BEGIN = "<!-- BEGIN GENERATED: overview_diagram -->"
OVERVIEW_END = "<!-- END GENERATED: overview_diagram -->"
DIAGRAM_BEGIN = "<!-- BEGIN GENERATED: transition_diagram -->"
DIAGRAM_END = "<!-- END GENERATED: transition_diagram -->"
TABLE_BEGIN = "<!-- BEGIN GENERATED: transition_table -->"
TABLE_END = "<!-- END GENERATED: transition_table -->"


def generated_sections() -> dict[tuple[str, str], str]:
    """What docs/clustering.md holds between each pair of markers."""
    return {
        (OVERVIEW_BEGIN, OVERVIEW_END): "```mermaid\n" + transition_diagram(compact=True) + "```\n",
        (DIAGRAM_BEGIN, DIAGRAM_END): "```mermaid\n" + transition_diagram() + "```\n",
        (TABLE_BEGIN, TABLE_END): transition_table_markdown(),
    }


def render_doc(text: str) -> str:
    """``text`` with every generated section replaced by the current rendering of TRANSITIONS."""
    for (begin, end), body in generated_sections().items():
        i, j = text.find(begin), text.find(end)
        if i < 0 or j < i:
            raise InputError(f"expected the markers {begin!r} … {end!r} in the document")
        text = text[: i + len(begin)] + "\n" + body + text[j:]
    return text


def _main(argv: list[str] | None = None) -> int:
    import argparse
    import pathlib

    parser = argparse.ArgumentParser(
        prog="python -m camnet.node.clustering",
        description="Print the clustering protocol's diagram, or rewrite a doc's generated sections. "
                    "Example: python -m camnet.node.clustering --write docs/clustering.md")
    parser.add_argument("--write", metavar="DOC", help="rewrite the generated sections of DOC in place")
    args = parser.parse_args(argv)
    if args.write:
        path = pathlib.Path(args.write)
        path.write_text(render_doc(path.read_text(encoding="utf-8")), encoding="utf-8")
    else:
        print(transition_diagram(), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
