"""The Transport interface: how a body moves one brain's wire bytes to and from its node's neighbours.

The daemon (Zenoh, `zenoh_transport.py`) and the simulator (the simulated radio, `memory.py`) both drive brains
through it, so a brain sees the same thing in either body:

* `broadcast(payload, kind=, channel=)` reaches every neighbour that wants that channel of this node;
  `unicast(dst, ...)` reaches one neighbour, whatever it wants;
* `receive()` drains what has arrived, in arrival order; `presence_changes()` the neighbours that came or went;
* `set_interest(wants)` gives the brain's `wants(peer, channel)`: on Zenoh the transport holds exactly those
  subscriptions (call `refresh_interest()` when the answer may have changed), on the simulated radio a broadcast
  the brain does not want is not heard (its receiver is off for it).

Bits are counted on both sides (the radio budget counts bits). Transports move bytes only; they never decode (a
bad message is the brain's business, counted and dropped).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

from camnet.brain import Broadcast, Output, Unicast

Interest = Callable[[int, str], bool]


class Received(NamedTuple):  # a tuple: one is made per message received, and a tuple is made fastest
    src: int  # sender's node id
    payload: bytes
    t_rx_s: float  # arrival time on the body's clock (simulated or wall)


@dataclass
class TransportStats:
    bits_sent: int = 0
    bits_received: int = 0
    messages_sent: int = 0
    messages_received: int = 0
    energy_tx_j: float = 0.0
    energy_rx_j: float = 0.0
    by_kind_bits_sent: dict[str, int] = field(default_factory=dict)
    by_kind_bits_received: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "bits_sent": self.bits_sent,
            "bits_received": self.bits_received,
            "messages_sent": self.messages_sent,
            "messages_received": self.messages_received,
            "energy_tx_j": self.energy_tx_j,
            "energy_rx_j": self.energy_rx_j,
            "by_kind_bits_sent": dict(self.by_kind_bits_sent),
            "by_kind_bits_received": dict(self.by_kind_bits_received),
        }


class Transport(ABC):
    """One brain's endpoint on one node."""

    node_id: int
    stats: TransportStats

    @abstractmethod
    def broadcast(self, payload: bytes, *, kind: str = "", channel: str = "") -> None:
        """Send to every current neighbour that wants `channel` (`kind` labels the bits in the stats)."""

    @abstractmethod
    def unicast(self, dst: int, payload: bytes, *, kind: str = "") -> None:
        """Send to one neighbour."""

    @abstractmethod
    def receive(self) -> list[Received]:
        """Drain what has arrived so far, in arrival order (never blocks)."""

    @abstractmethod
    def neighbours(self) -> set[int]:
        """Current communication neighbours (one hop)."""

    @abstractmethod
    def presence_changes(self) -> list[tuple[bool, int]]:
        """(up, peer) for every neighbour that came or went since the last call."""

    @abstractmethod
    def set_interest(self, wants: Interest) -> None:
        """The brain's `wants(peer, channel)`."""

    def refresh_interest(self) -> None:  # noqa: B027 - a transport that asks at delivery needs nothing here
        """The brain's answers may have changed: hold exactly the subscriptions it wants now."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (sockets, sessions)."""


def send(transport: Transport, outputs: Iterable[Output]) -> None:
    """Carry out a brain's messages on its transport (its commands are for the body's devices: `HeadCommand`)."""
    for o in outputs:
        if isinstance(o, Broadcast):
            transport.broadcast(o.payload, kind=o.kind, channel=o.channel)
        elif isinstance(o, Unicast):
            transport.unicast(o.dst, o.payload, kind=o.kind)
