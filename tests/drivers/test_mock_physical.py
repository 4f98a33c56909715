"""mock://wand?render=physical: what the sensor model must show, against its own truth.

Tolerances: the core/halo colour tests read single pixels of a 640×480 noiseless frame (the PSF's σ is 0.8 px,
the LED's radius ≈ 1–2 px there), so "ring" is radius + 1.5 px from the true centre, where the light is
already below the clip in the modelled sensor.
"""

from __future__ import annotations

import colorsys

import numpy as np
import pytest
from camnet.drivers.camera import open_camera
from camnet.drivers.camera.mock_physical import led_raw_bgr

from camnet.errors import InputError

BASE = "mock://wand?scenario=room12&camera=0&seed=1&t0=5&frames=3&width=640&height=480&render=physical"


def _hue_sat(bgr) -> tuple[float, float]:
    b, g, r = (float(c) / 255.0 for c in bgr)
    h, s, _ = colorsys.rgb_to_hsv(r, g, b)
    return 360.0 * h, s


def test_deterministic_and_different_from_the_basic_rendering():
    with open_camera(BASE + "&glints=2&indicators=4&jpeg=80") as a, open_camera(BASE + "&glints=2&indicators=4"
                                                                                "&jpeg=80") as b:
        fa, fb = a.read(), b.read()
    assert np.array_equal(fa.image, fb.image) and np.array_equal(fa.truth.uv, fb.truth.uv)
    with open_camera(BASE.replace("&render=physical", "")) as c:
        fc = c.read()
    assert np.allclose(fc.truth.uv, fa.truth.uv)  # same world, same truth
    assert not np.array_equal(fc.image, fa.image)


def test_green_leds_clipped_core_loses_its_colour_which_lives_in_the_halo():
    with open_camera(BASE.replace("width=640&height=480", "width=1920&height=1080") + "&noise=0&clutter=0"
                     "&lights=0&exposure=2000") as cam:
        f = cam.read()
    t = f.truth
    assert t.core_lost[1]  # green at 2 ms: every channel clipped in the core
    u, v = t.uv[1]
    core = f.image[int(round(v)), int(round(u))]
    assert core.min() > 230  # white (or cyan-white): no green hue left
    ys, xs = np.mgrid[0:f.image.shape[0], 0:f.image.shape[1]]
    d = np.hypot(xs - u, ys - v)
    r = t.radius_px[1]
    ring = f.image[(d > r + 0.5) & (d < r + 2.5)].astype(float).mean(axis=0)
    around = f.image[(d > r + 8) & (d < r + 12)].astype(float).mean(axis=0)
    h, s = _hue_sat(np.maximum(ring - around, 0))  # the light the halo adds is green
    assert abs(h - 120.0) < 30.0 and s > 0.5, (h, s)


def test_sensor_crosstalk_of_the_led_colours():
    g = led_raw_bgr(120.0)  # B, G, R
    assert g[1] == 1.0 and 0.2 < g[0] < 0.4 and 0.05 < g[2] < 0.2
    assert np.allclose(led_raw_bgr(120.0, crosstalk=0.0), [0, 1, 0])


def test_lit_room_is_normally_exposed_and_glints_are_drawn_where_the_truth_says():
    with open_camera(BASE + "&lighting=lit&glints=2&noise=0") as cam:
        f = cam.read()
        assert cam._physical.exposure_ms > 5.0  # auto exposure of a room: milliseconds, not microseconds
    assert 90 < float(np.median(f.image)) < 190
    shown = ~np.isnan(f.truth.glint_uv[:, 0])
    assert shown.any()
    for uv in f.truth.glint_uv[shown]:
        u, v = (int(round(c)) for c in uv)
        assert f.image[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2].max() > 200


def test_rolling_shutter_moves_the_truth_with_the_row_time():
    with open_camera(BASE + "&rolling_shutter_us=30000") as rs, open_camera(BASE) as gs:
        a, b = rs.read(), gs.read()
    d = np.linalg.norm(a.truth.uv - b.truth.uv, axis=1)
    assert (d > 0.01).any() and (d < 20).all()  # rows away from the middle are exposed earlier or later


@pytest.mark.parametrize(("opt", "msg"), [("render=fancy", "render must be basic or physical"),
                                          ("lighting=dim", "lighting must be dark or lit"),
                                          ("jpeg=101", "jpeg must be a quality"), ("blink=2", "blink must be")])
def test_bad_options(opt, msg):
    with pytest.raises(InputError, match=msg):
        open_camera(f"mock://wand?{opt}")
