"""The loop head → camera without hardware: `mock://targets` rendered through a VISCA head emulated on a pty and
driven by the real driver. Pointing the head at a person puts the person's marker at the image centre, to the
head's angular resolution; zooming in grows it by the profile's magnification."""

from __future__ import annotations

import math

import numpy as np
import pytest
from camnet.drivers.camera import open_camera
from camnet.drivers.camera.mock_targets import driver_head, emulator_head

from camnet.vision.markers import MarkerDetector


def test_the_mock_camera_sees_through_the_head_it_follows(make_head):
    emu, drv = make_head("evi-d70")
    cam = open_camera("mock://targets?camera=1&targets=3&seed=4&frames=10&profile=evi-d70")
    cam.follow(driver_head(drv))
    det = MarkerDetector()
    t_s = cam.time_of(0)
    who = 1
    pan, tilt = cam.model.look_at(cam.markers_at(t_s)[who])
    drv.goto(math.degrees(pan), math.degrees(tilt))
    head = cam.head()
    assert emulator_head(emu)() == head  # the driver's inquiries read what the emulated head reached
    image, truth = cam.render_at(t_s, head)
    found = det.detect(image)
    mine = found.uv[found.colour == truth.colour[who]]
    assert len(mine) == 1
    c = cam.camera(head)
    # the head reaches whole units: 1 unit of pan and tilt off the aim at most, in pixels at this focal length
    unit_px = c.fx * math.radians(max(cam.profile.pan.deg_per_unit, cam.profile.tilt.deg_per_unit))
    assert np.linalg.norm(mine[0] - [c.cx, c.cy]) < 1.5 * unit_px + 0.3

    zoom = cam.profile.zoom
    drv.zoom_to(units=zoom.units_for_magnification(3.0))
    head_tele = cam.head()
    magnification = zoom.magnification(head_tele.zoom_units) / zoom.magnification(head.zoom_units)
    assert 2.8 < magnification < 3.2 and head_tele.pan_deg == head.pan_deg
    image, truth = cam.render_at(t_s, head_tele)
    found = det.detect(image)
    mine = found.uv[found.colour == truth.colour[who]]
    assert len(mine) == 1 and np.linalg.norm(mine[0] - [c.cx, c.cy]) < 1.5 * magnification * unit_px + 0.3
    # at the tele end the marker's area above half-maximum is its disc's (the PSF and bloom matter less)
    area = max(b.area_px for b in found.blobs if b.led == truth.colour[who] + 1)
    assert math.sqrt(area / math.pi) == pytest.approx(truth.radius_px[who], rel=0.1)
    frame = cam.read()  # a frame read from the stream is rendered where the head is at its capture
    assert frame.meta["head"] == head_tele and frame.truth.head == head_tele
