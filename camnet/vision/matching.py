"""Matching a received feature digest against the receiver's own full SIFT list, and the vision-graph edge decision
(paper 001 §III-C).

1. Putative matches: for each of the sender's M digest features, the nearest and second-nearest receiver features
   in descriptor space, accepted when d1/d2 < `ratio` (Lowe) and, of several sender features taking one receiver
   position, only the closest kept (a correspondence is one-to-one; SIFT's orientation twins, two descriptors at
   one position, count as one receiver feature, else two sender features could both land on one point).
   *Space*: the receiver's descriptors are projected into the sender's PCA space, q_i = Qᵀ(r_i − v̄), and compared
   with the digest's p_j in ℝᴷ (`descriptor_space="project"`). The paper instead reconstructs v̂_j = v̄ + Q p_j and
   compares in ℝ¹²⁸ (`"reconstruct"`, kept for the ROC study). The two differ by one term:
   ‖v̂_j − r_i‖² = ‖p_j − q_i‖² + ‖r_⊥,i‖², r_⊥,i the part of r_i outside the sender's subspace. That term is the
   PCA truncation error (≈ 200 for K = 24, against ‖p_j − q_i‖ ≈ 100 for a true match), nearly the same for every
   receiver feature and unknown for the sender's own features, so it adds to d1 and d2 alike and pushes d1/d2
   towards 1: on the corner pairs of tests/bench/bench_digest.py the reconstruction at ratio 0.7 finds no match
   beyond a 1 m baseline where the projection still finds 85–135, and at the ratio that recovers wide baselines
   (0.9) it lets unrelated pairs score 9 where the projection at 0.7 scores 0. The projection also costs less
   (K-D products). Both are computed through q (`descriptor_distances`).
2. Robust epipolar geometry: the fundamental matrix F (x_receiverᵀ F x_sender = 0) from the putative matches by
   OpenCV's USAC MAGSAC++ (`cv2.findFundamentalMat(..., cv2.USAC_MAGSAC, ...)`); the putative matches within
   `epipolar_px` of both epipolar lines are kept.
3. Growing (the paper's "we add feature matches that are consistent with the epipolar geometry and for which the
   ratio d1/d2 is suitably low"): a digest feature not yet matched whose nearest receiver feature is still free,
   lies within `epipolar_px` of its epipolar line (and it of the receiver feature's) and passes the looser ratio
   `grow_ratio` is added (one-to-one again). Taking the best receiver feature *on the line* instead of the nearest
   overall lets chance in: among the ~30 receiver features in a ±2 px band the best beats the second by 0.9 for
   a third of unrelated features, so the grown set of an unrelated pair filled up with false matches.
4. Edge: the score is the number of epipolar-consistent correspondences after growing (both point-to-line
   distances ≤ `epipolar_px`); an edge when score ≥ τ (`DigestOptions.edge_threshold`). The score is what an ROC
   study thresholds. Fewer than 8 putative matches give no F and score 0 (MAGSAC needs 7 and a little redundancy).

5. The undirected edge {i, j} from the two directed scores (i's digest in j, j's in i): `pair_score` takes their
   minimum (`edge_rule="min"`: both directions reach τ) or maximum ("max": either does); `undirected_edge`
   decides, `roc_curve` gives P_d and P_fa for every τ.

Default τ = 20 with the rule "min", from the ROC study on the textured world (tests/bench/bench_vision_graph_roc.py,
docs/vision_graph.md): the smallest τ keeping P_fa ≤ 0.05 on its tuning seeds. A pair sharing no co-visible surface
scores at most 14 at the default digest (a fundamental matrix through 7–8 chance matches fits a few more), the rules
min, max and one direction alone give the same ROC within 0.03 at that digest, and min is the one whose edges hold ≥
τ correspondences at *both* cameras, which is what each camera's cluster calibration uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.errors import InputError
from camnet.vision.digest import DigestOptions, FeatureDigestMsg, ImageFeatures

MIN_PUTATIVE = 8


@dataclass(frozen=True, eq=False)
class DigestMatch:
    """The result of matching one digest against one receiver's features.

    `pairs[r] = (j, i)`: digest feature j (the sender's) ↔ receiver feature i; `grown[r]` when growing found it;
    `F_recv_send` maps a sender pixel to its epipolar line in the receiver (x_rᵀ F x_s = 0), None when fewer than
    8 putative matches (or no model) were found."""

    edge: bool
    score: int  # epipolar-consistent correspondences after growing: the ROC score, compared with τ
    n_putative: int  # ratio-test matches
    n_inliers: int  # of those, epipolar-consistent under F
    n_grown: int  # added by growing
    F_recv_send: np.ndarray | None
    pairs: np.ndarray  # (score, 2) int: (digest index, receiver index)
    grown: np.ndarray  # (score,) bool
    xy_sender_px: np.ndarray  # (score, 2)
    xy_receiver_px: np.ndarray  # (score, 2)
    epipolar_px: np.ndarray  # (score,) the larger of the two point-to-line distances


def descriptor_distances(digest: FeatureDigestMsg, receiver: ImageFeatures, space: str = "project"
                         ) -> np.ndarray:
    """(M, N) Euclidean distances between the digest's features and the receiver's (module docstring, step 1)."""
    mean, Q, p = digest.mean, digest.basis, digest.coeffs
    r = receiver.descriptors.astype(np.float64) - mean
    q = r @ Q  # (N, K): the receiver's coordinates in the sender's basis
    if space == "reconstruct":
        # ‖v̂ − r̃‖² = ‖Qp − r‖² = pᵀ(QᵀQ)p − 2 p·q + ‖r‖² (QᵀQ = I up to the basis's quantisation, so kept exact)
        pp = np.einsum("mk,kl,ml->m", p, Q.T @ Q, p)
        rr = (r * r).sum(1)
    elif space == "project":
        pp, rr = (p * p).sum(1), (q * q).sum(1)
    else:
        raise InputError(f"space must be 'reconstruct' or 'project', found {space!r}")
    d2 = pp[:, None] + rr[None, :] - 2.0 * p @ q.T
    return np.sqrt(np.maximum(d2, 0.0))


def _two_nearest(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: index of the nearest column, its distance, and the second-nearest distance (inf if none)."""
    m, n = d.shape
    if n == 0:
        return np.zeros(m, np.intp), np.full(m, np.inf), np.full(m, np.inf)
    j1 = np.argmin(d, axis=1)
    d1 = d[np.arange(m), j1]
    if n == 1:
        return j1, d1, np.full(m, np.inf)
    d2 = np.partition(d, 1, axis=1)[:, 1]
    return j1, d1, d2


def _position_ids(xy_px: np.ndarray) -> np.ndarray:
    """(N,) one id per distinct position: SIFT's orientation twins (one keypoint, two descriptors) share theirs."""
    if len(xy_px) == 0:
        return np.zeros(0, np.intp)
    return np.unique(xy_px, axis=0, return_inverse=True)[1].reshape(-1)


def _one_to_one(send: np.ndarray, recv_key: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Mask keeping, per receiver key (a receiver position id), only its closest sender feature."""
    order = np.argsort(dist, kind="stable")
    _, first = np.unique(recv_key[order], return_index=True)
    keep = np.zeros(len(send), bool)
    keep[order[first]] = True
    return keep


def _homog(xy: np.ndarray) -> np.ndarray:
    return np.column_stack([xy, np.ones(len(xy))])


def epipolar_distances(F_recv_send: np.ndarray, xy_send: np.ndarray, xy_recv: np.ndarray) -> np.ndarray:
    """(n,) the larger of: the receiver point's distance to its epipolar line F x_s, the sender point's to Fᵀ x_r."""
    xs, xr = _homog(xy_send), _homog(xy_recv)
    lr = xs @ F_recv_send.T  # lines in the receiver
    ls = xr @ F_recv_send  # lines in the sender
    alg = np.abs((xr * lr).sum(1))
    dr = alg / np.maximum(np.hypot(lr[:, 0], lr[:, 1]), 1e-300)
    ds = alg / np.maximum(np.hypot(ls[:, 0], ls[:, 1]), 1e-300)
    return np.maximum(dr, ds)


def fundamental_magsac(xy_send: np.ndarray, xy_recv: np.ndarray, options: DigestOptions) -> np.ndarray | None:
    """F_recv_send by OpenCV's USAC MAGSAC++, or None when it finds no model (a degenerate set included)."""
    import cv2

    try:
        F, _ = cv2.findFundamentalMat(np.ascontiguousarray(xy_send, np.float64),
                                      np.ascontiguousarray(xy_recv, np.float64), cv2.USAC_MAGSAC, options.ransac_px,
                                      options.ransac_confidence, options.ransac_max_iters)
    except cv2.error:
        # USAC asserts (`!model.empty()`) instead of returning nothing on some degenerate sets: points on one plane
        # with a repeated point (tests/vision/test_matching.py holds one from the textured world)
        return None
    if F is None or F.shape != (3, 3) or not np.isfinite(F).all():
        return None
    return F


def _empty(n_putative: int) -> DigestMatch:
    z2 = np.zeros((0, 2))
    return DigestMatch(False, 0, n_putative, 0, 0, None, np.zeros((0, 2), np.intp), np.zeros(0, bool), z2, z2,
                       np.zeros(0))


def match_digest(digest: FeatureDigestMsg, receiver: ImageFeatures, options: DigestOptions | None = None
                 ) -> DigestMatch:
    """Match a received digest against the receiver's full feature list and decide the edge (module docstring)."""
    options = options or DigestOptions()
    m, n = digest.n_features, len(receiver)
    if m == 0 or n < 2:
        return _empty(0)
    D = descriptor_distances(digest, receiver, options.descriptor_space)
    xy_s, xy_r = digest.xy_px, receiver.xy_px
    pos_r = _position_ids(xy_r)  # one-to-one is per receiver *position* (orientation twins count once)

    # 1. ratio test, one-to-one
    j1, d1, d2 = _two_nearest(D)
    ok = d1 < options.ratio * d2
    send = np.flatnonzero(ok)
    recv = j1[ok]
    keep = _one_to_one(send, pos_r[recv], d1[ok])
    send, recv = send[keep], recv[keep]
    n_put = len(send)
    if n_put < MIN_PUTATIVE:
        return _empty(n_put)

    # 2. robust epipolar geometry
    F = fundamental_magsac(xy_s[send], xy_r[recv], options)
    if F is None:
        return _empty(n_put)
    e = epipolar_distances(F, xy_s[send], xy_r[recv])
    inl = e <= options.epipolar_px
    send, recv = send[inl], recv[inl]
    n_inl = len(send)

    # 3. growing: digest features still unmatched whose nearest receiver feature is still free, lies on the
    # epipolar line and passes the looser ratio
    matched_s = np.zeros(m, bool)
    matched_s[send] = True
    matched_r = np.isin(pos_r, pos_r[recv])  # a receiver feature is taken when its position is
    g_send = np.flatnonzero(~matched_s & ~matched_r[j1] & (d1 < options.grow_ratio * d2))
    g_recv = j1[g_send]
    on_line = epipolar_distances(F, xy_s[g_send], xy_r[g_recv]) <= options.epipolar_px
    g_send, g_recv = g_send[on_line], g_recv[on_line]
    keep = _one_to_one(g_send, pos_r[g_recv], d1[g_send])
    g_send, g_recv = g_send[keep], g_recv[keep]

    pairs = np.column_stack([np.concatenate([send, g_send]), np.concatenate([recv, g_recv])]).astype(np.intp)
    grown = np.concatenate([np.zeros(len(send), bool), np.ones(len(g_send), bool)])
    a, b = xy_s[pairs[:, 0]], xy_r[pairs[:, 1]]
    score = len(pairs)
    return DigestMatch(score >= options.edge_threshold, score, n_put, n_inl, len(g_send), F, pairs, grown, a, b,
                       epipolar_distances(F, a, b))


# --------------------------------------------------------------------------------------------
# The undirected edge from the two directed scores, and the ROC
# --------------------------------------------------------------------------------------------
EDGE_RULES = ("min", "max")


def pair_score(score_ij, score_ji, rule: str):
    """The undirected pair's score from the two directed ones (i's digest in j, j's digest in i): their minimum
    (an edge when *both* directions reach τ) or maximum (when *either* does). Works on arrays elementwise."""
    if rule == "min":
        return np.minimum(score_ij, score_ji)
    if rule == "max":
        return np.maximum(score_ij, score_ji)
    raise InputError(f"edge rule must be one of {', '.join(EDGE_RULES)}, found {rule!r}")


def undirected_edge(score_ij: int, score_ji: int, options: DigestOptions | None = None) -> bool:
    """The vision-graph edge {i, j}: `pair_score` under `options.edge_rule` ≥ τ (`options.edge_threshold`)."""
    options = options or DigestOptions()
    return bool(pair_score(score_ij, score_ji, options.edge_rule) >= options.edge_threshold)


def roc_curve(scores: np.ndarray, is_edge: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(τ, P_d, P_fa) for every threshold τ = 1 .. max score + 1: P_d the share of true edges with score ≥ τ, P_fa
    the share of non-edges with score ≥ τ (NaN when there are no edges, or no non-edges)."""
    s = np.asarray(scores).reshape(-1)
    y = np.asarray(is_edge, bool).reshape(-1)
    if s.shape != y.shape:
        raise InputError(f"scores and labels differ in length: {s.shape[0]} and {y.shape[0]}")
    tau = np.arange(1, int(s.max(initial=0)) + 2)
    ge = s[None, :] >= tau[:, None]
    with np.errstate(invalid="ignore"):
        p_d = ge[:, y].mean(1) if y.any() else np.full(len(tau), np.nan)
        p_fa = ge[:, ~y].mean(1) if (~y).any() else np.full(len(tau), np.nan)
    return tau, p_d, p_fa


__all__ = ["EDGE_RULES", "MIN_PUTATIVE", "DigestMatch", "descriptor_distances", "epipolar_distances",
           "fundamental_magsac", "match_digest", "pair_score", "roc_curve", "undirected_edge"]
