"""The vision-graph brain in the daemon (docs/vision_graph.md, "The daemon"): calibration without a wand.

* `mock://scene` against its scene's truth: what a frame shows where the truth projects it.
* The `[graph]` table's errors.
* The brain's state through JSON: a restarted brain keeps its round's results.
* Six daemons in one process, each a Zenoh router on its own loopback port (multicast scouting off) linked to daemon
  0 (a star: one route between any two), each with a `mock://scene` camera of one textured scene (building, 6 views,
  seed 2, 480 × 360): at one instant of the shared clock each takes its image, publishes its digest, decides its
  edges, calibrates its cluster (focal lengths unknown, from a 60° guess) and refines it by belief propagation, over
  Zenoh. Asserted against the scene's truth: the vision graph found, and each cluster's estimate of its owner after
  a 7-dof alignment to the true poses.
"""

from __future__ import annotations

import json
import threading
import time

import cv2
import numpy as np
import pytest
from camnet.drivers.camera import open_camera

from camnet.cli_daemon import free_ports
from camnet.daemon import Daemon, daemon_config_from_dict
from camnet.errors import ConfigError, InputError
from camnet.geometry import so3
from camnet.status import graph_rows, query_status
from camnet.transport.zenoh_transport import open_session, zenoh_config
from camnet.vision import bp
from camnet.vision.cluster_types import ClusterEstimate
from camnet.vision.graph_brain import GraphBrain, GraphState
from camnet.world.textured import backproject, render_view, true_vision_graph

KIND, VIEWS, SEED, W, H = "building", 6, 2, 480, 360


def scene_url(camera: int, extra: str = "") -> str:
    return f"mock://scene?kind={KIND}&views={VIEWS}&camera={camera}&seed={SEED}&width={W}&height={H}{extra}"


def test_a_scene_frame_shows_each_surface_point_where_the_truth_projects_it():
    """SIFT matches between two cameras' frames: the surface point camera 1's feature sees (the truth's ray
    cast) projects, by camera 2's source (its model and pose), onto the matched feature."""
    a, b = open_camera(scene_url(1, "&frames=1")), open_camera(scene_url(2, "&frames=1"))
    fa, fb = a.read(), b.read()
    assert b.read() is None  # frames=1
    assert fa.image.shape == (H, W, 3) and fa.clock == "scenario" and fa.t_capture_ns == 0
    assert fa.truth.camera == a.camera and np.allclose(fa.truth.T_world_cam, a.scene.views[1].T_world_cam)
    assert np.array_equal(cv2.cvtColor(fa.image, cv2.COLOR_BGR2GRAY), render_view(a.scene, 1, seed=0))
    sift = cv2.SIFT_create()
    ka, da = sift.detectAndCompute(cv2.cvtColor(fa.image, cv2.COLOR_BGR2GRAY), None)
    kb, db = sift.detectAndCompute(cv2.cvtColor(fb.image, cv2.COLOR_BGR2GRAY), None)
    pairs = [m for m, n in cv2.BFMatcher().knnMatch(da, db, k=2) if m.distance < 0.6 * n.distance]
    uv_a = np.array([ka[m.queryIdx].pt for m in pairs])
    uv_b = np.array([kb[m.trainIdx].pt for m in pairs])
    X, plane = backproject(a.scene, 1, uv_a)
    hit = plane >= 0
    err = np.linalg.norm(b.project(X[hit]) - uv_b[hit], axis=1)
    assert hit.sum() >= 40, hit.sum()
    # SIFT's localisation on these renders: most within a pixel (a few ratio-test matches are wrong)
    assert np.median(err) < 0.5 and np.mean(err < 1.0) >= 0.8, np.percentile(err, [50, 80, 95])


def test_scene_url_errors():
    with pytest.raises(InputError, match=r"camera must be in 0\.\.views-1"):
        open_camera("mock://scene?views=4&camera=4")
    with pytest.raises(InputError, match="kind must be"):
        open_camera("mock://scene?kind=castle")
    with pytest.raises(InputError, match="unknown option 'scenario'"):
        open_camera("mock://scene?scenario=ring6")


def _config(**graph) -> dict:
    return {"node": {"id": 0, "camera": scene_url(0), "brains": ["graph"]}, "graph": graph}


def test_graph_table_errors():
    with pytest.raises(ConfigError, match=r'node\.brains does not list "graph"'):
        daemon_config_from_dict({"node": {"id": 0, "camera": scene_url(0)}, "graph": {"fov_deg": 50.0}})
    with pytest.raises(ConfigError, match=r"unknown key graph\.tau"):
        daemon_config_from_dict(_config(tau=20))
    with pytest.raises(ConfigError, match=r"graph\.focal out of range.*one of estimate, known"):
        daemon_config_from_dict(_config(focal="guess"))
    with pytest.raises(ConfigError, match=r"graph\.bp_after_s out of range.*above graph\.cluster_after_s"):
        daemon_config_from_dict(_config(cluster_after_s=5.0, bp_after_s=4.0))
    with pytest.raises(ConfigError, match="n_cells"):
        daemon_config_from_dict(_config(n_features=10, n_cells=11))
    with pytest.raises(ConfigError, match=r"graph\.image_at_s must be float"):
        daemon_config_from_dict(_config(image_at_s="soon"))
    cfg = daemon_config_from_dict(_config(image_at_s=12, edge_threshold=15))
    assert cfg.graph.image_at_s == 12.0 and cfg.graph.digest_options().edge_threshold == 15


def test_a_restored_graph_brain_keeps_its_rounds_results_and_takes_no_new_image():
    from camnet.calib.features import CameraPrior
    from camnet.vision.graph_brain import SceneImage

    rng = np.random.default_rng(3)
    est = ClusterEstimate(1, (0, 1, 2), rng.normal(size=(3, 7)), np.eye(21), rng.normal(size=(5, 3)), 0.21,
                          "owner-origin")
    prior = CameraPrior.from_fov(W, H, 60.0)
    st = GraphState(1, "bp", 3.0, [0, 2], [0, 2], {"match_errors": 1}, est, None, 0.17, 12, [0, 2], False, 0.8)
    from camnet.state import to_json

    b = GraphBrain.restore(json.loads(json.dumps(to_json(st))), prior)
    assert b.phase == "done" and b.counters["restored_mid_round"] == 1  # a round cannot resume
    assert b.vision_neighbours() == [0, 2] and b.estimate() is b.initial
    assert np.array_equal(b.estimate().theta, est.theta) and b.estimate().cameras == (0, 1, 2)
    assert b.handle(SceneImage(40.0, np.zeros((H, W), np.uint8))) == [] and b.counters["images_ignored"] == 1
    again = GraphBrain.restore(json.loads(json.dumps(b.snapshot())), prior)
    assert again.snapshot() == b.snapshot()
    fresh = GraphBrain.restore(GraphBrain(1, prior).snapshot(), prior)
    assert fresh.phase == "wait" and fresh.t_image is None


# ------------------------------------------------------------------------------------------------
# The network
# ------------------------------------------------------------------------------------------------
def _theta(cams: dict) -> tuple[tuple[int, ...], np.ndarray]:
    """The status' cameras as θ rows (ω of R_cam_world, centre, f), camera ids ascending."""
    ids = tuple(sorted(int(c) for c in cams))
    rows = []
    for c in ids:
        e = cams[str(c)]
        R_cam_world = so3.exp(np.asarray(e["rotvec_world_camera_rad"])).T
        rows.append(np.r_[so3.log(R_cam_world), e["t_world_camera"], e["f_px"]])
    return ids, np.array(rows)


def _own_errors(owner: int, cams: dict, scene) -> tuple[float, float, float]:
    """The owner's (centre m, rotation deg, focal %) after the 7-dof alignment of its cluster to the truth."""
    ids, th = _theta(cams)
    ref = np.array([np.r_[so3.log(scene.views[c].T_world_cam[:3, :3].T), scene.views[c].T_world_cam[:3, 3],
                          scene.views[c].camera.fx] for c in ids])
    al = bp.align_similarity(th, ref).apply_theta(th)
    k = ids.index(owner)
    drot = so3.log(so3.exp(al[k, :3]) @ so3.exp(ref[k, :3]).T)
    return (float(np.linalg.norm(al[k, 3:6] - ref[k, 3:6])), float(np.degrees(np.linalg.norm(drot))),
            float(100 * abs(al[k, 6] / ref[k, 6] - 1)))


@pytest.mark.slow
def test_six_daemons_find_the_vision_graph_and_calibrate_without_a_wand_over_zenoh(tmp_path, cli):
    from camnet.drivers.camera.mock_scene import scene_of

    scene = scene_of(KIND, VIEWS, SEED, W, H)
    for i in range(VIEWS):  # its textures are drawn on first use: once, before six threads would each draw them
        render_view(scene, i)
    ports = free_ports(VIEWS)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    epoch = time.time()
    image_at_s = 6.0  # every daemon is up and subscribed well before (each opens in < 1 s)
    sessions = [open_session(zenoh_config(mode="router", listen=[ep[0]]))]
    sessions += [open_session(zenoh_config(mode="router", listen=[ep[i]], connect=[ep[0]])) for i in range(1, VIEWS)]
    daemons, threads = [], []
    for i in range(VIEWS):
        cfg = daemon_config_from_dict({
            "node": {"id": i, "camera": scene_url(i), "network": "vgraph", "brains": ["graph"],
                     "state_dir": str(tmp_path / f"s{i}")},
            "clock": {"epoch_unix_s": epoch, "status_interval_s": 0.25},
            # six daemons share two cores and one interpreter here: SIFT on six images and 30 digest matches take
            # seconds, not the default 2 s, and the six cluster solves (6 cameras each, 3-4 s each on one core)
            # 20-35 s; the phases wait for them (a cluster solved later than bp_after_s is left out of the others'
            # BP: late_estimates), and BP runs at most 20 rounds
            "graph": {"image_at_s": image_at_s, "matches_after_s": 4.0, "cluster_after_s": 6.0,
                      "bp_after_s": 34.0, "bp_rounds": 20}})
        daemons.append(Daemon(cfg, session=sessions[i]))
        threads.append(threading.Thread(target=daemons[-1].run, kwargs={"install_signals": False}, daemon=True))
        threads[-1].start()
    operator = None
    try:
        deadline = time.monotonic() + 30.0
        while operator is None:
            try:
                operator = open_session(zenoh_config(mode="client", connect=[ep[0]]))
            except Exception:
                assert time.monotonic() < deadline, "no operator session"
                time.sleep(0.2)
        deadline = time.monotonic() + 70.0
        nodes: dict = {}
        while time.monotonic() < deadline:
            nodes = query_status(operator, "vgraph", 1.0)["nodes"]
            if len(nodes) == VIEWS and all(s["graph"]["phase"] == "done" for s in nodes.values()):
                break
            time.sleep(0.5)
        phases = {i: s["graph"]["phase"] for i, s in nodes.items()}
        assert len(nodes) == VIEWS and set(phases.values()) == {"done"}, phases
        # the operator's view of it: `camnet graph status`
        code, out, err = cli(["graph", "status", "--network", "vgraph", "--connect", ep[0], "--json"])
        assert code == 0, err
        seen = json.loads(out)["nodes"]
        assert sorted(int(n) for n in seen) == list(range(VIEWS))
        rows = graph_rows({"network": "vgraph", "nodes": seen})
        assert [r[0] for r in rows] == [str(i) for i in range(VIEWS)] and {r[1] for r in rows} == {"done"}
    finally:
        if operator is not None:
            operator.close()
        # the star's leaves first, its hub (daemon 0) last, one at a time: closing all six routers of one process
        # at once was seen to panic inside Zenoh's router (unregister_router_entities, in a link's teardown)
        for d, t in reversed(list(zip(daemons, threads, strict=True))):
            d.stop_event.set()
            t.join(timeout=15.0)
    g = {int(i): s["graph"] for i, s in nodes.items()}
    for i, s in nodes.items():
        assert s["brain_errors"] == {} and s["errors"] == 0, (i, s["last_error"])
        assert g[i]["t_image_s"] == pytest.approx(image_at_s, abs=1e-3)  # one instant for all
        assert s["traffic"]["by_kind_bits_sent"].get("digest", 0) > 0
        late = {k: v for k, v in g[i]["counters"].items() if k in ("late_digests", "late_matches")}
        assert not late, (i, late)  # the digests and matches came within their phases: the clusters are the simulator's

    # the vision graph: an edge found when either end decided it (measured: all 15 true edges, nothing else)
    found = {tuple(sorted((i, j))) for i, s in g.items() for j in s["edges_decided"]}
    true_e = {tuple(sorted(e)) for e in true_vision_graph(scene)}
    non_edges = VIEWS * (VIEWS - 1) // 2 - len(true_e)
    p_d = len(found & true_e) / len(true_e)
    p_fa = len(found - true_e) / max(non_edges, 1)
    print(f"vision graph: {len(found)} edges found, {len(found & true_e)} of {len(true_e)} true (P_d {p_d:.2f}, "
          f"P_fa {p_fa:.2f})")
    assert p_d >= 0.9 and p_fa <= 0.1, (sorted(found), sorted(true_e))

    # the clusters: each camera's own cluster's estimate of it, aligned to the truth by a similarity (the cluster's
    # frame and scale are its own). In the simulator on this scene, three other noise draws
    # (tests/bench/bench_graph_daemon_scene.py): 6, 3 and 6 of the 6 nodes solve a cluster (of all 6 cameras; the
    # others are refused, a focal length run off: cluster_implausible); 12 of the 15 clusters place their own
    # camera within 0.66 m (10 % of the 6.3 m the cameras span) and 2.4°, six of them within 0.051 m, 0.45° and
    # 0.8 %; 3 fall into wrong minima (1.5-3.0 m, 11-23°; docs/feature_calibration.md). Here (measured: six
    # clusters, 0.038-0.32 m, 0.64-0.87°, 0.5-3.9 %): two clusters or more, each fitting its sightings within a
    # pixel, and one at least as good as the simulator's good ones (within 2.5 % of the span, 1.5° and 3 %).
    span = max(np.linalg.norm(a.T_world_cam[:3, 3] - b.T_world_cam[:3, 3]) for a in scene.views for b in scene.views)
    errs = {}
    for i, s in g.items():
        if s["estimate"] is None:
            continue
        assert len(s["cluster"]) >= 3 and i in s["cluster"] and s["mean_px"] < 1.0, s
        errs[i] = _own_errors(i, s["estimate"]["cameras"], scene)
    print("cluster solves (s):", {i: s["cluster_solve_s"] for i, s in g.items()})
    print("own camera after 7-dof alignment (centre m, rotation deg, focal %), refined by BP:",
          {i: (tuple(round(x, 3) for x in e), g[i]["estimate"]["refined"]) for i, e in errs.items()})
    assert len(errs) >= 2, {i: s["counters"] for i, s in g.items()}
    assert any(dc <= 0.025 * span and dr <= 1.5 and df <= 3.0 for dc, dr, df in errs.values()), errs


def test_the_example_config_loads():
    from pathlib import Path

    from camnet.daemon import load_daemon_config

    cfg = load_daemon_config(Path(__file__).resolve().parents[2] / "configs" / "graph.example.toml")
    assert cfg.brains == ("graph",) and cfg.graph.image_at_s is None and cfg.graph.focal == "estimate"


def test_the_graph_status_table_says_why_a_node_has_no_cluster():
    from camnet.status import render_graph_table

    g = {"phase": "done", "image_at_s": 6.0, "edges_decided": [1, 2], "vision_neighbours": [1, 2, 3], "cluster": [],
         "mean_px": None, "estimate": None, "bp_rounds": 0, "bp_diverged": False,
         "counters": {"cluster_implausible": 1, "late_digests": 2}}
    snap = {"network": "lab", "nodes": {4: {"graph": g, "last_error": None}, 2: {"graph": None}}}
    (row,) = graph_rows(snap)
    assert row[:6] == ["4", "done", "6", "1,2", "1,2,3", "cluster_implausible"] and row[9] == "2"
    assert len(render_graph_table(snap)) == 1


def test_the_camera_prior_takes_the_models_principal_point_and_distortion_and_its_focal_length_if_known():
    import math

    from camnet.daemon_graph import GraphDaemonConfig, camera_prior
    from camnet.geometry.camera import PinholeCamera

    cam = PinholeCamera(W, H, 300.0, 300.0, 241.0, 178.5, (-0.1, 0.02, 0.0, 0.0, 0.0))
    p = camera_prior(cam, GraphDaemonConfig(fov_deg=70.0))
    start = p.start_camera()
    assert not p.f_known and start.fx == pytest.approx(0.5 * W / math.tan(math.radians(35.0)))
    assert (start.cx, start.cy, tuple(start.dist)) == (241.0, 178.5, cam.dist)
    assert camera_prior(cam, GraphDaemonConfig(focal="known")).start_camera() == cam
