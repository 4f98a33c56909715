"""Benchmark: the operator's page (`camnet ui`) in headless chromium (Debian's, through selenium): how long the page
takes to load and draw every panel, how long an update takes from the status poll and from the server's push to
being drawn, how long a draw holds the page's main thread, and how late the page's timers run meanwhile (the page
stays responsive when they run on time).

Against real `camnet daemon` processes (`--sizes`) on Zenoh over loopback (routers on free ports), mock cameras
at 320x240: ring6 for 6 daemons, the first N cameras of cube50 for more, at --fps frames/s (2 by default). Thirty
daemons do not fit two shared cores beside the browser (their load passed 50 and chromium stopped answering), so
the page alone is also measured at `--synthetic` node counts: its model fed synthetic replies of cube50's cameras
every second, every σ, coverage cell and counter moving at each poll, so every panel is drawn at every update.

    .venv/bin/python tests/bench/bench_ui.py --sizes 6,12 --synthetic 30 [--loads 5] [--window-s 20] [--fps 2]

Page load: from the navigation's start to the first draw that shows every node answering (`firstRenderMs` of
camnet/ui/static/app.js); the first load fetches plotly.js (4.8 MB), the later ones take it from the cache.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import tempfile
import time
import urllib.request
from pathlib import Path

from camnet.cli_daemon import LocalNetwork, wait_for_session
from camnet.cli_daemon import wait_until as _wait
from camnet.ui.browser import HeadlessChromium
from camnet.ui.server import OperatorUi

LAG_PROBE_JS = """
window.lagMs = [];
let expected = performance.now() + 50;
window.lagTimer = setInterval(() => { const now = performance.now(); lagMs.push(now - expected); expected = now + 50; },
                              50);
return [camnetUi.pushToRenderMs.length, camnetUi.pollToRenderMs.length, camnetUi.renderMs.length];
"""


class FirstCameras(LocalNetwork):
    """The first `count` cameras of a scenario, one daemon each."""

    count: int = 0

    def prepare(self) -> None:
        from camnet.world.scenarios import build_scenario

        sc = build_scenario(self.scenario, self.seed)
        self.cam_ids = sc.camera_ids[:self.count]
        self.wand_length_m = sc.wand_length_m
        self._write_configs(list(range(self.count)))


def _pct(v: list[float], p: float) -> float:
    v = sorted(v)
    return v[min(len(v) - 1, round(p / 100 * (len(v) - 1)))] if v else float("nan")


def measure_page(url: str, size: int, loads: int, window_s: float) -> dict:
    """Load the page `loads` times, then follow its live updates for `window_s` with a timer probing its main
    thread every 50 ms."""
    load_avg = [os.getloadavg()[0]]  # the machine is shared: its load says how far to trust the timings
    with HeadlessChromium(1400, 1800) as browser:
        load_ms = []
        for _ in range(loads):
            browser.driver.get(url)
            _wait(lambda: browser.js("return window.camnetUi && camnetUi.firstRenderMs != null && "
                                     f"+document.getElementById('summary').dataset.answering === {size}"), 60.0,
                  "the page's first draw")
            load_ms.append(browser.js("return camnetUi.firstRenderMs"))
        start = browser.js(LAG_PROBE_JS)
        time.sleep(window_s)
        load_avg.append(os.getloadavg()[0])
        got = browser.js("clearInterval(lagTimer); return {push: camnetUi.pushToRenderMs, "
                         "poll: camnetUi.pollToRenderMs, render: camnetUi.renderMs, lag: lagMs, "
                         "error: camnetUi.lastError,"
                         " calibrated: +document.getElementById('summary').dataset.calibrated};")
    with urllib.request.urlopen(url + "state.json", timeout=10) as r:
        state_bytes = len(r.read())
    push, poll, render = got["push"][start[0]:], got["poll"][start[1]:], got["render"][start[2]:]
    return {"calibrated": got["calibrated"], "updates": len(render),
            "load_first_ms": load_ms[0], "load_median_ms": statistics.median(load_ms[1:] or load_ms),
            "push_to_draw_median_ms": statistics.median(push), "poll_to_draw_median_ms": statistics.median(poll),
            "draw_median_ms": statistics.median(render), "draw_max_ms": max(render),
            "timer_lag_p99_ms": _pct(got["lag"], 99), "timer_lag_max_ms": max(got["lag"]),
            "state_kB": state_bytes / 1e3, "page_error": got["error"], "loadavg_1min": max(load_avg)}


def measure_daemons(size: int, loads: int, window_s: float, fps: float, settle_s: float, root: Path) -> dict:
    scenario = "ring6" if size <= 6 else "cube50"
    net = FirstCameras(root / f"n{size}", scenario, 0, network=f"uib{os.getpid()}n{size}", extra_url=f"&fps={fps:g}")
    net.count = size
    net.prepare()
    net.start_all()
    ui = None
    try:
        ui = OperatorUi(net.network, wait_for_session(net, 90.0), interval_s=1.0).start()
        _wait(lambda: sum(st == "up" for st in ui.model.states(time.monotonic()).values()) == size, 180.0,
              f"all {size} daemons to answer")
        # the page as the operator sees it mid-session: wait (bounded) until half the cameras hold a pose
        deadline = time.monotonic() + settle_s
        while time.monotonic() < deadline and 2 * sum(
                1 for r in list(ui.model.nodes.values()) if r.status and r.status["calibrated"]) < size:
            time.sleep(1.0)
        row = measure_page(ui.url, size, loads, window_s)
        row["poll_ms"] = ui.model.poll["duration_ms"]
    finally:
        if ui is not None:
            ui.close()
        net.stop_all(timeout_s=20.0)
    return {"daemons": size, "source": f"{scenario} daemons, {fps:g} fps", **row}


@functools.cache
def _cube50(seed: int):
    from camnet.world.scenarios import build_scenario

    return build_scenario("cube50", seed)


def synthetic_statuses(size: int, t_s: float, seed: int = 0) -> dict[int, dict]:
    """Status replies of `size` calibrating cameras of cube50 (the truth's poses in camera 0's frame, six
    nearest neighbours each) at `t_s` seconds into a session: every σ, coverage cell and counter moves at every
    poll, so every panel is drawn again at every update (the page's worst case)."""
    import numpy as np

    sc = _cube50(seed)
    ids = sc.camera_ids[:size]
    T0_inv = np.linalg.inv(sc.T_world_cam[ids[0]])
    centres = np.array([sc.T_world_cam[c][:3, 3] for c in ids])
    rng = np.random.default_rng(int(t_s * 10) + seed)
    out = {}
    for i, c in enumerate(ids):
        T = T0_inv @ sc.T_world_cam[c]
        sd_m = 0.0 if i == 0 else 0.003 + 0.05 * np.exp(-t_s / 60.0) * (1 + 0.1 * (i % 7))
        cov = np.diag([sd_m**2] * 3 + [1e-6] * 3)
        nbrs = [int(k) for k in np.argsort(np.linalg.norm(centres - centres[i], axis=1))[1:7]]
        cam = sc.intrinsics[c]
        counts = rng.poisson(max(t_s, 1.0) / 10.0, size=(6, 8))
        pose = {"reference": 0, "R_world_camera": T[:3, :3].tolist(), "t_world_camera": T[:3, 3].tolist(),
                "covariance": cov.tolist(), "sigma_position_m": float(np.sqrt(3) * sd_m),
                "sigma_rotation_deg": 0.02, "rotvec_world_camera_rad": [0.0, 0.0, 0.0], "hops": 1}
        out[i] = {"node": i, "network": "synthetic", "brains": ["calib"], "alive": True,
                  "role": "reference" if i == 0 else "peer", "camera": "mock://wand", "calibrated": True,
                  "reference": 0, "pose": pose, "pose_age_s": 1.0,
                  "intrinsics": {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx,
                                 "cy": cam.cy, "dist": list(cam.dist)},
                  "wand_length_m": sc.wand_length_m, "neighbours": nbrs, "measurements": int(10 * t_s),
                  "discovery": {"shared_slots": {str(k): round(t_s * (1 + k % 3), 1) for k in nbrs}},
                  "pairs": {str(k): {"owner": k > i, "correspondences": int(5 * t_s), "calibrated": True}
                            for k in nbrs}, "pairs_lacking": [],
                  "coverage": {"fraction": float((counts > 0).mean()), "counts": counts.tolist(),
                               "empty": ["top-left"] if counts[:2, :2].sum() == 0 else []},
                  "traffic": {"bits_sent": int(1e4 * t_s), "bits_received": int(3e4 * t_s), "energy_j": 1e-3 * t_s},
                  "budget": {"enabled": False}, "end_of_stream": False, "last_error": None, "tracking": None}
    return out


def measure_synthetic(size: int, loads: int, window_s: float) -> dict:
    """The page alone at `size` nodes: a model fed synthetic replies every second (no daemons, no Zenoh)."""
    import threading

    from camnet.ui.model import NetworkModel
    from camnet.ui.server import UiServer

    model = NetworkModel("synthetic")
    stop = threading.Event()
    t0 = time.monotonic()

    def feed() -> None:
        while not stop.is_set():
            a = time.monotonic()
            nodes = synthetic_statuses(size, 30.0 + time.monotonic() - t0)
            snap = {"network": "synthetic", "t_unix_s": time.time(), "silent": [], "errors": [], "nodes": nodes}
            model.update(snap, time.monotonic(), time.monotonic() - a)
            stop.wait(max(0.05, 1.0 - (time.monotonic() - a)))

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    server = UiServer(model, port=0)
    server.start()
    try:
        _wait(lambda: model.poll["polls"] > 0, 30.0, "the first synthetic poll")
        row = measure_page(server.url, size, loads, window_s)
        row["poll_ms"] = model.poll["duration_ms"]
    finally:
        stop.set()
        server.close()
        feeder.join(timeout=5.0)
    return {"daemons": size, "source": "synthetic replies (cube50), no daemons", **row}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="6,12", help="daemon counts, comma-separated")
    ap.add_argument("--synthetic", default="30", help="node counts of the page alone, fed synthetic replies")
    ap.add_argument("--loads", type=int, default=5, help="page loads per size (the first one cold)")
    ap.add_argument("--window-s", type=float, default=20.0, help="seconds of live updates measured per size")
    ap.add_argument("--fps", type=float, default=2.0, help="the mock cameras' frame rate")
    ap.add_argument("--settle-s", type=float, default=120.0,
                    help="at most this long, wait for half the cameras to calibrate; then measure")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-ui-") as tmp:
        for size in (int(s) for s in args.sizes.split(",") if s):
            rows.append(measure_daemons(size, args.loads, args.window_s, args.fps, args.settle_s, Path(tmp)))
            print(json.dumps(rows[-1]), flush=True)
        for size in (int(s) for s in args.synthetic.split(",") if s):
            rows.append(measure_synthetic(size, args.loads, args.window_s))
            print(json.dumps(rows[-1]), flush=True)
    print()
    print("| nodes | source | calibrated | load, first (ms) | load, cached (median ms) | poll → drawn (median ms) | "
          "push → drawn (median ms) | draw (median / max ms) | timer lag (p99 / max ms) | state kB | updates | "
          "load avg |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['daemons']} | {r['source']} | {r['calibrated']} | {r['load_first_ms']:.0f} | "
              f"{r['load_median_ms']:.0f} | "
              f"{r['poll_to_draw_median_ms']:.0f} | {r['push_to_draw_median_ms']:.0f} | {r['draw_median_ms']:.0f} / "
              f"{r['draw_max_ms']:.0f} | {r['timer_lag_p99_ms']:.0f} / {r['timer_lag_max_ms']:.0f} | "
              f"{r['state_kB']:.0f} | {r['updates']} | {r.get('loadavg_1min', float('nan')):.1f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
