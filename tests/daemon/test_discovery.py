"""Neighbours on a LAN from sighting digests (camnet.discovery): the cameras that see the wand with this one become
its neighbours, at most max_neighbours of them, with hysteresis, following the wand as it moves; the digest's
codec. Driven by the corridor24 world's own sightings (each camera shares the wand with a few others)."""

from __future__ import annotations

import numpy as np
import pytest

from camnet import wire
from camnet.discovery import Discovery, DiscoveryConfig, slot_of
from camnet.errors import ConfigError, WireError
from camnet.world.scenarios import build_scenario


def test_the_digest_round_trips_and_rejects_bad_bodies():
    slots = [1000, 1001, 1005, 1017, 1100]
    m = wire.SightingDigestMsg.from_slots(7, slots)
    back = wire.decode(wire.encode(m))
    assert back.sender == 7 and back.slots() == slots
    assert len(wire.encode(m)) == 2 + 7 + (1100 - 1000) // 8 + 1
    with pytest.raises(WireError, match="bitmap bytes must be"):
        wire.decode(wire.encode(m)[:-1])
    with pytest.raises(WireError, match="at most 255"):
        wire.encode(wire.SightingDigestMsg(7, 0, bytes(256)))


def _sightings(name: str):
    sc = build_scenario(name, 0, {"wand.duration_s": 240.0})
    obs = sc.observations()[0]
    both = np.isfinite(obs.uv1[:, 0]) & np.isfinite(obs.uv2[:, 0])
    by_cam = {int(c): sorted(obs.timestamp[(obs.camera_id == c) & both]) for c in sc.camera_ids}
    return sc, by_cam


def _run(by_cam, t_end_s: float, config: DiscoveryConfig, late_s: dict[int, float] | None = None):
    """Every camera's discovery fed its own sightings, digests delivered to all (those of the cameras in `late_s`
    that much later, as from a daemon that lags its camera), ticks every 0.5 s."""
    nodes = {i: Discovery(i, config) for i in by_cam}
    cursor = {i: 0 for i in by_cam}
    late_s = late_s or {}
    queue: list[tuple[float, bytes]] = []
    t = 0.0
    while t <= t_end_s:
        for i, ts in by_cam.items():
            while cursor[i] < len(ts) and ts[cursor[i]] <= t:
                nodes[i].own(ts[cursor[i]])
                cursor[i] += 1
        queue += [(t + late_s.get(d.sender, 0.0), wire.encode(d)) for d in (n.tick(t) for n in nodes.values())
                  if d is not None]
        for _, payload in [q for q in queue if q[0] <= t]:
            back = wire.decode(payload)
            for n in nodes.values():
                n.heard(back)
        queue = [q for q in queue if q[0] > t]
        t += 0.5
    present = set(by_cam)
    return nodes, {i: n.neighbours(present - {i}) for i, n in nodes.items()}


def test_neighbours_are_the_cameras_that_share_the_wand():
    _sc, by_cam = _sightings("corridor24")
    _nodes, nbrs = _run(by_cam, 240.0, DiscoveryConfig())
    slots = {i: {slot_of(t) for t in ts} for i, ts in by_cam.items()}
    shared = {(i, k): len(slots[i] & slots[k]) for i in slots for k in slots if i != k}
    for i, ns in nbrs.items():
        assert len(ns) <= 12
        for k in ns:  # every neighbour shares the wand with it (its score only counts shared slots)
            assert shared[(i, k)] >= 20, (i, k, shared[(i, k)])
        for k in set(slots) - ns - {i}:  # and a camera that shares a lot with it is one
            assert shared[(i, k)] < 100 or len(ns) == 12, (i, k, shared[(i, k)])
    sizes = [len(ns) for ns in nbrs.values() if ns]
    assert sizes and np.median(sizes) <= 6  # a corridor: a few neighbours each, not the whole network
    # neighbourhood is symmetric as it comes from the same shared slots (up to the decayed threshold)
    asym = sum(1 for i, ns in nbrs.items() for k in ns if i not in nbrs[k])
    assert asym <= 0.1 * sum(sizes)


def test_a_peer_whose_digests_come_late_is_still_a_neighbour_both_ways():
    """A daemon that lags its camera publishes its digests seconds late (corridor24 on a small machine: 10 s and
    more); a shared slot counts when the later of the two sightings is known, so both ends of a pair see the same
    score: the neighbourhoods with three cameras' digests 12 s late are those with none late."""
    _sc, by_cam = _sightings("corridor24")
    _n, on_time = _run(by_cam, 240.0, DiscoveryConfig())
    _n, late = _run(by_cam, 240.0, DiscoveryConfig(), late_s={3: 12.0, 9: 12.0, 15: 12.0})
    assert late == on_time
    assert all(late[i] for i in (3, 9, 15))


def test_the_count_is_bounded_and_the_set_follows_the_wand():
    _sc, by_cam = _sightings("corridor6")
    nodes, nbrs = _run(by_cam, 240.0, DiscoveryConfig(max_neighbours=2, half_life_s=20.0))
    assert all(len(ns) <= 2 for ns in nbrs.values())
    # with a short half-life, a camera the wand has not been near for minutes falls out
    n = nodes[0]
    n.tick(2000.0)
    assert n.neighbours(set(by_cam) - {0}) == set()


def test_bad_discovery_parameters_are_refused():
    with pytest.raises(ConfigError, match=r"discovery\.max_neighbours"):
        DiscoveryConfig(max_neighbours=0)
