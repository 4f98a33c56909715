"""Every input parser not fuzzed elsewhere (list in tests/fuzz/parsers.py) on structured-but-wrong input: mutated
valid files, wrong types, truncation, huge numbers, NaN/inf, unicode, missing keys, random bytes. The outcome is
the error the reader documents (with a message) or a valid result; never another exception or a hang; a brain
counts every payload it drops and still ticks, reports status and writes its state. Derandomized: the same inputs
every run. The long campaign over the same strategies: tests/bench/bench_fuzz.py."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

sys.path.insert(0, str(Path(__file__).parent))
from parsers import _calibration_seeds, outcome, targets

from camnet.errors import InputError

TARGETS = {t.name: t for t in targets()}
FUZZ = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("name", list(TARGETS))
def test_a_bad_input_is_the_documented_error_or_a_valid_result(name):
    target = TARGETS[name]

    @FUZZ
    @given(target.strategy)
    def check(x):
        outcome(target, x)

    target.warm()
    check()


# Inputs the fuzzers found at the edges of each parser (another exception type is easy to raise there, and NaN or
# inf periods would make a config the daemon or simulator cannot run): each is its documented error, naming the key.
HUGE = "1" + "0" * 400  # an integer beyond the float range (TOML and JSON allow any size)
LONG = "1" + "0" * 5000  # past Python's 4300-digit limit for str -> int
HEADER = "camera_id,timestamp,u1,v1,u2,v2\n"
NODE = '[node]\nid = 3\ncamera = "mock://wand?scenario=ring6&camera=3"\n'
RADIO = "[radio]\nrange_m = 10.0\n"
FOUND = [
    ("observations CSV", HEADER + "0,1.0\r2.0,3.0,4.0,5.0,6.0\n", "not a CSV row"),
    ("intrinsics JSON", '{"cameras": {"0": {"width": %s, "height": 480, "fov_deg": 70}}}'.replace("%s", HUGE),
     "'width'"),
    ("intrinsics JSON", '{"cameras": {"0": {"width": 640, "height": 480, "fx": 1, "fy": 1, "cx": %s, "cy": 1}}}'
     .replace("%s", HUGE), "'cx' must be a number"),
    ("calibration JSON", '{"format": "camnet.calibration/1", "cameras": {"0": {"R_world_camera": [[%s, 0, 0], '
     '[0, 1, 0], [0, 0, 1]], "t_world_camera": [0, 0, 0]}}}'.replace("%s", HUGE), "arrays of finite numbers"),
    ("calibration JSON", '{"format": "camnet.calibration/1", "cameras": {"0": {"R_world_camera": [[1e300, 0, 0], '
     '[0, 1, 0], [0, 0, 1]], "t_world_camera": [0, 0, 0]}}}', "not a rotation matrix"),
    ("calibration JSON", '{"format": "camnet.calibration/1", "wand_length_m": %s, "cameras": {}}'.replace("%s", LONG),
     "not readable JSON"),
    ("calibration JSON", '{"format": "camnet.calibration/1", "wand_length_m": %s, "cameras": {}}'.replace("%s", HUGE),
     "'wand_length_m'"),
    ("world frame JSON", '{"format": "camnet.calibration/1", "cameras": {}, "world_frame": {"T_world_calib": '
     '[[%s, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}}'.replace("%s", HUGE), "T_world_calib"),
    ("anipose TOML", '[cam_0]\nsize = [640, 480]\nmatrix = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n'
     'distortions = ["null", 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\n', "'distortions'"),
    ("anipose TOML", f"[cam_0]\nsize = [{LONG}, 480]\n", "not valid TOML"),
    ("anipose TOML", f"[cam_0]\nsize = [640, 480]\nmatrix = [[{HUGE}, 0, 320], [0, 500, 240], [0, 0, 1]]\n"
     'distortions = []\nrotation = [0, 0, 0]\ntranslation = [0, 0, 0]\n', "'matrix'"),
    ("OpenCV YAML", "%YAML:1.0\n---\n- 1\n- 2\n", "not an OpenCV calibration"),
    ("OpenCV YAML", ("   dt: d", '   dt: "3d"'), "dt must be one single-channel type"),
    ("OpenCV YAML", ("   rows: 3", "   rows: 300"), "data must hold rows x cols"),
    ("OpenCV YAML", "%YAML:1.0\n---\ncam:\n   K: [[500., 0., 320.], [0., 500., 240.], [0., 0., 1.]]\n"
     '   image_width: "wide"\n   image_height: 480\n   T: [0., 0., 0.]\n   R: [0., 0., 0.]\n', "must be numbers"),
    ("daemon TOML", b"[node]\nid = 3\n\xe3\x28\n", "not a UTF-8 text file"),
    ("daemon TOML", NODE + "[clock]\ntick_s = nan\n", "clock.tick_s must be a finite number"),
    ("daemon TOML", NODE + f"[clock]\ntick_s = {HUGE}\n", "clock.tick_s must be a finite float"),
    ("daemon TOML", NODE + "[budget]\nburst_s = {a = 1}\n", "burst_s must be a finite number"),
    ("daemon TOML", NODE + f"[budget]\nenergy_j_per_hour = {HUGE}\n", "energy_j_per_hour"),
    ("node config", None, "a node config is a table"),
    ("node config", {"approach": "p2p", "wand_length_m": int(HUGE)}, "'wand_length_m' must be a finite number"),
    ("scenario TOML", b"\x9c4", "not a UTF-8 text file"),
    ("scenario TOML", ("size_m = [8.0, 8.0, 8.0]", f"size_m = [{HUGE}, 8.0, 8.0]"), "'size_m'"),
    ("PTZ profile TOML", b"\xf6[visca]\n", "utf-8"),
    ("PTZ profile TOML", ("sign = 1 ", 'sign = "null" '), "sign"),
    ("PTZ profile TOML", ("speed_deg_s = [0.67,", "speed_deg_s = [[0.67],"), "speed_deg_s"),
    ("PTZ profile TOML", ("max_socket = 2", "max_socket = 2.5"), "max_socket"),
    ("radio TOML", b"\xda[radio]\n", "not a UTF-8 text file"),
    ("radio TOML", RADIO + f"latency_s = {HUGE}\n", "radio.latency_s must be a number within the float range"),
    ("radio TOML", RADIO + "jitter_s = nan\n", "jitter_s must be a finite number"),
    ("camera URL", "mock://[1, 2]/wand", "not a URL"),
]


CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EDITED = {"OpenCV YAML": None, "scenario TOML": CONFIGS / "scenarios" / "tiny8.toml",
          "PTZ profile TOML": CONFIGS / "ptz" / "evi-d70.toml"}  # OpenCV: camnet's export (the fuzzer's seed)


def _edited(prefix: str, old: str, new: str) -> bytes:
    """A valid file with one edit: `old` (which must be in it) replaced by `new`."""
    path = EDITED[prefix]
    text = _calibration_seeds()["cal.yaml"].decode() if path is None else path.read_text()
    assert old in text, (prefix, old)
    return text.replace(old, new, 1).encode()


@pytest.mark.parametrize(("prefix", "data", "match"), FOUND, ids=[f"{p}: {m}" for p, _, m in FOUND])
def test_an_edge_input_the_fuzzers_found_is_the_documented_error(prefix, data, match):
    (target,) = [t for name, t in TARGETS.items() if name.startswith(prefix)]
    if isinstance(data, tuple):
        data = _edited(prefix, *data)
    if isinstance(data, str) and target.run.__name__ == "run":  # a file's text
        data = data.encode()
    with pytest.raises(target.expected, match=match):
        target.run(data)


ROS = ("image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
       "  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n")


@pytest.mark.parametrize(("text", "match"), [
    (ROS + "distortion_coefficients:\n  rows: 1\n  cols: 5\n  dt: d\n", "not a matrix"),  # a map with no data
    (ROS + "distortion_coefficients: 0.1\n", "not a matrix"),
    (ROS.replace("[500, 0, 320", "[.nan, 0, 320"), "non-finite"),
    (ROS.replace("image_width: 640", "image_width: .inf"), "whole number of pixels"),
    (ROS.replace("data: [500, 0,", 'data: ["a", 0,'), "numbers only"),
])
def test_an_edge_input_of_the_intrinsics_import_is_an_input_error(text, match):
    target = TARGETS["intrinsics import (import_intrinsics: OpenCV, ROS)"]
    with pytest.raises(InputError, match=match):
        target.run(text.encode())
