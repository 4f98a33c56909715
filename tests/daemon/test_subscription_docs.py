"""docs/daemon.md's table of who subscribes to a neighbour's broadcasts ("Neighbours and subscriptions by role") is
what the calibration brains' `wants` answer: each row's state is set up on a real p2p or cluster node (node 3; a
lower neighbour 1, a higher one 5, a cluster head 5 and another node 9) and each cell checked for every channel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from camnet import wire
from camnet.brain import MessageReceived, NeighbourUp, RadioBudget
from camnet.geometry.camera import PinholeCamera
from camnet.node import make_node
from camnet.node.base import WandSighting
from camnet.node.cluster_messages import HeadAnnounce, JoinAck
from camnet.node.clustering import State
from camnet.node.config import NodeConfig

DOC = Path(__file__).resolve().parents[2] / "docs" / "daemon.md"
CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
ME, LOWER, HIGHER, HEAD, OTHER = 3, 1, 5, 5, 9
PEERS = (LOWER, HIGHER, OTHER)
CHANNELS = ("m", "e", "c")


def table() -> dict[str, list[str]]:
    """Row label → its cells for m, e, c."""
    text = DOC.read_text()
    section = text[text.index("## Neighbours and subscriptions by role"):]
    section = section[:section.index("\n## ")]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) == 4 and cells[0].startswith(("p2p", "cluster")):
            rows[cells[0]] = cells[1:]
    return rows


def _p2p(budget: RadioBudget | None = None):
    n = make_node(ME, CAM, NodeConfig.build("p2p", wand_length_m=1.0), np.random.default_rng(ME))
    if budget is not None:
        n.handle(budget)
    return n


def _cluster(member: bool = False, receivers_on: bool = True):
    n = make_node(ME, CAM, NodeConfig.build("cluster", wand_length_m=1.0), np.random.default_rng(ME))
    if member:  # as tests/node/test_cluster_node.py makes one: announce, sighting, join, ack
        n.handle(NeighbourUp(0.0, HEAD))
        n.handle(MessageReceived(0.0, HEAD, wire.encode(HeadAnnounce(HEAD, 0, epoch=0, criterion=0.9, n_members=0))))
        n.handle(WandSighting(0.1, 0.1, np.array([[300.0, 200.0], [340.0, 220.0]]), 0))
        n.handle(MessageReceived(0.12, HEAD, wire.encode(JoinAck(HEAD, 0, dst_id=ME, epoch=0))))
        assert n.collection.proto.state(0) is State.MEMBER
    if not receivers_on:
        n.handle(RadioBudget(0.2, limited=True, headroom=0.1, receivers_on=False))
    return n


def _heard(node, channel: str) -> set[int]:
    return {p for p in PEERS if node.wants(p, channel)}


def _cell(text: str, heads: set[int]) -> set[int]:
    """The peers a cell says are subscribed to."""
    return {"every neighbour": set(PEERS), "the higher ids": {p for p in PEERS if p > ME}, "none": set(),
            "its heads": heads}[text]


def test_the_documented_subscriptions_are_the_brains_wants():
    rows = table()
    low = RadioBudget(1.0, limited=True, headroom=0.1, receivers_on=False)
    setups = {"p2p, no budget": _p2p(), "p2p, a budget": _p2p(RadioBudget(1.0, limited=True, headroom=0.8)),
              "p2p, receivers off": _p2p(low), "cluster, a member": _cluster(member=True),
              "cluster, any other role": _cluster()}
    assert len(rows) == len(setups) + 1, sorted(rows)
    for prefix, node in setups.items():
        (label,) = [r for r in rows if r.startswith(prefix)]
        for ch, cell in zip(CHANNELS, rows[label], strict=True):
            assert _heard(node, ch) == _cell(cell, {HEAD}), (label, ch)
    (off,) = [r for r in rows if r.startswith("cluster, receivers off")]
    for member in (True, False):
        node, on = _cluster(member=member, receivers_on=False), _cluster(member=member)
        for ch, cell in zip(CHANNELS, rows[off], strict=True):
            want = _heard(on, ch) if cell == "as the two rows above" else _cell(cell, {HEAD})
            assert _heard(node, ch) == want, (off, member, ch)


@pytest.mark.parametrize("channel", CHANNELS)
def test_without_a_budget_both_ends_of_a_p2p_pair_hear_each_other(channel):
    lower = make_node(LOWER, CAM, NodeConfig.build("p2p", wand_length_m=1.0), np.random.default_rng(LOWER))
    higher = make_node(HIGHER, CAM, NodeConfig.build("p2p", wand_length_m=1.0), np.random.default_rng(HIGHER))
    assert lower.wants(HIGHER, channel) and higher.wants(LOWER, channel)
