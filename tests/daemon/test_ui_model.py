"""What `camnet ui` shows, from status replies (pure: no daemon, no Zenoh), and its web server over HTTP on
loopback: frusta and 2σ ellipsoids in the reference's frame, nodes gone by liveliness or by silence, the table
of `camnet calibrate status`, the graphs, the coverage regions, the tracking top view, the page's files and its
event stream."""

from __future__ import annotations

import http.client
import json
import math
import time

import numpy as np
import pytest

from camnet.geometry import so3
from camnet.ui.model import GONE, SILENT, UP, NetworkModel, ellipsoid_axes_m, frustum_corners_m
from camnet.ui.server import UiServer

INTR = {"width": 320, "height": 240, "fx": 200.0, "fy": 210.0, "cx": 159.5, "cy": 119.5, "dist": [0.0] * 5}


def _status(i: int, n: int = 4, calibrated: bool = True, reference: int = 0, tracking: dict | None = None) -> dict:
    """A p2p daemon's reply (the keys the page reads), its camera on a circle looking at the centre."""
    a = 2 * math.pi * i / n
    c = np.array([2.0 * math.sin(a), 0.0, 2.0 - 2.0 * math.cos(a)])
    R = so3.exp(np.array([0.0, -a, 0.0]))
    cov = np.diag([1e-6 * (i + 1), 4e-6 * (i + 1), 9e-6 * (i + 1), 1e-6, 1e-6, 1e-6]) * (i != reference)
    pose = {"reference": reference, "R_world_camera": R.tolist(), "t_world_camera": c.tolist(),
            "covariance": cov.tolist(), "sigma_position_m": float(np.sqrt(np.trace(cov[:3, :3]))),
            "sigma_rotation_deg": 0.05, "rotvec_world_camera_rad": so3.log(R).tolist(), "hops": 1}
    nbrs = [k for k in range(n) if k != i]
    counts = np.zeros((6, 8), int)
    counts[1:4, 2:6] = 5 + i
    return {
        "format": "camnet.node_status/1", "node": i, "network": "lab", "brains": ["track"] if tracking else ["calib"],
        "alive": True, "role": "reference" if i == reference else "peer", "camera": "mock://wand",
        "calibrated": calibrated, "reference": reference if calibrated else None,
        "pose": pose if calibrated else None, "pose_age_s": 3.0 if calibrated else None, "intrinsics": INTR,
        "wand_length_m": 0.6, "neighbours": nbrs, "measurements": 100 + i,
        "discovery": {"neighbours": nbrs, "shared_slots": {str(k): 10.0 * (k + i) for k in nbrs}},
        "pairs": {str(k): {"owner": k > i, "correspondences": 40, "calibrated": calibrated, "frames": 40}
                  for k in nbrs},
        "pairs_lacking": [] if calibrated else nbrs,
        "coverage": {"fraction": float((counts > 0).mean()), "counts": counts.tolist(),
                     "empty": ["top-left", "bottom-right"]},
        "traffic": {"bits_sent": 1000, "bits_received": 2000, "energy_j": 0.01}, "budget": {"enabled": False},
        "end_of_stream": False, "last_error": None, "tracking": tracking,
    }


def _snap(statuses: dict[int, dict], silent=(), t_unix_s: float = 1_700_000_000.0) -> dict:
    return {"network": "lab", "t_unix_s": t_unix_s, "nodes": statuses, "silent": list(silent), "errors": []}


def test_a_frustum_is_the_centre_then_the_image_corners_at_its_depth_in_the_world():
    R = so3.exp(np.array([0.1, -0.4, 0.2]))
    t = np.array([1.0, -2.0, 0.5])
    F = frustum_corners_m(R, t, INTR, 0.8)
    assert F.shape == (5, 3) and np.allclose(F[0], t)
    p_cam = (F[1:] - t) @ R  # back into the camera frame
    assert np.allclose(p_cam[:, 2], 0.8)
    uv = p_cam[:, :2] / p_cam[:, 2:] * [INTR["fx"], INTR["fy"]] + [INTR["cx"], INTR["cy"]]
    assert np.allclose(uv, [[-0.5, -0.5], [319.5, -0.5], [319.5, 239.5], [-0.5, 239.5]])


def test_the_ellipsoid_axes_are_two_sigma_of_the_position_block():
    L = np.array([[2.0, 0, 0], [0.5, 1.0, 0], [0.1, -0.3, 0.4]]) * 1e-3
    cov = np.zeros((6, 6))
    cov[:3, :3] = L @ L.T
    cov[3:, 3:] = np.eye(3)  # the rotation block does not enter
    A = np.asarray(ellipsoid_axes_m(cov))
    assert np.allclose(A @ A.T, 4.0 * cov[:3, :3])
    assert ellipsoid_axes_m(np.zeros((6, 6))) is None  # the reference camera's
    assert ellipsoid_axes_m(np.full((6, 6), np.nan)) is None


def test_the_scene_is_in_the_lowest_reference_frame_and_lists_the_rest():
    st = {i: _status(i) for i in range(4)}
    st[3] = _status(3, reference=3)  # a second group, in camera 3's frame
    st[2] = _status(2, calibrated=False)
    m = NetworkModel("lab")
    m.update(_snap(st), now_s=10.0)
    sc = m.page_doc(10.0)["scene"]
    assert sc["reference"] == 0 and [c["id"] for c in sc["cameras"]] == [0, 1]
    assert sc["other_frames"] == {"3": [3]} and sc["not_placed"] == [2]
    c0, c1 = sc["cameras"]
    assert c0["reference"] and c0["ellipsoid_axes_m"] is None and c1["ellipsoid_axes_m"] is not None
    assert sc["frustum_depth_m"] == pytest.approx(0.4 * np.linalg.norm(np.subtract(c0["centre_m"], c1["centre_m"])))


def test_a_node_is_gone_when_its_token_goes_or_it_stops_answering_and_back_when_it_answers():
    m = NetworkModel("lab", gone_after_s=3.0)
    st = {i: _status(i) for i in range(4)}
    m.update(_snap(st), now_s=0.0)
    for i in range(4):
        m.liveliness(i, True, 0.0)
    assert m.states(0.5) == {0: UP, 1: UP, 2: UP, 3: UP}
    m.liveliness(1, False, 0.6)  # SIGKILL: the token goes at once
    assert m.states(0.7)[1] == GONE
    m.update(_snap(st), now_s=0.55)  # a poll asked before the death brings 1's last reply after it
    assert m.states(0.8)[1] == GONE
    m.update(_snap({k: v for k, v in st.items() if k != 1}), now_s=1.0)
    assert m.states(3.9)[2] == UP and m.states(4.1)[2] == SILENT  # no reply for more than 3 s, its token held
    m.update(_snap({0: st[0], 3: st[3]}, silent=[2]), now_s=2.0)  # 2 holds its token but does not answer
    assert m.states(4.9) == {0: UP, 1: GONE, 2: SILENT, 3: UP}
    m.liveliness(2, False, 5.0)
    assert m.states(5.0)[2] == GONE
    m.liveliness(1, True, 6.0)
    m.update(_snap(st), now_s=6.5)  # 1 restarted
    assert m.states(6.6) == {0: UP, 1: UP, 2: UP, 3: UP}
    doc = m.page_doc(6.6)
    assert [r["state"] for r in doc["table"]["rows"]] == [UP] * 4
    assert doc["version"] == m.version


def test_the_page_document_holds_every_panel():
    m = NetworkModel("lab")
    st = {i: _status(i) for i in range(4)}
    m.update(_snap(st, t_unix_s=100.0), now_s=0.0)
    st[1] = {**st[1], "measurements": 250}
    m.update(_snap(st, t_unix_s=101.0), now_s=1.0)
    doc = m.page_doc(1.0, with_history=True)
    json.dumps(doc, allow_nan=False)
    rows = {r["id"]: r for r in doc["table"]["rows"]}
    assert doc["table"]["columns"][:3] == ["node", "calib", "ref"] and rows[2]["cells"]["calib"] == "yes"
    assert rows[1]["changed"] == [] and rows[0]["changed"] == []  # meas counts up: marked only when it drops
    g = doc["graphs"]
    assert [n["id"] for n in g["nodes"]] == [0, 1, 2, 3] and len(g["radio"]) == 6
    assert all(e["calibrated"] for e in g["vision"]) and len(g["vision"]) == 6
    cov = {c["id"]: c for c in doc["coverage"]}
    assert cov[0]["width_px"] == 320 and len(cov[0]["counts"]) == 6
    assert {e["name"]: (e["rows"], e["cols"]) for e in cov[0]["empty"]} == {"top-left": ([0, 2], [0, 2]),
                                                                             "bottom-right": ([4, 6], [6, 8])}
    assert doc["history"]["1"] == [[100.0, st[1]["pose"]["sigma_position_m"], 0.05],
                                   [101.0, st[1]["pose"]["sigma_position_m"], 0.05]]
    assert doc["sample"]["t_unix_s"] == 101.0 and set(doc["sample"]["sigma_position_m"]) == {"0", "1", "2", "3"}
    assert doc["tracking"] is None and any("camera 0" in g for g in doc["guidance"])


def test_the_cameras_table_and_the_scene_show_each_cameras_residual():
    st = {i: _status(i) for i in range(3)}
    st[1]["residual"] = {"rms_px": 0.4137, "sightings": 412, "outliers": 2, "neighbours": 2, "t_s": 50.0}
    st[2]["residual"] = None  # no neighbourhood adjustment yet
    m = NetworkModel("lab")
    m.update(_snap(st), now_s=0.0)
    st2 = {**st, 1: {**st[1], "residual": {**st[1]["residual"], "rms_px": 0.3921}}}
    m.update(_snap(st2), now_s=1.0)
    doc = m.page_doc(1.0)
    cols = doc["table"]["columns"]
    assert cols.index("resid px") == cols.index("σrot °") + 1  # beside how good the pose is
    rows = {r["id"]: r for r in doc["table"]["rows"]}
    assert rows[1]["cells"]["resid px"] == "0.39" and rows[2]["cells"]["resid px"] == "-"
    assert rows[0]["cells"]["resid px"] == "-"  # a reply without the key (an older daemon's)
    assert rows[1]["changed"] == ["resid px"]  # a new adjustment's residual is marked
    cams = {c["id"]: c for c in doc["scene"]["cameras"]}
    assert cams[1]["residual"] == {"rms_px": 0.3921, "sightings": 412, "neighbours": 2}
    assert cams[2]["residual"] is None and cams[0]["residual"] is None


def test_the_graphs_carry_the_clusters_each_member_names_and_its_head_confirms():
    st = {i: {**_status(i, n=6), "role": "cluster idle", "clusters": {}} for i in range(6)}
    st[4].update(role="cluster head", clusters={"0": 4})
    for k in (1, 5):
        st[k].update(role="cluster member", clusters={"0": 4})
    st[2].update(role="cluster member", clusters={"0": 3})  # 3 stepped down: it no longer says it heads wand 0
    st[0].update(role="cluster member", clusters={"0": 4, "1": 0})  # wand 1's head, wand 0's member
    m = NetworkModel("lab")
    m.update(_snap(st), now_s=0.0)
    m.liveliness(5, False, 0.5)  # a member gone: no longer drawn in its cluster
    g = m.page_doc(1.0)["graphs"]
    assert g["clusters"] == [{"wand": 0, "head": 3, "members": [2], "confirmed": False},
                             {"wand": 0, "head": 4, "members": [0, 1], "confirmed": True},
                             {"wand": 1, "head": 0, "members": [], "confirmed": True}]
    m.update(_snap({i: _status(i, n=6) for i in range(6)}), now_s=2.0)  # p2p replies: no clusters drawn
    assert m.page_doc(2.0)["graphs"]["clusters"] == []


def test_the_tracking_top_view_draws_each_field_of_view_at_the_reached_setting():
    trk = {"reached": {"pan_deg": 10.0, "tilt_deg": -20.0, "focal_px": 600.0}, "serving": "tracking",
           "imaging": None, "in_view": {"1": 80.0}, "cycle": 12, "targets_t_s": 12.0,
           "targets": {"1": {"x_m": 6.0, "y_m": 5.0, "vx_m_s": 0.3, "vy_m_s": 0.0, "sd_m": 0.2}}}
    st = {i: {**_status(i, 3, calibrated=False, tracking=trk), "coverage": None, "camera": "mock://targets?camera=0"}
          for i in range(3)}
    m = NetworkModel("lab", track_cameras="ucr3")
    m.update(_snap(st), now_s=0.0)
    tv = m.page_doc(0.5)["tracking"]
    assert [c["id"] for c in tv["cameras"]] == [0, 1, 2] and tv["targets"][0]["id"] == 1
    for c in tv["cameras"]:
        fp = np.array(c["footprint_m"])
        assert fp.shape[1] == 2 and np.allclose(fp[0], fp[-1])  # a closed polygon on the floor
        assert c["in_view"] == [1]
    assert m.page_doc(0.5)["table"]["rows"] == []  # tracking-only nodes: the tracking panel shows them


def _get(url_port: int, path: str) -> tuple[int, str, bytes]:
    c = http.client.HTTPConnection("127.0.0.1", url_port, timeout=10)
    c.request("GET", path)
    r = c.getresponse()
    return r.status, r.getheader("Content-Type"), r.read()


def test_the_server_serves_the_page_plotly_the_state_and_pushes_each_update():
    m = NetworkModel("lab")
    m.update(_snap({i: _status(i) for i in range(3)}), now_s=time.monotonic())
    srv = UiServer(m, port=0)
    srv.start()
    try:
        port = srv.httpd.server_address[1]
        code, ctype, body = _get(port, "/")
        assert code == 200 and ctype.startswith("text/html") and b'src="/plotly.min.js"' in body
        assert b"http://" not in body and b"https://" not in body  # nothing from the internet
        for path in ("/app.js", "/style.css"):
            code, _, body = _get(port, path)
            assert code == 200 and b"https://" not in body
        code, ctype, body = _get(port, "/plotly.min.js")
        assert code == 200 and ctype.startswith("text/javascript") and len(body) > 1_000_000
        code, _, body = _get(port, "/state.json")
        assert code == 200 and len(json.loads(body)["nodes"]) == 3
        assert _get(port, "/nothing")[0] == 404

        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        c.request("GET", "/events")
        r = c.getresponse()
        assert r.getheader("Content-Type") == "text/event-stream"

        def event() -> tuple[str, dict]:
            kind, data = None, None
            while True:
                line = r.fp.readline().decode().rstrip("\n")
                if line.startswith("event: "):
                    kind = line[7:]
                elif line.startswith("data: "):
                    data = json.loads(line[6:])
                elif line == "" and kind:
                    return kind, data

        kind, full = event()
        assert kind == "full" and "history" in full and full["pushed_unix_ms"] > 0
        m.liveliness(2, False, time.monotonic())
        kind, upd = event()
        assert kind == "update" and upd["version"] > full["version"]
        assert {n["id"]: n["state"] for n in upd["nodes"]}[2] == GONE and "history" not in upd
        c.close()
    finally:
        srv.close()
