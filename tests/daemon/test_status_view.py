"""The operator's table of `camnet calibrate status` rendered from status replies (pure: no daemon, no Zenoh):
the default view fits a 100-column terminal, `--wide` has every column, and `--watch` marks exactly the cells
that changed."""

from __future__ import annotations

import copy
import io
import math

from rich.console import Console

from camnet.status import (
    CHANGE_MARK,
    DEFAULT_COLUMNS,
    DEFAULT_WIDTH,
    WIDE_COLUMNS,
    WatchView,
    calibration_view,
    changed_cells,
    network_calibrated,
    network_reference,
    render_table,
    table_cells,
)

FULL_HEADERS = ["node", "alive", "role", "calib", "ref", "position m", "rotvec °", "σpos mm", "σrot °", "resid px",
                "pose age s", "nbrs", "meas", "pairs", "tx/rx kbit", "mJ", "budget", "last error"]


def _node(i: int, n: int) -> dict:
    """A reply as a p2p daemon of a 30-camera cube gives it an hour into a run, values at their widest."""
    calibrated = i % 7 != 6
    nbrs = [k for k in range(n) if k != i and abs(k - i) <= 4][:8]
    pairs = {str(k): {"owner": k > i, "correspondences": 40 + k, "calibrated": (k + i) % 3 != 0, "frames": 40 + k}
             for k in nbrs}
    pose = None
    if calibrated:
        pose = {"reference": 0, "t_world_camera": [12.345 - i, 3.21 * (i % 3) - 1.0, 6.5],
                "rotvec_world_camera_rad": [math.radians(-170.0), math.radians(95.0), math.radians(-3.0)],
                "sigma_position_m": 0.0 if i == 0 else 0.0042 + 0.0113 * i, "sigma_rotation_deg": 0.0193 * (i % 5),
                "covariance": [[0.0] * 6 for _ in range(6)], "hops": 2}
    budget = {"enabled": i % 2 == 0, "spent_j": 0.3 + 0.01 * i}
    if budget["enabled"]:
        budget.update(allowed_j=0.4, remaining_j=0.1, within=i % 10 != 4, limiting=i % 4 == 0)
    return {
        "node": i, "network": "lab", "brains": ["calib"], "alive": True, "role": "reference" if i == 0 else "peer",
        "calibrated": calibrated, "reference": 0 if calibrated else None, "pose": pose,
        "pose_age_s": 1834.2 + i if calibrated else None,
        "residual": {"rms_px": 12.345 if i == 1 else 0.3 + 0.0123 * i, "sightings": 1800, "outliers": 3,
                     "neighbours": len(nbrs), "t_s": 3600.0} if calibrated else None,
        "neighbours": nbrs, "measurements": 12345 + 100 * i,
        "pairs": pairs, "pairs_lacking": [int(k) for k, p in pairs.items() if not p["calibrated"]],
        "coverage": {"fraction": 0.4 if i % 5 == 0 else 0.9, "counts": [], "empty": ["top-left", "bottom-right"]},
        "traffic": {"bits_sent": 1_234_567 + 1000 * i, "bits_received": 9_876_543 + 1000 * i,
                    "energy_j": 0.1234 + 0.001 * i},
        "budget": budget, "end_of_stream": False,
        "last_error": None if i % 3 else ("2025-03-01T12:34:56Z brain calib: ValueError: a neighbour's measurement"
                                          " has 3 LEDs, expected 2 (handling MessageReceived, at camnet/node/p2p.py:"
                                          "412)"),
    }


def _snapshot(n: int = 30, silent: tuple[int, ...] = (30, 31)) -> dict:
    return {"network": "lab", "t_unix_s": 1_700_000_000.0, "nodes": {i: _node(i, n) for i in range(n)},
            "silent": list(silent), "errors": []}


def _lines(renderables, width: int) -> list[str]:
    console = Console(width=width, record=True, color_system=None, file=io.StringIO())
    for r in renderables:
        console.print(r)
    return console.export_text().splitlines()


def test_the_default_view_of_30_cameras_fits_100_columns_one_line_per_node():
    snap = _snapshot()
    # in a wide console the table takes its own width, not the console's: at most 100 characters
    table = _lines([render_table(snap)], 200)
    assert max(len(x) for x in table) <= DEFAULT_WIDTH
    # in a 100-column terminal nothing wraps: a title, the header and its rule, then one line per node
    table = _lines([render_table(snap)], DEFAULT_WIDTH)
    assert len(table) == 3 + 32
    # the whole view (with where to wave next) keeps to 100 characters per line
    assert max(len(x) for x in _lines(calibration_view(snap), DEFAULT_WIDTH)) <= DEFAULT_WIDTH
    header = table[1].split()
    assert header[:3] == ["node", "calib", "ref"] and "σpos" in header and "age" in header and "energy" in header
    assert [c.header for c in DEFAULT_COLUMNS if c.width is None] == []  # fixed widths: refreshes do not jitter


def test_the_default_view_shows_what_the_operator_needs_in_short_form():
    snap = _snapshot()
    rows = table_cells(snap)
    assert rows["0"]["calib"] == "yes" and rows["6"]["calib"] == "no" and rows["6"]["ref"] == "-"
    assert rows["1"]["σpos mm"] == "15.5" and rows["1"]["age s"] == "1835" and rows["1"]["pairs"] == "3/5"
    assert rows["0"]["energy"] == "75% lim" and rows["4"]["energy"] == "85% OVER" and rows["1"]["energy"] == "124.4 mJ"
    assert rows["0"]["last error (UTC)"].startswith("12:34:56 brain calib: ValueError")
    assert rows["30"]["calib"] == "?" and rows["30"]["last error (UTC)"] == "no status reply"
    line = next(x for x in _lines([render_table(snap)], DEFAULT_WIDTH) if x.startswith("0 "))
    assert line.rstrip().endswith("…")  # the long error is cut, not wrapped


def test_wide_has_every_column_with_the_full_cells():
    snap = _snapshot()
    assert [c.header for c in WIDE_COLUMNS] == FULL_HEADERS
    rows = table_cells(snap, wide=True)
    assert list(rows["3"]) == FULL_HEADERS
    assert rows["3"]["position m"] == "+9.35 -1.00 +6.50" and rows["3"]["rotvec °"] == "-170 +95 -3"
    assert rows["0"]["budget"] == "300.0 of 400.0 mJ, limiting" and rows["1"]["budget"] == "-"
    assert rows["0"]["last error"].startswith("2025-03-01T12:34:56Z brain calib")
    text = "\n".join(_lines([render_table(snap, wide=True)], 400))
    for h in FULL_HEADERS:
        assert h in text
    assert "(handling MessageReceived, at camnet/node/p2p.py:412)" in text


def test_watch_marks_exactly_the_changed_cells():
    previous = _snapshot()
    current = copy.deepcopy(previous)
    n = current["nodes"]
    for s in n.values():  # a running network: counters and ages grow everywhere, which is not marked
        s["measurements"] += 50
        s["traffic"]["bits_sent"] += 40_000
        s["traffic"]["energy_j"] += 0.002
        if s["pose_age_s"] is not None:
            s["pose_age_s"] += 1.0
        if s["budget"]["enabled"]:
            s["budget"]["spent_j"] += 0.002
    n[3]["pose"]["sigma_position_m"] = 0.0212  # a better pose: σ changes and its age restarts
    n[3]["pose_age_s"] = 0.4
    n[6].update(calibrated=True, reference=0, pose=copy.deepcopy(n[5]["pose"]), pose_age_s=0.0)  # newly calibrated
    n[8]["pairs"]["7"]["calibrated"] = True
    n[9]["last_error"] = "2025-03-01T12:40:00Z send failed: session closed"
    n[2]["budget"]["limiting"] = True  # the budget starts to limit the node
    n[12]["measurements"] = 10  # the daemon restarted: its counters dropped
    del n[29]
    n[29] = _node(29, 30)  # reordered but unchanged: not marked
    current["silent"] = [31]
    n[30] = _node(30, 32)  # a silent node answers

    wv = WatchView()
    first = _lines(wv(previous), DEFAULT_WIDTH)
    assert CHANGE_MARK not in "".join(first[:3 + 32]) and first[3 + 32].startswith(CHANGE_MARK)  # nothing yet
    view = wv(current)
    got = changed_cells(table_cells(previous), table_cells(current))
    expected = {("3", "σpos mm"), ("3", "age s"),
                ("6", "calib"), ("6", "ref"), ("6", "σpos mm"), ("6", "σrot °"), ("6", "age s"),
                ("8", "pairs"), ("9", "last error (UTC)"), ("2", "energy"), ("12", "meas")}
    expected |= {("30", c.header) for c in DEFAULT_COLUMNS if c.header != "node"}
    assert got == expected
    lines = _lines(view, DEFAULT_WIDTH)
    assert max(len(x) for x in lines) <= DEFAULT_WIDTH
    marked = {x.split()[0] for x in lines if CHANGE_MARK in x and x.split() and x.split()[0].isdigit()}
    assert marked == {"2", "3", "6", "8", "9", "12", "30"}
    row3 = next(x for x in lines if x.startswith("3 "))
    assert "21.2*" in row3 and "0*" in row3 and "yes*" not in row3
    assert f"{CHANGE_MARK} marks {len(expected)} cell(s) changed" in "\n".join(lines)
    # the next refresh with nothing new marks nothing; a node that goes away is named
    again = copy.deepcopy(current)
    del again["nodes"][7]
    lines = _lines(wv(again), DEFAULT_WIDTH)
    assert CHANGE_MARK not in "".join(lines[:3 + 31])
    assert lines[3 + 31].startswith(f"{CHANGE_MARK} marks 0 cell(s)") and lines[3 + 31].endswith("node(s) 7")


def test_watch_marks_cells_in_the_wide_table_too():
    previous = _snapshot(6, ())
    current = copy.deepcopy(previous)
    current["nodes"][2]["neighbours"] = [0, 1, 3]
    current["nodes"][2]["role"] = "cluster head"
    got = changed_cells(table_cells(previous, True), table_cells(current, True), wide=True)
    assert got == {("2", "nbrs"), ("2", "role")}
    wv = WatchView(wide=True)
    wv(previous)
    text = "\n".join(_lines(wv(current), 300))
    assert "cluster head*" in text and "0,1,3*" in text and text.count(CHANGE_MARK) == 2 + 1  # and the legend's


def test_the_network_is_calibrated_when_every_node_is_in_one_frame_whose_reference_answers():
    def snap(*nodes):  # (id, calibrated, reference)
        return {"nodes": {i: {"calibrated": c, "reference": r} for i, c, r in nodes}}

    # a late camera 0 joined camera 2's frame (docs/p2p.md step 7): calibrated, in camera 2's frame
    joined = snap((0, True, 2), (1, True, 2), (2, False, 2), (3, True, 2))
    assert network_calibrated(joined, 4) and network_reference(joined) == 2
    assert not network_calibrated(joined, 5)  # fewer answer than expected
    assert not network_calibrated(snap((0, False, 0), (1, True, 2), (2, False, 2)))  # two frames
    assert network_reference(snap((0, False, 0), (1, True, 2))) is None
    assert not network_calibrated(snap((1, True, 2), (3, True, 2)))  # the frame's reference does not answer
    assert not network_calibrated(snap((0, True, 2), (1, False, 2), (2, False, 2)))  # 1 holds no pose


def test_the_residual_column_in_wide_shows_the_own_sightings_rms_and_marks_a_new_one():
    previous = _snapshot(8, ())
    current = copy.deepcopy(previous)
    current["nodes"][3]["residual"]["rms_px"] = 0.512  # a new adjustment: its residual moved
    current["nodes"][6]["residual"] = {"rms_px": 157.2, "sightings": 40, "outliers": 38, "neighbours": 1, "t_s": 9.0}
    current["nodes"][4]["residual"] = {"rms_px": math.nan, "sightings": 0, "outliers": 12, "neighbours": 1,
                                       "t_s": 9.0}  # every sighting beyond the gate: no figure
    rows = table_cells(current, wide=True)
    assert rows["3"]["resid px"] == "0.51" and rows["1"]["resid px"] == "12.3" and rows["2"]["resid px"] == "0.32"
    assert rows["6"]["resid px"] == "157" and rows["4"]["resid px"] == "-" and rows["5"]["resid px"] == "0.36"
    assert changed_cells(table_cells(previous, True), rows, wide=True) == {("3", "resid px"), ("6", "resid px"),
                                                                         ("4", "resid px")}
    assert "resid px" not in table_cells(current)["3"]  # the default's 100 columns have no room for it
    text = "\n".join(_lines([render_table(current, wide=True)], 400))
    assert "resid px" in text and " 157 " in text
