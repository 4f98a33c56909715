"""`mock://targets` and the marker detector against the room's ground truth: markers found where they are, in
their colours, and nothing else; the walkers walk at their speed on the floor."""

from __future__ import annotations

import numpy as np
import pytest
from camnet.drivers.camera import open_camera

from camnet.errors import InputError
from camnet.vision.colours import parse_colour
from camnet.vision.markers import MarkerConfig, MarkerDetector
from camnet.world.rooms import UCR3_FLOOR_M, Walkers


@pytest.mark.parametrize("camera", [0, 2])
def test_every_marker_is_found_where_it_is_in_its_colour(camera):
    """Eight people, 2 grey levels of noise, 20 frames: each marker whose disc is inside the image and apart from
    the others' is found within 0.25 px of its true centre in its own colour (six colours, the seventh and eighth
    repeat the first two), and every detection is near a visible marker of its colour (no false ones)."""
    cam = open_camera(f"mock://targets?camera={camera}&targets=8&seed=3&frames=20&fps=1")
    det = MarkerDetector()
    checked = 0
    for f in cam:
        d = det.detect(f.image)
        tr = f.truth
        assert d.status == "ok"
        margin = tr.radius_px + 3.0
        uv = np.nan_to_num(tr.uv, nan=-1e6)
        inside = tr.visible & np.all((uv > margin[:, None]) & (uv < np.array([f.width, f.height]) - margin[:, None]),
                                     axis=1)
        gap = np.linalg.norm(uv[:, None] - uv[None], axis=2) - 3.0 * (tr.radius_px[:, None] + tr.radius_px[None])
        np.fill_diagonal(gap, np.inf)
        alone = (gap > 0).all(axis=1)  # two markers' glows that touch are one blob, of mixed colour
        for i in np.flatnonzero(inside & alone):
            same = d.uv[d.colour == tr.colour[i]]
            assert len(same), (f.seq, i)
            assert np.linalg.norm(same - tr.uv[i], axis=1).min() < 0.25, (f.seq, i)
            checked += 1
        for uv, c in zip(d.uv, d.colour, strict=True):  # each detection is a visible marker of its colour
            mine = tr.visible & (tr.colour == c)
            assert mine.any() and np.linalg.norm(tr.uv[mine] - uv, axis=1).min() < 3.0 * tr.radius_px.max()
    assert checked >= 40


def test_walkers_walk_at_their_speed_on_the_floor():
    w = Walkers(6, 120.0, seed=2, walk="wandering", speed_m_s=1.3)
    assert w.states.shape[1] == 6
    assert np.allclose(np.linalg.norm(w.states[:, :, 2:], axis=2), 1.3)
    lo, hi = UCR3_FLOOR_M
    assert (w.states[:, :, :2] >= lo).all() and (w.states[:, :, :2] <= hi).all()
    a, b = w.at(10.0), w.at(10.1)
    assert np.allclose(b[:, :2] - a[:, :2], 0.1 * b[:, 2:], atol=1e-9)  # a sample's velocity took it there
    with pytest.raises(ValueError, match="walk must be"):
        Walkers(1, 10.0, walk="run")


def test_marker_colours_must_be_apart():
    with pytest.raises(InputError, match="closer than twice the hue tolerance"):
        MarkerDetector(MarkerConfig(colours=(parse_colour("red"), parse_colour("orange"))))
