"""The Zenoh transport: one brain's one-hop broadcast and unicast over Eclipse Zenoh (docs/keyspace.md).

`ZenohNode` is a daemon's presence on the network: its liveliness token, the other nodes' tokens, the byte and
energy counts. `ZenohNode.endpoint(brain)` gives one brain its `Transport`: every broadcast goes on one of the
node's keys for that brain and channel, and a neighbour receives it only if it holds a subscription on that key,
so traffic nobody wants (a cluster member with its receivers off, a neighbour's sightings a node has no use for)
is not delivered at all. Neighbours are the nodes present, optionally restricted to a configured list.

Bytes are counted on both sides as payload + a configurable per-message overhead, and converted to energy with
the simulator's first-order radio model (camnet.transport.memory.tx_energy_j / rx_energy_j).

Zenoh routers linked in a graph with cycles deliver a sample more than once while their link state converges (a
router joining, restarting or leaving; docs/daemon.md, "Topology"). Every put carries an 8-byte attachment, the
sender's incarnation (random per process start) and a sequence number per key; the receiver drops a (key,
incarnation, sequence) it has seen (`Dedupe`) and counts it in `duplicates_dropped`, not in the bits, messages
and energy. A sample without that attachment (an outside client's) is taken as it comes.

Zenoh's callback subscribers run on Zenoh's threads: they only append to queues that `receive()` drains on the
daemon's thread. A process holding callback subscribers never exits unless the session is closed, so the owner
must call `close()` in a `finally` (docs/daemon.md).
"""

from __future__ import annotations

import contextlib
import json
import secrets
import struct
import threading
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field

from camnet.errors import ConfigError
from camnet.transport.base import Interest, Received, Transport, TransportStats
from camnet.transport.memory import RadioConfig, rx_energy_j, tx_energy_j


@dataclass(frozen=True)
class KeySpace:
    """Zenoh key expressions of one network (docs/keyspace.md)."""

    network: str

    def __post_init__(self) -> None:
        if not self.network or any(ch in self.network for ch in "/*$?#@ "):
            raise ConfigError(f"network name must be non-empty without '/', '*', '$', '?', '#', '@' or spaces, "
                              f"found {self.network!r}", where="node.network")

    @property
    def root(self) -> str:
        return f"camnet/{self.network}"

    def bcast(self, node: int | str, brain: str, channel: str) -> str:
        return f"{self.root}/{node}/{brain}/{channel}"

    def ucast(self, dst: int | str, brain: str, src: int | str) -> str:
        return f"{self.root}/{dst}/{brain}/u/{src}"

    def alive(self, node: int | str) -> str:
        return f"{self.root}/alive/{node}"

    def seen(self, node: int | str) -> str:
        return f"{self.root}/{node}/seen"

    def status(self, node: int | str) -> str:
        return f"{self.root}/{node}/status"


# the attachment of every put: the sender's incarnation (u32, random per process start) and the sequence number of
# the put on its key (u32, from 0), little-endian
TAG = struct.Struct("<II")
SEQ_WINDOW = 256  # sequence numbers behind the newest one that a receiver remembers per (key, incarnation)
INCARNATIONS_KEPT = 4  # per key: a restarted sender's late duplicates of its previous runs are still recognised
_U32 = 0xFFFFFFFF


@dataclass
class ZenohStats(TransportStats):
    """The transport's counts plus what only Zenoh has: duplicates dropped, and messages by key (relative to the
    network's root, e.g. `3/calib/m`, `0/calib/u/3`: sent on this node's keys, received after the duplicates are
    dropped), which `tests/bench/bench_demo_delivery.py` compares across the nodes."""

    duplicates_dropped: int = 0
    messages_sent_by_key: dict[str, int] = field(default_factory=dict)
    messages_received_by_key: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {**super().to_dict(), "duplicates_dropped": self.duplicates_dropped,
                "messages_sent_by_key": dict(self.messages_sent_by_key),
                "messages_received_by_key": dict(self.messages_received_by_key)}

    @classmethod
    def from_dict(cls, d: dict) -> ZenohStats:
        """What `to_dict` wrote (a missing key counts from zero)."""
        s = cls()
        for k in ("bits_sent", "bits_received", "messages_sent", "messages_received", "duplicates_dropped"):
            setattr(s, k, int(d.get(k, 0)))
        for k in ("energy_tx_j", "energy_rx_j"):
            setattr(s, k, float(d.get(k, 0.0)))
        for k in ("by_kind_bits_sent", "by_kind_bits_received", "messages_sent_by_key", "messages_received_by_key"):
            setattr(s, k, {str(a): int(b) for a, b in d.get(k, {}).items()})
        return s


class SeqWindow:
    """The sequence numbers seen of one sender's incarnation on one key: the newest, and a bit for each of the
    SEQ_WINDOW before it (bit b: newest − b seen), so samples that overtake each other on two routes are each taken
    once. A number older than the window cannot be told from a duplicate and is dropped (as IPsec's anti-replay
    window does); routes reorder by milliseconds, the window spans SEQ_WINDOW messages of one key."""

    __slots__ = ("mask", "newest")

    def __init__(self, seq: int) -> None:
        self.newest = seq
        self.mask = 1

    def take(self, seq: int) -> bool:
        """True the first time `seq` is seen (and remember it); False for a duplicate."""
        ahead = (seq - self.newest) & _U32
        if 0 < ahead < 1 << 31:  # newer (modulo 2^32: a sequence wraps after 4·10⁹ puts)
            self.mask = ((self.mask << ahead) | 1) & ((1 << SEQ_WINDOW) - 1) if ahead < SEQ_WINDOW else 1
            self.newest = seq
            return True
        behind = (self.newest - seq) & _U32
        if behind >= SEQ_WINDOW:
            return False
        bit = 1 << behind
        if self.mask & bit:
            return False
        self.mask |= bit
        return True


class Dedupe:
    """Which tagged samples were seen, per key and sender incarnation (the INCARNATIONS_KEPT latest of each key).
    Keys are bounded by the network: its nodes × brains × channels, and the unicast keys between neighbours."""

    def __init__(self) -> None:
        self._seen: dict[str, OrderedDict[int, SeqWindow]] = {}

    def take(self, key: str, attachment: bytes | None) -> bool:
        """True to deliver: first sight of (key, incarnation, sequence), or a sample without camnet's tag."""
        if attachment is None or len(attachment) != TAG.size:
            return True
        incarnation, seq = TAG.unpack(attachment)
        runs = self._seen.setdefault(key, OrderedDict())
        w = runs.get(incarnation)
        if w is None:
            runs[incarnation] = SeqWindow(seq)
            while len(runs) > INCARNATIONS_KEPT:
                runs.popitem(last=False)
            return True
        runs.move_to_end(incarnation)
        return w.take(seq)


def zenoh_config(*, config_file: str | None = None, mode: str | None = None, listen: list[str] | None = None,
                 connect: list[str] | None = None, lease_ms: int | None = None, where: str = "zenoh"):
    """A zenoh.Config: the JSON5 file passed through as is, then camnet's few overrides. Multicast scouting and
    gossip are always off (neighbours are configured endpoints; gossip would build a full mesh)."""
    import zenoh

    try:
        cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    except Exception as e:  # zenoh raises ZError with the parser's message
        raise ConfigError(f"cannot read Zenoh config: {e}", where=config_file or where) from None

    def put(key: str, value) -> None:
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as e:
            raise ConfigError(f"Zenoh rejected {key} = {value!r}: {e}", where=where) from None

    if mode is not None:
        if mode not in ("peer", "client", "router"):
            raise ConfigError(f"zenoh.mode must be peer, client or router, found {mode!r}", where=where)
        put("mode", mode)
    if listen is not None:
        put("listen/endpoints", list(listen))
    if connect is not None:
        put("connect/endpoints", list(connect))
    if lease_ms is not None:
        put("transport/link/tx/lease", int(lease_ms))
    put("scouting/multicast/enabled", False)
    put("scouting/gossip/enabled", False)
    put("scouting/delay", 0)
    _check_enrolled(cfg, where)
    return cfg


def _check_enrolled(cfg, where: str) -> None:
    """A config with mutual TLS on (an enrolled node, docs/security.md) links over tls/ only: a tcp/ connect
    would reach a router nobody authenticated, a tcp/ listener would accept anyone (the ACL denies them, but a
    client runs no ACL)."""
    def get(key: str):
        try:
            return json.loads(cfg.get_json(key))
        except Exception:  # an unset key
            return None

    if get("transport/link/tls/enable_mtls") is not True:
        return
    mode = get("mode") or "peer"
    for key in ("listen/endpoints", "connect/endpoints"):
        eps = get(key) or []
        if isinstance(eps, dict):  # Zenoh's per-mode form: {router: [...], peer: [...], client: [...]}
            eps = eps.get(mode) or []
        bad = [e for e in eps if not str(e).startswith(("tls/", "quic/"))]
        if bad:
            raise ConfigError(f"mutual TLS is on (transport/link/tls/enable_mtls), so {key.split('/')[0]} takes "
                              f"tls/ endpoints only, found {', '.join(map(str, bad))}", where=where)


def open_session(cfg, where: str = "zenoh"):
    import zenoh

    try:
        return zenoh.open(cfg)
    except Exception as e:
        raise ConfigError(f"cannot open the Zenoh session: {e}", where=where) from None


class ZenohNode:
    """A node's presence on a Zenoh session (the session is the caller's; `close()` closes it too).

    `clock()` gives the body's clock (seconds) for arrival times. `allowed` restricts neighbours to a set (a
    configured one-hop list, or the neighbours discovered from sightings: `set_allowed`; None: every present
    node). Bits and energy of every endpoint go into one `stats`. The node's sighting digests go on its `seen`
    key, and everyone's are heard on one wildcard subscription (`digests()`)."""

    def __init__(self, session, network: str, node_id: int, *, clock: Callable[[], float],
                 allowed: set[int] | None = None, overhead_bytes: int = 0, radio: RadioConfig | None = None,
                 range_m: float | None = None, stats: ZenohStats | None = None) -> None:
        if overhead_bytes < 0:
            raise ConfigError(f"overhead_bytes must be ≥ 0, found {overhead_bytes}", where="radio.overhead_bytes")
        self.session = session
        self.keys = KeySpace(network)
        self.node_id = int(node_id)
        self.clock = clock
        self.allowed = None if allowed is None else {int(a) for a in allowed} - {self.node_id}
        self.overhead_bytes = int(overhead_bytes)
        self.radio = radio or RadioConfig()
        self.range_m = float(range_m if range_m is not None else self.radio.range_m)
        self.stats = stats if stats is not None else ZenohStats()
        self.lock = threading.Lock()
        self.incarnation = secrets.randbits(32)  # a restarted sender is a new run, not duplicates of the old one
        self._seq: dict[str, int] = {}  # next sequence number per key this node puts on
        self._dedupe = Dedupe()
        self.arrived = threading.Event()  # set on every arrival: the body can wait on it
        self._present: set[int] = set()
        self._endpoints: list[ZenohTransport] = []
        self._closed = False
        self._token = session.liveliness().declare_token(self.keys.alive(self.node_id))
        self._live_sub = session.liveliness().declare_subscriber(self.keys.alive("*"), self._on_live, history=True)
        self._digests: deque[bytes] = deque()
        self._seen_pub = None
        self._seen_sub = None

    def share_sightings(self) -> None:
        """Publish and hear sighting digests (neighbour discovery on a LAN)."""
        if self._seen_pub is None:
            self._seen_pub = self.session.declare_publisher(self.keys.seen(self.node_id))
            self._seen_sub = self.session.declare_subscriber(self.keys.seen("*"), self._on_digest)

    def _on_digest(self, sample) -> None:
        key_expr = str(sample.key_expr)
        key = key_expr.rsplit("/", 2)
        if len(key) == 3 and key[1] == str(self.node_id):
            return
        payload = sample.payload.to_bytes()
        with self.lock:
            if not self.accept(key_expr, sample, len(payload)):
                return
            self._digests.append(payload)
        self.arrived.set()

    def publish_digest(self, payload: bytes) -> None:
        self.put(self._seen_pub, self.keys.seen(self.node_id), payload, "sighting_digest")

    # -- tagging and counting -----------------------------------------------------------------------
    def _rel(self, key: str) -> str:
        return key[len(self.keys.root) + 1:] if key.startswith(self.keys.root + "/") else key

    def put(self, publisher, key: str, payload: bytes, kind: str) -> None:
        """Put `payload` on `key` (through `publisher`, or the session's put when None) with the tag, and count it.
        The tag's 8 bytes are not counted: `radio.overhead_bytes` stands for a radio frame's header, which carries
        a sequence number of its own (docs/daemon.md, "Radio-power budget")."""
        rel = self._rel(key)
        with self.lock:
            seq = self._seq.get(rel, 0)
            self._seq[rel] = (seq + 1) & _U32
        tag = TAG.pack(self.incarnation, seq)
        if publisher is None:
            self.session.put(key, payload, attachment=tag)
        else:
            publisher.put(payload, attachment=tag)
        self.count_tx(len(payload), kind, rel)

    def accept(self, key: str, sample, nbytes: int) -> bool:
        """(holding the lock) Count an arrival and say whether to deliver it: a duplicate is counted in
        `duplicates_dropped` only."""
        att = sample.attachment
        rel = self._rel(key)
        if not self._dedupe.take(rel, None if att is None else att.to_bytes()):
            self.stats.duplicates_dropped += 1
            return False
        self.count_rx(nbytes, rel)
        return True

    def digests(self) -> list[bytes]:
        with self.lock:
            out = list(self._digests)
            self._digests.clear()
        return out

    def set_allowed(self, allowed: set[int]) -> None:
        """The neighbours may be these (of the nodes present): the endpoints see the difference as presence."""
        allowed = {int(a) for a in allowed} - {self.node_id}
        with self.lock:
            before = {p for p in self._present if self.is_neighbour(p)}
            self.allowed = allowed
            after = {p for p in self._present if self.is_neighbour(p)}
            for ep in self._endpoints:
                ep._presence.extend([(False, p) for p in sorted(before - after)]
                                    + [(True, p) for p in sorted(after - before)])

    def endpoint(self, brain: str) -> ZenohTransport:
        ep = ZenohTransport(self, brain)
        with self.lock:
            self._endpoints.append(ep)
            ep._presence.extend((True, p) for p in sorted(self._present) if self.is_neighbour(p))
        return ep

    def is_neighbour(self, peer: int) -> bool:
        return self.allowed is None or peer in self.allowed

    def present(self) -> set[int]:
        with self.lock:
            return set(self._present)

    def neighbours(self) -> set[int]:
        return {p for p in self.present() if self.is_neighbour(p)}

    def _on_live(self, sample) -> None:
        import zenoh

        peer = _last_int(str(sample.key_expr))
        if peer is None or peer == self.node_id:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self.lock:
            (self._present.add if up else self._present.discard)(peer)
            if self.is_neighbour(peer):
                for ep in self._endpoints:
                    ep._presence.append((up, peer))
        self.arrived.set()

    def count_rx(self, nbytes: int, rel_key: str = "") -> None:
        """(holding the lock)"""
        nbits = 8 * (nbytes + self.overhead_bytes)
        s = self.stats
        s.bits_received += nbits
        s.messages_received += 1
        s.energy_rx_j += rx_energy_j(self.radio, nbits)
        if rel_key:
            s.messages_received_by_key[rel_key] = s.messages_received_by_key.get(rel_key, 0) + 1

    def count_tx(self, nbytes: int, kind: str, rel_key: str = "") -> None:
        nbits = 8 * (nbytes + self.overhead_bytes)
        s = self.stats
        with self.lock:
            s.bits_sent += nbits
            s.messages_sent += 1
            if rel_key:
                s.messages_sent_by_key[rel_key] = s.messages_sent_by_key.get(rel_key, 0) + 1
            # a broadcast is sent at the power that reaches the configured range; so is a unicast (on a LAN the
            # distance to the receiver is unknown, so the range is the bound)
            s.energy_tx_j += tx_energy_j(self.radio, nbits, self.range_m)
            if kind:
                s.by_kind_bits_sent[kind] = s.by_kind_bits_sent.get(kind, 0) + nbits

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.session.close()


class ZenohTransport(Transport):
    """One brain's endpoint (made by `ZenohNode.endpoint`). `set_interest(wants)` decides the broadcast
    subscriptions; call `refresh_interest()` after the answers may have changed."""

    def __init__(self, node: ZenohNode, brain: str) -> None:
        self.node = node
        self.brain = brain
        self.node_id = node.node_id
        self.stats = node.stats
        self.keys = node.keys
        self.wanted: Interest = lambda peer, ch: True
        self.channels: tuple[str, ...] = ()
        self._inbox: deque[Received] = deque()
        self._presence: deque[tuple[bool, int]] = deque()
        self._subs: dict[tuple[int, str], object] = {}
        self._pubs: dict[str, object] = {}
        self._ucast_sub = node.session.declare_subscriber(self.keys.ucast(self.node_id, brain, "*"), self._on_ucast)

    def declare_channels(self, channels: tuple[str, ...]) -> None:
        """The brain's broadcast channels: a publisher each, and what `refresh_interest` subscribes to."""
        self.channels = tuple(channels)
        for ch in channels:
            if ch not in self._pubs:
                self._pubs[ch] = self.node.session.declare_publisher(self.keys.bcast(self.node_id, self.brain, ch))

    # -- Zenoh threads: only queue ------------------------------------------------------------------
    def _on_data(self, src: int, sample, key: str) -> None:
        payload = sample.payload.to_bytes()
        with self.node.lock:
            if not self.node.accept(key, sample, len(payload)):
                return
            self._inbox.append(Received(src, payload, self.node.clock()))
        self.node.arrived.set()

    def _on_ucast(self, sample) -> None:
        key = str(sample.key_expr)
        src = _last_int(key)
        if src is None or src == self.node_id:
            return
        self._on_data(src, sample, key)

    # -- Transport ----------------------------------------------------------------------------------
    def broadcast(self, payload: bytes, *, kind: str = "", channel: str = "") -> None:
        pub = self._pubs.get(channel)
        if pub is None:
            raise ConfigError(f"brain {self.brain!r} has no broadcast channel {channel!r} (declared: "
                              f"{', '.join(self.channels) or 'none'})")
        self.node.put(pub, self.keys.bcast(self.node_id, self.brain, channel), payload, kind)

    def unicast(self, dst: int, payload: bytes, *, kind: str = "") -> None:
        self.node.put(None, self.keys.ucast(int(dst), self.brain, self.node_id), payload, kind)

    def receive(self) -> list[Received]:
        with self.node.lock:
            out = list(self._inbox)
            self._inbox.clear()
            self.node.arrived.clear()
        return out

    def presence_changes(self) -> list[tuple[bool, int]]:
        with self.node.lock:
            out = list(self._presence)
            self._presence.clear()
        return out

    def neighbours(self) -> set[int]:
        return self.node.neighbours()

    def subscriptions(self) -> list[str]:
        return sorted(self.keys.bcast(p, self.brain, ch) for p, ch in self._subs)

    def set_interest(self, wants: Interest) -> None:
        self.wanted = wants

    def refresh_interest(self) -> None:
        """Hold exactly the broadcast subscriptions the brain wants now."""
        want = {(p, ch) for p in self.neighbours() for ch in self.channels if self.wanted(p, ch)}
        for key in [k for k in self._subs if k not in want]:
            self._subs.pop(key).undeclare()
        for p, ch in sorted(want - set(self._subs)):
            key = self.keys.bcast(p, self.brain, ch)
            self._subs[(p, ch)] = self.node.session.declare_subscriber(
                key, lambda s, p=p, key=key: self._on_data(p, s, key))

    def close(self) -> None:
        self.node.close()


def _last_int(key: str) -> int | None:
    tail = key.rsplit("/", 1)[-1]
    return int(tail) if tail.isdigit() else None
