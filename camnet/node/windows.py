"""Sighting windows: a node's own recent sightings and each neighbour's, waiting to be paired by capture time.

A sighting waits `match_window_s` (by capture time) for its partner from the other camera; a pair found is a
correspondence for the edge's set (`pairs.EdgeEstimator`). p2p keeps a window per neighbour whose sightings it
pairs (the higher ids: the lower id of a pair estimates the edge). The one writer of the windows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from camnet.node.correspondences import MeasurementWindow


@dataclass
class WindowsState:
    own: MeasurementWindow = field(default_factory=MeasurementWindow)
    nbr: dict[int, MeasurementWindow] = field(default_factory=dict)


class SightingWindows:
    """`keep=True` keeps every sighting until the end (the offline baseline); otherwise a matched neighbour
    sighting leaves its window and `expire` drops what is past the window."""

    def __init__(self, state: WindowsState | None = None, *, keep: bool = False) -> None:
        self.state = state or WindowsState()
        self.keep = keep

    def add_neighbour(self, k: int) -> None:
        self.state.nbr.setdefault(k, MeasurementWindow())

    def drop_neighbour(self, k: int) -> None:
        self.state.nbr.pop(k, None)

    def forget_own(self) -> None:
        """The own camera moved: its waiting sightings are of its pose before the move."""
        self.state.own = MeasurementWindow()

    def own(self, t_ms: int, uv: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """The own sighting of capture t_ms: the neighbours' sightings of it waiting, as (neighbour, uv)."""
        self.state.own.add(t_ms, uv)
        out = []
        for k, win in self.state.nbr.items():
            hit = win.get(t_ms)
            if hit is not None:
                out.append((k, hit[1]))
                if not self.keep:
                    win.pop(hit[0])
        return out

    def neighbour(self, k: int, t_ms: int, uv: np.ndarray) -> np.ndarray | None:
        """Neighbour k's sighting: the own sighting of the same capture, if it is waiting."""
        win = self.state.nbr.setdefault(k, MeasurementWindow())
        hit = self.state.own.get(t_ms)
        if hit is None or self.keep:
            win.add(t_ms, uv)
        return None if hit is None else hit[1]

    def expire(self, horizon_ms: int) -> None:
        self.state.own.expire(horizon_ms)
        for win in self.state.nbr.values():
            win.expire(horizon_ms)

    def n_measurements(self) -> int:
        return len(self.state.own) + sum(len(w) for w in self.state.nbr.values())
