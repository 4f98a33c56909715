"""Benchmark: one camnet daemon's frame-to-published-measurement latency (median, p99) and the measurement
messages per second it sustains, next to a bare Zenoh publish of the same payload on the same sessions,
measured in the same run. Real Zenoh on 127.0.0.1 (a router session for the daemon, a client subscriber that
counts deliveries). The mock camera runs unpaced (as fast as frames can be rendered), so the daemon's rate is
render + detect + node + publish; the render share is measured separately and printed.

    .venv/bin/python tests/bench/bench_daemon.py [--frames 400]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--puts", type=int, default=20000)
    args = ap.parse_args()


    from camnet.drivers.camera import open_camera

    from camnet import wire
    from camnet.cli_daemon import free_ports
    from camnet.daemon import Daemon, daemon_config_from_dict
    from camnet.transport.zenoh_transport import KeySpace, open_session, zenoh_config
    from camnet.vision.detector import WandDetector

    port = free_ports(1)[0]
    ep = f"tcp/127.0.0.1:{port}"
    router = open_session(zenoh_config(mode="router", listen=[ep]))
    client = open_session(zenoh_config(mode="client", connect=[ep]))
    got = {"n": 0}
    lock = threading.Lock()

    def on_sample(_s):
        with lock:
            got["n"] += 1

    keys = KeySpace("bench")
    client.declare_subscriber(keys.bcast(0, "calib", "m"), on_sample)
    try:
        time.sleep(0.5)
        url = "mock://wand?scenario=ring6&camera=0&seed=0&width=320&height=240&t0=0.0&realtime=0"
        with tempfile.TemporaryDirectory() as tmp:
            cfg = daemon_config_from_dict({"node": {"id": 0, "camera": url, "network": "bench",
                                                    "state_dir": str(Path(tmp) / "s"), "log_observations": False},
                                           "calibration": {"wand_length_m": 0.6}})
            d = Daemon(cfg, session=router)
            t0 = time.perf_counter()
            d.run(max_frames=args.frames, install_signals=False)  # closes the router session at the end
            wall = time.perf_counter() - t0
        time.sleep(0.3)
        lat = np.array(d.latencies_s)
        n_meas = len(lat)  # one latency sample per published measurement
        with lock:
            delivered_daemon = got["n"]

        # render + detect alone on the same camera (the share of the loop that is not the daemon's)
        cam = open_camera(url)
        det = WandDetector()
        t_r = []
        t_d = []
        for _ in range(min(args.frames, 200)):
            a = time.perf_counter()
            f = cam.read()
            b = time.perf_counter()
            det.detect(f.image)
            t_r.append(b - a)
            t_d.append(time.perf_counter() - b)
        cam.close()

    finally:
        client.close()

    # bare Zenoh publish of the same payload on a fresh router/client pair (the daemon closed its session)
    port = free_ports(1)[0]
    ep = f"tcp/127.0.0.1:{port}"
    router = open_session(zenoh_config(mode="router", listen=[ep]))
    client = open_session(zenoh_config(mode="client", connect=[ep]))
    got["n"] = 0
    try:
        client.declare_subscriber(keys.bcast(0, "calib", "m"), on_sample)
        time.sleep(0.5)
        payload = wire.encode(wire.Measurement(0, 1234, (100.0, 100.0, 150.0, 120.0), 0))
        pub = router.declare_publisher(keys.bcast(0, "calib", "m"))
        put_lat = np.empty(args.puts)
        t0 = time.perf_counter()
        for k in range(args.puts):
            a = time.perf_counter()
            pub.put(payload)
            put_lat[k] = time.perf_counter() - a
        put_wall = time.perf_counter() - t0
        time.sleep(0.5)
        with lock:
            delivered_bare = got["n"]
    finally:
        client.close()
        router.close()

    med, p99 = np.median(lat) * 1e3, np.percentile(lat, 99) * 1e3
    bmed, bp99 = np.median(put_lat) * 1e6, np.percentile(put_lat, 99) * 1e6
    rate = n_meas / wall
    bare_rate = args.puts / put_wall
    print(f"daemon: {args.frames} frames in {wall:.2f} s, {n_meas} measurements published "
          f"({rate:.0f} msg/s), {delivered_daemon} delivered to the subscriber")
    print(f"  frame-to-published-measurement latency: median {med:.2f} ms, p99 {p99:.2f} ms (n = {len(lat)})")
    print(f"  of which render (mock camera) median {np.median(t_r) * 1e3:.2f} ms is before the frame is handed "
          f"over; detect median {np.median(t_d) * 1e3:.2f} ms is inside the latency")
    print(f"bare Zenoh put of the same {len(payload)}-byte payload: median {bmed:.1f} µs, p99 {bp99:.1f} µs, "
          f"{bare_rate:.0f} msg/s, {delivered_bare}/{args.puts} delivered")
    print(f"ratios: daemon latency / bare put latency = {med * 1e3 / bmed:.0f}x (median); "
          f"bare put rate / daemon rate = {bare_rate / rate:.0f}x")


def receive_phase(n_msgs: int) -> None:
    """Messages per second the daemon sustains on its receive path: a neighbour (node 1) publishes measurement
    messages as fast as it can; the daemon (node 0, the edge owner, so subscribed) drains and handles them."""
    from camnet import wire
    from camnet.cli_daemon import free_ports
    from camnet.daemon import Daemon, daemon_config_from_dict
    from camnet.transport.zenoh_transport import KeySpace, open_session, zenoh_config

    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    router = open_session(zenoh_config(mode="router", listen=[ep]))
    peer = open_session(zenoh_config(mode="client", connect=[ep]))
    keys = KeySpace("benchrx")
    tok = peer.liveliness().declare_token(keys.alive(1))
    try:
        url = "mock://wand?scenario=ring6&camera=0&seed=0&width=320&height=240&t0=0.0&realtime=0&frames=1"
        with tempfile.TemporaryDirectory() as tmp:
            cfg = daemon_config_from_dict({"node": {"id": 0, "camera": url, "network": "benchrx", "neighbours": [1],
                                                    "state_dir": str(Path(tmp) / "s"), "log_observations": False},
                                           "calibration": {"wand_length_m": 0.6}})
            d = Daemon(cfg, session=router)
            th = threading.Thread(target=d.run, kwargs={"install_signals": False}, daemon=True)
            th.start()
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and (d.transport is None
                                                    or keys.bcast(1, "calib", "m") not in d.transport.subscriptions()):
                time.sleep(0.05)
            time.sleep(0.5)
            pub = peer.declare_publisher(keys.bcast(1, "calib", "m"))
            base = d.node.counters.get("received", 0)
            payloads = [wire.encode(wire.Measurement(1, 1000 + k, (100.0, 100.0, 150.0, 120.0), 0))
                        for k in range(n_msgs)]
            t0 = time.perf_counter()
            for p in payloads:
                pub.put(p)
            t_pub = time.perf_counter() - t0
            last, t_last = -1, time.perf_counter()
            while time.perf_counter() - t_last < 1.0:
                n = d.node.counters.get("received", 0) - base
                if n != last:
                    last, t_last = n, time.perf_counter()
                time.sleep(0.01)
            d.stop_event.set()
            th.join(timeout=10)
        print(f"receive path: {n_msgs} measurement messages published in {t_pub:.2f} s; the daemon handled {last} "
              f"in {t_last - t0:.2f} s = {last / (t_last - t0):.0f} msg/s sustained")
    finally:
        tok.undeclare()
        peer.close()


if __name__ == "__main__":
    main()
    receive_phase(20000)
