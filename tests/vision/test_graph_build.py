"""`camnet graph build` on a `camnet sim scene` output: the vision graph it finds against the scene's true edges, the
files it writes, and its errors on bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from camnet.cli import main
from camnet.vision.digest import DigestOptions

# A building scene of 7 views (640×480, the study's size): 10 true edges of 21 pairs. Measured at the defaults:
# P_d = 1.0 (10 of 10), P_fa = 0.0 (0 of 11); the bounds leave 2 missed edges and 1 false one of margin.
KIND, SEED, VIEWS = "building", 5, 7
MIN_P_D, MAX_P_FA = 0.8, 0.1


def _run(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as e:
        return int(e.code or 0)
    return 0


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    assert _run(["sim", "scene", KIND, "--views", str(VIEWS), "--seed", str(SEED), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def built(scene_dir, tmp_path_factory):
    """`graph build` with every output, run once for the module (its stdout and stderr captured by hand)."""
    import contextlib
    import io

    work = tmp_path_factory.mktemp("graph")
    images = sorted(scene_dir.glob("view_*.png"))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = _run(["graph", "build", *map(str, images), "-o", str(work / "graph.json"), "--png",
                     str(work / "graph.png"), "--truth", str(scene_dir / "ground_truth.json"), "--roc",
                     str(work / "roc.png")])
    return code, out.getvalue(), err.getvalue(), work, images


def test_graph_build_recovers_the_true_edges_and_writes_its_files(built, scene_dir):
    code, out, err, work, images = built
    assert code == 0, err
    doc = json.loads((work / "graph.json").read_text())
    opts = DigestOptions()
    names = [p.name for p in images]
    assert doc["format"] == "camnet.vision_graph/1" and [nd["name"] for nd in doc["nodes"]] == names
    assert (doc["options"]["n_features"], doc["options"]["n_dims"], doc["options"]["edge_threshold"],
            doc["options"]["edge_rule"]) == (opts.n_features, opts.n_dims, opts.edge_threshold, opts.edge_rule)
    assert len(doc["edges"]) == VIEWS * (VIEWS - 1) // 2
    # the decision follows from the two directed scores by the rule
    for e in doc["edges"]:
        want = min(e["score_ab"], e["score_ba"]) if opts.edge_rule == "min" else max(e["score_ab"], e["score_ba"])
        assert e["score"] == want and e["edge"] == (want >= opts.edge_threshold)
    # scored here against the scene's own truth file, independently of the command's figures
    truth = json.loads((scene_dir / "ground_truth.json").read_text())
    image_of = {cid: c["image"] for cid, c in truth["cameras"].items()}
    true_pairs = {frozenset((image_of[a], image_of[b])) for a, b in truth["vision_graph"]["edges"]}
    is_true = np.array([frozenset((e["a"], e["b"])) in true_pairs for e in doc["edges"]])
    found = np.array([e["edge"] for e in doc["edges"]])
    p_d, p_fa = found[is_true].mean(), found[~is_true].mean()
    assert is_true.sum() >= 6 and p_d >= MIN_P_D and p_fa <= MAX_P_FA, (p_d, p_fa)
    assert f"P_d = {p_d:.3f}" in out and f"P_fa = {p_fa:.3f}" in out
    assert doc["truth"]["p_d"] == pytest.approx(p_d) and doc["truth"]["true_edges"] == is_true.sum()
    for png in ("graph.png", "roc.png"):
        data = (work / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and 5_000 < len(data) < 150_000
    # progress on stderr: a line per digest and per sender
    lines, total = err.splitlines(), VIEWS * (VIEWS - 1)
    assert sum(ln.startswith("digest ") for ln in lines) == VIEWS and f"matched {total}/{total}" in err


def test_graph_build_without_truth_draws_a_circle_and_prints_no_rates(cli, scene_dir, tmp_path):
    images = sorted(scene_dir.glob("view_*.png"))[:3]
    code, out, err = cli(["graph", "build", *map(str, images), "--png", str(tmp_path / "g.png"), "-q",
                          "--threshold", "5", "--rule", "max"])
    assert code == 0, err
    assert "3 images" in out and "P_d" not in out and err == ""
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"


def test_graph_build_explains_bad_input(cli, scene_dir, tmp_path):
    images = [str(p) for p in sorted(scene_dir.glob("view_*.png"))[:2]]
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    cases = [
        ([*images, str(tmp_path / "nope.png"), str(junk)], "cannot read 2 of 4 images"),
        ([images[0]], "at least 2 images"),
        ([*images, "--roc", str(tmp_path / "r.png")], "--roc needs --truth"),
        ([*images, "--rule", "mean"], "--rule must be 'min'"),
        ([*images, "--threshold", "0"], "--threshold must be in 1.."),
        ([*images, "--truth", str(tmp_path / "none.json")], "does not exist"),
        ([*images, "--truth", str(junk)], "cannot read the ground truth"),
    ]
    for argv, message in cases:
        code, _, err = cli(["graph", "build", *argv, "-q"])
        assert code == 2 and message in err and "Traceback" not in err, (argv, err)
    assert "does not exist" in cli(["graph", "build", *images, str(tmp_path / "nope.png")])[2]
    other = tmp_path / "other.png"
    other.write_bytes((scene_dir / "view_00.png").read_bytes())
    code, _, err = cli(["graph", "build", images[0], str(other), "--truth", str(scene_dir / "ground_truth.json")])
    assert code == 2 and "not cameras of the ground truth" in err and "other.png" in err


def test_graph_build_help_teaches_and_the_cli_defaults_are_the_options(cli):
    from camnet import cli_graph

    d = DigestOptions()
    cli_defaults = (cli_graph.DEFAULT_FEATURES, cli_graph.DEFAULT_DIMS, cli_graph.DEFAULT_CELLS,
                    cli_graph.DEFAULT_THRESHOLD, cli_graph.DEFAULT_RULE)
    assert cli_defaults == (d.n_features, d.n_dims, d.n_cells, d.edge_threshold, d.edge_rule)
    code, out, _ = cli(["graph", "build", "--help"])
    assert code == 0 and "camnet sim scene" in out and "--truth" in out and "--roc" in out
