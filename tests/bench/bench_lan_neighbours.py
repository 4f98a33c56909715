"""Benchmark: daemons on a LAN without a configured neighbour list, in worlds where each camera shares the wand
with a few others (corridorN: N cameras along a corridor, 2.5 m apart). Per network size, the subscriptions and
the bits received per node, with neighbours discovered from sightings (the default) against every present daemon a
neighbour (node.neighbours = all others: the baseline, run the same way in the same process). Real daemon
processes, real Zenoh on 127.0.0.1 (every daemon a router, free ports), mock cameras at 320x240, 10 Hz.

One wand walks the corridor, so in a long corridor a camera sees it only for part of the session (corridor24: the
first camera after 184 s): the figures are over the whole wand session (`--window-s` shortens it), from the moment
every daemon answers to the session's end, and neighbours are counted over the cameras that saw the wand.

    .venv/bin/python tests/bench/bench_lan_neighbours.py --sizes 6,12,24
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from camnet.cli_daemon import LocalNetwork, wait_for_session
from camnet.status import query_status
from camnet.world.scenarios import load_scenario_config


def measure(size: int, everyone: bool, window_s: float | None, root: Path) -> dict:
    mode = "everyone" if everyone else "discovered"
    scenario = f"corridor{size}"
    session_s = load_scenario_config(scenario).duration_s
    net = LocalNetwork(root / f"{size}-{mode}", scenario, 0, network=f"lan{os.getpid()}{size}{mode[0]}",
                       all_neighbours=everyone)
    net.prepare()
    net.start_all()
    try:
        session = wait_for_session(net, 60.0)
        try:
            deadline = time.monotonic() + 120.0
            while len(query_status(session, net.network, 3.0)["nodes"]) < size and time.monotonic() < deadline:
                time.sleep(1.0)
            a = query_status(session, net.network, 3.0)["nodes"]
            end = net.epoch_unix_s + session_s if window_s is None else time.time() + window_s
            time.sleep(max(0.0, end - time.time()))
            b = query_status(session, net.network, 3.0)["nodes"]
        finally:
            session.close()
    finally:
        net.stop_all(timeout_s=20.0)
    common = sorted(set(a) & set(b))
    rx = [(b[k]["traffic"]["bits_received"] - a[k]["traffic"]["bits_received"])
          / max(b[k]["uptime_s"] - a[k]["uptime_s"], 1e-9) for k in common]
    subs = [len(b[k]["subscriptions"]) for k in common]
    saw = [k for k in common if b[k]["measurements"] > 0]
    nbrs = [len(b[k]["neighbours"]) for k in saw] or [0]
    digest = [b[k]["traffic"]["by_kind_bits_sent"].get("sighting_digest", 0) for k in common]
    return {"size": size, "mode": mode, "answering": len(common), "saw_wand": len(saw),
            "window_s": float(statistics.median([b[k]["uptime_s"] - a[k]["uptime_s"] for k in common])),
            "neighbours_median": statistics.median(nbrs), "neighbours_max": max(nbrs),
            "subscriptions_median": statistics.median(subs), "subscriptions_max": max(subs),
            "rx_bits_per_s_median": statistics.median(rx), "rx_bits_per_s_max": max(rx),
            "digest_bits_sent_total": sum(digest)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="6,12,24")
    ap.add_argument("--window-s", type=float, default=None,
                    help="measure this long after every daemon answers (default: to the end of the wand session)")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.sizes.split(",")):
            for everyone in (False, True):
                r = measure(n, everyone, args.window_s, Path(tmp))
                rows.append(r)
                print(f"{n:3d} daemons {r['mode']:10s}: {r['saw_wand']} saw the wand in {r['window_s']:.0f} s; "
                      f"neighbours median {r['neighbours_median']:4.1f} max "
                      f"{r['neighbours_max']:3d}; subscriptions median {r['subscriptions_median']:5.1f} max "
                      f"{r['subscriptions_max']:3d}; received per node {r['rx_bits_per_s_median'] / 1e3:7.1f} kbit/s "
                      f"median, {r['rx_bits_per_s_max'] / 1e3:7.1f} max", flush=True)
    print("\nratios, discovered / everyone (same size, same process):")
    by = {(r["size"], r["mode"]): r for r in rows}
    for n in sorted({r["size"] for r in rows}):
        d, e = by[(n, "discovered")], by[(n, "everyone")]
        print(f"{n:3d} daemons: subscriptions {d['subscriptions_median'] / e['subscriptions_median']:.2f}, "
              f"bits received {d['rx_bits_per_s_median'] / e['rx_bits_per_s_median']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
