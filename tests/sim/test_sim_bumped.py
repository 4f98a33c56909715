"""A bumped camera in the simulated network (camnet/sim/bumped.py; docs/p2p.md, "A moved camera"): ring6's p2p nodes
with camera `BUMPED` turned 2° about its own y axis at `BUMP_AT_S` (camnet/world/bump.py) say so within
`DETECT_S`, the bumped camera's pose comes back within `TOL_M` / `TOL_DEG` of its moved pose within
`RECALIBRATE_S`, no other node detects a move, and the others end within `K_SIGMA` of the same world's unbumped
run (under that run's covariances); the unbumped run detects nothing."""

from __future__ import annotations

import pytest

from camnet.sim.bumped import against_unbumped, run_bumped
from camnet.world.bump import Bump

ROOM_PARAMS = {"pairs.capacity": 600, "frames.adjust_interval_s": 5.0, "factors.lambda_min": 0.05}
BUMPED = "3"
BUMP_AT_S = 20.0
END_S = 35.0
DETECT_S = 5.0
RECALIBRATE_S = 15.0
TOL_M, TOL_DEG = 0.01, 0.1
K_SIGMA = 3.0


@pytest.fixture(scope="module")
def clean():
    return run_bumped("ring6", 0, None, t_end_s=END_S, t_mark_s=BUMP_AT_S, node=ROOM_PARAMS, tol_m=TOL_M,
                      tol_deg=TOL_DEG)


def test_unbumped_network_detects_no_move(clean):
    assert clean.false_alarms == 0
    assert clean.t_detect_s is None


def test_bumped_camera_detected_recalibrated_others_kept(clean):
    r = run_bumped("ring6", 0, Bump(BUMPED, BUMP_AT_S, 2.0, "y"), t_end_s=END_S, node=ROOM_PARAMS, tol_m=TOL_M,
                   tol_deg=TOL_DEG)
    others = against_unbumped(r, clean)
    print(f"detected after {r.t_detect_s} s, within {TOL_M * 1e3:.0f} mm / {TOL_DEG}° after {r.t_recalibrate_s} s, "
          f"at the end {r.bumped_error_m * 1e3:.1f} mm / {r.bumped_error_deg:.3f}°; others against the unbumped run "
          f"(σ): {others}; their change over the bump (σ): {r.others_sigma}")
    assert r.t_detect_s is not None and 0.0 <= r.t_detect_s <= DETECT_S
    assert r.t_recalibrate_s is not None and r.t_recalibrate_s <= RECALIBRATE_S
    assert r.bumped_error_m <= TOL_M and r.bumped_error_deg <= TOL_DEG
    assert r.false_alarms == 0
    assert len(others) == 4 and max(others.values()) <= K_SIGMA, others
