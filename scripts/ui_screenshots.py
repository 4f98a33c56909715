"""The operator page's screenshots in docs/results/ui/ (docs/ui.md): `camnet ui` against the demo's six daemons
(ring6, mock cameras, Zenoh on loopback) in headless chromium, each panel once the cameras have calibrated and
the page has followed them for a while, the camera table after one daemon is killed, the graphs with the clusters
of six daemons of ring6 running the cluster approach, and the tracking top view against the three tracking
daemons of the paper's room.

    .venv/bin/python scripts/ui_screenshots.py --out docs/results/ui [--run-s 40] [--only clusters]
"""

from __future__ import annotations

import argparse
import functools
import io
import os
import tempfile
import time
from pathlib import Path

from camnet.cli_daemon import LocalNetwork, TrackingNetwork, wait_for_session, wait_until
from camnet.ui.browser import HeadlessChromium
from camnet.ui.server import OperatorUi

MAX_BYTES = 300_000  # per PNG in the docs


_wait = functools.partial(wait_until, poll_s=0.5)


def _save(browser: HeadlessChromium, css: str, path: Path) -> None:
    """One element's screenshot, scaled down until it is under MAX_BYTES."""
    from PIL import Image

    el = browser.driver.find_element("css selector", css)
    browser.js("arguments[0].scrollIntoView({block: 'start'}); window.scrollBy(0, -60);", el)
    time.sleep(0.8)  # plotly's transitions and the scroll settle
    img = Image.open(io.BytesIO(el.screenshot_as_png)).convert("RGB")
    scale = 1.0
    while True:
        out = img if scale == 1.0 else img.resize((int(img.width * scale), int(img.height * scale)), Image.LANCZOS)
        buf = io.BytesIO()
        out.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
        if buf.tell() <= MAX_BYTES or scale < 0.4:
            break
        scale *= 0.85
    path.write_bytes(buf.getvalue())
    print(f"{path}: {out.width}x{out.height}, {buf.tell() / 1e3:.0f} kB")


def _answering(browser: HeadlessChromium) -> int:
    return browser.js("const s = document.getElementById('summary'); return s ? +s.dataset.answering : 0")


def calibration_shots(out: Path, run_s: float, root: Path) -> None:
    net = LocalNetwork(root / "calib", "ring6", 0, network=f"shots{os.getpid()}")
    net.prepare()
    net.start_all()
    ui = browser = None
    try:
        ui = OperatorUi(net.network, wait_for_session(net, 60.0), interval_s=1.0).start()
        browser = HeadlessChromium(1400, 1800)
        browser.driver.get(ui.url)
        _wait(lambda: _answering(browser) == 6, 60.0, "six answering nodes")
        _wait(lambda: browser.js("return +document.getElementById('summary').dataset.calibrated") == 6, 120.0,
              "six calibrated cameras")
        time.sleep(run_s)  # σ over time gets a history, the coverage grows
        for name, css in (("scene", "#panel-scene"), ("cameras", "#panel-state"), ("coverage", "#panel-coverage"),
                          ("graphs", "#panel-graphs"), ("sigma", "#panel-history")):
            _save(browser, css, out / f"{name}.png")
        browser.driver.set_window_size(1400, 1100)
        browser.js("window.scrollTo(0, 0)")
        time.sleep(1.0)
        _save(browser, "body", out / "overview.png")
        net.kill(3)
        _wait(lambda: browser.js("return +document.getElementById('summary').dataset.gone") == 1, 10.0,
              "the killed daemon shown gone")
        time.sleep(1.5)
        _save(browser, "#panel-state", out / "cameras-gone.png")
    finally:
        if browser is not None:
            browser.close()
        if ui is not None:
            ui.close()
        net.stop_all(timeout_s=15.0)


def clusters_shot(out: Path, root: Path) -> None:
    """The graphs panel once the cluster approach's daemons have formed a cluster with two members or more."""
    net = LocalNetwork(root / "clusters", "ring6", 0, network=f"shotc{os.getpid()}", approach="cluster")
    net.prepare()
    net.start_all()
    ui = browser = None
    try:
        ui = OperatorUi(net.network, wait_for_session(net, 60.0), interval_s=1.0).start()
        browser = HeadlessChromium(1400, 1800)
        browser.driver.get(ui.url)
        _wait(lambda: _answering(browser) == 6, 60.0, "six answering nodes")
        _wait(lambda: browser.js("const g = document.getElementById('graphs').dataset;"
                                 "return +(g.clusterEdges || 0) >= 2"), 120.0, "a cluster with two members")
        _save(browser, "#panel-graphs", out / "clusters.png")
    finally:
        if browser is not None:
            browser.close()
        if ui is not None:
            ui.close()
        net.stop_all(timeout_s=15.0)


def tracking_shot(out: Path, root: Path) -> None:
    net = TrackingNetwork(root / "track", network=f"shott{os.getpid()}", targets=3, seed=2)
    net.prepare()
    net.start_all()
    ui = browser = None
    try:
        ui = OperatorUi(net.network, wait_for_session(net, 90.0), interval_s=1.0, track_cameras="ucr3").start()
        browser = HeadlessChromium(1400, 1200)
        browser.driver.get(ui.url)
        _wait(lambda: browser.js("const t = document.getElementById('topview');"
                                 "return t && !document.getElementById('panel-tracking').hidden && "
                                 "+t.dataset.targets >= 2"), 150.0, "tracked targets in the top view")
        time.sleep(3.0)
        _save(browser, "#panel-tracking", out / "tracking.png")
    finally:
        if browser is not None:
            browser.close()
        if ui is not None:
            ui.close()
        net.stop_all(timeout_s=15.0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("docs/results/ui"))
    ap.add_argument("--run-s", type=float, default=40.0, help="seconds the page follows the calibrated network")
    ap.add_argument("--only", choices=("calibration", "clusters", "tracking"), help="one of the three networks")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ui-shots-") as tmp:
        if args.only in (None, "calibration"):
            calibration_shots(args.out, args.run_s, Path(tmp))
        if args.only in (None, "clusters"):
            clusters_shot(args.out, Path(tmp))
        if args.only in (None, "tracking"):
            tracking_shot(args.out, Path(tmp))


if __name__ == "__main__":
    main()
