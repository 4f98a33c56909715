"""The body contract: what a brain is and what a body (the daemon, the simulator, a test) may ask of it.

A brain is pure (sans-IO): it takes events, each carrying the current time on the body's clock, and returns the
outputs for its body to carry out. It never reads a clock, opens a socket, a camera or a serial port, sleeps, or
draws from a global random generator. Everything a body needs to know about a brain is declared here, with a
default, so no body probes a brain for attributes:

* `name` — its segment in the network's key space (a daemon hosts several brains, each on its own keys);
* `channels` — the broadcast channels it publishes on; every `Broadcast` names one;
* `senses` — the sensor events it takes from the body's camera pipeline (the generic events below go to every
  brain);
* `tick_s` — how often the body should send it a `Tick` (at least);
* `wants(peer, channel)` — whether it needs a neighbour's broadcasts on a channel now: the daemon holds exactly
  those subscriptions, the simulator's radio delivers nothing else (a receiver that is off);
* `status()` — a typed snapshot for the operator (`BrainStatus.to_json()`);
* `snapshot()` / `restore()` — its whole state as JSON-able data, for a restart that resumes.

Brains raise only `CamnetError`s on purpose; the daemon survives any exception a brain raises while handling one
event (docs/daemon.md, "Errors").
"""

from __future__ import annotations

import abc
from dataclasses import asdict, dataclass, field
from typing import ClassVar


# ------------------------------------------------------------------------------------------------
# Events every brain takes
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MessageReceived:
    """Bytes from a neighbour `src` on this brain's keys (decoded by the brain; bad bytes are counted)."""

    t_s: float
    src: int
    payload: bytes


@dataclass(frozen=True)
class Tick:
    """Timer: what rate limits held back goes out, old data expires, scheduled work runs."""

    t_s: float


@dataclass(frozen=True)
class NeighbourUp:
    t_s: float
    peer: int


@dataclass(frozen=True)
class NeighbourDown:
    t_s: float
    peer: int


@dataclass(frozen=True)
class EndOfData:
    """No more sensor data will come (a recording ended, the wand session is over)."""

    t_s: float


@dataclass(frozen=True)
class RadioBudget:
    """The body's radio-power budget: `limited` when one is configured, `headroom` the fraction of it left
    now (1.0 when unlimited), `receivers_on` whether the body's budget lets it receive data now (it keeps only
    what the brain must hear to stay in its protocols). A brain gives up its most expensive traffic first."""

    t_s: float
    limited: bool
    headroom: float
    receivers_on: bool = True


# ------------------------------------------------------------------------------------------------
# Outputs
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Broadcast:
    """To every neighbour that wants `channel` of this node; `kind` labels the bits in the statistics."""

    payload: bytes
    kind: str
    channel: str


@dataclass(frozen=True)
class Unicast:
    """To one neighbour (delivered whatever it subscribes to)."""

    dst: int
    payload: bytes
    kind: str


@dataclass(frozen=True)
class HeadCommand:
    """Move this node's PTZ head to a setting (radians; zoom in the camera model's unit) for the image at
    ``for_capture_s``; the body's head driver carries it out, and the setting the head *reached* comes back with
    the next image."""

    pan_rad: float
    tilt_rad: float
    zoom: float
    for_capture_s: float


Output = Broadcast | Unicast | HeadCommand


# ------------------------------------------------------------------------------------------------
# The brain
# ------------------------------------------------------------------------------------------------
@dataclass
class BrainStatus:
    """The part of a node's status a brain reports (each brain extends it). `counters` are its event and error
    counts by name; `memory_bytes` what it stores."""

    brain: str
    node: int
    counters: dict[str, int] = field(default_factory=dict)
    memory_bytes: int = 0

    def to_json(self) -> dict:
        return asdict(self)


class Brain(abc.ABC):
    name: ClassVar[str]
    channels: ClassVar[tuple[str, ...]]
    senses: ClassVar[tuple[type, ...]] = ()

    node_id: int

    @property
    def tick_s(self) -> float:
        """The longest interval between two `Tick`s this brain works well with."""
        return 0.5

    @abc.abstractmethod
    def handle(self, event) -> list[Output]:
        """One event in (its time inside), the outputs to carry out back."""

    def wants(self, peer: int, channel: str) -> bool:
        """Does this brain need `peer`'s broadcasts on `channel` now?"""
        return True

    @abc.abstractmethod
    def status(self) -> BrainStatus:
        """What the operator sees of this brain."""

    @abc.abstractmethod
    def snapshot(self) -> dict:
        """The whole state as JSON-able data; the brain's class restores it (`restore`)."""

    def memory_bytes(self) -> int:
        """Bytes of stored data (the paper's Fig. 9 quantity for the calibration brain)."""
        return 0
