"""The vision graph from wand co-visibility (camnet/vision/covisibility.py): hand-made rows with known counts, and a
scenario's observations against the counts its own geometry gives."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.calib.formats import Observations
from camnet.errors import InputError
from camnet.vision.covisibility import wand_vision_graph
from camnet.world.scenarios import build_scenario


def _rows(rows: list[tuple[str, float, bool, bool]]) -> Observations:
    """(camera, timestamp, LED 1 seen, LED 2 seen) → observations with made-up pixels."""
    cam = np.array([r[0] for r in rows], dtype=object)
    t = np.array([r[1] for r in rows])
    uv1 = np.array([[10.0, 20.0] if r[2] else [np.nan, np.nan] for r in rows])
    uv2 = np.array([[30.0, 40.0] if r[3] else [np.nan, np.nan] for r in rows])
    return Observations(cam, t, uv1, uv2)


def test_counts_frames_where_both_cameras_saw_both_leds():
    rows = []
    for f in range(10):
        t = 0.1 * f
        rows.append(("10", t, True, True))
        rows.append(("2", t + 0.0004, True, f != 0))  # within the 1 ms sync tolerance; frame 0: one LED only
        if f < 8:
            rows.append(("3", t - 0.0003, True, True))
    obs = _rows(rows)
    assert wand_vision_graph(obs) == {("2", "10"): 9, ("3", "10"): 8}  # "2" and "3": 7 frames, under 8
    assert wand_vision_graph(obs, min_shared_frames=7) == {("2", "3"): 7, ("2", "10"): 9, ("3", "10"): 8}
    assert wand_vision_graph(obs, min_shared_frames=9) == {("2", "10"): 9}
    assert wand_vision_graph(obs, sync_tolerance_s=1e-4) == {}  # no rows line up at 0.1 ms
    with pytest.raises(InputError, match="min_shared_frames"):
        wand_vision_graph(obs, min_shared_frames=0)


def test_matches_the_scenarios_own_visibility():
    sc = build_scenario("tiny8", seed=1, overrides={"wand.duration_s": 20.0})
    obs, _ = sc.observations(with_noise=False)
    P1, P2 = sc.wand_at(sc.frame_times_s)
    both = {}
    for cid in sc.camera_ids:
        uv1, v1 = sc.project(cid, P1)
        uv2, v2 = sc.project(cid, P2)
        both[cid] = v1 & v2 & (np.linalg.norm(uv1 - uv2, axis=1) >= sc.config.realism.min_separation_px)
    expected = {}
    ids = sc.camera_ids
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            k = int((both[a] & both[b]).sum())
            if k >= 8:
                expected[(a, b)] = k
    graph = wand_vision_graph(obs)
    assert graph == expected
    assert 0 < len(graph) < len(ids) * (len(ids) - 1) // 2 or len(graph) > 0
