"""Matching a digest against a receiver's features: correct correspondences and an edge on two views of one textured
corner (known poses, so every match's true position is known), no edge on two independent textures."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from camnet import wire
from camnet.vision.digest import DigestOptions, build_digest, extract_features
from camnet.vision.matching import (
    MIN_PUTATIVE,
    _one_to_one,
    _position_ids,
    epipolar_distances,
    fundamental_magsac,
    match_digest,
)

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


# Putative matches of make_scene("courtyard", 20, 0) view 2's digest in view 13 (in 1/16 px, the wire's pixel code):
# 27 of the 29 lie on one facade (a homography) and two sender features take twins (one position, two orientations)
# of one receiver feature (rows 4 and 6). OpenCV 5.1's USAC MAGSAC asserts `!model.empty()` on this set.
_DEGENERATE_SEND_16 = [
    [2215, 2362], [2294, 3058], [1690, 1710], [2307, 2207], [2234, 2063], [954, 3827], [2203, 3180], [2164, 3972],
    [2523, 2285], [3681, 3243], [3638, 2558], [2903, 2479], [3062, 3226], [3371, 2536], [3715, 3082], [2924, 3840],
    [3071, 2197], [2334, 4522], [964, 4842], [2085, 4771], [2971, 4792], [3750, 4516], [2917, 4039], [3480, 4620],
    [3439, 4457], [3210, 4745], [3541, 4841], [4138, 4931], [3885, 5126]]
_DEGENERATE_RECV_16 = [
    [3456, 2745], [3511, 3217], [3089, 2344], [3506, 2643], [3858, 3931], [2685, 3777], [3858, 3931], [3443, 3844],
    [3654, 2679], [4476, 3288], [4439, 2801], [3912, 2784], [4035, 3298], [4242, 2803], [4494, 3167], [3955, 3734],
    [4016, 2579], [3564, 4214], [2708, 4436], [3406, 4386], [3998, 4393], [4540, 4200], [3945, 3874], [4355, 4273],
    [4327, 4158], [4166, 4363], [4401, 4432], [4843, 4494], [4654, 4632]]


def _is_model_or_none(F):
    return F is None or (F.shape == (3, 3) and np.isfinite(F).all())


def test_fundamental_magsac_gives_none_on_a_degenerate_set_instead_of_raising():
    send, recv = np.array(_DEGENERATE_SEND_16) / 16.0, np.array(_DEGENERATE_RECV_16) / 16.0
    assert _is_model_or_none(fundamental_magsac(send, recv, OPTIONS))
    # other degenerate sets: a plane seen twice with one duplicated receiver point, all points on a line, one point
    rng = np.random.default_rng(5)
    H = np.array([[0.6, 0.05, 100.0], [0.02, 0.7, 40.0], [1e-4, 0.0, 1.0]])
    for _ in range(40):
        a = rng.uniform(50, 300, (29, 2))
        b = cv2.perspectiveTransform(a[None], H)[0] + rng.normal(0, 0.2, a.shape)
        b[1] = b[0]
        assert _is_model_or_none(fundamental_magsac(a, b, OPTIONS))
    t = np.linspace(0, 1, 12)[:, None]
    line = np.hstack([600 * t, 400 * t])
    for a, b in ((line, line + 5.0), (np.tile([[10.0, 20.0]], (12, 1)), np.tile([[30.0, 40.0]], (12, 1)))):
        assert _is_model_or_none(fundamental_magsac(a, b, OPTIONS))


def test_one_to_one_counts_a_receiver_position_once():
    """SIFT gives one position two descriptors (two orientations); two sender features matched to the two twins
    are one correspondence, not two."""
    rng = np.random.default_rng(2)
    recv_xy = rng.uniform(0, 600, (30, 2))
    recv_xy = np.vstack([recv_xy, recv_xy[:5]])  # twins of the first five receiver features
    send = np.arange(35)  # sender features 30-34 took the twins
    recv = np.arange(35)
    dist = rng.uniform(50, 100, 35)
    keep = _one_to_one(send, _position_ids(recv_xy)[recv], dist)
    assert keep.sum() == 30 and len(np.unique(recv_xy[recv[keep]], axis=0)) == 30
    # of each pair of twins the closer one stays
    for k in range(5):
        assert keep[k] == (dist[k] <= dist[30 + k]) and keep[30 + k] != keep[k]
