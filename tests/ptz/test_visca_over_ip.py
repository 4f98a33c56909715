"""Sony VISCA over IP (UDP, 8-byte header): the emulator's UDP face and the driver's viscaip:// port."""

from __future__ import annotations

import socket

import pytest
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.emulator import ViscaEmulator
from camnet.drivers.ptz.profiles import load_profile


def h(s: str) -> bytes:
    return bytes.fromhex(s)


@pytest.fixture
def udp_emulator(no_leaks):
    emu = ViscaEmulator(load_profile("evi-d70"), pty=False, udp_port=0, time_scale=20.0).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(1.0)
    try:
        yield emu, sock
    finally:
        sock.close()
        emu.close()


def exchange(sock, emu, dgram: bytes) -> bytes:
    sock.sendto(dgram, emu.udp_address)
    return sock.recv(2048)


def test_header_reset_sequence_echo_and_errors(udp_emulator):
    emu, sock = udp_emulator
    # control RESET as sent by visca-over-ip (visca.md §1.7): answered by control reply 01 with the same seq
    assert exchange(sock, emu, h("02 00 00 01 00 00 00 01 01")) == h("02 01 00 01 00 00 00 01 01")
    assert codec.ip_wrap(codec.IP_TYPE_COMMAND, 0, h("81 01 04 3F 02 01 FF")) == h(
        "01 00 00 07 00 00 00 00 81 01 04 3F 02 01 FF"
    )  # the preset-recall example, byte for byte
    ans = exchange(sock, emu, codec.ip_wrap(codec.IP_TYPE_INQUIRY, 7, codec.version_inquiry(1)))
    assert ans == codec.ip_wrap(codec.IP_TYPE_REPLY, 7, h("90 50 00 20 04 0E 01 00 02 FF"))
    # visca-over-ip sends inquiries with payload type 01 00: accepted too
    ans = exchange(sock, emu, codec.ip_wrap(codec.IP_TYPE_COMMAND, 8, codec.power_inquiry(1)))
    assert ans == codec.ip_wrap(codec.IP_TYPE_REPLY, 8, h("90 50 02 FF"))
    # a length field that disagrees with the payload: control ERROR 0F 02
    assert exchange(sock, emu, h("01 10 00 09 00 00 00 09 81 09 06 12 FF")) == h("02 01 00 02 00 00 00 00 0F 02")


def test_a_resend_with_the_same_sequence_number_is_not_executed_twice(udp_emulator):
    emu, sock = udp_emulator
    rel = codec.ip_wrap(codec.IP_TYPE_COMMAND, 41, codec.pan_tilt_relative(1, 100, 0, 0x18, 0x17))
    assert exchange(sock, emu, rel) == codec.ip_wrap(codec.IP_TYPE_REPLY, 41, h("90 41 FF"))
    assert sock.recv(2048) == codec.ip_wrap(codec.IP_TYPE_REPLY, 41, h("90 51 FF"))  # Completion, same seq
    # the controller missed the replies and resends with the same number: replies again, no second move
    assert exchange(sock, emu, rel) == codec.ip_wrap(codec.IP_TYPE_REPLY, 41, h("90 41 FF"))
    assert sock.recv(2048) == codec.ip_wrap(codec.IP_TYPE_REPLY, 41, h("90 51 FF"))
    assert emu.state()["pan_units"] == 100
    rel42 = codec.ip_wrap(codec.IP_TYPE_COMMAND, 42, codec.pan_tilt_relative(1, 100, 0, 0x18, 0x17))
    exchange(sock, emu, rel42)
    sock.recv(2048)
    assert emu.state()["pan_units"] == 200  # a new number is a new command


def test_driver_over_viscaip(udp_emulator):
    from camnet.drivers.ptz.visca_serial import ViscaPtz

    emu, _ = udp_emulator
    with ViscaPtz(emu.udp_url, "evi-d70", command_spacing_s=0, inquiry_spacing_s=0) as ptz:
        assert ptz.version().model_id == 0x040E
        ptz.goto(-45.0, 10.0)
        pos = ptz.position()
        assert pos.pan_deg == pytest.approx(-45.0) and pos.tilt_deg == pytest.approx(10.0, abs=0.076)
        m = ptz.goto(100.0, 0.0, pan_speed_deg_s=5.0, wait=False)
        ptz.stop()
        assert m.wait(2.0).interrupted
        ptz.zoom_to(hfov_deg=30.0)
        assert ptz.zoom().hfov_deg == pytest.approx(30.0, abs=0.1)
        assert ptz.stats.timeouts == 0 and ptz.stats.stray == 0


def test_viscaip_port_resends_an_unanswered_packet_with_its_sequence_number(udp_emulator):
    import serial
    from camnet.drivers.ptz import visca_serial  # noqa: F401  (registers the viscaip:// handler)

    emu, _ = udp_emulator
    port = serial.serial_for_url(emu.udp_url, timeout=0.5)
    try:
        rel = codec.pan_tilt_relative(1, 50, 0, 0x18, 0x17)
        port.write(rel)
        port.write(rel)  # a retry before any reply was read: same sequence number
        # the camera answers the resend with the ACK it already sent, and completes the move once
        assert port.read(9) == h("90 41 FF 90 41 FF 90 51 FF")
        assert port.read(3) == b""
        assert emu.state()["pan_units"] == 50
        assert emu.state()["counts"]["udp_resends"] == 1
        with pytest.raises(serial.SerialException, match="expected viscaip://"):
            serial.serial_for_url("viscaip://127.0.0.1", timeout=0.1)
    finally:
        port.close()
