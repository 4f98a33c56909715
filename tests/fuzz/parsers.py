"""Every input parser of camnet with a hypothesis strategy of structured-but-wrong inputs for it, shared by the suite
(tests/fuzz/test_parsers_fuzz.py, few examples) and the campaign (tests/bench/bench_fuzz.py, many).

An input is a valid file, URL or payload mutated: truncated, bytes flipped or deleted, a number replaced by NaN,
inf, 1e999, a 5000-digit integer or a string, a JSON/TOML value swapped for one of another type, a key removed,
invalid UTF-8, or plain random bytes. `outcome` runs a parser on one input and says "ok" (a valid result) or
"error" (the project's error the reader documents); anything else, a parser that runs longer than `HANG_S`, or a
brain that does not count a message it drops raises `CrashError`.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import signal
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from hypothesis import strategies as st

from camnet.errors import ConfigError, InputError

HANG_S = 10.0  # one parse longer than this is a hang (the slowest valid parse here takes milliseconds)
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


class CrashError(AssertionError):
    """A parser raised something other than its documented error, hung, or left a brain's counts wrong."""


class HangError(Exception):
    pass


@dataclass(frozen=True)
class Target:
    name: str  # the parser, as the table names it
    inputs: str  # what is fed to it
    strategy: st.SearchStrategy
    run: Callable[[Any], Any]  # parses one input: returns on a valid result (a brain: its counts), raises `expected`
    expected: tuple[type[BaseException], ...]
    warm: Callable[[], None] = lambda: None  # compiles what the parser's first use compiles (numba), untimed


@contextlib.contextmanager
def _deadline(seconds: float):
    def fire(signum, frame):
        raise HangError(f"no result after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome(target: Target, x: Any) -> str:
    """ "ok" or "error" for one input; raises CrashError for anything else."""
    return outcome_counts(target, x)[0]


def outcome_counts(target: Target, x: Any) -> tuple[str, dict[str, int]]:
    """The outcome and what the parser counted (a brain: messages fed, dropped; a file parser: nothing)."""
    try:
        with _deadline(HANG_S):
            result = target.run(x)
        counts = result if isinstance(result, dict) else {}  # a brain's counts; a file parser's result is not a count
    except target.expected as e:
        if not str(e):
            raise CrashError(f"{target.name}: {type(e).__name__} without a message on {x!r:.300}") from e
        return "error", {}
    except CrashError:
        raise
    except BaseException as e:
        if isinstance(e, KeyboardInterrupt):
            raise
        raise CrashError(f"{target.name}: {type(e).__name__}: {e} on {x!r:.300}") from e
    return "ok", counts


# --------------------------------------------------------------------------------------------------------------------
# Mutations
# --------------------------------------------------------------------------------------------------------------------
WEIRD_TOKENS = ("nan", "NaN", "inf", "-inf", "Infinity", "-Infinity", "1e999", "-1e999", "1" + "0" * 400,
                "1" + "0" * 5000, "-0", "0", "-1", "0.5", "1e-320", "18446744073709551616", "true", "null", '""',
                '"1"', "[]", "{}", "[1, 2]", "'", '"', ",", "=", "\x00", "\ufeff", "é\u202e", "💥", "\n")
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")

weird_value = st.one_of(
    st.none(), st.booleans(), st.integers(), st.sampled_from([10**400, -(10**30), 2**64, 2**31, -1, 0]),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=2)), max_size=5),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@st.composite
def mutated_bytes(draw, seeds: list[bytes]) -> bytes:
    """A seed with one to four edits: cut, delete, insert a token, replace a number, duplicate or flip bytes."""
    data = bytearray(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 4))):
        n = len(data)
        op = draw(st.sampled_from(("cut", "delete", "insert", "number", "number", "dup", "flip")))
        i = draw(st.integers(0, n))
        if op == "cut":
            del data[i:]
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 16))]
        elif op == "insert":
            tok = draw(st.one_of(st.sampled_from(WEIRD_TOKENS).map(str.encode), st.binary(min_size=1, max_size=6)))
            data[i:i] = tok
        elif op == "number":
            spans = [m.span() for m in _NUMBER.finditer(data)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                tok = draw(st.one_of(st.sampled_from(WEIRD_TOKENS), st.floats().map(repr), st.integers().map(str)))
                data[a:b] = tok.encode("utf-8", "surrogatepass")
        elif op == "dup" and n:
            j = draw(st.integers(i, min(n, i + 64)))
            data[j:j] = data[i:j]
        elif op == "flip" and n:
            k = min(i, n - 1)
            data[k] ^= draw(st.integers(1, 255))
    return bytes(data)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for k, v in enumerate(obj):
            yield from _paths(v, (*prefix, k))


@st.composite
def mutated_tree(draw, seeds: list[Any], value=weird_value):
    """A seed's parsed tree with one to three values swapped for another type or removed (dict keys)."""
    tree = json.loads(json.dumps(draw(st.sampled_from(seeds))))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(tree) if p]
        if not paths:
            return draw(value)
        path = draw(st.sampled_from(paths))
        parent = tree
        for k in path[:-1]:
            parent = parent[k]
        if isinstance(parent, dict) and draw(st.booleans()):
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(value)
    return tree


def _toml_safe(v):
    """tomli_w has no null and wants string keys: nulls become a string, the rest as is."""
    if v is None:
        return "null"
    if isinstance(v, dict):
        return {str(k): _toml_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_toml_safe(x) for x in v]
    return v


def _dump_toml(tree) -> bytes:
    tree = _toml_safe(tree)
    if not isinstance(tree, dict):
        tree = {"value": tree}
    try:
        return tomli_w.dumps(tree).encode()
    except (TypeError, ValueError):  # a top-level value tomli_w cannot write as a table
        return json.dumps(tree, default=str).encode()


def file_inputs(seeds: list[bytes], load: Callable[[bytes], Any] | None, dump: Callable[[Any], bytes] | None
                ) -> st.SearchStrategy[bytes]:
    """Byte mutations of the seeds, value mutations of their parsed trees (when `load` and `dump` are given), and
    plain random bytes."""
    parts = [mutated_bytes(seeds), st.binary(max_size=64)]
    if load is not None and dump is not None:
        parts.append(mutated_tree([load(s) for s in seeds]).map(dump))
    return st.one_of(*parts)


def _json_dump(tree) -> bytes:
    return json.dumps(tree, allow_nan=True, default=str).encode()


def _in_file(parse: Callable[[Path], Any], suffix: str) -> Callable[[bytes], None]:
    def run(data: bytes) -> None:
        with tempfile.TemporaryDirectory(prefix="camnet-fuzz-") as d:
            p = Path(d) / f"input{suffix}"
            p.write_bytes(data)
            parse(p)

    return run


# --------------------------------------------------------------------------------------------------------------------
# Seeds: valid inputs, written by camnet's own writers or shipped in configs/
# --------------------------------------------------------------------------------------------------------------------
def _calibration_seeds() -> dict[str, bytes]:
    import cv2

    from camnet.calib.formats import (
        Calibration,
        CameraPose,
        Observations,
        write_calibration,
        write_intrinsics,
        write_observations,
    )
    from camnet.calib.interop import write_anipose_toml, write_opencv_yaml
    from camnet.geometry import so3
    from camnet.geometry.camera import PinholeCamera

    rng = np.random.default_rng(7)
    cams = {}
    for k, cid in enumerate(("0", "1", "cam_2")):
        R = np.eye(3) if k == 0 else so3.exp(rng.normal(0, 0.4, 3))
        t = np.zeros(3) if k == 0 else rng.normal(0, 1.5, 3)
        cov = None if k == 0 else np.diag(rng.uniform(1e-6, 1e-3, 6))
        cams[cid] = CameraPose(R, t, cov, None)
    frame = {"T_world_calib": np.eye(4).tolist(), "method": "marked_points", "calib_frame": "camera 0",
             "description": "origin at the mark", "figures": {"rms_m": 0.01}, "notes": []}
    cal = Calibration("0", 1.0, cams, None, {"rms_px": 0.4}, None)
    cal_wf = Calibration("0", 1.0, cams, {"7": "not linked"}, None, frame)
    intr = {cid: PinholeCamera(640, 480, 500.0 + 10 * k, 501.0, 319.5, 239.5, (0.01 * k, -0.02, 0.0, 0.0, 0.001))
            for k, cid in enumerate(cams)}
    obs = Observations(np.array(["0", "1", "0", "1"], dtype=object), np.array([0.0, 0.0, 0.04, 0.04]),
                       np.array([[10.5, 20.25], [30.0, 40.0], [np.nan, np.nan], [11.0, 21.0]]),
                       np.array([[50.0, 60.0], [70.0, 80.0], [52.0, 61.0], [np.nan, np.nan]]), np.arange(4))
    out = {}
    with tempfile.TemporaryDirectory(prefix="camnet-fuzz-seed-") as d:
        d = Path(d)
        write_calibration(d / "cal.json", cal)
        write_calibration(d / "cal_wf.json", cal_wf)
        write_intrinsics(d / "intr.json", intr, {"1": ("focal",)})
        write_observations(d / "obs.csv", obs)
        write_anipose_toml(cal, intr, d / "cal.toml")
        write_opencv_yaml(cal, intr, d / "cal.yaml")
        fs = cv2.FileStorage(str(d / "opencv_intr.yaml"), cv2.FILE_STORAGE_WRITE)  # as cv2.calibrateCamera users
        fs.write("image_width", 1280)
        fs.write("image_height", 720)
        fs.write("camera_matrix", np.array([[901.5, 0, 640.25], [0, 902.5, 360.75], [0, 0, 1]]))
        fs.write("distortion_coefficients", np.array([[-0.21, 0.07, 0.001, -0.002, 0.01]]))
        fs.release()
        for p in d.iterdir():
            out[p.name] = p.read_bytes()
    out["ros_camera_info.yaml"] = (
        b"image_width: 640\nimage_height: 480\ncamera_name: left\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        b"  data: [500.5, 0.0, 319.5, 0.0, 501.0, 239.25, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\n"
        b"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0.0, 0.001, 0.0]\n")
    out["intr_fov.json"] = _json_dump({"cameras": {"0": {"width": 640, "height": 480, "fov_deg": 70.0,
                                                         "estimate": ["k1"]}}})
    return out


def _cfg(*names: str) -> list[bytes]:
    return [(CONFIGS / n).read_bytes() for n in names]


CAMERA_URLS = [
    "mock://wand?scenario=room12&camera=0&seed=1", "mock://board?camera=1&seed=3", "mock://targets?scenario=tiny8",
    "v4l2:///dev/video0?width=640&height=480&fps=30", "v4l2://0", "depthai://?fps=30", "depthai://14442C10D13EABCE00",
    "file:///tmp/recording.mp4?loop=1", "file://rec%20one.mkv",
]


@st.composite
def mutated_url(draw) -> str:
    url = draw(st.sampled_from(CAMERA_URLS))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(("insert", "cut", "value", "key", "scheme")))
        i = draw(st.integers(0, len(url)))
        if op == "insert":
            tok = draw(st.one_of(st.sampled_from(("&", "=", "?", "%", "%zz", "%00", "://", "#", "..", "/", "&&=",
                                                  *WEIRD_TOKENS)), st.text(max_size=4)))
            url = url[:i] + tok + url[i:]
        elif op == "cut":
            url = url[:i]
        elif op == "value":
            val = draw(st.one_of(st.sampled_from(WEIRD_TOKENS), st.integers().map(str), st.floats().map(repr)))
            url = re.sub(r"=[^&]*", "=" + val.replace("\\", "/"), url, count=1)
        elif op == "key":
            url += draw(st.sampled_from(("?", "&"))) + draw(st.text(max_size=6)) + "=" + draw(st.text(max_size=6))
        else:
            url = draw(st.sampled_from(("MOCK", "mock", "v4l2", "file", "depthai", "http", "", "mock:"))) + \
                url[url.find("://"):] if "://" in url else url
    return url


# --------------------------------------------------------------------------------------------------------------------
# Brains: the payloads of every key a daemon subscribes to (a neighbour's m/e/c broadcasts, the graph channel)
# --------------------------------------------------------------------------------------------------------------------
def _payload_seeds() -> list[bytes]:
    from camnet import wire
    from camnet.geometry import se3
    from camnet.geometry.camera import PinholeCamera
    from camnet.node import cluster  # noqa: F401 - registers the clustering messages with the wire codec
    from camnet.node.cluster_messages import HeadAnnounce, Heartbeat, Join, JoinAck

    T = se3.exp(np.array([0.1, -0.2, 0.3, 0.5, 1.0, -0.4]))
    S = np.diag([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3])
    cam = PinholeCamera(640, 480, 500.0, 501.0, 319.5, 239.5, (0.01, -0.02, 0.0, 0.0, 0.001))
    msgs = [
        wire.Measurement(1, 1_000, (10.3, 47.9, 639.5, -0.5)),
        wire.Measurement(1, 1_040, (math.nan, math.nan, 100.0, 200.0), target=2),
        wire.PairEstimateMsg(1, 3, 7, 25, T, S),
        wire.GlobalPoseMsg(1, 0, 9, 4, 1, T, S),
        wire.RouteBeacon(1, 0, 3),
        wire.RoutedMeasurement(1, 12, 99, (1.0, 2.0, 3.0, 4.0)),
        wire.FaithfulState(1, 0, True, (0.0, 0.0, 0.1, 5.0, 6.0, 7.0), S,
                           (wire.FaithfulPair(3, (0.1, 0.2, 0.3, 1.0, 2.0, 3.0), S),)),
        wire.IntrinsicsMsg.from_camera(1, cam),
        wire.SolveStepMsg(1, 3, 4, 0, np.array([1e-3, -2.0, 0.5, 0.0, 1e-7, 3.0])),
        wire.FactorMsg(1, 0, (wire.FactorEntry(3, 5, S, np.array([2.0, -3.0, 1.0, 5e-2, 0.0, -7e-3])),)),
        wire.GaugeMsg(1, 0, 5, np.array([-1e-4, 2e-3, 0.0, 5e-6, -7e-5, 1e-3])),
        wire.MovedMsg(1, 2),
        HeadAnnounce(1, 0, epoch=0, criterion=0.9, n_members=2),
        Join(1, 0, dst_id=3, criterion=0.8),
        JoinAck(1, 0, dst_id=3, epoch=0),
        Heartbeat(1, 0, epoch=0, criterion=0.9, members=(3,)),
    ]
    return [wire.encode(m) for m in msgs]


SENDER = 1  # the neighbour every payload comes from; the node under test is 3


def _brain_inputs() -> st.SearchStrategy:
    seeds = _payload_seeds()
    payload = st.one_of(mutated_bytes(seeds), st.binary(max_size=96), st.sampled_from(seeds))
    src = st.sampled_from((SENDER, SENDER, 2, 65534))
    return st.lists(st.tuples(src, payload), min_size=1, max_size=8)


def _calibration_node(approach: str):
    from camnet.geometry.camera import PinholeCamera
    from camnet.node import make_node
    from camnet.node.config import NodeConfig

    cam = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
    return make_node(3, cam, NodeConfig.build(approach, wand_length_m=1.0), np.random.default_rng(3))


def _graph_node():
    from camnet.calib.features import CameraPrior
    from camnet.vision.graph_brain import GraphBrain

    return GraphBrain(3, CameraPrior(640, 480))


def _feed(make, accounted: Callable[[Any], int], dropped: Callable[[Any], int], taken: Callable[[bytes], bool]
          ) -> Callable[[list], dict]:
    """Feed the messages to a fresh brain (its neighbour up): every message the brain does not take uncounted
    (`taken`) is in its counts (`accounted`), and the brain still ticks, reports status and writes its state.
    Returns the messages fed and those counted as dropped."""
    from camnet.brain import MessageReceived, NeighbourUp, Tick

    def run(msgs: list) -> dict[str, int]:
        brain = make()
        brain.handle(NeighbourUp(0.0, SENDER))
        before, before_dropped = accounted(brain), dropped(brain)
        t = 0.0
        for src, payload in msgs:
            t += 0.05
            brain.handle(MessageReceived(t, src, payload))
            brain.handle(Tick(t + 0.01))
        n_counted = accounted(brain) - before
        must = sum(not taken(p) for _, p in msgs)
        if n_counted < must:
            raise CrashError(f"{must} of {len(msgs)} messages to be counted, {n_counted} counted: "
                             f"{brain.status().to_json()}")
        brain.status().to_json()
        json.dumps(brain.snapshot(), default=float)
        return {"messages": len(msgs), "dropped": dropped(brain) - before_dropped}

    return run


def _warm_brains() -> None:
    """The numba kernels the brains call (compiled on first use, ~30 s under load: not a hang)."""
    from camnet.node.fusion import fuse_se3, gate_candidates

    eye = np.eye(4)
    fuse_se3([eye, eye], [np.eye(6), np.eye(6)])
    gate_candidates([eye, eye, eye], [np.eye(6)] * 3)


def _node_config(d: Any) -> None:
    from camnet.node.config import NodeConfig

    NodeConfig.from_dict(d)


def _calib_dropped(brain) -> int:
    c = brain.counters
    return c.get("malformed", 0) + c.get("inconsistent_sender", 0)


def _calib_accounted(brain) -> int:
    return brain.counters.get("received", 0) + _calib_dropped(brain)


def _calib_taken(payload: bytes) -> bool:
    """A calibration brain counts every message: `received` when it decodes with its sender's id, else dropped."""
    return False


def _graph_dropped(brain) -> int:
    c = brain.counters
    return c.get("bad_messages", 0) + c.get("other_messages", 0) + c.get("bp_early", 0)


def _graph_taken(payload: bytes) -> bool:
    """The graph brain keeps a digest, a matches report or a cluster estimate without a count (a belief message
    too, once it runs belief propagation; before that it is counted `bp_early`)."""
    from camnet import wire
    from camnet.errors import CamnetError
    from camnet.vision.digest import FeatureDigestMsg
    from camnet.vision.graph_messages import ClusterEstimateMsg, FeatureMatchesMsg

    try:
        msg = wire.decode(payload)
    except CamnetError:
        return False
    return isinstance(msg, (FeatureDigestMsg, FeatureMatchesMsg, ClusterEstimateMsg))


# --------------------------------------------------------------------------------------------------------------------
# The targets
# --------------------------------------------------------------------------------------------------------------------
def targets() -> list[Target]:
    """Every parser not fuzzed elsewhere (the wire codec: tests/node/test_wire_codec.py and
    test_cluster_protocol_properties.py; VISCA and VISCA-over-IP: tests/ptz/test_visca_fuzz.py; the digest:
    tests/vision/test_digest.py; tracking messages: tests/tracking/)."""
    from camnet.drivers.camera.url import parse_camera_url
    from camnet.drivers.ptz.profiles import load_profile

    from camnet.calib.formats import read_calibration, read_intrinsics_marked, read_observations
    from camnet.calib.interop import read_anipose_toml, read_opencv_yaml
    from camnet.calib.world_frame import world_frame_of
    from camnet.daemon import load_daemon_config
    from camnet.transport.memory import load_radio_config
    from camnet.vision.intrinsics import import_intrinsics
    from camnet.world.scenarios import load_scenario_config

    s = _calibration_seeds()
    toml_load = lambda b: __import__("tomllib").loads(b.decode())  # noqa: E731
    cal_json = [s["cal.json"], s["cal_wf.json"]]
    node_seeds = [{"approach": a, "wand_length_m": 1.0} for a in ("p2p", "cluster", "central")]
    return [
        Target("observations CSV (read_observations)", "mutated CSV bytes",
               file_inputs([s["obs.csv"]], None, None), _in_file(read_observations, ".csv"), (InputError,)),
        Target("intrinsics JSON (read_intrinsics)", "mutated JSON bytes and values",
               file_inputs([s["intr.json"], s["intr_fov.json"]], json.loads, _json_dump),
               _in_file(read_intrinsics_marked, ".json"), (InputError,)),
        Target("calibration JSON (read_calibration)", "mutated JSON bytes and values",
               file_inputs(cal_json, json.loads, _json_dump), _in_file(read_calibration, ".json"), (InputError,)),
        Target("world frame JSON (world_frame_of)", "mutated JSON bytes and values",
               file_inputs([s["cal_wf.json"]], json.loads, _json_dump), _in_file(world_frame_of, ".json"),
               (InputError,)),
        Target("anipose TOML (read_anipose_toml)", "mutated TOML bytes and values",
               file_inputs([s["cal.toml"]], toml_load, _dump_toml), _in_file(read_anipose_toml, ".toml"),
               (InputError,)),
        Target("OpenCV YAML (read_opencv_yaml)", "mutated YAML bytes",
               file_inputs([s["cal.yaml"]], None, None), _in_file(read_opencv_yaml, ".yaml"), (InputError,)),
        Target("intrinsics import (import_intrinsics: OpenCV, ROS)", "mutated YAML bytes",
               file_inputs([s["opencv_intr.yaml"], s["ros_camera_info.yaml"]], None, None),
               _in_file(import_intrinsics, ".yaml"), (InputError,)),
        Target("daemon TOML (load_daemon_config)", "mutated TOML bytes and values",
               file_inputs(_cfg("node.example.toml", "track.example.toml"), toml_load, _dump_toml),
               _in_file(load_daemon_config, ".toml"), (ConfigError,)),
        Target("node config (NodeConfig.from_dict)", "mutated [calibration] tables",
               mutated_tree(node_seeds), _node_config, (ConfigError,)),
        Target("scenario TOML (load_scenario_config)", "mutated TOML bytes and values",
               file_inputs(_cfg("scenarios/tiny8.toml", "scenarios/cube50-waypoints.toml"), toml_load, _dump_toml),
               _in_file(load_scenario_config, ".toml"), (ConfigError,)),
        Target("PTZ profile TOML (load_profile)", "mutated TOML bytes and values",
               file_inputs(_cfg("ptz/evi-d70.toml", "ptz/brc-h700.toml"), toml_load, _dump_toml),
               _in_file(load_profile, ".toml"), (ConfigError,)),
        Target("radio TOML (load_radio_config)", "mutated TOML bytes and values",
               file_inputs(_cfg("radio.toml"), toml_load, _dump_toml), _in_file(load_radio_config, ".toml"),
               (ConfigError,)),
        Target("camera URL (parse_camera_url)", "mutated URLs", st.one_of(mutated_url(), st.text(max_size=24)),
               parse_camera_url, (InputError,)),
        Target("p2p brain: neighbour payloads", "message sequences (1-8)", _brain_inputs(),
               _feed(lambda: _calibration_node("p2p"), _calib_accounted, _calib_dropped, _calib_taken), (),
               _warm_brains),
        Target("cluster brain: neighbour payloads", "message sequences (1-8)", _brain_inputs(),
               _feed(lambda: _calibration_node("cluster"), _calib_accounted, _calib_dropped, _calib_taken), (),
               _warm_brains),
        Target("graph brain: graph channel payloads", "message sequences (1-8)", _brain_inputs(),
               _feed(_graph_node, _graph_dropped, _graph_dropped, _graph_taken), ()),
    ]
