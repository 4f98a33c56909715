"""The tracker brain, driven by a small body in the test: three cameras of the paper's room on a line of
neighbours, images at 1 Hz of targets walking on known paths, the neighbours' broadcasts delivered (some lost).
Asserted against the targets' true positions and against the centralised filter on the same detections."""

from __future__ import annotations

import contextlib
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from camnet import wire
from camnet.brain import Broadcast, EndOfData, MessageReceived, NeighbourUp, Tick
from camnet.errors import ConfigError, WireError
from camnet.tracking.filters import Gaussian, InfoPair, information_update, pixel_information
from camnet.tracking.messages import ShareEntry, TrackShareMsg
from camnet.tracking.motion import ConstantVelocity
from camnet.tracking.tracker import TargetDetections, Track, TrackerConfig, TrackerNode
from camnet.tracking.value import in_view_probability
from camnet.tracking.views import PtzSetting
from camnet.world.rooms import detect, ucr3_cameras, waypoint_walk

WIDE = PtzSetting(0.0, np.radians(-30.0), 600.0)
LINE = {0: [1, 2], 1: [0], 2: [0]}


class Body:
    """Runs the nodes through images: each image's detections, then the broadcasts until the rounds end."""

    def __init__(self, cfg: TrackerConfig, loss: float = 0.0, seed: int = 0) -> None:
        self.cams = ucr3_cameras(sigma_px=4.0)
        self.nodes = [TrackerNode(i, c, len(self.cams), cfg) for i, c in enumerate(self.cams)]
        self.rng = np.random.default_rng(seed)
        self.loss = loss
        self.sent_bits = 0
        for i, n in enumerate(self.nodes):
            for j in LINE[i]:
                n.handle(NeighbourUp(0.0, j))

    def detections(self, truth: np.ndarray) -> list[np.ndarray]:
        return [detect(cam, WIDE, truth, self.rng)[0] for cam in self.cams]

    def labelled(self, truth: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The detections and their targets' identities (each target its index, as distinct marker colours)."""
        out = [detect(cam, WIDE, truth, self.rng) for cam in self.cams]
        return [uv for uv, _ in out], [np.flatnonzero(seen) for _, seen in out]

    def image(self, t_s: float, dets: list[np.ndarray], labels: list[np.ndarray] | None = None) -> None:
        queue: deque = deque()
        for i, n in enumerate(self.nodes):
            ev = TargetDetections(t_s, t_s, WIDE, dets[i], None if labels is None else labels[i])
            queue += [(i, o) for o in n.handle(ev)]
        t = t_s
        while True:
            while queue:
                src, out = queue.popleft()
                assert isinstance(out, Broadcast)
                self.sent_bits += 8 * len(out.payload)
                t += 1e-4
                for j in LINE[src]:
                    if self.rng.random() < self.loss:
                        continue
                    queue += [(j, o) for o in self.nodes[j].handle(MessageReceived(t, src, out.payload))]
            if all(n.cycle is None for n in self.nodes):
                return
            t += 0.06  # past the round timeout: the nodes go on with what they heard
            for i, n in enumerate(self.nodes):
                queue += [(i, o) for o in n.handle(Tick(t))]


def _worst_matched_m(node: TrackerNode, truth: np.ndarray) -> float:
    """The largest distance between a target and its track, tracks matched to targets by least total distance."""
    ests = np.array([t.est.x[:2] for t in node.tracks.values()])
    d = np.linalg.norm(ests[:, None, :] - truth[None, :, :2], axis=2)
    r, c = linear_sum_assignment(d)
    return float(d[r, c].max())


def _central(cams, truth_seq, dets_seq, P0):
    """The centralised filter on the same detections (one target, every camera's detection of it)."""
    motion = ConstantVelocity(TrackerConfig().accel_psd_m2_s3)
    est, out = None, []
    for dets in dets_seq:
        if est is None:
            est = Gaussian(out_init := np.r_[truth_seq[0][:2] + 0.5, 0.0, 0.0], P0)
            del out_init
        info = InfoPair.zero()
        for cam, uv in zip(cams, dets, strict=True):
            for z in uv:
                info = info + pixel_information(cam, WIDE, z, est.x)
        est = information_update(est, info)
        out.append(est.x.copy())
        est = Gaussian(*motion.predict(est.x, est.P, 1.0))
    return np.array(out)


@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_three_cameras_track_one_walker_as_well_as_the_centralised_filter(loss):
    rng = np.random.default_rng(11)
    truth = waypoint_walk(rng, 80, 1.0)
    body = Body(TrackerConfig(), loss=loss, seed=3)
    dets_seq, errs = [], []
    for k, x in enumerate(truth):
        dets = body.detections(x[None])
        dets_seq.append(dets)
        body.image(float(k), dets)
        if k >= 10:
            for n in body.nodes:
                assert len(n.tracks) == 1, (k, n.node_id, n.tracks.keys())
                (t,) = n.tracks.values()
                errs.append(np.sum((t.est.x[:2] - x[:2]) ** 2))
    rmse = np.sqrt(np.mean(errs))
    c = _central(body.cams, truth, dets_seq, np.diag([1.0, 1.0, 2.25, 2.25]))
    rmse_c = np.sqrt(np.mean(np.sum((c[10:, :2] - truth[10:, :2]) ** 2, axis=1)))
    assert rmse < 0.3
    assert rmse <= 1.2 * rmse_c
    # every node holds the same track id: one birth, the others joined it (or merged into it)
    assert len({next(iter(n.tracks)) for n in body.nodes}) == 1


def test_two_walkers_keep_two_tracks_and_a_target_that_leaves_every_view_ends():
    """Two walkers who pass each other twice (images 18 and 38, 0.8 and 0.4 m apart, one of them seen by one
    camera only): two tracks throughout, both within 0.5 m of a target in at least 85 % of the images after the
    start (each pass may swap the tracks or put one off for up to three images), then nothing seen: the tracks
    end."""
    rng = np.random.default_rng(2)
    a, b = waypoint_walk(rng, 40, 1.0), waypoint_walk(rng, 40, 1.0)
    body = Body(TrackerConfig())
    good = []
    for k in range(40):
        truth = np.array([a[k], b[k]])
        body.image(float(k), body.detections(truth))
        if k >= 8:
            for n in body.nodes:
                assert len(n.tracks) == 2, (k, n.node_id)
                good.append(_worst_matched_m(n, truth) < 0.5)
    assert np.mean(good) >= 0.85
    for k in range(40, 80):  # nobody sees anything any more: the tracks' uncertainty grows until they end
        body.image(float(k), [np.zeros((0, 2))] * 3)
    assert all(not n.tracks for n in body.nodes)
    assert all(n.counters["tracks_ended"] >= 2 for n in body.nodes)


def test_a_walker_who_appears_beside_a_tracked_one_gets_a_track_and_a_duplicate_detection_does_not():
    """A walker tracked for 6 images; a second appears 2 m from it (well inside the first track's one-second
    prediction, σ ≈ 0.8 m): within two images every node holds two tracks, each within 0.5 m of a walker. The
    same walker detected twice, 1 px apart (a detector's double hit), stays one track."""
    a = np.array([[4.0 + 0.5 * k, 6.0, 0.5, 0.0] for k in range(12)])
    b = a + np.array([0.0, 2.0, 0.0, 0.0])
    body = Body(TrackerConfig(), seed=3)
    for k in range(12):
        truth = a[k:k + 1] if k < 6 else np.array([a[k], b[k]])
        body.image(float(k), body.detections(truth))
        if k >= 7:
            for n in body.nodes:
                assert len(n.tracks) == 2, (k, n.node_id)
                assert _worst_matched_m(n, truth) < 0.5, (k, n.node_id)
    twice = Body(TrackerConfig(), seed=3)
    for k in range(8):
        dets = [np.vstack([uv, uv + 1.0]) for uv in twice.detections(a[k:k + 1])]
        twice.image(float(k), dets)
    assert all(len(n.tracks) == 1 for n in twice.nodes)
    assert all(n.counters["detections_ambiguous"] >= 5 for n in twice.nodes)


def test_a_zoomed_camera_gives_its_one_detection_to_the_track_it_expects_in_its_frame():
    """One camera zoomed onto walker A (x = 6, y = 7.1) sees A only; walker B (x = 8.8) is outside its frame. A's
    track was predicted 1.1 m short of A (σ 0.9 m) and B's, more uncertain (σ 1.9 m), 1.2 m from A at the frame's
    edge, so the detection is nearer B's track in the gates; it goes to A's track, which the camera expects in its
    frame (0.8 against 0.46): A's track ends within 0.2 m of A (one linearisation at its prior), B's stays where it
    was predicted."""
    cam = ucr3_cameras(sigma_px=4.0)[0]
    zoomed = PtzSetting(0.0, np.radians(-35.0), 1500.0)
    a, b = np.array([6.0, 7.1, 0.0, 0.0]), np.array([8.8, 7.1, 0.0, 0.0])
    uv, seen = detect(cam, zoomed, np.array([a, b]), np.random.default_rng(0))
    assert seen.tolist() == [True, False]
    node = TrackerNode(0, cam, 1, TrackerConfig())
    x_a, x_b = np.array([6.0, 6.0, 0.0, 0.0]), np.array([7.2, 7.1, 0.0, 0.0])
    node.tracks = {1: Track(1, Gaussian(x_a, 0.05 * np.eye(4)), 0.0, 0),
                   2: Track(2, Gaussian(x_b, 1.5 * np.eye(4)), 0.0, 0)}
    node.last_cycle = 0
    # the set-up: at the image, the detection is nearer B's track, and A's track is likelier in the frame
    priors = [node._predicted(node.tracks[t], 1.0) for t in (1, 2)]
    proj = cam.project(zoomed, np.array([p.x for p in priors]))
    P = np.array([p.P for p in priors])
    S = np.einsum("nki,nij,nlj->nkl", proj.H, P, proj.H) + (cam.noise_px(proj) ** 2)[:, None, None] * np.eye(2)
    d = uv[0] - proj.uv_px
    m2 = np.einsum("ni,nij,nj->n", d, np.linalg.inv(S), d)
    assert m2[1] + 0.5 < m2[0] < TrackerConfig().gate_chi2
    p_view = in_view_probability(proj, P)
    assert p_view[0] > p_view[1] + 0.3
    node.handle(TargetDetections(1.0, 1.0, zoomed, uv))
    assert node.cycle is None and sorted(node.tracks) == [1, 2]
    assert np.linalg.norm(node.tracks[1].est.x[:2] - a[:2]) < 0.2
    assert np.linalg.norm(node.tracks[2].est.x[:2] - x_b[:2]) < 0.05


def test_targets_that_show_their_identity_keep_their_tracks_through_the_passes():
    """The same two walkers, each detection labelled with its walker (a marker colour): every node holds two
    tracks, each labelled, each within 0.5 m of the walker of its label in every image after the start, and the
    labels travel in the shares (a track a node joined has its label too)."""
    rng = np.random.default_rng(2)
    a, b = waypoint_walk(rng, 40, 1.0), waypoint_walk(rng, 40, 1.0)
    body = Body(TrackerConfig())
    for k in range(40):
        truth = np.array([a[k], b[k]])
        body.image(float(k), *body.labelled(truth))
        if k >= 8:
            for n in body.nodes:
                assert sorted(t.label for t in n.tracks.values()) == [0, 1], (k, n.node_id)
                for t in n.tracks.values():
                    assert np.linalg.norm(t.est.x[:2] - truth[t.label, :2]) < 0.5, (k, n.node_id, t.label)
    assert sum(n.counters.get("tracks_joined", 0) for n in body.nodes) >= 2


def test_a_restored_tracker_equals_the_original_and_bad_bytes_are_counted():
    rng = np.random.default_rng(4)
    truth = waypoint_walk(rng, 6, 1.0)
    body = Body(TrackerConfig())
    for k, x in enumerate(truth):
        body.image(float(k), body.detections(x[None]))
    n = body.nodes[0]
    r = TrackerNode.restore(n.snapshot(), n.camera)
    assert r.snapshot() == n.snapshot()
    assert r.tracks.keys() == n.tracks.keys()
    for tid, t in n.tracks.items():
        assert np.array_equal(r.tracks[tid].est.x, t.est.x) and np.array_equal(r.tracks[tid].est.P, t.est.P)
    assert n.handle(MessageReceived(10.0, 1, b"\x01\x40garbage")) == []
    assert n.counters["malformed"] == 1
    n.handle(EndOfData(11.0))
    assert n.status().tracks and n.status().cycle == 5


def test_bad_tracker_parameters_are_refused_with_the_key():
    with pytest.raises(ConfigError, match=r"tracker\.rounds"):
        TrackerConfig(rounds=0)
    with pytest.raises(ConfigError, match="birth_chi2"):
        TrackerConfig(gate_chi2=20.0, birth_chi2=10.0)
    with pytest.raises(ConfigError, match="network_size"):
        TrackerNode(0, ucr3_cameras()[0], 0)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_share_messages_round_trip_and_random_bodies_raise_only_wire_error(body):
    rng = np.random.default_rng(len(body))
    A = rng.normal(size=(4, 4))
    V = (A + A.T).astype(np.float32).astype(float)  # what float32 carries exactly
    msg = TrackShareMsg(3, 123456, 7, (ShareEntry(65536, rng.normal(size=4).astype(np.float32).astype(float), V),))
    back = wire.decode(wire.encode(msg))
    assert back.sender == 3 and back.cycle == 123456 and back.round == 7
    assert back.entries[0].track_id == 65536 and np.array_equal(back.entries[0].V, V)
    assert np.array_equal(back.entries[0].v, msg.entries[0].v)
    assert len(wire.encode(msg)) == 11 + 61  # docs/wire.md: 11 + 61 n bytes with the header
    assert back.entries[0].label == -1
    labelled = TrackShareMsg(3, 1, 0, (ShareEntry(7, msg.entries[0].v, V, 5),))
    assert wire.decode(wire.encode(labelled)).entries[0].label == 5
    with contextlib.suppress(WireError):
        wire.decode(bytes((wire.WIRE_VERSION, TrackShareMsg.TYPE_ID)) + body)


def test_a_share_message_of_many_tracks_decodes_every_track_exactly_and_names_a_non_finite_one():
    rng = np.random.default_rng(5)
    entries = []
    for j in range(20):
        A = rng.normal(size=(4, 4))
        V = (A + A.T).astype(np.float32).astype(float)
        entries.append(ShareEntry(65536 + 3 * j, rng.normal(size=4).astype(np.float32).astype(float), V, j % 4 - 1))
    back = wire.decode(wire.encode(TrackShareMsg(2, 9, 4, tuple(entries), 3)))
    assert back.degree == 3 and len(back.entries) == 20
    for got, sent in zip(back.entries, entries, strict=True):
        assert (got.track_id, got.label) == (sent.track_id, sent.label)
        assert np.array_equal(got.v, sent.v) and np.array_equal(got.V, sent.V)
    bad = list(entries)
    bad[7] = ShareEntry(bad[7].track_id, np.array([0.0, np.inf, 0.0, 0.0]), bad[7].V)
    with pytest.raises(WireError, match=f"track {bad[7].track_id}: non-finite"):
        wire.decode(wire.encode(TrackShareMsg(2, 9, 4, tuple(bad), 3)))
