"""The Transport interface: how a node's body moves wire bytes to and from its one-hop neighbours.

Two addressing modes cover both the paper's radio and Zenoh: `broadcast` (every communication neighbour hears
it; on Zenoh a put on the sender's broadcast key that neighbours subscribe to) and `unicast` (one neighbour;
on Zenoh a put on the destination's key). Bytes are counted on both sides: the radio budget counts bits.
Transports move bytes only; they never decode (a bad message is the node's business, counted and dropped).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Received:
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
    """One node's endpoint. Implementations: memory.MemoryTransport (simulated radio); Zenoh (later)."""

    node_id: int
    stats: TransportStats

    @abstractmethod
    def broadcast(self, payload: bytes, *, kind: str = "") -> None:
        """Send to every current communication neighbour (`kind` labels the bits in the stats)."""

    @abstractmethod
    def unicast(self, dst: int, payload: bytes, *, kind: str = "") -> None:
        """Send to one neighbour."""

    @abstractmethod
    def receive(self) -> list[Received]:
        """Drain what has arrived so far, in arrival order (never blocks)."""

    @abstractmethod
    def neighbours(self) -> set[int]:
        """Current communication neighbours (one hop)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (sockets, sessions)."""
