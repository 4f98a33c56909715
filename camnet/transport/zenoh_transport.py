"""The Zenoh Transport: a node's one-hop broadcast and unicast over Eclipse Zenoh (docs/keyspace.md).

Every message a node broadcasts goes on one of its own keys, by channel (measurements, estimates, cluster
control); a neighbour receives it only if it holds a subscription on that key, so a node that does not need
a channel (a cluster member with its receivers off, a p2p node whose edge is owned by the neighbour) is not
delivered that traffic at all. Neighbours are the nodes present (Zenoh liveliness tokens), optionally
restricted to a configured list of one-hop neighbours.

Bytes are counted on both sides as payload + a configurable per-message overhead, and converted to energy
with the simulator's first-order radio model (camnet.transport.memory.tx_energy_j / rx_energy_j).

Zenoh's callback subscribers run on Zenoh's threads: they only append to a queue that `receive()` drains on
the daemon's thread. A process holding callback subscribers never exits unless the session is closed, so the
owner must call `close()` in a `finally` (docs/daemon.md).
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from camnet.errors import ConfigError
from camnet.transport.base import Received, Transport, TransportStats
from camnet.transport.memory import RadioConfig, rx_energy_j, tx_energy_j

# channel of each output kind (camnet.node.outputs kind labels); anything else rides the estimate channel
CHANNELS = ("m", "e", "c")
_KIND_CHANNEL = {"measurement": "m", "cluster": "c"}


def channel_of(kind: str) -> str:
    if kind in _KIND_CHANNEL:
        return _KIND_CHANNEL[kind]
    if kind.startswith(("protocol:", "cluster")):  # the clustering protocol's kinds (node/cluster_calib.py)
        return "c"
    return "e"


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

    def bcast(self, node: int, channel: str) -> str:
        return f"{self.root}/{node}/{channel}"

    def ucast(self, dst: int, src: int | str) -> str:
        return f"{self.root}/{dst}/u/{src}"

    def alive(self, node: int | str) -> str:
        return f"{self.root}/alive/{node}"

    def status(self, node: int | str) -> str:
        return f"{self.root}/{node}/status"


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
    return cfg


def open_session(cfg, where: str = "zenoh"):
    import zenoh

    try:
        return zenoh.open(cfg)
    except Exception as e:
        raise ConfigError(f"cannot open the Zenoh session: {e}", where=where) from None


class ZenohTransport(Transport):
    """One node's endpoint on a Zenoh session (the session is the caller's; `close()` closes it too).

    `clock()` gives the body's clock (seconds) for arrival times. `allowed` restricts neighbours to a
    configured one-hop list (None: every present node). `wanted(peer, channel)` decides the subscriptions;
    call `sync_subscriptions()` after the answer may have changed.
    """

    def __init__(self, session, network: str, node_id: int, *, clock: Callable[[], float],
                 allowed: set[int] | None = None, overhead_bytes: int = 0, radio: RadioConfig | None = None,
                 range_m: float | None = None, wanted: Callable[[int, str], bool] | None = None,
                 stats: TransportStats | None = None) -> None:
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
        self.wanted = wanted or (lambda peer, ch: True)
        self.stats = stats or TransportStats()
        self._lock = threading.Lock()
        self._inbox: deque[Received] = deque()
        self._presence: deque[tuple[bool, int]] = deque()
        self._present: set[int] = set()
        self._subs: dict[tuple[int, str], object] = {}
        self.arrived = threading.Event()  # set on every arrival: the body can wait on it
        self._closed = False
        self._pubs = {ch: session.declare_publisher(self.keys.bcast(self.node_id, ch)) for ch in CHANNELS}
        self._ucast_sub = session.declare_subscriber(self.keys.ucast(self.node_id, "*"), self._on_ucast)
        self._token = session.liveliness().declare_token(self.keys.alive(self.node_id))
        self._live_sub = session.liveliness().declare_subscriber(self.keys.alive("*"), self._on_live,
                                                                 history=True)

    # -- Zenoh threads: only queue ------------------------------------------------------------------
    def _count_rx(self, nbytes: int) -> None:
        nbits = 8 * (nbytes + self.overhead_bytes)
        s = self.stats
        s.bits_received += nbits
        s.messages_received += 1
        s.energy_rx_j += rx_energy_j(self.radio, nbits)

    def _on_data(self, src: int, sample) -> None:
        payload = sample.payload.to_bytes()
        with self._lock:
            self._count_rx(len(payload))
            self._inbox.append(Received(src, payload, self.clock()))
        self.arrived.set()

    def _on_ucast(self, sample) -> None:
        src = _last_int(str(sample.key_expr))
        if src is None or src == self.node_id:
            return
        self._on_data(src, sample)

    def _on_live(self, sample) -> None:
        import zenoh

        peer = _last_int(str(sample.key_expr))
        if peer is None or peer == self.node_id:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            (self._present.add if up else self._present.discard)(peer)
            self._presence.append((up, peer))
        self.arrived.set()

    # -- Transport ----------------------------------------------------------------------------------
    def _count_tx(self, nbytes: int, kind: str) -> None:
        nbits = 8 * (nbytes + self.overhead_bytes)
        s = self.stats
        with self._lock:
            s.bits_sent += nbits
            s.messages_sent += 1
            # a broadcast is sent at the power that reaches the configured range; so is a unicast (on a LAN
            # the distance to the receiver is unknown, so the range is the bound)
            s.energy_tx_j += tx_energy_j(self.radio, nbits, self.range_m)
            if kind:
                s.by_kind_bits_sent[kind] = s.by_kind_bits_sent.get(kind, 0) + nbits

    def broadcast(self, payload: bytes, *, kind: str = "") -> None:
        self._pubs[channel_of(kind)].put(payload)
        self._count_tx(len(payload), kind)

    def unicast(self, dst: int, payload: bytes, *, kind: str = "") -> None:
        self.session.put(self.keys.ucast(int(dst), self.node_id), payload)
        self._count_tx(len(payload), kind)

    def receive(self) -> list[Received]:
        with self._lock:
            out = list(self._inbox)
            self._inbox.clear()
            self.arrived.clear()
        return out

    def presence_changes(self) -> list[tuple[bool, int]]:
        """(up, peer) for every neighbour that came or went since the last call (filtered by `allowed`)."""
        with self._lock:
            out = [(up, p) for up, p in self._presence if self.allowed is None or p in self.allowed]
            self._presence.clear()
        return out

    def present(self) -> set[int]:
        with self._lock:
            return set(self._present)

    def neighbours(self) -> set[int]:
        p = self.present()
        return p if self.allowed is None else p & self.allowed

    def subscriptions(self) -> list[str]:
        return sorted(self.keys.bcast(p, ch) for p, ch in self._subs)

    def sync_subscriptions(self) -> None:
        """Hold exactly the broadcast subscriptions the node's role needs now."""
        want = {(p, ch) for p in self.neighbours() for ch in CHANNELS if self.wanted(p, ch)}
        for key in [k for k in self._subs if k not in want]:
            self._subs.pop(key).undeclare()
        for p, ch in sorted(want - set(self._subs)):
            self._subs[(p, ch)] = self.session.declare_subscriber(
                self.keys.bcast(p, ch), lambda s, p=p: self._on_data(p, s))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.session.close()


def _last_int(key: str) -> int | None:
    tail = key.rsplit("/", 1)[-1]
    return int(tail) if tail.isdigit() else None
