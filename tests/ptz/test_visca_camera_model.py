"""The emulator's camera state machine on simulated time (no I/O): motion, sockets, completions, errors."""

from __future__ import annotations

import numpy as np
import pytest
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.emulator import ViscaCameraModel
from camnet.drivers.ptz.profiles import load_profile


def h(s: str) -> bytes:
    return bytes.fromhex(s)


@pytest.fixture
def d70():
    return load_profile("evi-d70")


def raws(out):
    return [b for _, b in out]


def run_until_idle(cam, t, dt=0.005, t_max=30.0):
    """Advance simulated time; return (time of the first Completion, replies, trace of (t, pan_units))."""
    trace, out = [], []
    while t < t_max:
        t += dt
        got = cam.advance(t)
        trace.append((t, cam.axes["pan"].pos, cam.axes["tilt"].pos))
        if got:
            out += raws(got)
            return t, out, trace
    raise AssertionError("no Completion")


def test_absolute_move_completes_when_it_really_ends_within_speed_and_accel_limits(d70):
    cam = ViscaCameraModel(d70)
    vv, ww = 0x10, 0x0C
    out = cam.handle(codec.pan_tilt_absolute(1, 1200, -300, vv, ww), 0.0)
    assert raws(out) == [h("90 41 FF")]  # ACK at once, no Completion yet
    t_done, done, trace = run_until_idle(cam, 0.0)
    assert done == [h("90 51 FF")]
    assert (cam.axes["pan"].pos, cam.axes["tilt"].pos) == (1200, -300)
    expected = d70.move_time_s(1200 * 0.075, 300 * 0.075, vv, ww)  # ideal trapezoid, slower axis
    assert expected - 0.002 <= t_done <= expected + 0.006  # + one 5 ms step of this loop
    t, pan = np.array([x[0] for x in trace]), np.array([x[1] for x in trace])
    v_deg_s = np.diff(pan) / np.diff(t) * d70.pan.deg_per_unit
    assert v_deg_s.max() <= d70.pan.speed_for_byte(vv) * 1.001
    # acceleration limit, except the final 5 ms where the axis settles onto the target unit
    assert np.abs(np.diff(v_deg_s) / np.diff(t)[1:])[:-1].max() <= d70.pan.accel_deg_s2 * 1.05
    # the position inquiry reports the moving position mid-way
    cam2 = ViscaCameraModel(d70)
    cam2.handle(codec.pan_tilt_absolute(1, 1200, 0, vv, ww), 0.0)
    mid = cam2.handle(codec.pan_tilt_position_inquiry(1), expected / 2)
    pan_mid, _ = codec.decode_pan_tilt_answer(codec.decode_reply(raws(mid)[0]).data)
    assert 300 < pan_mid < 900


def test_travel_limits(d70):
    cam = ViscaCameraModel(d70)
    cam.handle(codec.pan_tilt_drive(1, codec.PAN_RIGHT, codec.TILT_UP, 0x18, 0x17), 0.0)
    cam.advance(10.0)
    assert cam.axes["pan"].pos == d70.pan.max_units and cam.axes["tilt"].pos == d70.tilt.max_units
    assert not cam.axes["pan"].moving
    out = cam.handle(codec.pan_tilt_relative(1, 500, 0, 0x18, 0x17), 10.0)  # relative clamps at the limit
    assert raws(out) == [h("90 41 FF")]
    assert cam.axes["pan"].target == d70.pan.max_units
    out = cam.handle(codec.pan_tilt_absolute(1, 3000, 0, 1, 1), 10.1)  # absolute beyond: syntax error
    assert raws(out)[-1] == h("90 60 02 FF")


def test_two_sockets_buffer_full_cancel_and_no_socket(d70):
    cam = ViscaCameraModel(d70)
    assert raws(cam.handle(codec.pan_tilt_absolute(1, 2000, 0, 1, 1), 0.0)) == [h("90 41 FF")]
    assert raws(cam.handle(codec.zoom_direct(1, 0x4000), 0.01)) == [h("90 42 FF")]
    cam.handle(codec.focus_manual(1), 0.02) and None
    assert raws(cam.handle(codec.focus_direct(1, 0x8000), 0.03)) == [h("90 60 03 FF")]  # buffer full
    assert raws(cam.handle(codec.pan_tilt_stop(1), 0.04)) == [h("90 60 03 FF")]  # even a stop
    assert raws(cam.handle(codec.pan_tilt_position_inquiry(1), 0.05))[0][:2] == h("90 50")  # inquiries pass
    assert raws(cam.handle(codec.cancel(1, 1), 0.06)) == [h("90 61 04 FF")]
    assert raws(cam.handle(codec.cancel(1, 1), 0.07)) == [h("90 61 05 FF")]  # nothing there any more
    done = raws(cam.advance(5.0))
    assert done == [h("90 52 FF")]  # only the zoom completes; the cancelled move never does
    assert not cam.axes["pan"].moving and cam.axes["pan"].pos < 2000


def test_override_completes_the_superseded_move(d70):
    cam = ViscaCameraModel(d70)
    cam.handle(codec.pan_tilt_absolute(1, 2000, 0, 1, 1), 0.0)
    out = raws(cam.handle(codec.pan_tilt_stop(1), 0.5))
    # the move in socket 1 completes, then the stop takes the freed socket 1: ACK + Completion
    assert out == [h("90 51 FF"), h("90 41 FF"), h("90 51 FF")]


def test_error_replies(d70):
    cam = ViscaCameraModel(d70)
    assert raws(cam.handle(bytes(range(0x01, 0x12)) + b"\xff", 0.0)) == [h("90 60 01 FF")]  # 18 bytes
    assert raws(cam.handle(h("81 01 7E 01 FF"), 0.0)) == [h("90 60 02 FF")]
    assert raws(cam.handle(h("81 01 06 01 19 01 01 03 FF"), 0.0)) == [h("90 60 02 FF")]  # speed > 18h
    assert raws(cam.handle(h("81 01 06 01 19 18 03 03 FF"), 0.0)) == [h("90 41 FF"), h("90 51 FF")]  # a stop
    assert raws(cam.handle(codec.focus_direct(1, 0x5000), 0.0)) == [h("90 61 41 FF")]  # AF on: not executable
    cam.handle(codec.power(1, False), 0.0)
    assert raws(cam.handle(codec.pan_tilt_home(1), 0.1)) == [h("90 61 41 FF")]
    assert raws(cam.handle(codec.power_inquiry(1), 0.1)) == [h("90 50 03 FF")]
    assert raws(cam.handle(h("82 09 06 12 FF"), 0.1)) == []  # another camera's packet: no reply


def test_strict_brc_rejects_zero_speed_drives_accepts_any_stop_and_answers_5_nibbles():
    p = load_profile("brc-h700")
    cam = ViscaCameraModel(p)
    assert raws(cam.handle(h("81 01 06 01 0C 00 02 03 FF"), 0.0)) == [h("90 60 02 FF")]  # obs-ptz #40
    assert raws(cam.handle(h("81 01 06 01 00 00 03 03 FF"), 0.0)) == [h("90 41 FF"), h("90 51 FF")]
    assert raws(cam.handle(h("81 01 06 01 18 14 03 03 FF"), 0.0)) == [h("90 41 FF"), h("90 51 FF")]
    cam.handle(codec.pan_tilt_absolute(1, -35416, 18749, 0x18, 0, pan_nibbles=5, single_speed=True), 0.0)
    cam.advance(30.0)
    ans = raws(cam.handle(codec.pan_tilt_position_inquiry(1), 30.0))[0]
    assert ans == h("90 50 0F 07 05 0A 08 04 09 03 0D FF")  # 12 bytes: 5-nibble pan


def test_boot_sequence_replies(d70):
    cam = ViscaCameraModel(d70)
    assert raws(cam.handle(codec.address_set(), 0.0)) == [h("88 30 02 FF")]
    assert raws(cam.handle(codec.if_clear(None), 0.0)) == [h("88 01 00 01 FF")]
    assert raws(cam.handle(codec.if_clear(1), 0.0)) == [h("90 50 FF")]
    assert raws(cam.handle(codec.version_inquiry(1), 0.0)) == [h("90 50 00 20 04 0E 01 00 02 FF")]
