"""The wire codec: round trips, sizes, the type registry, and malformed bytes -> WireError only."""

from __future__ import annotations

import contextlib
import math
import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from camnet import wire
from camnet.errors import WireError
from camnet.geometry import se3, so3


def _pose(seed: int, angle: float | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = rng.uniform(0, np.pi) if angle is None else angle
    return se3.make(so3.exp(axis * ang), rng.normal(0, 5, 3))


def _cov(seed: int) -> np.ndarray:
    A = np.random.default_rng(seed).normal(size=(6, 6))
    return A @ A.T * 1e-3


def test_measurement_round_trip_quantises_to_a_sixteenth_pixel():
    m = wire.Measurement(7, 123_456, (10.3, 479.96, 639.5, -0.5), target=2)
    b = wire.encode(m)
    assert len(b) == 18 and wire.size_bits(m) == 144
    d = wire.decode(b)
    assert (d.sender, d.t_ms, d.target) == (7, 123_456, 2)
    assert np.allclose(d.uv_px, m.uv_px, atol=1 / 32 + 1e-9)


def test_measurement_with_one_led_keeps_nan():
    d = wire.decode(wire.encode(wire.Measurement(1, 5, (math.nan, math.nan, 100.0, 200.0))))
    assert math.isnan(d.uv_px[0]) and math.isnan(d.uv_px[1]) and d.uv_px[2:] == (100.0, 200.0)


def test_pixels_outside_the_wire_range_are_refused():
    with pytest.raises(WireError, match="outside the wire range"):
        wire.encode(wire.Measurement(1, 5, (5000.0, 1.0, 2.0, 3.0)))


@pytest.mark.parametrize("angle", [0.0, 0.3, np.pi - 1e-4, np.pi])
def test_pose_messages_round_trip_any_rotation_including_half_turns(angle):
    T = _pose(1, angle)
    S = _cov(2)
    for msg in (wire.PairEstimateMsg(3, 9, 65535, 250, T, S), wire.GlobalPoseMsg(3, 0, 17, 4, 1, T, S)):
        d = wire.decode(wire.encode(msg))
        T2 = d.T_sender_peer if isinstance(d, wire.PairEstimateMsg) else d.T_world_sender
        dt, dr = se3.distance(T, T2)
        assert dt < 1e-5 and dr < 1e-5  # float32 on the wire
        assert np.allclose(d.cov, S, rtol=1e-6, atol=1e-9)
        assert np.allclose(d.cov, d.cov.T)


def test_faithful_state_carries_all_pairs():
    pairs = tuple(wire.FaithfulPair(k, (0.1, 0.2, 0.3, 1.0, 2.0, 3.0), _cov(k)) for k in (4, 8, 15))
    msg = wire.FaithfulState(2, 0, True, (0.0, 0.0, 0.1, 5.0, 6.0, 7.0), _cov(9), pairs)
    d = wire.decode(wire.encode(msg))
    assert [p.peer for p in d.pairs] == [4, 8, 15]
    assert wire.size_bits(msg) == 8 * (2 + struct.calcsize("<HHB6f21fB") + 3 * struct.calcsize("<H6f21f"))


def test_other_messages_round_trip():
    for msg in (wire.RouteBeacon(4, 0, 3), wire.RoutedMeasurement(0, 12, 99, (1.0, 2.0, 3.0, 4.0))):
        assert wire.decode(wire.encode(msg)) == msg
    from camnet.geometry.camera import PinholeCamera

    cam = PinholeCamera(640, 480, 500.0, 501.0, 319.5, 239.5, (0.01, -0.02, 0.0, 0.0, 0.001))
    d = wire.decode(wire.encode(wire.IntrinsicsMsg.from_camera(5, cam)))
    assert d.request == wire.NO_NODE and d.camera().width == 640
    assert np.allclose(d.camera().K, cam.K, atol=1e-4)
    step = wire.SolveStepMsg(0, 65535, 19, 1, np.array([1e-3, -2.0, 0.5, 0.0, 1e-7, 3.0]))
    back = wire.decode(wire.encode(step))
    assert back == step and len(wire.encode(step)) == 15
    for it, kind in ((0, 0), (127, 0), (127, 1), (0, 1)):  # iteration and kind share a byte
        m = wire.decode(wire.encode(wire.SolveStepMsg(2, 5, it, kind, np.ones(6))))
        assert (m.iteration, m.kind) == (it, kind)
    with pytest.raises(WireError):
        wire.encode(wire.SolveStepMsg(2, 5, 128, 0, np.ones(6)))
    assert np.abs(back.vec - step.vec).max() <= 3.0 / 127
    info = _cov(3)
    fac = wire.FactorMsg(3, 0, (wire.FactorEntry(7, 65535, info, np.array([2e4, -3e3, 1.0, 5e-2, 0.0, -7e-3])),))
    back = wire.decode(wire.encode(fac))
    assert len(wire.encode(fac)) == 2 + 5 + 96 and back.entries[0].target == 7 and back.entries[0].seq == 65535
    np.testing.assert_allclose(back.entries[0].info, info, rtol=1e-6)  # the preconditioner's block: float32
    assert np.abs(back.entries[0].eta[:3] - fac.entries[0].eta[:3]).max() <= 2e4 / 127
    assert np.abs(back.entries[0].eta[3:] - fac.entries[0].eta[3:]).max() <= 5e-2 / 127
    gauge = wire.GaugeMsg(9, 0, 65535, np.array([-1e-4, 2e-3, 0.0, 5e-6, -7e-5, 1e-3]))
    back = wire.decode(wire.encode(gauge))
    assert back == gauge and np.allclose(back.w, gauge.w, rtol=1e-6) and len(wire.encode(gauge)) == 32
    moved = wire.MovedMsg(9, 65535)
    assert wire.decode(wire.encode(moved)) == moved and len(wire.encode(moved)) == 6
    with pytest.raises(WireError, match="MovedMsg body must be 4 bytes"):
        wire.decode(wire.encode(moved)[:-1])


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"", "shorter than"),
        (b"\x01", "shorter than"),
        (b"\x09\x01" + bytes(16), "version 9"),
        (b"\x01\xee" + bytes(16), "unknown message type id 0xee"),
        (b"\x01\x01" + bytes(15), "must be 16 bytes"),
        (b"\x01\x01" + bytes(16), "LED mask"),
        (b"\x01\x03" + struct.pack("<HHHBH6f21f", 1, 0, 0, 0, 0, *([math.nan] * 27)), "non-finite"),
        (b"\x01\x06" + bytes(5), "at least"),
        (b"\x01\x0b" + bytes(12), "expected 13"),
        (b"\x01\x0c" + bytes(29), "expected 30"),
        (b"\x01\x0c" + struct.pack("<HHH6f", 1, 0, 2, math.nan, *([0.0] * 5)), "non-finite"),
    ],
)
def test_malformed_bytes_raise_wire_error(data, match):
    with pytest.raises(WireError, match=match):
        wire.decode(data)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.integers(-60, 60), st.integers(-60, 60))
@example([0.0, 0.0, 0.0, 0.0, 0.0, 5e-324], 0, 0)  # a subnormal largest entry
def test_a_solve_step_vector_keeps_each_half_within_one_127th_of_its_largest_entry(x, e_rho, e_phi):
    """The halves [ρ, φ] are scaled on their own: a rotation 2⁻¹²⁰ times the translation keeps its precision
    (entries below 2⁻¹²⁸ · 127, the smallest scale, are kept to 2⁻¹²⁸)."""
    v = np.concatenate([np.array(x[:3]) * 2.0**e_rho, np.array(x[3:]) * 2.0**e_phi])
    back = wire.unpack_q6(wire.pack_q6(v))
    for s in (slice(0, 3), slice(3, 6)):
        assert np.all(np.abs(back[s] - v[s]) <= max(np.abs(v[s]).max() / 127 * (1 + 1e-12), 2.0**-128))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_raise_anything_but_wire_error(data):
    with contextlib.suppress(WireError):
        wire.decode(data)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 255), st.binary(max_size=120))
def test_registered_types_with_random_bodies_raise_only_wire_error(tid, body):
    with contextlib.suppress(WireError):
        wire.decode(bytes((wire.WIRE_VERSION, tid)) + body)


def test_registry_lets_other_modules_add_types_and_refuses_a_taken_id():
    @dataclass(frozen=True)
    class Ping:
        TYPE_ID: ClassVar[int] = 0x3E
        n: int

        def pack_body(self) -> bytes:
            return struct.pack("<I", self.n)

        @classmethod
        def unpack_body(cls, body: bytes):
            return cls(struct.unpack("<I", body)[0])

    wire.register(Ping)
    try:
        assert wire.decode(wire.encode(Ping(42))) == Ping(42)
        with pytest.raises(WireError, match="did not decode"):
            wire.decode(b"\x01\x3e\x00")

        class Impostor(Ping):
            pass

        Impostor.__qualname__ = "Impostor"
        with pytest.raises(WireError, match="already registered"):
            wire.register(Impostor)
    finally:
        wire._REGISTRY.pop(0x3E, None)
    with pytest.raises(WireError, match="not a registered"):
        wire.encode(Ping(1))


def test_a_huge_covariance_saturates_and_a_nan_one_is_refused():
    big = np.diag([1e40] * 3 + [1.0] * 3)
    msg = wire.decode(wire.encode(wire.GlobalPoseMsg(1, 0, 1, 1, 1, np.eye(4), big)))
    assert np.isfinite(msg.cov).all() and msg.cov[0, 0] >= 1e29 and msg.cov[5, 5] == 1.0
    with pytest.raises(WireError):
        wire.encode(wire.GlobalPoseMsg(1, 0, 1, 1, 1, np.eye(4), np.full((6, 6), np.nan)))


def test_a_small_message_is_decoded_once_for_all_its_receivers_and_cannot_be_changed():
    T = se3.exp(np.array([0.3, -0.2, 1.0, 0.1, 0.2, -0.3]))
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
    payload = wire.encode(wire.GlobalPoseMsg(3, 0, 7, 2, 5, T, cov))
    assert len(payload) <= wire.SHARED_DECODE_BYTES
    a, b = wire.decode(payload), wire.decode(bytes(bytearray(payload)))  # equal bytes, another object
    assert a is b  # one decoding, shared
    with pytest.raises(ValueError):
        a.T_world_sender[0, 3] = 1.0  # a receiver cannot change what the others hold
    with pytest.raises(ValueError):
        a.cov[0, 0] = 1.0
    np.testing.assert_allclose(a.T_world_sender, T, atol=1e-6)
    # a malformed payload is refused every time (an error is never held as a result)
    for _ in range(2):
        with pytest.raises(WireError):
            wire.decode(payload[:-1])


def test_a_large_message_is_decoded_afresh():
    msg = wire.FrameCensusMsg(4, 1000, tuple((1000 + 33 * i, 2 + i % 5) for i in range(400)))
    payload = wire.encode(msg)
    assert len(payload) > wire.SHARED_DECODE_BYTES
    a, b = wire.decode(payload), wire.decode(payload)
    assert a == b and a is not b
