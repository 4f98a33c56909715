"""The simulated radio: unit-disk range, optional loss, latency and jitter (reordering), seeded,
per-node bits and first-order radio energy (Heinzelman 2000). docs/radio.md describes the model and config.

`SimRadio` is the shared medium of one simulated network: it schedules what is sent (range, loss, latency,
jitter, from its seeded generator, in the order the simulator sends) and hands out what is due, in arrival order
(`due_until`). `MemoryTransport` is one node's Transport: the simulator sets its clock, hands it the deliveries due
and takes what the node sent (`take_outbox`) to put on the radio. A node's receiver hears a broadcast only on a
channel its brain wants from that sender (`set_interest`): a cluster member's receiver is off; unicasts are always
heard. Bits received are counted for what was heard (`heard`), the rest is `unheard_bits`.
"""

from __future__ import annotations

import heapq
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from camnet.brain import Broadcast, Unicast
from camnet.errors import ConfigError
from camnet.packaged import packaged_file
from camnet.transport.base import Interest, Received, Transport, TransportStats


@dataclass(frozen=True)
class RadioConfig:
    range_m: float = 10.0
    loss: float = 0.0
    latency_s: float = 0.005
    jitter_s: float = 0.010
    e_elec_j_per_bit: float = 50e-9
    eps_amp_j_per_bit_m2: float = 100e-12

    def with_overrides(self, **kw) -> RadioConfig:
        cfg = replace(self, **{k: v for k, v in kw.items() if v is not None})
        cfg.validate("overrides")
        return cfg

    def validate(self, where: str) -> None:
        for name, v in vars(self).items():
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{name} must be a finite number, found {v!r}", where=where)
        if not self.range_m > 0:
            raise ConfigError(f"radio.range_m must be > 0, found {self.range_m}", where=where)
        if not 0.0 <= self.loss < 1.0:
            raise ConfigError(f"radio.loss must be in [0, 1), found {self.loss}", where=where)
        if self.latency_s < 0 or self.jitter_s < 0:
            raise ConfigError("radio.latency_s and radio.jitter_s must be ≥ 0", where=where)
        if self.e_elec_j_per_bit < 0 or self.eps_amp_j_per_bit_m2 < 0:
            raise ConfigError("energy parameters must be ≥ 0", where=where)


def tx_energy_j(config: RadioConfig, nbits: int, d_m: float) -> float:
    """First-order radio model: sending nbits over d_m metres (E_elec k + eps_amp k d²)."""
    return nbits * (config.e_elec_j_per_bit + config.eps_amp_j_per_bit_m2 * d_m * d_m)


def rx_energy_j(config: RadioConfig, nbits: int) -> float:
    """First-order radio model: receiving nbits (E_elec k)."""
    return nbits * config.e_elec_j_per_bit


def load_radio_config(path: str | Path | None = None) -> RadioConfig:
    """The radio model in ``path``, or the packaged configs/radio.toml."""
    p = Path(path) if path is not None else packaged_file("radio.toml")
    if not p.is_file():
        raise ConfigError("radio config file not found", where=str(p))
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(p)) from None
    except ValueError as e:  # tomllib.TOMLDecodeError, or an integer past Python's digit limit
        raise ConfigError(f"not valid TOML: {e}", where=str(p)) from None
    known = {
        "radio": ("range_m", "loss", "latency_s", "jitter_s"),
        "energy": ("e_elec_j_per_bit", "eps_amp_j_per_bit_m2"),
    }
    kw = {}
    for sec, body in raw.items():
        if sec not in known or not isinstance(body, dict):
            raise ConfigError(f"unknown section [{sec}]; expected [radio] and [energy]", where=str(p))
        for k, v in body.items():
            if k not in known[sec]:
                raise ConfigError(
                    f"unknown key {sec}.{k}; expected one of {', '.join(known[sec])}", where=str(p)
                )
            if not isinstance(v, (int, float)) or isinstance(v, bool) or (isinstance(v, int) and abs(v) >= 2**1023):
                raise ConfigError(f"{sec}.{k} must be a number within the float range, found {v!r:.60}",
                                  where=str(p))
            kw[k] = float(v)
    cfg = RadioConfig(**kw)
    cfg.validate(str(p))
    return cfg


class Delivery(NamedTuple):  # a tuple: one is made per receiver of every message, and a tuple is made fastest
    t_rx_s: float
    dst: int
    src: int
    payload: bytes
    kind: str = ""
    channel: str = ""  # a broadcast's channel ("" for a unicast)


class SimRadio:
    """Shared medium. Positions in metres; node ids are ints. Everything random comes from `rng`."""

    def __init__(self, positions_m: dict[int, np.ndarray], config: RadioConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self.ids = sorted(positions_m)
        self.pos = {i: np.asarray(positions_m[i], dtype=float) for i in self.ids}
        P = np.stack([self.pos[i] for i in self.ids]) if self.ids else np.zeros((0, 3))
        D = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=-1)
        self._dist = {
            (a, b): float(D[ia, ib]) for ia, a in enumerate(self.ids) for ib, b in enumerate(self.ids)
        }
        self._nbrs = {
            a: sorted(b for ib, b in enumerate(self.ids) if b != a and D[ia, ib] <= config.range_m)
            for ia, a in enumerate(self.ids)
        }
        self.stats = {i: TransportStats() for i in self.ids}
        self._queue: list[tuple[float, int, Delivery]] = []
        self._seq = 0
        self.dropped = 0
        self.unheard_bits = {i: 0 for i in self.ids}  # broadcasts a receiver did not want

    def neighbours(self, node: int) -> list[int]:
        return self._nbrs[node]

    def distance_m(self, a: int, b: int) -> float:
        return self._dist[(a, b)]

    def hop_counts(self, src: int) -> dict[int, int]:
        """BFS hop distance from `src` over the radio graph (for reports; the nodes never see it)."""
        out = {src: 0}
        frontier = [src]
        while frontier:
            nxt = []
            for a in frontier:
                for b in self._nbrs[a]:
                    if b not in out:
                        out[b] = out[a] + 1
                        nxt.append(b)
            frontier = nxt
        return out

    def _account_tx(self, src: int, nbits: int, d_m: float, kind: str) -> None:
        c = self.config
        s = self.stats[src]
        s.bits_sent += nbits
        s.messages_sent += 1
        s.energy_tx_j += tx_energy_j(c, nbits, d_m)
        if kind:
            s.by_kind_bits_sent[kind] = s.by_kind_bits_sent.get(kind, 0) + nbits

    def _schedule(self, t_s: float, src: int, dst: int, payload: bytes, kind: str = "", channel: str = "") -> None:
        c = self.config
        if c.loss > 0 and self.rng.random() < c.loss:
            self.dropped += 1
            return
        t_rx = t_s + c.latency_s + (self.rng.random() * c.jitter_s if c.jitter_s > 0 else 0.0)
        self._seq += 1
        heapq.heappush(self._queue, (t_rx, self._seq, Delivery(t_rx, dst, src, payload, kind, channel)))

    def broadcast(self, src: int, payload: bytes, t_s: float, kind: str = "", channel: str = "") -> None:
        # one transmission at the power that reaches the whole disk
        self._account_tx(src, 8 * len(payload), self.config.range_m, kind)
        for dst in self._nbrs[src]:
            self._schedule(t_s, src, dst, payload, kind, channel)

    def unicast(self, src: int, dst: int, payload: bytes, t_s: float, kind: str = "") -> None:
        if dst not in self._nbrs[src]:
            raise ConfigError(
                f"node {src} cannot unicast to {dst}: not within radio range "
                f"({self._dist[(src, dst)]:.1f} m > {self.config.range_m} m)"
            )
        self._account_tx(src, 8 * len(payload), self._dist[(src, dst)], kind)
        self._schedule(t_s, src, dst, payload, kind)

    def next_arrival_s(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def due_until(self, t_s: float, before: bool = False) -> list[Delivery]:
        """The deliveries due by t_s (strictly before it with `before`), in arrival order; each must then be
        reported `heard` or not."""
        out = []
        while self._queue and (self._queue[0][0] < t_s if before else self._queue[0][0] <= t_s):
            out.append(heapq.heappop(self._queue)[2])
        return out

    def heard(self, d: Delivery, heard: bool = True) -> None:
        """Count a delivery as received (its receiver was on for it) or as unheard."""
        nbits = 8 * len(d.payload)
        if not heard:
            self.unheard_bits[d.dst] += nbits
            return
        s = self.stats[d.dst]
        if d.kind:
            s.by_kind_bits_received[d.kind] = s.by_kind_bits_received.get(d.kind, 0) + nbits
        s.bits_received += nbits
        s.messages_received += 1
        s.energy_rx_j += rx_energy_j(self.config, nbits)

    def pending(self) -> int:
        return len(self._queue)


class MemoryTransport(Transport):
    """One node's Transport in the simulator. The simulator owns the time: `set_time` before each of the node's
    events, `deliver` for each delivery due (False: its receiver did not want it), `take_outbox` for what the node
    sent, as (time sent, output) to put on the radio."""

    def __init__(self, node_id: int, neighbours: list[int], stats: TransportStats | None = None) -> None:
        self.node_id = node_id
        self.stats = stats or TransportStats()
        self.now_s = 0.0
        self._nbrs = set(neighbours)
        self._inbox: list[Received] = []
        self._outbox: list = []
        self._presence = [(True, k) for k in sorted(neighbours)]  # the radio's disk is fixed
        self._wants: Interest = lambda peer, channel: True

    def set_time(self, t_s: float) -> None:
        self.now_s = t_s

    def deliver(self, src: int, payload: bytes, t_rx_s: float, channel: str) -> bool:
        if channel and not self._wants(src, channel):
            return False
        self._inbox.append(Received(src, payload, t_rx_s))
        return True

    def broadcast(self, payload: bytes, *, kind: str = "", channel: str = "") -> None:
        self._outbox.append((self.now_s, Broadcast(payload, kind, channel)))

    def unicast(self, dst: int, payload: bytes, *, kind: str = "") -> None:
        if dst not in self._nbrs:
            raise ConfigError(f"node {self.node_id} cannot unicast to {dst}: not within radio range")
        self._outbox.append((self.now_s, Unicast(dst, payload, kind)))

    def take_outbox(self) -> list:
        out, self._outbox = self._outbox, []
        return out

    def receive(self) -> list[Received]:
        out, self._inbox = self._inbox, []
        return out

    def neighbours(self) -> set[int]:
        return set(self._nbrs)

    def presence_changes(self) -> list[tuple[bool, int]]:
        out, self._presence = self._presence, []
        return out

    def set_interest(self, wants: Interest) -> None:
        self._wants = wants
