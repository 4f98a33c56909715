"""The detector on mock://wand?render=physical (a colour sensor's view: clipped cores that lose their hue,
coloured halos, glints, a lit room), against the mock's truth.

Clips are 20 frames of room12 camera 0 (seed 2, t0 20 s, the wand at 3–7 m, four lamps); the first frame is
the detector's warm-up and is not counted. Tolerances: an LED counts as found when reported within 2 px of
its true centre; ≥ 17 of the 19 counted frames (one LED radius is ≈ 0.9 px at 640×480, where a 2 ms
exposure clips every channel of both cores); median error < 0.3 px at 640×480, < 0.2 px at 1280×720;
no report farther than 2 px from its LED or of a glint.
"""

from __future__ import annotations

import numpy as np
from camnet.drivers.camera import open_camera

from camnet.vision.detector import DetectorConfig, WandDetector

CLIP = "mock://wand?scenario=room12&camera=0&seed=2&t0=20&frames=20&render=physical&lights=4"


def _run(url: str):
    det = WandDetector(DetectorConfig())
    found, errors, wrong, near_glint, glint_frames, core_lost = [0, 0], [], 0, 0, 0, [0, 0]
    with open_camera(url) as cam:
        for k, f in enumerate(cam):
            d, t = det.detect(f.image), f.truth
            shown = t.glint_uv[~np.isnan(t.glint_uv[:, 0])]
            glint_frames += len(shown) > 0
            for i, uv in enumerate((d.uv1, d.uv2)):
                core_lost[i] += bool(t.core_lost[i])
                if uv is None:
                    continue
                near_glint += any(np.linalg.norm(uv - g) <= 2.0 for g in shown)
                e = float(np.linalg.norm(uv - t.uv[i])) if t.visible[i] else np.inf
                if e > 2.0:
                    wrong += 1
                elif k > 0:
                    found[i] += 1
                    errors.append(e)
    return found, np.array(errors), wrong, near_glint, glint_frames, core_lost


def test_the_green_led_whose_core_reads_white_is_found():
    found, errors, wrong, _, _, core_lost = _run(CLIP + "&width=640&height=480&exposure=2000")
    assert core_lost == [20, 20]  # both cores clip in every channel: white / yellow-white, the hue is in the halo
    assert found[1] >= 17 and found[0] >= 17
    assert np.median(errors) < 0.3
    assert wrong == 0


def test_same_colour_glints_are_refused():
    found, _, wrong, near_glint, glint_frames, _ = _run(CLIP + "&width=640&height=480&exposure=2000&glints=2")
    assert glint_frames >= 15  # reflections of both LEDs, of their colours, moving with them, in view
    assert near_glint == 0 and wrong == 0
    assert min(found) >= 17


def test_leds_are_found_in_a_normally_exposed_lit_room():
    # auto exposure ≈ 12 ms: LEDs small, white-cored and motion-blurred against a bright wall; ≥ 14 of 19 is the
    # floor this detector holds (the goal, 95 %, is not reached yet: see docs/detector.md)
    found, errors, wrong, _, _, _ = _run(CLIP + "&width=1280&height=720&lighting=lit")
    assert min(found) >= 14
    assert np.median(errors) < 0.2
    assert wrong == 0
