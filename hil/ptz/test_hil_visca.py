"""Contract tests of the VISCA driver against a real PTZ head (see hil/ptz/README.md). Skipped without one."""

from __future__ import annotations

import os
import time

import pytest
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.codec import PtzError

PORT = os.environ.get("CAMNET_PTZ_PORT")
MODEL = os.environ.get("CAMNET_PTZ_MODEL", "evi-d70")
BAUD = int(os.environ["CAMNET_PTZ_BAUD"]) if os.environ.get("CAMNET_PTZ_BAUD") else None

pytestmark = [
    pytest.mark.hil,
    pytest.mark.skipif(not PORT, reason="no PTZ head: set CAMNET_PTZ_PORT (see hil/ptz/README.md)"),
]


@pytest.fixture(scope="module")
def ptz():
    from camnet.drivers.ptz.visca_serial import ViscaPtz

    head = ViscaPtz(PORT, MODEL, baud=BAUD)
    try:
        yield head
    finally:
        try:
            head.stop()
        finally:
            head.close()


def test_boot_and_version(ptz):
    v = ptz.boot()
    print("version:", v)
    assert v.max_socket == 2
    assert v.vendor_id in (0x0001, 0x0020, ptz.profile.vendor_id)


def test_absolute_move_reaches_target_and_completes_when_still(ptz):
    k = ptz.profile.pan.deg_per_unit
    for pan, tilt in [(30.0, 10.0), (-30.0, -10.0), (0.0, 20.0)]:
        m = ptz.goto(pan, tilt, timeout_s=30.0)
        p1 = ptz.position()
        time.sleep(0.3)
        p2 = ptz.position()
        print(f"goto {pan:+.1f},{tilt:+.1f}: {m.duration_s:.2f} s -> {p1.pan_deg:+.3f},{p1.tilt_deg:+.3f}")
        assert (p1.pan_units, p1.tilt_units) == (p2.pan_units, p2.tilt_units)
        assert abs(p1.pan_deg - pan) <= 1.01 * k and abs(p1.tilt_deg - tilt) <= 1.01 * ptz.profile.tilt.deg_per_unit


def test_stop_during_a_move(ptz):
    ptz.goto(-30.0, 0.0, timeout_s=30.0)
    m = ptz.goto(30.0, 0.0, pan_speed_deg_s=10.0, wait=False)
    time.sleep(1.0)
    ptz.stop()
    time.sleep(0.5)
    a = ptz.position()
    time.sleep(0.3)
    b = ptz.position()
    print(f"stopped at {a.pan_deg:+.3f} deg; move interrupted={m.interrupted}")
    assert a.pan_units == b.pan_units and -30.0 < a.pan_deg < 30.0


def test_error_replies(ptz):
    with pytest.raises(PtzError) as e:
        ptz.send_raw(bytes.fromhex("81 01 7E 01 FF"))
    assert e.value.code == codec.ERR_SYNTAX
    with pytest.raises(PtzError) as e:
        ptz.send_raw(codec.cancel(ptz.address, 2))
    assert e.value.code == codec.ERR_NO_SOCKET


def test_zoom_to_field_of_view(ptz):
    ptz.zoom_to(hfov_deg=20.0, timeout_s=15.0)
    z = ptz.zoom()
    print(f"zoom {z.units:#06x}: HFOV {z.hfov_deg:.2f} deg (profile model), f {z.focal_px:.1f} px")
    assert z.units == ptz.profile.zoom.units_for_hfov(20.0)
    ptz.zoom_to(units=0, timeout_s=15.0)


def test_inquiry_round_trip_is_at_least_the_wire_time(ptz):
    n, t0 = 10, time.monotonic()
    for _ in range(n):
        ptz.position()
    rtt = (time.monotonic() - t0) / n
    wire = (5 + 3 + ptz.profile.pan_nibbles + 4) * 10 / ptz.baud
    print(
        f"inquiry round trip {rtt * 1000:.1f} ms (wire {wire * 1000:.1f} ms, spacing "
        f"{ptz.inquiry_spacing_s * 1000:.0f} ms)"
    )
    assert rtt >= wire
