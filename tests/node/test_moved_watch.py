"""The watch for a moved camera (camnet/node/moved.py) on ring6's true poses and intrinsics, the wand's LEDs at random
points of the room seen with 0.3 px noise: quiet frames raise no alarm; the own camera turned 2° is detected within a
few frames of the bump; a neighbour turned 2° alarms only its own pair, and the own camera is not taken for moved; the
own held pose stepping by more than its covariance (a pose graph update, a factor epoch) restarts the pairs instead
of raising an alarm."""

from __future__ import annotations

import numpy as np

from camnet.node.config import MovedConfig
from camnet.node.moved import MoveWatch
from camnet.node.pose import NeighbourPose
from camnet.world.bump import Bump
from camnet.world.scenarios import build_scenario

SIGMA_PX = 0.3


def _world():
    sc = build_scenario("ring6", 0)
    return sc, {int(c): sc.intrinsics[c] for c in sc.camera_ids}, {int(c): sc.T_world_cam[c] for c in sc.camera_ids}


def _frames(sc, poses, n, rng, own=2):
    """n frames: per camera that sees it, (2, 2) distorted pixels of a wand at a random place (the own camera and at
    least three others see it)."""
    m = 100 * n
    c = rng.uniform([-1.2, -1.2, 0.8], [1.2, 1.2, 1.6], (m, 3))
    u = rng.normal(size=(m, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    P = np.stack([c + 0.3 * u, c - 0.3 * u], axis=1)  # (m, 2, 3)
    uv, seen = {}, {}
    for i, T in poses.items():
        cam = sc.intrinsics[str(i)]
        p = (P - T[:3, 3]) @ T[:3, :3]
        front = (p[..., 2] > 0.1).all(axis=1)
        p[~front] = [0.0, 0.0, 1.0]
        uv[i] = cam.project(p) + rng.normal(0.0, SIGMA_PX, (m, 2, 2))
        seen[i] = front & cam.in_image(uv[i].reshape(-1, 2)).reshape(m, 2).all(axis=1)
    ok = seen[own] & (sum(seen[i].astype(int) for i in poses if i != own) >= 3)
    idx = np.flatnonzero(ok)[:n]
    assert len(idx) == n
    return [{i: uv[i][j] for i in poses if seen[i][j]} for j in idx]


def _run(watch, frames, held, t0_ms=0, cov_own=np.eye(6)):
    posed = {k: NeighbourPose(0, T, np.eye(6), 1, 1, 1, 0.0) for k, T in held.items() if k != watch.node_id}
    hits = []
    for j, f in enumerate(frames):
        own = f[watch.node_id]
        nbr = {k: v for k, v in f.items() if k != watch.node_id}
        if watch.score([(t0_ms + 100 * j, own, nbr)], held[watch.node_id], cov_own, 0, posed, cams) is not None:
            hits.append(j)
    return hits


def _run_at_once(watch, frames, held, t0_ms=0, cov_own=np.eye(6)):
    """The same frames scored in one call (as a node scores those that joined at one tick)."""
    posed = {k: NeighbourPose(0, T, np.eye(6), 1, 1, 1, 0.0) for k, T in held.items() if k != watch.node_id}
    batch = [(t0_ms + 100 * j, f[watch.node_id], {k: v for k, v in f.items() if k != watch.node_id})
             for j, f in enumerate(frames)]
    return watch.score(batch, held[watch.node_id], cov_own, 0, posed, cams)


sc, cams, truth = _world()


def test_quiet_frames_raise_no_alarm_and_a_turn_of_the_own_camera_is_found_at_once():
    rng = np.random.default_rng(0)
    w = MoveWatch(2, cams[2], MovedConfig(), sc.wand_length_m)
    assert _run(w, _frames(sc, truth, 400, rng), truth) == []
    assert w.status()["watched"] == 5 and w.disagreeing() == []
    moved = dict(truth)
    moved[2] = Bump("2", 0.0, 2.0, "y").moved(truth[2])
    hits = _run(w, _frames(sc, moved, 40, rng), truth, t0_ms=40_000)
    assert hits and hits[0] <= 5, hits


def test_frames_scored_at_once_decide_as_frames_scored_one_by_one():
    """A node scores the frames that joined at one tick in one call: the move is found at the same frame."""
    quiet, moved = np.random.default_rng(3), dict(truth)
    moved[2] = Bump("2", 0.0, 2.0, "y").moved(truth[2])
    before, after = _frames(sc, truth, 60, quiet), _frames(sc, moved, 20, quiet)
    one, many = (MoveWatch(2, cams[2], MovedConfig(), sc.wand_length_m) for _ in range(2))
    assert _run(one, before, truth) == [] and _run_at_once(many, before, truth) is None
    hits = _run(one, after, truth, t0_ms=60_000)
    assert hits and _run_at_once(many, after, truth, t0_ms=60_000) == 60_000 + 100 * hits[0]


def test_a_neighbours_turn_alarms_its_pair_alone():
    rng = np.random.default_rng(1)
    w = MoveWatch(2, cams[2], MovedConfig(), sc.wand_length_m)
    assert _run(w, _frames(sc, truth, 100, rng), truth) == []
    moved = dict(truth)
    moved[4] = Bump("4", 0.0, 2.0, "x").moved(truth[4])
    assert _run(w, _frames(sc, moved, 150, rng), truth, t0_ms=10_000) == []
    assert w.disagreeing() == [4]


def test_a_step_of_the_held_pose_beyond_its_covariance_restarts_the_pairs_and_raises_no_alarm():
    cov = np.eye(6) * 1e-4  # 1 cm, 0.01 rad
    step = Bump("2", 0.0, 0.5, "y").moved(truth[2])  # the held pose turned 0.5° about y ...
    step[:3, 3] += [0.08, 0.0, 0.0]  # ... and 8 cm off: d² ≈ 64 + 8 under cov; the camera itself stays
    for gate, alarms in ((MovedConfig().pose_gate_chi2, False), (1e9, True)):
        rng = np.random.default_rng(2)
        w = MoveWatch(2, cams[2], MovedConfig(pose_gate_chi2=gate), sc.wand_length_m)
        assert _run(w, _frames(sc, truth, 100, rng), truth, cov_own=cov) == []
        held = {**truth, 2: step}
        hits = _run(w, _frames(sc, truth, 150, rng), held, t0_ms=10_000, cov_own=cov)
        assert bool(hits) == alarms, (gate, hits)
        if not alarms:
            assert w.status()["watched"] == 5 and w.disagreeing() == []  # every pair's baseline learnt again
