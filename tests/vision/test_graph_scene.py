"""The distributed vision-graph calibration and the central feature solve on one small rendered scene
(courtyard, 8 views, 640 × 480, seed 0), scored against its truth; and the commands' errors."""

from __future__ import annotations

import pytest

from camnet.sim.graph import KINDS, run_graph
from camnet.vision.digest import DigestOptions, digest_length_bytes


@pytest.fixture(scope="module")
def report():
    return run_graph("courtyard", 8, 0)


def test_distributed_pipeline_finds_the_graph_and_calibrates_the_cameras_of_its_clusters(report):
    s = report.summary
    vg = s["vision_graph"]
    assert vg["p_d"] >= 0.8 and vg["p_fa"] <= 0.2, vg  # measured 0.92 / 0.125
    d = s["distributed"]
    # measured 7 of the 8 cameras in a cluster, 3 clusters solved (the others refused: too few nucleus points or a
    # focal length run off, docs/feature_calibration.md)
    assert d["cameras_in_a_cluster"] >= 7 and d["clusters"] >= 3, d
    assert d["mean_reprojection_px"] < 0.5  # measured 0.13 px (rendered features, 2 grey levels of noise)


def test_bits_are_counted_by_kind(report):
    opt = DigestOptions()
    digest_bits = 8 * digest_length_bytes(opt.n_features, opt.n_dims)
    bits = report.per_node_bits
    for i, b in bits.items():
        assert b["digest"] == digest_bits, (i, b)  # one digest broadcast per node
        assert b["matches"] > 0 and b["received"] > 0
    with_cluster = [i for i, b in report.brains.items() if b.initial is not None]
    assert all(bits[i]["estimates"] > 0 for i in with_cluster)
    assert sum(bits[i]["bp"] for i in with_cluster) > 0
    assert set(KINDS) == {"digest", "matches", "estimates", "bp"}


def test_central_solve_recovers_poses_and_focal_lengths(report):
    c = report.summary["central"]
    assert c["registered"] >= 6, c  # cameras 0 and 1 link to the rest through one camera only
    # measured: centre 0.44 m RMS in a ~30 m courtyard, rotation 0.77°, focal 2.3 %
    assert c["centre_m"] < 1.0 and c["rotation_deg"] < 2.0 and c["focal_pct"] < 5.0, c


def test_command_errors(cli, tmp_path):
    code, _, err = cli(["calibrate", "solve", "--features", "-o", str(tmp_path / "c.json")])
    assert code == 2 and "needs the images" in err
    code, _, err = cli(["calibrate", "solve", str(tmp_path / "a.png")])
    assert code == 2 and "without --features" in err
    code, _, err = cli(["calibrate", "solve", "--features", str(tmp_path / "a.png"), "--observations", "o.csv"])
    assert code == 2 and "do not apply" in err
    code, _, err = cli(["calibrate", "solve"])
    assert code == 2 and "--observations is required" in err
    code, _, err = cli(["calibrate", "solve", "--features", *(str(tmp_path / f"v_{k}.png") for k in range(3))])
    assert code == 2 and "image file not found" in err
    code, _, err = cli(["sim", "graph", "--views", "2"])
    assert code == 2 and "at least 3 cameras" in err
    code, _, err = cli(["sim", "graph", "--bp", "loopy"])
    assert code == 2 and "--bp" in err
