"""The central feature solve (camnet/calib/feature_solve.py) on a small rendered scene with planar facades
(building, 8 views, 640 × 480, seed 1), focal lengths unknown (guessed from a 60° field of view, the truth within
±20 % of nominal), scored against the scene's truth after a 7-dof alignment.

On this scene a solve that estimates each new camera's focal length in its resection, with no prior on it, ends at
a focal-length minimum that still fits the pixels (all 8 cameras, centres 10 m RMS off in a ~30 m scene, focal
lengths 47 % off, 0.4 px)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet.calib.feature_solve import solve_images
from camnet.sim.graph import _errors, priors_for, truth_theta
from camnet.world.textured import make_scene, render_view


@pytest.fixture(scope="module")
def solved():
    scene = make_scene("building", 8, 1)
    images = [render_view(scene, i, seed=1) for i in range(8)]
    res = solve_images(images, priors_for(scene, 60.0))
    th = res.solution.theta()
    cams = tuple(sorted(th))
    return scene, res, _errors(cams, np.stack([th[c] for c in cams]), truth_theta(scene))


def _rms(v) -> float:
    v = list(v)
    return math.sqrt(sum(x * x for x in v) / len(v))


def test_planar_building_poses_and_focal_lengths_against_truth(solved):
    _, res, errs = solved
    assert len(errs) >= 6, res.solution.unregistered  # measured 7 of 8 (camera 0 shares too few points)
    # measured: centre 0.15 m RMS, rotation 0.14°, focal 2.1 %, mean reprojection 0.14 px
    assert _rms(e[0] for e in errs.values()) < 0.5
    assert _rms(e[1] for e in errs.values()) < 1.0
    assert _rms(e[2] for e in errs.values()) < 5.0
    assert max(e[2] for e in errs.values()) < 10.0
    assert res.solution.mean_px < 0.5

