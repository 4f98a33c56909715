"""Events into the pure node. Each carries the current time (the body's clock, seconds); the node never
reads a clock itself."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OwnMeasurement:
    """The node's own camera saw the wand: uv_px (2, 2) = [LED1 (u, v), LED2 (u, v)], distorted px, NaN if
    not seen; t_capture_s on the clock shared by the cameras (it identifies the frame across cameras)."""

    t_s: float
    t_capture_s: float
    uv_px: np.ndarray
    target: int = 0


@dataclass(frozen=True)
class MessageReceived:
    t_s: float
    src: int
    payload: bytes


@dataclass(frozen=True)
class Tick:
    """Timer: the node sends what its rate limits held back, expires old data, re-announces."""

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
    """No more measurements will come (the wand session is over): the offline approach calibrates now,
    the centralized base station solves one last time."""

    t_s: float


Event = OwnMeasurement | MessageReceived | Tick | NeighbourUp | NeighbourDown | EndOfData
