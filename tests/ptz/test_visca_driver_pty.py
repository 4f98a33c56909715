"""The real VISCA driver against the emulator over a pty: every command and inquiry, every error reply, buffer
full, a stop during a move, garbled/truncated replies, threads, 9600-baud timing, TCP, a third-party boot."""

from __future__ import annotations

import statistics
import threading
import time

import pytest
import serial
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.codec import PtzError, PtzProtocolError, PtzTimeoutError

from camnet.errors import DeviceError, InputError


def h(s: str) -> bytes:
    return bytes.fromhex(s)


def test_every_command_and_inquiry(make_head):
    emu, ptz = make_head("evi-d70")
    v = ptz.boot()
    assert (v.vendor_id, v.model_id, v.max_socket) == (0x0020, 0x040E, 2)
    assert ptz.max_speed_bytes() == (0x18, 0x17)
    assert ptz.power_on()
    m = ptz.goto(45.0, -20.0)
    assert m.done and m.socket == 1 and not m.interrupted
    pos = ptz.position()
    assert (pos.pan_deg, pos.tilt_deg) == (pytest.approx(45.0), pytest.approx(-19.95, abs=0.076))
    assert emu.state()["pan_deg"] == pytest.approx(45.0)
    ptz.move_by(-5.0, 2.0)
    pos = ptz.position()
    # whole VISCA units: 0.075 deg each on this model
    assert pos.pan_deg == pytest.approx(40.0, abs=0.076) and pos.tilt_deg == pytest.approx(-18.0, abs=0.076)
    ptz.drive(-30.0, 0.0).wait()  # left at ~30 deg/s
    time.sleep(0.1)
    assert ptz.position().pan_deg < 40.0
    ptz.stop().wait()
    ptz.home()
    assert ptz.position().pan_units == 0 and ptz.position().tilt_units == 0
    ptz.reset()
    assert ptz.position().pan_units == 0
    z = ptz.zoom_to(hfov_deg=12.0)
    assert z.done and ptz.zoom().hfov_deg == pytest.approx(12.0, abs=0.05)
    ptz.zoom_to(units=0x4000)
    assert ptz.zoom_units() == 0x4000
    ptz.zoom_to(focal_px=2000.0)
    assert ptz.zoom().focal_px == pytest.approx(2000.0, rel=0.005)
    ptz.zoom_drive(-1, speed=7).wait()
    time.sleep(0.05)
    ptz.zoom_drive(0).wait()
    assert ptz.zoom_units() < 0x4000
    assert ptz.focus_mode_auto()
    ptz.set_focus_auto(False).wait()
    assert not ptz.focus_mode_auto()
    ptz.focus_to(0x8000)
    assert ptz.focus_units() == 0x8000
    ptz.focus_drive(-1, 3).wait()
    ptz.focus_drive(0).wait()
    ptz.set_focus_auto(True).wait()
    ptz.power(False)
    assert not ptz.power_on()
    ptz.power(True)
    assert ptz.power_on()
    assert ptz.cancel(1) is False  # nothing to cancel
    m = ptz.goto(-90.0, 0.0, pan_speed_deg_s=5.0, wait=False)
    ptz.if_clear(broadcast=False)  # IF_Clear to the camera (z0 50 FF): sockets emptied, motion stopped
    with pytest.raises(PtzError, match="cleared by IF_Clear"):
        m.wait(0.5)
    time.sleep(0.1)
    assert not emu.state()["moving"]["pan"]
    assert ptz.stats.timeouts == 0 and ptz.stats.stray == 0 and ptz.stats.garbage_bytes == 0


def test_every_error_reply_is_a_ptz_error_with_its_code(make_head):
    _emu, ptz = make_head("evi-d70")
    with pytest.raises(PtzError, match="message length") as e:
        ptz.send_raw(bytes([0x81, *range(1, 17)]) + b"\xff")
    assert e.value.code == codec.ERR_MESSAGE_LENGTH
    with pytest.raises(PtzError, match="syntax error") as e:
        ptz.send_raw(h("81 01 7E 01 FF"))
    assert e.value.code == codec.ERR_SYNTAX
    with pytest.raises(PtzError, match="not executable") as e:
        ptz.focus_to(0x5000)  # auto focus is on
    assert (e.value.code, e.value.socket) == (codec.ERR_NOT_EXECUTABLE, 1)
    m = ptz.goto(-170.0, 0.0, pan_speed_deg_s=5.0, wait=False)
    assert ptz.cancel(m.socket) is True
    with pytest.raises(PtzError, match="cancelled") as e:
        m.wait()
    assert e.value.code == codec.ERR_CANCELLED
    with pytest.raises(PtzError, match="no socket") as e:
        ptz.send_raw(codec.cancel(1, 2))
    assert (e.value.code, e.value.socket) == (codec.ERR_NO_SOCKET, 2)
    # buffer full: both sockets busy with moves, a third move
    ptz.set_focus_auto(False).wait()
    a = ptz.goto(100.0, 0.0, pan_speed_deg_s=5.0, wait=False)
    b = ptz.zoom_to(units=0x4000, wait=False)
    assert {a.socket, b.socket} == {1, 2}
    with pytest.raises(PtzError, match="buffer full") as e:
        ptz.send_raw(codec.focus_direct(1, 0x9000))
    assert e.value.code == codec.ERR_BUFFER_FULL
    # bad input is refused before anything is sent
    with pytest.raises(InputError, match="--pan-deg"):
        ptz.goto(200.0, 0.0)


def test_buffer_full_is_retried_until_a_socket_frees(make_head):
    _emu, ptz = make_head("evi-d70", time_scale=5.0)
    ptz.set_focus_auto(False).wait()
    # slow enough (20° at 10°/s = 2 s, 0.4 s at 5×) that both sockets are still busy when the focus goes out
    a = ptz.goto(20.0, 0.0, pan_speed_deg_s=10.0, wait=False)
    b = ptz.zoom_to(units=0x2000, wait=False)
    t0 = time.monotonic()
    c = ptz.focus_to(0x9000, wait=False)  # buffer full at first; sent again when a socket is free
    assert ptz.stats.buffer_full >= 1
    assert a.done or b.done
    assert c.socket in (1, 2) and time.monotonic() - t0 > 0.02
    c.wait()
    assert ptz.focus_units() == 0x9000


def test_stop_during_a_move_and_with_both_sockets_busy(make_head):
    _emu, ptz = make_head("evi-d70", time_scale=1.0)
    m = ptz.goto(170.0, 0.0, pan_speed_deg_s=30.0, wait=False)
    waiter = {}
    t = threading.Thread(target=lambda: waiter.setdefault("move", m.wait()))
    t.start()
    time.sleep(0.3)
    ptz.stop()  # sent while the goto is pending in another thread
    t.join(2.0)
    assert not t.is_alive() and waiter["move"].interrupted
    time.sleep(0.3)  # deceleration
    p1 = ptz.position().pan_deg
    time.sleep(0.2)
    assert ptz.position().pan_deg == p1 and 3.0 < p1 < 30.0
    # both sockets busy: the stop gets buffer full, cancels the pan-tilt socket, then stops
    ptz.set_focus_auto(False).wait()
    m = ptz.goto(-170.0, 0.0, pan_speed_deg_s=30.0, wait=False)
    ptz.zoom_to(units=0x4000, wait=False)
    time.sleep(0.2)
    ptz.stop()
    with pytest.raises(PtzError, match="cancelled"):
        m.wait(1.0)
    assert m.interrupted and ptz.stats.buffer_full >= 1
    time.sleep(0.3)
    p2 = ptz.position().pan_deg
    time.sleep(0.2)
    assert ptz.position().pan_deg == p2 and p2 > -20.0


def test_garbled_and_truncated_replies(make_head):
    emu, ptz = make_head("evi-d70")
    ptz.goto(-30.0, 15.0)
    expected = ptz.position()
    emu.inject_fault("garble")  # a nibble byte becomes 0x1F
    assert ptz.position() == expected
    assert ptz.stats.garbled == 1 and ptz.stats.retries == 1
    emu.inject_fault("truncate")  # the last nibble and the FF are lost
    assert ptz.position() == expected
    assert ptz.stats.timeouts == 1 and ptz.stats.retries == 2 and ptz.stats.garbage_bytes > 0
    emu.inject_fault("garble")
    emu.inject_fault("garble")
    emu.inject_fault("garble")
    with pytest.raises(PtzProtocolError, match="nibble"):
        ptz.position()  # retries exhausted: a clear error, never a wrong value
    # a garbled ACK on a non-idempotent relative move: timeout, and no retry (it could move twice). The move
    # is slow so that its Completion (which would also prove acceptance) comes after the ACK timeout.
    before = ptz.position()
    emu.inject_fault("garble")
    retries = ptz.stats.retries
    with pytest.raises(PtzTimeoutError, match="RelativePosition"):
        ptz.move_by(10.0, 0.0, pan_speed_deg_s=0.7)
    assert ptz.stats.retries == retries
    deadline = time.monotonic() + 3.0
    while emu.state()["moving"]["pan"] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ptz.position().pan_deg == pytest.approx(before.pan_deg + 10.0, abs=0.076)  # executed exactly once


def test_threads_share_one_head(make_head):
    _emu, ptz = make_head("evi-d70")
    errors, positions = [], []

    def poll():
        try:
            for _ in range(25):
                positions.append(ptz.position())
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=poll) for _ in range(4)]
    for t in threads:
        t.start()
    ptz.goto(60.0, 30.0)
    ptz.zoom_to(units=0x3000)
    for t in threads:
        t.join(10)
    assert not errors and len(positions) == 100
    assert all(-0.1 <= p.pan_deg <= 60.1 and -0.1 <= p.tilt_deg <= 30.1 for p in positions)
    assert ptz.stats.stray == 0 and ptz.stats.timeouts == 0


def test_round_trip_time_at_9600_baud_is_the_wire_time(make_head):
    _emu, ptz = make_head("evi-d70", baud=9600, time_scale=1.0, processing_latency_s=0.0)
    ptz.position()
    rtts = []
    for _ in range(20):
        t0 = time.monotonic()
        ptz.position()
        rtts.append(time.monotonic() - t0)
    wire = (5 + 11) * 10 / 9600  # inquiry 5 B + answer 11 B, 10 bits each: 16.7 ms
    assert min(rtts) >= wire  # never faster than the line
    assert statistics.median(rtts) < wire + 0.010, rtts  # and little overhead (scheduling on a busy machine)
    # a profile's spacing is honoured: PTZOptics needs >= 150 ms between inquiries
    _emu2, ptz2 = make_head("ptzoptics-g2", baud=9600, time_scale=1.0, driver_kw={"inquiry_spacing_s": None})
    ptz2.position()
    t0 = time.monotonic()
    for _ in range(3):
        ptz2.position()
    # sends are >= 150 ms apart; answer-to-answer times also carry the jitter of two round trips
    assert 0.145 <= (time.monotonic() - t0) / 3 < 0.25


def test_completion_arrives_when_the_move_really_ends(make_head):
    _emu, ptz = make_head("evi-d70", baud=9600, time_scale=1.0)
    p = ptz.profile
    vv = p.pan.byte_for_speed(40.0)
    m = ptz.goto(30.0, 0.0, pan_speed_deg_s=40.0)
    ideal = p.move_time_s(30.0, 0.0, vv, p.tilt.speed_max)
    # the camera starts once the 15-byte command is in, and its 3-byte Completion takes 3 byte times
    earliest = ideal + (15 + 3) * 10 / 9600
    # never before the move really ends; the upper bound leaves room for a loaded 2-core machine
    assert earliest - 0.005 <= m.duration_s <= earliest + 0.1, (m.duration_s, earliest)


def test_five_nibble_model_and_tcp(make_head):
    _emu, ptz = make_head("brc-h700", tcp_port=0, url="tcp")
    assert ptz.url.startswith("socket://127.0.0.1:")
    ptz.goto(120.0, -25.0)
    pos = ptz.position()
    assert pos.pan_deg == pytest.approx(120.0, abs=0.005) and pos.tilt_deg == pytest.approx(-25.0, abs=0.005)
    assert pos.pan_units < 0  # this model counts +units to the left
    ptz.drive(50.0, 0.0).wait()  # single speed, non-zero stop speeds (BRC rejects 00)
    ptz.stop().wait()


def test_unopenable_port_is_a_device_error(no_leaks):
    from camnet.drivers.ptz.visca_serial import ViscaPtz

    with pytest.raises(DeviceError, match="/dev/nonexistent-visca"):
        ViscaPtz("/dev/nonexistent-visca", "evi-d70")


def test_third_party_boot_sequence_is_answered_as_a_camera_does(no_leaks):
    """libvisca's start-up bytes (visca.md §5.2: AddressSet twice, IF_Clear, CAM_VersionInq) from a plain
    pyserial client at 9600 baud; replies are checked byte for byte against the Sony tables."""
    from camnet.drivers.ptz.emulator import ViscaEmulator
    from camnet.drivers.ptz.profiles import load_profile

    with (
        ViscaEmulator(load_profile("evi-d70"), baud=9600) as emu,
        serial.Serial(emu.port, 9600, timeout=0.5) as client,
    ):
        for packet, reply in [
            ("88 30 01 FF", "88 30 02 FF"),
            ("88 30 01 FF", "88 30 02 FF"),
            ("81 01 00 01 FF", "90 50 FF"),
            ("81 09 00 02 FF", "90 50 00 20 04 0E 01 00 02 FF"),
            ("81 09 06 12 FF", "90 50 00 00 00 00 00 00 00 00 FF"),
            ("81 01 06 04 FF", "90 41 FF"),
        ]:
            t0 = time.monotonic()
            client.write(h(packet))
            assert client.read(len(h(reply))) == h(reply), packet
            # wire time: the packet and its reply at 10 bits per byte
            assert time.monotonic() - t0 >= (len(h(packet)) + len(h(reply))) * 10 / 9600
        assert client.read(3) == h("90 51 FF")  # Home completes (already home)


def test_spy_url_logs_the_traffic(make_head, tmp_path):
    """pyserial's spy:// wrapper (a device path inside) works as a port: a hex log of the VISCA exchange."""
    log = tmp_path / "spy.txt"
    emu, _ = make_head("evi-d70", driver=False)
    from camnet.drivers.ptz.visca_serial import ViscaPtz

    with ViscaPtz(f"spy://{emu.port}?file={log}", "evi-d70", command_spacing_s=0, inquiry_spacing_s=0) as ptz:
        ptz.boot()
        ptz.zoom_drive(+1).wait()  # standard-speed tele, then wide, then stop
        ptz.zoom_drive(-1).wait()
        ptz.zoom_drive(0).wait()
    text = log.read_text()
    for sent in (
        "88 30 01 FF",
        "88 01 00 01 FF",
        "81 09 00 02 FF",
        "81 01 04 07 02 FF",
        "81 01 04 07 03 FF",
        "81 01 04 07 00 FF",
    ):
        assert sent in text, sent


def test_a_new_goto_overrides_a_pending_one(make_head):
    emu, ptz = make_head("evi-d70", time_scale=5.0)
    first = ptz.goto(-120.0, 0.0, pan_speed_deg_s=20.0, wait=False)
    time.sleep(0.05)
    second = ptz.goto(10.0, 5.0, wait=False)
    assert first.wait(1.0).interrupted and not second.interrupted
    second.wait()
    assert ptz.position().pan_deg == pytest.approx(10.0, abs=0.076)
    assert emu.state()["sockets"] == {1: None, 2: None}


def test_viscaemu_url_runs_the_driver_against_a_private_emulator(no_leaks):
    from camnet.drivers.ptz.visca_serial import ViscaPtz

    with ViscaPtz("viscaemu://brc-h700?baud=0&time_scale=20", "brc-h700", command_spacing_s=0) as ptz:
        assert ptz.boot().vendor_id == 0x0001
        ptz.goto(-60.0, 30.0)
        assert ptz.position().pan_deg == pytest.approx(-60.0, abs=0.005)
    with pytest.raises(DeviceError, match=r"viscaemu://evi-d99: .*unknown PTZ model"):
        ViscaPtz("viscaemu://evi-d99", "evi-d70")
    with pytest.raises(DeviceError, match="option 'speed' unknown"):
        ViscaPtz("viscaemu://evi-d70?speed=3", "evi-d70")


def test_a_truncated_answer_is_reported_with_the_bytes_that_arrived(make_head):
    emu, ptz = make_head("evi-d70", driver_kw={"retries": 0})
    emu.inject_fault("truncate")  # 90 50 00 00 00 00 FF loses its last nibble and the FF
    with pytest.raises(PtzTimeoutError) as e:
        ptz.zoom_units()
    msg = str(e.value)
    assert "CAM_ZoomPosInq" in msg and ptz.url in msg and "sent 81 09 04 47 ff" in msg
    assert "received 90 50 00 00 00 (incomplete: no FF)" in msg
    assert ptz.zoom_units() == 0  # the next answer's header ends the fragment; the parser is in step again


@pytest.mark.parametrize(
    "model,stop",
    [
        ("evi-d70", "81 01 06 01 18 18 03 03 FF"),  # WW 18 is above the EVI-D70 tilt maximum 17
        ("evi-d70", "81 01 06 01 7F 00 03 03 FF"),
        ("brc-h700", "81 01 06 01 00 00 03 03 FF"),  # obs-ptz's stop template (visca.md §1.2)
    ],
)
def test_a_stop_is_accepted_whatever_its_speed_bytes(make_head, model, stop):
    emu, ptz = make_head(model)
    ptz.drive(30.0, 0.0).wait()
    time.sleep(0.05)
    assert ptz.send_raw(h(stop)).kind is codec.ReplyKind.ACK
    time.sleep(0.3)
    assert not emu.state()["moving"]["pan"]


def test_a_brc_drive_with_a_zero_speed_byte_is_still_a_syntax_error(make_head):
    """BRC-300 answers 60 02 to a single-axis drive with speed 00 (visca.md §4); only the full stop is exempt."""
    _emu, ptz = make_head("brc-h700")
    with pytest.raises(PtzError, match="syntax error"):
        ptz.send_raw(h("81 01 06 01 0C 00 02 03 FF"))
