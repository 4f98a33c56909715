"""Matching a digest against a receiver's features: correct correspondences and an edge on two views of one textured
corner (known poses, so every match's true position is known), no edge on two independent textures."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from camnet import wire
from camnet.vision.digest import DigestOptions, build_digest, extract_features
from camnet.vision.matching import MIN_PUTATIVE, epipolar_distances, match_digest

sys.path.insert(0, str(Path(__file__).parent))
from textured_pair import corner_pair

OPTIONS = DigestOptions()


def _match(pair, options=OPTIONS):
    f0, f1 = extract_features(pair.image0), extract_features(pair.image1)
    digest = wire.decode(wire.encode(build_digest(f0, options, sender=1)))  # what the receiver gets
    return digest, f1, match_digest(digest, f1, options)


@pytest.fixture(scope="module")
def related():
    pair = corner_pair(11, noise_sigma=2.0, baseline_m=1.0)
    return (pair, *_match(pair))


@pytest.fixture(scope="module")
def unrelated(related):
    """The related pair's sender against a view of a corner with independent textures."""
    _, digest, _, _ = related
    other = extract_features(corner_pair(12, noise_sigma=2.0, related=False).image1)
    return digest, other, match_digest(digest, other, OPTIONS)


def test_two_views_of_one_scene_match_correctly_and_make_an_edge(related):
    pair, digest, f1, r = related
    assert r.edge and r.score >= OPTIONS.edge_threshold
    assert r.score == len(r.pairs) == r.n_inliers + r.n_grown and r.n_inliers <= r.n_putative
    err = np.linalg.norm(pair.true_xy1(r.xy_sender_px) - r.xy_receiver_px, axis=1)
    assert np.mean(err < 2.0) >= 0.9  # ≥ 90 % within 2 px of the true correspondence
    assert np.mean(err[r.grown] < 2.0) >= 0.9 and r.n_grown >= 10  # growing finds more, and right ones
    # the pairs index the digest's and the receiver's features, and the result's positions are theirs
    assert np.array_equal(r.xy_sender_px, digest.xy_px[r.pairs[:, 0]])
    assert np.array_equal(r.xy_receiver_px, f1.xy_px[r.pairs[:, 1]])
    assert len(np.unique(r.pairs[:, 1])) == len(r.pairs)  # one-to-one
    assert (r.epipolar_px <= OPTIONS.epipolar_px).all()


def test_the_fundamental_matrix_fits_the_true_geometry(related):
    pair, _, _, r = related
    rng = np.random.default_rng(0)
    xy0 = np.column_stack([rng.uniform(0, 639, 4000), rng.uniform(0, 479, 4000)])
    xy1 = pair.true_xy1(xy0)
    inside = np.isfinite(xy1).all(1) & (xy1 >= 0).all(1) & (xy1[:, 0] < 640) & (xy1[:, 1] < 480)
    e = epipolar_distances(r.F_recv_send, xy0[inside], xy1[inside])
    assert inside.sum() > 1000 and np.median(e) < 0.7 and np.percentile(e, 90) < 2.0


def test_two_unrelated_textures_make_no_edge(unrelated):
    _, _, r = unrelated
    assert not r.edge and r.score < OPTIONS.edge_threshold


def test_matching_is_deterministic(related):
    _, digest, f1, r = related
    again = match_digest(digest, f1, OPTIONS)
    assert again.score == r.score and np.array_equal(again.pairs, r.pairs)


def test_the_papers_reconstruction_space_also_matches_correctly(related):
    pair, digest, f1, _ = related
    opt = DigestOptions(descriptor_space="reconstruct", ratio=0.8)
    rr = match_digest(digest, f1, opt)
    err = np.linalg.norm(pair.true_xy1(rr.xy_sender_px) - rr.xy_receiver_px, axis=1)
    assert rr.edge and np.mean(err < 2.0) >= 0.9


def test_a_stricter_threshold_refuses_the_same_pair(related):
    _, digest, f1, r = related
    strict = match_digest(digest, f1, DigestOptions(edge_threshold=r.score + 1))
    assert strict.score == r.score and not strict.edge


def test_nothing_to_match_gives_score_zero(related):
    _, digest, f1, _ = related
    blank = extract_features(np.full((480, 640), 100, np.uint8))
    for d, f in ((digest, blank), (build_digest(blank), f1)):
        r = match_digest(d, f)
        assert not r.edge and r.score == 0 and r.F_recv_send is None and r.pairs.shape == (0, 2)
    assert MIN_PUTATIVE == 8
