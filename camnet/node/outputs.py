"""Outputs of the pure node: messages for its body to send. `kind` labels the bits in the radio stats."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Broadcast:
    payload: bytes
    kind: str


@dataclass(frozen=True)
class Unicast:
    dst: int
    payload: bytes
    kind: str


Output = Broadcast | Unicast
