"""`camnet ui` in a real headless browser (Debian's chromium through selenium and Debian's chromedriver) against
real daemons: five `camnet daemon` processes of ring6 on Zenoh over loopback (routers on free ports, multicast
scouting off), the operator's page served by `camnet.ui.server.OperatorUi` on a free port. Asserted on the page:
every panel renders with the right node count; a sixth daemon started late appears uncalibrated and is shown
calibrated once it is; a daemon killed with SIGKILL is shown gone within a few seconds. Every process is killed by
process group in the finalizers; chromium is quit.

Chromium is required, not optional: a machine without it fails here with the command that installs it
(scripts/browser.sh, which scripts/test.sh runs)."""

from __future__ import annotations

import functools
import os
import time

import pytest

from camnet.cli_daemon import LocalNetwork, wait_for_session, wait_until
from camnet.ui.browser import HeadlessChromium
from camnet.ui.server import OperatorUi

LATE_NODE = 5  # started once the page shows the other five: it must turn from uncalibrated to calibrated
KILLED_NODE = 3
GONE_WITHIN_S = 5.0

# what the test reads off the page: the panels' own counts, each node's row, marker and graph node
PAGE_STATE_JS = """
const q = (s) => [...document.querySelectorAll(s)];
const sum = document.getElementById('summary').dataset;
const scene = document.getElementById('scene');
return {
  renders: camnetUi.renders, error: camnetUi.lastError,
  answering: +sum.answering, calibrated: +sum.calibrated, gone: +sum.gone,
  rows: q('#state tbody tr').map(tr => [+tr.dataset.node, tr.dataset.state,
                                        tr.querySelector('td[data-col=calib]').textContent]),
  scene_cameras: +(scene.dataset.cameras || 0), scene_up: +(scene.dataset.up || 0),
  scene_ellipsoids: +(scene.dataset.ellipsoids || 0), scene_reference: scene.dataset.reference,
  scene_gl: q('#scene canvas').length, scene_traces: (scene.data || []).length,
  coverage: q('#coverage .cov').map(e => [+e.dataset.node, e.dataset.state, q('#coverage canvas').length]),
  radio: q('#graphs svg[data-kind=radio] circle[data-node]').map(c => [+c.dataset.node, c.dataset.state]),
  vision: q('#graphs svg[data-kind=vision] circle[data-node]').length,
  resid_cells: q('#state tbody td[data-col="resid px"]').length,
  scene_residuals: scene.dataset.residuals, clusters: document.getElementById('graphs').dataset.clusters,
  vision_edges: q('#graphs svg[data-kind=vision] line').length,
  history: (document.getElementById('history').data || []).length,
  tracking_hidden: document.getElementById('panel-tracking').hidden,
};
"""


_wait = functools.partial(wait_until, poll_s=0.25)


@pytest.mark.slow
def test_page_renders_every_panel_and_follows_calibration_and_a_killed_daemon(tmp_path):
    t_start = time.monotonic()
    browser = HeadlessChromium(1400, 1800)  # fails with the install command when chromium is missing
    net = LocalNetwork(tmp_path / "net", "ring6", 0, network=f"ui{os.getpid()}")
    net.prepare()
    ui = None
    try:
        for i in net.ids:
            if i != LATE_NODE:
                net.start(i)
        ui = OperatorUi(net.network, wait_for_session(net, 45.0), interval_s=1.0, gone_after_s=3.0).start()
        browser.driver.get(ui.url)

        def page():
            s = browser.js(PAGE_STATE_JS)
            assert s["error"] is None, s["error"]
            return s

        s = _wait(lambda: (p := page())["answering"] == 5 and p, 30.0, "the page to show five answering nodes")
        t_five = time.monotonic()
        assert [r[0] for r in s["rows"]] == [0, 1, 2, 3, 4] and all(r[1] == "up" for r in s["rows"])
        assert [c[0] for c in s["coverage"]] == [0, 1, 2, 3, 4] and s["coverage"][0][2] == 5
        assert [n for n, _ in s["radio"]] == [0, 1, 2, 3, 4] and s["vision"] == 5
        assert s["history"] == 5
        assert s["scene_gl"] >= 1 and s["scene_traces"] == 5, "plotly's 3-D scene (WebGL) is drawn"
        assert s["tracking_hidden"], "no node tracks: the top view stays hidden"
        assert s["resid_cells"] == 5 and s["scene_residuals"] is not None, "the residual column and the hover's count"
        assert s["clusters"] == "0", "p2p: the graphs panel draws no clusters"

        # -- a sixth daemon, started late: it appears uncalibrated, then calibrated -----------------------------
        net.start(LATE_NODE)
        seen_uncalibrated = _wait(lambda: any(r[0] == LATE_NODE and r[2] == "no" for r in page()["rows"]), 30.0,
                                  f"camera {LATE_NODE} to appear uncalibrated")
        assert seen_uncalibrated
        t_appeared = time.monotonic()
        s = _wait(lambda: (p := page())["calibrated"] == 6 and p["scene_up"] == 6 and p, 40.0,
                  "the page to show all six cameras calibrated")
        t_calibrated = time.monotonic()
        assert [r[2] for r in s["rows"]] == ["yes"] * 6
        assert s["scene_cameras"] == 6 and s["scene_reference"] == "0"
        assert s["scene_ellipsoids"] >= 5, "every camera but the reference has a 2σ ellipsoid"
        assert len(s["coverage"]) == 6 and len(s["radio"]) == 6 and s["vision_edges"] >= 5 and s["history"] == 6

        # -- a daemon killed: gone within a few seconds, everywhere on the page ---------------------------------
        t_kill = time.monotonic()
        net.kill(KILLED_NODE)
        s = _wait(lambda: (p := page())["gone"] == 1 and p, GONE_WITHIN_S, f"camera {KILLED_NODE} to show as gone")
        t_gone = time.monotonic() - t_kill
        lost = ui.model.nodes[KILLED_NODE].token_lost_s
        t_token = float("nan") if lost is None else lost - t_kill
        assert dict((r[0], r[1]) for r in s["rows"])[KILLED_NODE] == "gone"
        assert dict((n, st) for n, st, _ in s["coverage"])[KILLED_NODE] == "gone"
        assert dict(s["radio"])[KILLED_NODE] == "gone"
        assert s["answering"] == 5 and s["scene_up"] == 5
        print(f"page: five nodes {t_five - t_start:.1f} s after start; camera {LATE_NODE} calibrated "
              f"{t_calibrated - t_appeared:.1f} s after it appeared; killed camera gone after {t_gone:.2f} s "
              f"(its token went after {t_token:.2f} s); "
              f"renders {s['renders']}; test {time.monotonic() - t_start:.1f} s")
    finally:
        browser.close()
        if ui is not None:
            ui.close()
        net.stop_all(timeout_s=10.0)
