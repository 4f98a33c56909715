"""The simulated radio: unit-disk neighbours, seeded loss and jitter, bits and first-order radio energy."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.errors import ConfigError
from camnet.transport.memory import MemoryTransport, RadioConfig, SimRadio, load_radio_config


def _radio(**kw) -> SimRadio:
    pos = {0: [0.0, 0, 0], 1: [6.0, 0, 0], 2: [12.0, 0, 0], 3: [0.0, 9.0, 0]}
    return SimRadio({k: np.array(v) for k, v in pos.items()}, RadioConfig(range_m=10.0, **kw),
                    np.random.default_rng(1))


def test_unit_disk_neighbours_and_hops():
    r = _radio()
    assert r.neighbours(0) == [1, 3] and r.neighbours(2) == [1]
    assert r.hop_counts(2) == {2: 0, 1: 1, 0: 2, 3: 3}


def test_bits_and_heinzelman_energy():
    r = _radio(latency_s=0.0, jitter_s=0.0)
    payload = bytes(100)
    r.broadcast(0, payload, 0.0, "x")
    got = r.due_until(0.0)
    assert sorted(d.dst for d in got) == [1, 3]
    for d in got:
        r.heard(d)
    c = r.config
    assert r.stats[0].bits_sent == 800 and r.stats[0].by_kind_bits_sent == {"x": 800}
    # broadcast at the power that reaches the range: E_elec k + eps_amp k R²
    assert r.stats[0].energy_tx_j == pytest.approx(800 * (c.e_elec_j_per_bit + c.eps_amp_j_per_bit_m2 * 100.0))
    assert r.stats[1].bits_received == 800 and r.stats[1].energy_rx_j == pytest.approx(800 * 50e-9)
    r.unicast(1, 2, payload, 1.0)
    assert r.stats[1].energy_tx_j == pytest.approx(800 * (50e-9 + 100e-12 * 36.0))
    with pytest.raises(ConfigError, match="not within radio range"):
        r.unicast(0, 2, payload, 1.0)


def test_loss_and_jitter_are_seeded_and_reorder():
    def run(seed):
        r = SimRadio({0: np.zeros(3), 1: np.ones(3)}, RadioConfig(loss=0.2, jitter_s=0.05, latency_s=0.001),
                     np.random.default_rng(seed))
        for n in range(2000):
            r.broadcast(0, n.to_bytes(2, "little"), n * 0.001)
        return [int.from_bytes(d.payload, "little") for d in r.due_until(100.0)], r.dropped

    a, dropped = run(5)
    assert run(5) == (a, dropped)
    assert 0.17 < dropped / 2000 < 0.23
    assert a != sorted(a)  # jitter larger than the send interval reorders


def test_memory_transport_implements_the_interface():
    """What a node sends waits in its transport's outbox for the simulator, with the time it was sent; a delivery
    the simulator hands it is received, unless it is a broadcast on a channel the node does not want (its
    receiver off for it: not heard, not counted); unicasts are always heard."""
    r = _radio(latency_s=0.01, jitter_s=0.0)
    t0, t1 = MemoryTransport(0, r.neighbours(0)), MemoryTransport(1, r.neighbours(1))
    t0.set_time(2.0)
    t0.broadcast(b"hello", kind="m", channel="m")
    t0.unicast(1, b"you", kind="pair_estimate")
    with pytest.raises(ConfigError, match="not within radio range"):
        t0.unicast(2, b"far")
    sent = t0.take_outbox()
    assert [(t, type(o).__name__) for t, o in sent] == [(2.0, "Broadcast"), (2.0, "Unicast")] and not t0.take_outbox()
    r.broadcast(0, b"hello", 2.0, "m", "m")
    r.unicast(0, 1, b"you", 2.0, "pair_estimate")
    t1.set_interest(lambda peer, ch: ch != "m")
    for d in r.due_until(3.0):
        if d.dst == 1:
            r.heard(d, t1.deliver(d.src, d.payload, d.t_rx_s, d.channel))
    (rx,) = t1.receive()
    assert (rx.src, rx.payload, rx.t_rx_s) == (0, b"you", pytest.approx(2.01))
    assert t1.receive() == [] and t0.neighbours() == {1, 3}
    assert r.stats[1].bits_received == 8 * 3 and r.unheard_bits[1] == 8 * 5
    assert sorted(t0.presence_changes()) == [(True, 1), (True, 3)] and t0.presence_changes() == []


def test_radio_config_file_and_errors(tmp_path):
    cfg = load_radio_config()
    assert cfg.range_m == 10.0 and cfg.e_elec_j_per_bit == 50e-9 and cfg.eps_amp_j_per_bit_m2 == 100e-12
    bad = tmp_path / "r.toml"
    bad.write_text("[radio]\nrange_m = 5\nloss = 1.5\n")
    with pytest.raises(ConfigError, match="loss must be in"):
        load_radio_config(bad)
    bad.write_text("[radio]\nrange = 5\n")
    with pytest.raises(ConfigError, match=r"unknown key radio\.range"):
        load_radio_config(bad)
    with pytest.raises(ConfigError, match="range_m must be > 0"):
        cfg.with_overrides(range_m=-1.0)
