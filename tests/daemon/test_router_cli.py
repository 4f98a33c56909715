"""`camnet router` as a separate process: two client-mode transports exchange a broadcast and see each other's
presence through it (client -> router -> client routes); SIGTERM ends it with exit code 0."""

from __future__ import annotations

import subprocess
import sys
import time

from camnet.cli_daemon import free_ports
from camnet.transport.zenoh_transport import ZenohNode, open_session, zenoh_config


def test_router_process_routes_clients_and_stops_cleanly(terminate):
    port = free_ports(1)[0]
    ep = f"tcp/127.0.0.1:{port}"
    p = subprocess.Popen([sys.executable, "-m", "camnet", "router", "--listen", ep], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, start_new_session=True)
    sessions = []
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                a = open_session(zenoh_config(mode="client", connect=[ep]))
                break
            except Exception:
                assert time.monotonic() < deadline and p.poll() is None, "router did not come up"
                time.sleep(0.2)
        sessions.append(a)
        b = open_session(zenoh_config(mode="client", connect=[ep]))
        sessions.append(b)
        ta = ZenohNode(a, "rt", 0, clock=time.monotonic).endpoint("calib")
        tb = ZenohNode(b, "rt", 1, clock=time.monotonic).endpoint("calib")
        ta.declare_channels(("e",))
        tb.declare_channels(("e",))
        # Each side learns of the other from the router's liveliness replay, in either order.
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (tb.neighbours() != {0} or ta.neighbours() != {1}):
            time.sleep(0.02)
        assert tb.neighbours() == {0} and ta.neighbours() == {1}
        tb.refresh_interest()
        time.sleep(0.3)
        ta.broadcast(b"hello", kind="global_pose", channel="e")
        deadline = time.monotonic() + 5
        got = []
        while time.monotonic() < deadline and not got:
            got = tb.receive()
            time.sleep(0.02)
        assert [(r.src, r.payload) for r in got] == [(0, b"hello")]
    finally:
        for s in sessions:
            s.close()
        code = terminate(p)
    assert code == 0
