"""The tracker's wire message (type ids 0x40-0x4F; docs/wire.md has the layout)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from camnet.errors import WireError
from camnet.wire import register

_UPPER = np.triu_indices(4)


@dataclass(frozen=True)
class ShareEntry:
    """One track's consensus share: ``v`` (4,) and ``V`` (4, 4) symmetric (its upper triangle travels)."""

    track_id: int
    v: np.ndarray
    V: np.ndarray


@register
@dataclass(frozen=True)
class TrackShareMsg:
    """A node's shares of every track it holds, for round ``round`` of the consensus on image ``cycle``:
    sender u16, cycle u32, round u8, count u8, then per track: track id u32, v 4×f32, upper triangle of V 10×f32
    (60 bytes a track)."""

    TYPE_ID: ClassVar[int] = 0x40
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HIBB")
    _ENTRY: ClassVar[struct.Struct] = struct.Struct("<I14f")
    MAX_TRACKS: ClassVar[int] = 255

    sender: int
    cycle: int
    round: int
    entries: tuple[ShareEntry, ...]

    def pack_body(self) -> bytes:
        if len(self.entries) > self.MAX_TRACKS:
            raise WireError(f"TrackShareMsg carries at most {self.MAX_TRACKS} tracks, found {len(self.entries)}")
        out = [self._HEAD.pack(self.sender, self.cycle, self.round, len(self.entries))]
        for e in self.entries:
            out.append(self._ENTRY.pack(e.track_id, *np.asarray(e.v, float), *np.asarray(e.V, float)[_UPPER]))
        return b"".join(out)

    @classmethod
    def unpack_body(cls, body: bytes) -> TrackShareMsg:
        if len(body) < cls._HEAD.size:
            raise WireError(f"TrackShareMsg body must be at least {cls._HEAD.size} bytes, found {len(body)}")
        sender, cycle, rnd, n = cls._HEAD.unpack_from(body)
        if len(body) != cls._HEAD.size + n * cls._ENTRY.size:
            raise WireError(f"TrackShareMsg with {n} tracks must be {cls._HEAD.size + n * cls._ENTRY.size} bytes, "
                            f"found {len(body)}")
        entries = []
        for j in range(n):
            tid, *vals = cls._ENTRY.unpack_from(body, cls._HEAD.size + j * cls._ENTRY.size)
            vals = np.asarray(vals, float)
            if not np.isfinite(vals).all():
                raise WireError(f"TrackShareMsg track {tid}: non-finite share")
            V = np.zeros((4, 4))
            V[_UPPER] = vals[4:]
            V = V + np.triu(V, 1).T
            entries.append(ShareEntry(tid, vals[:4], V))
        return cls(sender, cycle, rnd, tuple(entries))
