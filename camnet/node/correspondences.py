"""Measurement windows and the bounded, well-spread correspondence set of one pair edge.

A correspondence is one frame where both LEDs are seen by both cameras: uv_i (2, 2) and uv_k (2, 2).
The set keeps at most `capacity` frames. Each frame falls in a cell of a coarse grid over both images
(wand midpoint, 4×4 per image) and the wand's apparent length (a depth proxy, 2 bins); when the set is full a
new frame evicts one from the most crowded cell, so the kept frames cover the images and the depth range
instead of the last few seconds of waving. Eviction inside a cell is uniformly random (seeded), so each cell
holds a uniform sample of its history.
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Callable

import numpy as np

MEAS_BYTES = 16  # one measurement tuple as stored and sent (the wire body of a Measurement)
_GRID = 4


def wand_px(uv: np.ndarray) -> float:
    """The wand's apparent length in an image (pixels between the two LEDs)."""
    uv = np.asarray(uv, dtype=float).reshape(2, 2)
    return float(np.linalg.norm(uv[0] - uv[1]))


class Cells:
    """The cell of each slot of a cell-balanced set and the slots of each cell (in slot order), kept as slots are
    filled and replaced, so choosing a victim looks at the cells' sizes, not at every slot."""

    def __init__(self, cells: list[int] | None = None) -> None:
        self.of_slot: list[int] = []
        self.members: dict[int, list[int]] = {}
        for c in cells or ():
            self.append(c)

    def append(self, c: int) -> None:
        self.members.setdefault(c, []).append(len(self.of_slot))  # the new slot is the highest: order kept
        self.of_slot.append(c)

    def replace(self, j: int, c: int) -> None:
        old = self.of_slot[j]
        if old == c:
            return
        slots = self.members[old]
        slots.remove(j)
        if not slots:
            del self.members[old]
        bisect.insort(self.members.setdefault(c, []), j)
        self.of_slot[j] = c

    def distinct(self) -> int:
        return len(self.members)

    def victim(self, c: int, rng: np.random.Generator,
               keep: Callable[[list[int]], list[bool]] | None = None) -> int:
        """The slot a full set gives up for a new frame in cell `c`: a uniformly random slot of the most crowded
        cell (ties to the highest cell id), or of `c` itself when adding the new frame would make `c` the most
        crowded; with `keep` (for a list of slots, whether each asks to be kept), a random one of that cell's
        slots that does not, if there is one."""
        crowded = max((len(v), x) for x, v in self.members.items())
        own = len(self.members.get(c, ()))
        victim_cell = c if own + 1 > crowded[0] else crowded[1]
        slots = self.members[victim_cell]
        if keep is not None:
            spare = [j for j, held in zip(slots, keep(slots), strict=True) if not held]
            pick = spare or slots
            return pick[int(rng.integers(len(pick)))]
        return slots[int(rng.integers(len(slots)))]


@functools.cache
def _offsets(tol_ms: int) -> tuple[int, ...]:
    return tuple(s * k for k in range(1, tol_ms + 1) for s in (-1, 1))


class MeasurementWindow:
    """Recent measurements by capture time (ms): a measurement waits here for its partners, then expires."""

    def __init__(self) -> None:
        self.by_t: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.by_t)

    def add(self, t_ms: int, uv: np.ndarray) -> None:
        self.by_t[t_ms] = np.asarray(uv, dtype=float).reshape(2, 2)

    def get(self, t_ms: int, tol_ms: int = 0) -> tuple[int, np.ndarray] | None:
        v = self.by_t.get(t_ms)
        if v is not None:
            return t_ms, v
        for d in _offsets(tol_ms):  # then −1, +1, −2, +2, … ms
            v = self.by_t.get(t_ms + d)
            if v is not None:
                return t_ms + d, v
        return None

    def pop(self, t_ms: int) -> None:
        self.by_t.pop(t_ms, None)

    def expire(self, older_than_ms: int) -> int:
        old = [t for t in self.by_t if t < older_than_ms]
        for t in old:
            del self.by_t[t]
        return len(old)

    def to_json(self) -> list:
        return [[t, v.ravel().tolist()] for t, v in self.by_t.items()]

    @classmethod
    def from_json(cls, data: list) -> MeasurementWindow:
        w = cls()
        for t, v in data:
            w.add(int(t), np.asarray(v, dtype=float))
        return w


class PairSet:
    def __init__(self, capacity: int | None, size_i: tuple[int, int], size_k: tuple[int, int]):
        self.capacity = capacity  # None: unbounded (the offline approach)
        self.size_i = size_i
        self.size_k = size_k
        self.uv_i: list[np.ndarray] = []
        self.uv_k: list[np.ndarray] = []
        self.t_ms: list[int] = []
        self.cells = Cells()
        self.total_seen = 0
        self.new_since_estimate = 0
        self.n_at_estimate = 0  # frames held at the last estimate

    def __len__(self) -> int:
        return len(self.t_ms)

    def _cell(self, uv_i: np.ndarray, uv_k: np.ndarray) -> int:
        # scalar arithmetic on the 4 + 4 numbers: the same mean and clip as the array forms
        def g(uv, size):
            (u0, v0), (u1, v1) = uv
            gx = int(min(max((u0 + u1) / 2 / size[0] * _GRID, 0), _GRID - 1))
            gy = int(min(max((v0 + v1) / 2 / size[1] * _GRID, 0), _GRID - 1))
            return gx * _GRID + gy

        d = uv_i[0] - uv_i[1]
        length = math.sqrt(d.dot(d))  # wand_px(uv_i): the norm is √(d·d)
        li, lk = uv_i.tolist(), uv_k.tolist()
        depth_bin = int(length > 0.08 * max(self.size_i))
        return (g(li, self.size_i) * _GRID * _GRID + g(lk, self.size_k)) * 2 + depth_bin

    def add(self, t_ms: int, uv_i: np.ndarray, uv_k: np.ndarray, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray] | None:
        """Add a frame; when full, returns the evicted frame (uv_i, uv_k) so its information can be kept."""
        uv_i = np.asarray(uv_i, dtype=float).reshape(2, 2)
        uv_k = np.asarray(uv_k, dtype=float).reshape(2, 2)
        c = self._cell(uv_i, uv_k)
        self.total_seen += 1
        self.new_since_estimate += 1
        if self.capacity is None or len(self) < self.capacity:
            self.uv_i.append(uv_i)
            self.uv_k.append(uv_k)
            self.t_ms.append(t_ms)
            self.cells.append(c)
            return None
        j = self.cells.victim(c, rng)
        evicted = (self.uv_i[j], self.uv_k[j])
        self.uv_i[j], self.uv_k[j], self.t_ms[j] = uv_i, uv_k, t_ms
        self.cells.replace(j, c)
        return evicted

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.stack(self.uv_i), np.stack(self.uv_k)

    def to_json(self) -> dict:
        return {
            "capacity": self.capacity,
            "size_i": list(self.size_i),
            "size_k": list(self.size_k),
            "uv_i": [u.ravel().tolist() for u in self.uv_i],
            "uv_k": [u.ravel().tolist() for u in self.uv_k],
            "t_ms": list(self.t_ms),
            "cells": list(self.cells.of_slot),
            "total_seen": self.total_seen,
            "new_since_estimate": self.new_since_estimate,
            "n_at_estimate": self.n_at_estimate,
        }

    @classmethod
    def from_json(cls, d: dict) -> PairSet:
        s = cls(d["capacity"], tuple(d["size_i"]), tuple(d["size_k"]))
        s.uv_i = [np.asarray(u, dtype=float).reshape(2, 2) for u in d["uv_i"]]
        s.uv_k = [np.asarray(u, dtype=float).reshape(2, 2) for u in d["uv_k"]]
        s.t_ms = [int(t) for t in d["t_ms"]]
        s.cells = Cells([int(c) for c in d["cells"]])
        s.total_seen = int(d["total_seen"])
        s.new_since_estimate = int(d["new_since_estimate"])
        s.n_at_estimate = int(d.get("n_at_estimate", 0))
        return s
