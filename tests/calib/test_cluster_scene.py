"""The cluster solve (camnet/calib/features.py) on a rendered courtyard: four cameras of the 20-view courtyard of
seed 1 (cameras 8, 1, 2, 4, the vision-graph cluster of node 8 in `camnet sim graph --scene courtyard --views 20
--seed 1`), 640 × 480, full-list SIFT matches and tracks as the central solve makes them, focal lengths unknown
from a 60° guess (the truth 11–21 % from it), scored against the scene's truth after a 7-dof alignment.

The cameras see mostly facades, where focal length and distance trade off. A start that refines each new camera's
focal length in its resection, with no prior on it, and adjusts locally ends in a minimum that still fits the
pixels (0.3 px RMS): centres up to 4.1 m off, rotations 11–19°, a focal length 70 % off."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.calib.feature_solve import build_tracks, match_pair
from camnet.calib.features import solve_cluster
from camnet.sim.graph import _errors, priors_for, truth_theta
from camnet.vision.cluster_types import PointTracks
from camnet.vision.digest import extract_features
from camnet.world.textured import make_scene, render_view

CAMERAS = (8, 1, 2, 4)


@pytest.mark.slow
def test_courtyard_cluster_reaches_the_true_minimum():
    scene = make_scene("courtyard", 20, 1)
    feats = [extract_features(render_view(scene, c, seed=1)) for c in CAMERAS]
    pairs = [pm for a in range(len(CAMERAS)) for b in range(a + 1, len(CAMERAS))
             if len((pm := match_pair(feats[a], feats[b], a, b)).idx_a)]
    tr = build_tracks([len(f) for f in feats], pairs, [f.xy_px for f in feats])
    tracks = PointTracks(np.array(CAMERAS)[tr.cam], tr.point, tr.uv)
    priors = priors_for(scene, 60.0)
    sol = solve_cluster(tracks, {c: priors[c] for c in CAMERAS}, owner=8)
    est = sol.estimate
    assert sorted(est.cameras) == sorted(CAMERAS), sol.refused
    errs = _errors(est.cameras, est.theta, truth_theta(scene))
    # measured: centres ≤ 0.06 m, rotations ≤ 0.18°, focal lengths ≤ 0.8 %, 0.16 px RMS
    assert max(e[0] for e in errs.values()) < 0.3, errs
    assert max(e[1] for e in errs.values()) < 0.5, errs
    assert max(e[2] for e in errs.values()) < 2.0, errs
    assert est.rms_px < 0.25
