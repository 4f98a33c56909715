"""The tracker's wire messages (type ids 0x40-0x4F; docs/wire.md has the layouts)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from camnet.errors import WireError
from camnet.wire import register

_UPPER = np.triu_indices(4)
_SHARE_ENTRY = np.dtype([("track_id", "<u4"), ("label", "u1"), ("vals", "<f4", (14,))])  # "<IB14f", unpadded


NO_LABEL = 255  # a track whose target carries no identity (or none seen yet) on the wire


@dataclass(frozen=True)
class ShareEntry:
    """One track's consensus share: ``v`` (4,) and ``V`` (4, 4) symmetric (its upper triangle travels), and its
    target's identity (``label``: a marker colour's index, -1 none)."""

    track_id: int
    v: np.ndarray
    V: np.ndarray
    label: int = -1


@register
@dataclass(frozen=True)
class TrackShareMsg:
    """A node's shares of every track it holds, for round ``round`` of the consensus on image ``cycle``:
    sender u16, cycle u32, round u8, degree u8 (the sender's neighbours, for the links' steps), count u8, then per
    track: track id u32, label u8 (255: none), v 4×f32, upper
    triangle of V 10×f32 (61 bytes a track)."""

    TYPE_ID: ClassVar[int] = 0x40
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HIBBB")
    _ENTRY: ClassVar[struct.Struct] = struct.Struct("<IB14f")
    MAX_TRACKS: ClassVar[int] = 255

    sender: int
    cycle: int
    round: int
    entries: tuple[ShareEntry, ...]
    degree: int = 0

    def pack_body(self) -> bytes:
        if len(self.entries) > self.MAX_TRACKS:
            raise WireError(f"TrackShareMsg carries at most {self.MAX_TRACKS} tracks, found {len(self.entries)}")
        out = [self._HEAD.pack(self.sender, self.cycle, self.round, min(self.degree, 255), len(self.entries))]
        for e in self.entries:
            if not -1 <= e.label < NO_LABEL:
                raise WireError(f"TrackShareMsg track {e.track_id}: label {e.label} outside -1..{NO_LABEL - 1}")
            out.append(self._ENTRY.pack(e.track_id, NO_LABEL if e.label < 0 else e.label, *np.asarray(e.v, float),
                                        *np.asarray(e.V, float)[_UPPER]))
        return b"".join(out)

    @classmethod
    def unpack_body(cls, body: bytes) -> TrackShareMsg:
        if len(body) < cls._HEAD.size:
            raise WireError(f"TrackShareMsg body must be at least {cls._HEAD.size} bytes, found {len(body)}")
        sender, cycle, rnd, degree, n = cls._HEAD.unpack_from(body)
        if len(body) != cls._HEAD.size + n * cls._ENTRY.size:
            raise WireError(f"TrackShareMsg with {n} tracks must be {cls._HEAD.size + n * cls._ENTRY.size} bytes, "
                            f"found {len(body)}")
        # every track's entry at once: a node hears one of these from each neighbour in each round
        rec = np.frombuffer(body, _SHARE_ENTRY, count=n, offset=cls._HEAD.size)
        vals = rec["vals"].astype(float)  # (n, 14): v, then V's upper triangle
        bad = np.flatnonzero(~np.isfinite(vals).all(axis=1))
        if len(bad):
            raise WireError(f"TrackShareMsg track {int(rec['track_id'][bad[0]])}: non-finite share")
        V = np.empty((n, 4, 4))
        V[:, _UPPER[0], _UPPER[1]] = V[:, _UPPER[1], _UPPER[0]] = vals[:, 4:]
        entries = [ShareEntry(tid, vals[j, :4], V[j], -1 if label == NO_LABEL else label)
                   for j, (tid, label) in enumerate(zip(rec["track_id"].tolist(), rec["label"].tolist(), strict=True))]
        return cls(sender, cycle, rnd, tuple(entries), degree)


@dataclass(frozen=True)
class TurnEntry:
    """One camera's setting for the next image as the token's holder knows it, and whether its last turn of this
    image found nothing to change."""

    camera: int
    pan_rad: float
    tilt_rad: float
    zoom: float
    settled: bool


@register
@dataclass(frozen=True)
class TurnMsg:
    """The turn token of the cameras' choice of settings (docs/tracking.md, "Turns over the network"): sender u16,
    seq u32 (the token's number, one per turn over the whole run), cycle u32 (the image whose posteriors the turn
    planned from), turn u8 (turns of that image so far), next u16 (the camera whose turn is next), value f32 (V
    after the turn), count u8, then per camera: id u16, pan f32, tilt f32, zoom f32, settled u8 (15 bytes)."""

    TYPE_ID: ClassVar[int] = 0x41
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HIIBHfB")
    _ENTRY: ClassVar[struct.Struct] = struct.Struct("<H3fB")
    MAX_CAMERAS: ClassVar[int] = 255

    sender: int
    seq: int
    cycle: int
    turn: int
    next: int
    value: float
    entries: tuple[TurnEntry, ...]

    def pack_body(self) -> bytes:
        if len(self.entries) > self.MAX_CAMERAS:
            raise WireError(f"TurnMsg carries at most {self.MAX_CAMERAS} cameras, found {len(self.entries)}")
        out = [self._HEAD.pack(self.sender, self.seq, self.cycle, self.turn, self.next, self.value,
                               len(self.entries))]
        out += [self._ENTRY.pack(e.camera, e.pan_rad, e.tilt_rad, e.zoom, int(e.settled)) for e in self.entries]
        return b"".join(out)

    @classmethod
    def unpack_body(cls, body: bytes) -> TurnMsg:
        if len(body) < cls._HEAD.size:
            raise WireError(f"TurnMsg body must be at least {cls._HEAD.size} bytes, found {len(body)}")
        sender, seq, cycle, turn, nxt, value, n = cls._HEAD.unpack_from(body)
        if not np.isfinite(value):
            raise WireError("TurnMsg: non-finite value")
        if len(body) != cls._HEAD.size + n * cls._ENTRY.size:
            raise WireError(f"TurnMsg with {n} cameras must be {cls._HEAD.size + n * cls._ENTRY.size} bytes, "
                            f"found {len(body)}")
        entries = []
        for j in range(n):
            cam, pan, tilt, zoom, settled = cls._ENTRY.unpack_from(body, cls._HEAD.size + j * cls._ENTRY.size)
            if not np.isfinite([pan, tilt, zoom]).all() or settled > 1:
                raise WireError(f"TurnMsg camera {cam}: non-finite setting or settled flag {settled}")
            entries.append(TurnEntry(cam, pan, tilt, zoom, bool(settled)))
        if len({e.camera for e in entries}) != len(entries):
            raise WireError("TurnMsg lists a camera twice")
        return cls(sender, seq, cycle, turn, nxt, value, tuple(entries))
