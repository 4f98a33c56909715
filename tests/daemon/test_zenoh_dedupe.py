"""A sample Zenoh delivers twice reaches the brain once and is counted once (docs/keyspace.md, "Duplicates"). Real
Zenoh sessions on 127.0.0.1 (free ports, multicast scouting off): a third session plays the duplicating route,
putting again what it heard with the same payload and attachment, as a router on a second route does; a restarted
sender (a new incarnation, its sequence from 0 again) is heard; an outside client's samples without camnet's tag are
taken as they come. The window itself: reordering within it is taken, what it has seen is not."""

from __future__ import annotations

import threading
import time

import pytest

from camnet.cli_daemon import free_ports
from camnet.transport import zenoh_transport
from camnet.transport.zenoh_transport import KeySpace, ZenohNode, open_session, zenoh_config

NET = "dedupe"
OVERHEAD_BYTES = 10


def _until(pred, timeout_s=5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


class Sessions:
    """Two routers linked (0 listens, 1 connects) and a client of router 0 that repeats what it hears; every
    session opened here is closed at the end (callback subscribers would keep the interpreter alive)."""

    def __init__(self) -> None:
        self.opened = []
        p0, p1 = free_ports(2)
        self.ep0, self.ep1 = f"tcp/127.0.0.1:{p0}", f"tcp/127.0.0.1:{p1}"
        self.r0 = self.open(mode="router", listen=[self.ep0], lease_ms=1000)
        self.r1 = self.open(mode="router", listen=[self.ep1], connect=[self.ep0], lease_ms=1000)
        self.client = self.open(mode="client", connect=[self.ep0])

    def open(self, **kw):
        s = open_session(zenoh_config(**kw))
        self.opened.append(s)
        return s


@pytest.fixture
def sessions():
    s = Sessions()
    try:
        yield s
    finally:
        for x in s.opened:
            x.close()


def _endpoint(session, i):
    t = ZenohNode(session, NET, i, clock=time.monotonic, overhead_bytes=OVERHEAD_BYTES).endpoint("calib")
    t.declare_channels(("m", "e", "c"))
    return t


class Route:
    """A duplicating route: hears samples on `keys` and puts them again with the same payload and attachment."""

    def __init__(self, session, keys) -> None:
        self.session = session
        self.heard: list[tuple[str, bytes, bytes | None]] = []
        self.lock = threading.Lock()
        self.subs = [session.declare_subscriber(k, self._on) for k in keys]

    def _on(self, sample) -> None:
        att = sample.attachment
        with self.lock:
            self.heard.append((str(sample.key_expr), sample.payload.to_bytes(),
                               None if att is None else att.to_bytes()))

    def repeat(self, n: int) -> None:
        """Put the first n samples heard again (the route's own puts, heard back, are not repeated)."""
        with self.lock:
            first = self.heard[:n]
        for key, payload, att in first:
            self.session.put(key, payload, attachment=att)


def test_a_sample_delivered_twice_reaches_the_brain_once_and_is_counted_once(sessions):
    client = sessions.client
    t0, t1 = _endpoint(sessions.r0, 0), _endpoint(sessions.r1, 1)
    assert _until(lambda: t1.neighbours() == {0} and t0.neighbours() == {1})
    t1.refresh_interest()
    keys = KeySpace(NET)
    route = Route(client, [keys.bcast(0, "calib", "m"), keys.ucast(1, "calib", 0)])
    time.sleep(0.3)  # subscriptions propagate through the routers
    t0.broadcast(b"meas", kind="measurement", channel="m")
    t0.unicast(1, b"est", kind="pair_estimate")
    assert _until(lambda: len(route.heard) >= 2 and len(t1._inbox) >= 2)
    route.repeat(2)  # the second route's copies
    assert _until(lambda: getattr(t1.stats, "duplicates_dropped", 0) >= 2 or len(t1._inbox) > 2)
    time.sleep(0.2)
    got = sorted((r.src, r.payload) for r in t1.receive())
    assert got == [(0, b"est"), (0, b"meas")]  # each once
    assert all(att is not None and len(att) == 8 for _, _, att in route.heard)  # incarnation, sequence
    s = t1.stats
    assert s.messages_received == 2 and s.bits_received == 8 * (4 + 3 + 2 * OVERHEAD_BYTES)
    assert s.duplicates_dropped == 2
    assert s.messages_received_by_key == {"0/calib/m": 1, "1/calib/u/0": 1}
    assert t0.stats.messages_sent_by_key == {"0/calib/m": 1, "1/calib/u/0": 1}

    # the sender restarts: a new incarnation whose sequence starts from 0 again is heard, not taken for duplicates
    t0.close()  # (router 0 and the route with it)
    t0b = _endpoint(sessions.open(mode="client", connect=[sessions.ep1]), 0)
    assert _until(lambda: t1.neighbours() == {0})
    time.sleep(0.3)
    t0b.broadcast(b"meas", kind="measurement", channel="m")
    t0b.unicast(1, b"est", kind="pair_estimate")
    assert _until(lambda: len(t1._inbox) >= 2)
    assert sorted((r.src, r.payload) for r in t1.receive()) == [(0, b"est"), (0, b"meas")]
    assert t1.stats.messages_received == 4 and t1.stats.duplicates_dropped == 2

    # an outside client's samples carry no tag: each is taken (the brain decodes and judges them)
    outside = sessions.open(mode="client", connect=[sessions.ep1])
    outside.put(keys.bcast(0, "calib", "m"), b"raw")
    outside.put(keys.bcast(0, "calib", "m"), b"raw")
    assert _until(lambda: len(t1._inbox) >= 2)
    time.sleep(0.1)
    assert [r.payload for r in t1.receive()] == [b"raw", b"raw"]
    assert t1.stats.duplicates_dropped == 2


def test_the_window_takes_reordered_samples_once_and_tells_incarnations_apart():
    zt = zenoh_transport
    w = zt.SeqWindow(10)
    assert [w.take(s) for s in (12, 11, 11, 12, 10, 13)] == [True, True, False, False, False, True]
    assert w.take(13 + zt.SEQ_WINDOW - 1) and w.take(14)  # 14 is the oldest the window still holds
    assert not w.take(13)  # behind the window: cannot be told from a duplicate
    wrap = zt.SeqWindow(0xFFFFFFFE)
    assert [wrap.take(s) for s in (0xFFFFFFFF, 0, 1, 0xFFFFFFFF)] == [True, True, True, False]

    d = zt.Dedupe()
    tag = zt.TAG.pack
    assert d.take("0/calib/m", tag(7, 0)) and d.take("0/calib/m", tag(7, 1))
    assert not d.take("0/calib/m", tag(7, 0))
    assert d.take("0/calib/e", tag(7, 0))  # another key, its own sequence
    assert d.take("0/calib/m", tag(8, 0)) and d.take("0/calib/m", tag(8, 1))  # the sender restarted
    assert not d.take("0/calib/m", tag(7, 1))  # a late copy of its previous run is still recognised
    assert d.take("0/calib/m", None) and d.take("0/calib/m", None)  # no tag: taken
    assert d.take("0/calib/m", b"\x01\x02")  # not camnet's tag: taken
