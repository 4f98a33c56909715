"""mock:// renders deterministically with true projections; file:// reads back what OpenCV wrote."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest
from camnet.drivers.camera import open_camera

from camnet.vision.detector import DetectorConfig, WandDetector
from camnet.world.scenarios import build_scenario

URL = "mock://wand?scenario=room12&camera=0&seed=1&t0=20&frames=12"


@pytest.fixture(scope="module")
def mock_frames():
    with open_camera(URL) as cam:
        return [cam.read() for _ in range(12)], cam


def test_mock_is_deterministic_and_truth_is_the_scenario_projection(mock_frames):
    frames, cam = mock_frames
    assert [f.seq for f in frames] == list(range(12))
    assert all(f.clock == "scenario" for f in frames)
    assert frames[3].t_capture_ns == round((20 + 3 / 30) * 1e9)  # room12 runs at 30 Hz
    again, truth = cam.render(3)
    assert np.array_equal(again, frames[3].image)
    sc = build_scenario("room12", 1)
    P1, P2 = sc.wand_at(20 + 3 / 30)
    uv, vis = sc.project("0", np.stack([P1, P2]))
    assert np.allclose(truth.uv[vis], uv[vis], atol=1e-9)
    with open_camera(URL.replace("seed=1", "seed=2")) as other:
        assert not np.array_equal(other.read().image, frames[0].image)
    assert cam.read() is None  # frames=12 ends the stream


def test_a_mock_stream_ends_at_end_s_whenever_it_started():
    """end_s is scenario time: a camera opened later (a restarted daemon) ends with the others; one opened after it
    is an empty stream, not an error."""
    base = "mock://wand?scenario=room12&camera=0&seed=1&width=64&height=36&noise=0&clutter=0&lights=0&end_s=20.2"
    for t0, n in ((20.0, 6), (20.1, 3), (21.0, 0)):  # room12 runs at 30 Hz
        with open_camera(f"{base}&t0={t0}") as cam:
            frames = list(iter(cam.read, None))
        assert len(frames) == n, (t0, len(frames))
        assert all(f.t_capture_ns < 20.2e9 for f in frames)


def test_mock_motion_blur_integrates_the_exposure():
    url = "mock://wand?scenario=room12&camera=0&seed=1&t0=20&frames=1&noise=0&clutter=0&lights=0"
    with open_camera(url + "&exposure=100") as a, open_camera(url + "&exposure=30000") as b:
        fa, fb = a.read(), b.read()
    assert fb.truth.blur_px[0] > 10 * fa.truth.blur_px[0] > 0
    det = WandDetector(DetectorConfig(roi=False, max_elongation=50, warmup=False, confirm_frames=1))
    da, db = det.detect(fa.image), det.detect(fb.image)
    assert db.blob1.elongation > 1.3 * da.blob1.elongation  # a 2.5 px streak on a ~4 px disc
    assert db.blob1.area_px > da.blob1.area_px


def test_a_bumped_mock_sees_the_world_from_its_moved_pose_from_the_bump_on():
    """bump_at_s: frames before it are the scenario's view, frames from it on the moved pose's (camnet/world/bump.py),
    and pose_at gives that ground truth; a bump without its time is refused."""
    from camnet.errors import InputError
    from camnet.world.bump import Bump

    url = ("mock://wand?scenario=room12&camera=2&seed=1&t0=20&frames=6&noise=0&clutter=0&lights=0"
           "&bump_at_s=20.1&bump_deg=2&bump_axis=x&bump_dz_m=0.05")
    sc = build_scenario("room12", 1)
    moved = Bump("2", 20.1, 2.0, "x", (0.0, 0.0, 0.05)).moved(sc.T_world_cam["2"])
    with open_camera(url) as cam:
        frames = list(iter(cam.read, None))
        assert np.allclose(cam.pose_at(20.0), sc.T_world_cam["2"]) and np.allclose(cam.pose_at(20.1), moved)
    moved_sc = dataclasses.replace(sc, T_world_cam={**sc.T_world_cam, "2": moved})
    for f in frames:
        t = f.t_capture_ns / 1e9
        world = moved_sc if t >= 20.1 else sc
        uv, vis = world.project("2", np.stack(sc.wand_at(t)))
        assert vis.any() and np.allclose(f.truth.uv[vis], uv[vis], atol=1e-9), t
    assert any(f.t_capture_ns < 20.1e9 for f in frames) and any(f.t_capture_ns >= 20.1e9 for f in frames)
    with pytest.raises(InputError, match="bump_at_s"):
        open_camera("mock://wand?scenario=room12&camera=2&bump_deg=2")


def test_mock_rescaled_camera_and_bad_camera_id():
    with open_camera("mock://wand?scenario=room12&camera=0&seed=1&width=640&height=360&frames=1") as cam:
        f = cam.read()
    assert f.image.shape == (360, 640, 3)
    from camnet.errors import InputError

    with pytest.raises(InputError, match="camera '99' is not in scenario 'room12'"):
        open_camera("mock://wand?scenario=room12&camera=99")


@pytest.mark.parametrize(("fourcc", "suffix", "tol_px"), [("FFV1", ".mkv", 1e-9), ("MJPG", ".avi", 0.3)])
def test_video_round_trip_gives_the_same_detections(tmp_path: Path, mock_frames, fourcc, suffix, tol_px):
    frames, _ = mock_frames
    path = tmp_path / f"clip{suffix}"
    h, w = frames[0].image.shape[:2]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30.0, (w, h))
    assert wr.isOpened()
    for f in frames:
        wr.write(f.image)
    wr.release()
    d_src = WandDetector(DetectorConfig(roi=False, warmup=False))
    d_file = WandDetector(DetectorConfig(roi=False, warmup=False))
    with open_camera(f"file://{path}") as cam:
        back = list(cam)
        assert cam.dropped == 0
    assert len(back) == len(frames)
    assert all(b.clock == "media" for b in back)
    assert np.all(np.diff([b.t_capture_ns for b in back]) > 0)
    n_both = 0
    for f, b in zip(frames, back, strict=True):
        a, c = d_src.detect(f.image), d_file.detect(b.image)
        assert a.status == c.status
        if a.status == "both":
            n_both += 1
            assert np.linalg.norm(a.uv1 - c.uv1) <= tol_px
            assert np.linalg.norm(a.uv2 - c.uv2) <= tol_px
    assert n_both >= 10


def test_file_loop_restarts_with_rising_timestamps(tmp_path: Path):
    path = tmp_path / "short.avi"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for i in range(3):
        wr.write(np.full((48, 64, 3), 40 * i, np.uint8))
    wr.release()
    with open_camera(f"file://{path}?loop=1") as cam:
        got = [cam.read() for _ in range(7)]
    assert [g.seq for g in got] == list(range(7))
    assert np.all(np.diff([g.t_capture_ns for g in got]) > 0)
    assert abs(int(got[3].image.mean()) - int(got[0].image.mean())) <= 2  # frame 0 again


def test_mock_frame_depends_on_time_not_on_frame_rate():
    with open_camera("mock://wand?scenario=room12&camera=0&seed=1&t0=20&fps=30") as a, \
            open_camera("mock://wand?scenario=room12&camera=0&seed=1&t0=20&fps=15") as b:
        fa = [a.read() for _ in range(3)][2]  # t = 20 + 2/30
        fb = [b.read() for _ in range(2)][1]  # t = 20 + 1/15
    assert fa.t_capture_ns == fb.t_capture_ns
    assert np.array_equal(fa.image, fb.image)


def test_realtime_mock_that_cannot_keep_up_counts_dropped_frames():
    # 1000 fps on the wall clock is faster than rendering: frames are skipped and counted, as on a real camera
    with open_camera("mock://wand?scenario=room12&camera=0&seed=1&fps=1000&realtime=1&frames=5000"
                     "&width=320&height=180") as cam:
        got = [cam.read() for _ in range(15)]
        seqs = [f.seq for f in got]
        assert cam.dropped > 0
        assert cam.dropped == sum(b - a - 1 for a, b in itertools.pairwise(seqs))


def test_file_image_sequence_and_realtime_pacing(tmp_path: Path):
    import time

    for i in range(6):
        cv2.imwrite(str(tmp_path / f"frame_{i:04d}.png"), np.full((24, 32, 3), 30 * i, np.uint8))
    with open_camera(f"file://{tmp_path}/frame_%04d.png?fps=50&realtime=1") as cam:
        t0 = time.monotonic()
        got = list(cam)
        elapsed = time.monotonic() - t0
    assert [int(g.image.mean()) for g in got] == [30 * i for i in range(6)]
    assert [g.t_capture_ns for g in got] == [i * 20_000_000 for i in range(6)]
    assert elapsed >= 0.09  # 5 frame periods of 20 ms, paced like a live camera
