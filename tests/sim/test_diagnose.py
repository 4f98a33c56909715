"""The run diagnosis (camnet.sim.diagnose) on tiny8 at a multi-hop range: its pose errors are the scorer's, its edge
errors those of the edge tables against the true relative poses, and the script prints them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from camnet.errors import InputError
from camnet.geometry import se3
from camnet.sim.diagnose import diagnose, report
from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import RadioConfig

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def run():
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 90.0})
    r = run_network(ds, RunOptions(approach="p2p", radio=RadioConfig(range_m=6.0)))
    truth = {i: ds.truth.cameras[c].T_world_camera for i, c in enumerate(r.ids)}
    return r, truth


def test_pose_errors_are_the_scorers(run):
    r, truth = run
    d = diagnose(r.nodes, truth)
    ref = int(r.score["reference_camera"])
    in_ref = [p for p in d.poses if p.reference == ref]
    assert len(in_ref) == r.summary["cameras_calibrated"] - 1  # every calibrated camera but the reference
    for p in in_ref:
        s = r.score["per_camera"][r.ids[p.i]]
        assert p.translation_m == pytest.approx(s["translation_error_m"], abs=1e-9)
        assert p.rotation_deg == pytest.approx(s["rotation_error_deg"], abs=1e-7)
        assert p.candidates, "a pose in a reference has a neighbour it came from"
    assert [p.translation_m for p in d.poses] == sorted((p.translation_m for p in d.poses), reverse=True)


def test_edge_errors_against_the_true_relative_poses(run):
    r, truth = run
    d = diagnose(r.nodes, truth)
    assert d.edges and all(e.i < e.k for e in d.edges)  # each edge once, by its lower id
    for e in d.edges:
        edge = r.nodes[e.i].edges.get(e.k)
        T_true = se3.inverse(truth[e.i]) @ truth[e.k]
        assert e.translation_m == pytest.approx(float(np.linalg.norm(edge.T_i_k[:3, 3] - T_true[:3, 3])))
    # tiny8's edges are good: none is far outside its own covariance (a failure here is a wrong edge)
    assert max(e.mahalanobis2 for e in d.edges) < 100.0
    assert "edges: " in report(d) and "poses: " in report(d)


def test_baselines_are_refused():
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 20.0})
    r = run_network(ds, RunOptions(approach="offline"))
    with pytest.raises(InputError, match="no online node"):
        diagnose(r.nodes, {})


@pytest.mark.slow
def test_script_prints_the_report():
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "trace_poses.py"), "--scenario", "tiny8",
                          "--duration-s", "40", "--worst", "2"], capture_output=True, text=True, check=True,
                         timeout=300).stdout
    assert "tiny8/seed0 p2p:" in out and "edges: " in out and "poses: " in out
