"""ZenohTransport between real Zenoh sessions in one process on 127.0.0.1 (free ports, multicast scouting off):
broadcast/unicast delivery, presence from liveliness, a configured neighbour list, subscriptions by role (a
channel not wanted is not delivered at all), and the byte/energy counts of the radio model."""

from __future__ import annotations

import time

import pytest

from camnet.cli_daemon import free_ports
from camnet.errors import ConfigError
from camnet.transport.memory import RadioConfig, rx_energy_j, tx_energy_j
from camnet.transport.zenoh_transport import KeySpace, ZenohNode, open_session, zenoh_config


def _until(pred, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def three():
    """Three router sessions in a chain 0 - 1 - 2 (router links route multi-hop)."""
    ports = free_ports(3)
    sessions = []
    try:
        for i, p in enumerate(ports):
            connect = [f"tcp/127.0.0.1:{ports[i - 1]}"] if i else []
            sessions.append(open_session(zenoh_config(mode="router", listen=[f"tcp/127.0.0.1:{p}"],
                                                      connect=connect, lease_ms=1000)))
        yield sessions
    finally:
        for s in sessions:
            s.close()


def _transport(session, i, wanted=None, brain="calib", **kw):
    t = ZenohNode(session, "unit", i, clock=time.monotonic, **kw).endpoint(brain)
    t.declare_channels(("m", "e", "c"))
    if wanted is not None:
        t.set_interest(wanted)
    return t


def test_broadcast_unicast_presence_and_counts(three):
    radio = RadioConfig()
    ts = [_transport(s, i, overhead_bytes=10, radio=radio, range_m=20.0) for i, s in enumerate(three)]
    assert _until(lambda: all(t.neighbours() == {0, 1, 2} - {t.node_id} for t in ts))
    assert sorted(ts[0].presence_changes()) == [(True, 1), (True, 2)]
    for t in ts:
        t.refresh_interest()
    time.sleep(0.3)  # subscriptions propagate through the routers
    ts[0].broadcast(b"\x01" * 20, kind="measurement", channel="m")
    ts[2].unicast(0, b"\x02" * 5, kind="pair_estimate")
    # 0 -> 2 goes two router hops: multi-hop reaches beyond the one-hop link
    assert _until(lambda: len(ts[2]._inbox) >= 1)
    got2 = ts[2].receive()
    assert [(r.src, r.payload) for r in got2] == [(0, b"\x01" * 20)]
    assert _until(lambda: len(ts[0]._inbox) >= 1)
    assert [(r.src, r.payload) for r in ts[0].receive()] == [(2, b"\x02" * 5)]
    s0 = ts[0].stats
    assert s0.bits_sent == 8 * (20 + 10) and s0.messages_sent == 1
    assert s0.energy_tx_j == pytest.approx(tx_energy_j(radio, 8 * 30, 20.0))
    assert s0.bits_received == 8 * (5 + 10)
    assert s0.energy_rx_j == pytest.approx(rx_energy_j(radio, 8 * 15))
    assert s0.by_kind_bits_sent == {"measurement": 240}
    # a node going away is seen as a presence change
    ts[2].close()
    assert _until(lambda: ts[0].neighbours() == {1}, 5.0)
    assert (False, 2) in ts[0].presence_changes()
    for t in ts:
        t.close()


def test_unwanted_channel_is_not_delivered_and_neighbour_list_restricts(three):
    wanted = {"m": False}
    t0 = _transport(three[0], 0, allowed={1}, wanted=lambda peer, ch: wanted.get(ch, True))
    t1 = _transport(three[1], 1)
    t2 = _transport(three[2], 2)
    assert _until(lambda: t0.node.present() == {1, 2})
    assert t0.node.neighbours() == {1}  # 2 is present but not a configured neighbour
    t0.refresh_interest()
    assert t0.subscriptions() == [KeySpace("unit").bcast(1, "calib", "c"), KeySpace("unit").bcast(1, "calib", "e")]
    time.sleep(0.3)
    t1.broadcast(b"meas", kind="measurement", channel="m")
    t1.broadcast(b"est", kind="global_pose", channel="e")
    t2.broadcast(b"est2", kind="global_pose", channel="e")
    assert _until(lambda: len(t0._inbox) >= 1)
    time.sleep(0.3)
    got = [(r.src, r.payload) for r in t0.receive()]
    assert got == [(1, b"est")]  # no measurement (receivers off for it), nothing from the non-neighbour
    assert t0.stats.messages_received == 1
    wanted["m"] = True
    t0.refresh_interest()
    time.sleep(0.3)
    t1.broadcast(b"meas2", kind="measurement", channel="m")
    assert _until(lambda: len(t0._inbox) >= 1)
    assert [(r.src, r.payload) for r in t0.receive()] == [(1, b"meas2")]
    for t in (t0, t1, t2):
        t.close()


def test_bad_names_and_configs_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="network name"):
        KeySpace("lab/1")
    with pytest.raises(ConfigError, match=r"zenoh\.mode"):
        zenoh_config(mode="mesh")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError, match=r"bad\.json5"):
        zenoh_config(config_file=str(bad))
