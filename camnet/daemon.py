"""`camnet daemon`: glue only — camera driver → wand detector → pure node → Zenoh, and back (docs/daemon.md).

The node (camnet.node) decides everything; this body supplies the wall clock (the shared camera clock, see
`SharedClock`), feeds it frames, arrivals, neighbour changes and ticks, sends what it returns, applies the
radio-power budget (camnet.budget), answers status queries (camnet.status), and persists the node's state
atomically so a restarted daemon resumes. SIGINT/SIGTERM end the loop; the state is saved and the Zenoh
session closed in a `finally`, so the process never hangs on exit.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import threading
import time
import tomllib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from camnet.brain import Brain, EndOfData, HeadCommand, MessageReceived, NeighbourDown, NeighbourUp, RadioBudget, Tick
from camnet.budget import Budget, BudgetConfig
from camnet.daemon_graph import GraphDaemonConfig
from camnet.daemon_track import TrackingConfig
from camnet.discovery import Discovery, DiscoveryConfig, DiscoveryState
from camnet.errors import CamnetError, ConfigError
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import WandSighting
from camnet.node.config import NodeConfig
from camnet.status import PoseAge

log = logging.getLogger("camnet.daemon")

STATE_FORMAT = "camnet.daemon_state/3"
COVERAGE_GRID = (8, 6)  # image cells (columns, rows) for the "where to wave" guidance
CALIBRATION = "calib"  # the calibration brain's name
TRACKING = "track"  # the tracker brain's name
GRAPH = "graph"  # the vision-graph brain's name
BRAINS = (CALIBRATION, TRACKING, GRAPH)


# ------------------------------------------------------------------------------------------------
# Config
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DaemonConfig:
    node_id: int
    camera: str
    network: str = "camnet"
    brains: tuple[str, ...] = (CALIBRATION,)  # the brains it hosts: calib (the wand), track (PTZ tracking), graph
    neighbours: tuple[int, ...] | None = None  # configured one-hop neighbours (None: every present node)
    state_dir: str = "state"
    intrinsics: str | None = None  # intrinsics JSON (the shared format); mock:// cameras bring their own
    intrinsics_camera: str | None = None  # its key in that file (default: the node id)
    # clock
    epoch_unix_s: float = 0.0  # the network's time origin: shared clock = CLOCK_REALTIME - epoch
    frame_slot_s: float | None = None  # quantise capture times to this grid (free-running cameras)
    tick_s: float = 0.1  # the brains' timer at most this coarse: the factor solve's half-rounds (0.75 s) land within it
    neighbour_grace_s: float = 10.0  # a neighbour back within this is a restart, not a departure
    save_interval_s: float = 2.0
    status_interval_s: float = 0.5
    wall_step_s: float = 0.5  # the wall clock moving this far from the shared clock is a step (reported, not followed)
    # devices (docs/daemon.md, "Faults")
    camera_stall_s: float = 5.0  # no frame for this long: the camera is closed and reopened
    reconnect_min_s: float = 0.5  # first delay before reopening a failed camera or PTZ head, doubling ...
    reconnect_max_s: float = 30.0  # ... up to this
    # zenoh
    zenoh_config: str | None = None
    zenoh_mode: str | None = None  # None: the config_file's mode (an enrolled client stays one), else router
    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] | None = None
    lease_ms: int = 3000
    # radio accounting
    overhead_bytes: int = 0
    range_m: float = 10.0
    radio_config: str | None = None  # configs/radio.toml by default (energy per bit)
    # detector colours
    led1: str = "red"
    led2: str = "green"
    calibration: NodeConfig = field(default_factory=NodeConfig)  # the calibration brain ([calibration])
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    discovery: DiscoveryConfig = field(default_factory=DiscoveryConfig)  # without node.neighbours
    tracking: TrackingConfig = field(default_factory=TrackingConfig)  # the tracker brain's body ([tracking])
    graph: GraphDaemonConfig = field(default_factory=GraphDaemonConfig)  # the vision-graph brain's ([graph])
    log_observations: bool = True  # state_dir/observations.csv in the shared format


_SECTIONS = {
    "node": {"id": "node_id", "camera": "camera", "network": "network", "neighbours": "neighbours",
             "brains": "brains", "state_dir": "state_dir",
             "intrinsics": "intrinsics", "intrinsics_camera": "intrinsics_camera",
             "log_observations": "log_observations"},
    "clock": {"epoch_unix_s": "epoch_unix_s", "frame_slot_s": "frame_slot_s", "tick_s": "tick_s",
              "neighbour_grace_s": "neighbour_grace_s", "save_interval_s": "save_interval_s",
              "status_interval_s": "status_interval_s", "wall_step_s": "wall_step_s"},
    "devices": {"camera_stall_s": "camera_stall_s", "reconnect_min_s": "reconnect_min_s",
                "reconnect_max_s": "reconnect_max_s"},
    "zenoh": {"config_file": "zenoh_config", "mode": "zenoh_mode", "listen": "listen", "connect": "connect",
              "lease_ms": "lease_ms"},
    "radio": {"overhead_bytes": "overhead_bytes", "range_m": "range_m", "config": "radio_config"},
    "detector": {"led1": "led1", "led2": "led2"},
}
_TYPES = {"node_id": int, "camera": str, "network": str, "state_dir": str, "intrinsics": str,
          "intrinsics_camera": str, "log_observations": bool, "epoch_unix_s": float, "frame_slot_s": float,
          "tick_s": float, "neighbour_grace_s": float, "save_interval_s": float, "status_interval_s": float,
          "wall_step_s": float, "camera_stall_s": float, "reconnect_min_s": float, "reconnect_max_s": float,
          "zenoh_config": str, "zenoh_mode": str, "lease_ms": int,
          "overhead_bytes": int, "range_m": float, "radio_config": str, "led1": str, "led2": str}


def _typed(key: str, value, typ, where: str):
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        if abs(value) >= 2**1023:
            raise ConfigError(f"{key} must be a finite float, found an integer beyond the float range (1.8e308)",
                              where=where)
        value = float(value)
    if not isinstance(value, typ) or (typ is not bool and isinstance(value, bool)):
        raise ConfigError(f"{key} must be {typ.__name__}, found {value!r:.60}", where=where)
    if typ is float and not math.isfinite(value):  # a NaN period or a never-ending one would stall the daemon
        raise ConfigError(f"{key} must be a finite number, found {value!r}", where=where)
    return value


_FIELD_TYPES = {"str": str, "str | None": str, "bool": bool, "int": int, "float": float, "float | None": float}


def _typed_table(section: str, body: dict, cls, where: str) -> dict:
    """A config table's keys checked against the dataclass `cls` and each value against its field's type."""
    known = {f.name: f.type for f in fields(cls)}
    out = {}
    for k, v in body.items():
        if k not in known:
            raise ConfigError(f"unknown key {section}.{k}; expected one of {', '.join(sorted(known))}", where=where)
        out[k] = _typed(f"{section}.{k}", v, _FIELD_TYPES[known[k]], where)
    return out


def daemon_config_from_dict(raw: dict, where: str = "node config", base_dir: Path | None = None) -> DaemonConfig:
    kw: dict = {}
    for sec, body in raw.items():
        if sec in ("calibration", "budget", "discovery", "tracking", "graph"):
            if not isinstance(body, dict):
                raise ConfigError(f"[{sec}] must be a table", where=where)
            continue
        if sec == "node_params":
            raise ConfigError("unknown section [node_params]: the calibration brain's parameters go in [calibration] "
                              "and its tables by part ([calibration.pairs], [calibration.factors], ...; "
                              "docs/node_parameters.md)", where=where)
        if sec not in _SECTIONS or not isinstance(body, dict):
            known = [*_SECTIONS, "budget", "discovery", "calibration", "tracking", "graph"]
            raise ConfigError(f"unknown section [{sec}]; expected one of {', '.join(known)}", where=where)
        for k, v in body.items():
            if sec == "node" and k in ("approach", "wand_length_m"):
                raise ConfigError(f"unknown key node.{k}: it is the calibration brain's, calibration.{k} in its "
                                  "[calibration] table", where=where)
            if k not in _SECTIONS[sec]:
                raise ConfigError(f"unknown key {sec}.{k}; expected one of {', '.join(_SECTIONS[sec])}",
                                  where=where)
            name = _SECTIONS[sec][k]
            if name in ("neighbours",):
                if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                    raise ConfigError(f"{sec}.{k} must be a list of node ids (integers), found {v!r}", where=where)
                v = tuple(v)
            elif name == "brains":
                if not isinstance(v, list) or not v or any(b not in BRAINS for b in v) or len(set(v)) != len(v):
                    raise ConfigError(f"node.brains must list some of {', '.join(BRAINS)} (each once), found {v!r}",
                                      where=where)
                v = tuple(v)
            elif name in ("listen", "connect"):
                if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                    raise ConfigError(f"{sec}.{k} must be a list of endpoint strings like "
                                      f"\"tcp/192.0.2.10:7447\", found {v!r}", where=where)
                v = tuple(v)
            else:
                v = _typed(f"{sec}.{k}", v, _TYPES[name], where)
            kw[name] = v
    for req in ("node_id", "camera"):
        if req not in kw:
            raise ConfigError(f"missing required key node.{'id' if req == 'node_id' else req}", where=where)
    if base_dir is not None:  # relative paths in a config file are relative to that file
        for name in ("state_dir", "intrinsics", "zenoh_config", "radio_config"):
            if name in kw and not Path(kw[name]).is_absolute():
                kw[name] = str(base_dir / kw[name])
    b = raw.get("budget", {})
    known_b = {f.name for f in fields(BudgetConfig)}
    for k in b:
        if k not in known_b:
            raise ConfigError(f"unknown key budget.{k}; expected one of {', '.join(sorted(known_b))}", where=where)
    try:
        kw["budget"] = BudgetConfig(**b)
    except ConfigError as e:
        raise ConfigError(str(e), where=where) from None
    kw["discovery"] = DiscoveryConfig(**_typed_table("discovery", raw.get("discovery", {}), DiscoveryConfig, where))
    trk = _typed_table("tracking", raw.get("tracking", {}), TrackingConfig, where)
    cams = trk.get("cameras")
    if base_dir is not None and cams is not None and cams != "ucr3" and not Path(cams).is_absolute():
        trk["cameras"] = str(base_dir / cams)
    kw["tracking"] = TrackingConfig(**trk)
    if TRACKING in kw.get("brains", ()):
        kw["tracking"].validate(where)
    elif trk:
        raise ConfigError("a [tracking] table, but node.brains does not list \"track\"", where=where)
    gr = _typed_table("graph", raw.get("graph", {}), GraphDaemonConfig, where)
    kw["graph"] = GraphDaemonConfig(**gr)
    if GRAPH in kw.get("brains", ()):
        kw["graph"].validate(where)
    elif gr:
        raise ConfigError("a [graph] table, but node.brains does not list \"graph\"", where=where)
    cal = dict(raw.get("calibration", {}))
    try:
        kw["calibration"] = NodeConfig.build(cal.pop("approach", "p2p"), **cal)
    except ConfigError as e:
        raise ConfigError(f"[calibration]: {e}", where=where) from None
    cfg = DaemonConfig(**kw)
    validate_daemon_config(cfg, where)
    return cfg


def validate_daemon_config(cfg: DaemonConfig, where: str) -> None:
    from camnet.transport.zenoh_transport import KeySpace

    if not 0 <= cfg.node_id < 0xFFFF:
        raise ConfigError(f"node.id must be in 0..65534, found {cfg.node_id}", where=where)
    KeySpace(cfg.network)
    for k in ("tick_s", "save_interval_s", "status_interval_s", "wall_step_s"):
        if not getattr(cfg, k) > 0:
            raise ConfigError(f"clock.{k} must be > 0, found {getattr(cfg, k)}", where=where)
    for k in ("camera_stall_s", "reconnect_min_s", "reconnect_max_s"):
        if not getattr(cfg, k) > 0:
            raise ConfigError(f"devices.{k} must be > 0, found {getattr(cfg, k)}", where=where)
    if cfg.reconnect_max_s < cfg.reconnect_min_s:
        raise ConfigError(f"devices.reconnect_max_s ({cfg.reconnect_max_s}) must be ≥ devices.reconnect_min_s "
                          f"({cfg.reconnect_min_s})", where=where)
    if cfg.neighbour_grace_s < 0:
        raise ConfigError(f"clock.neighbour_grace_s must be ≥ 0, found {cfg.neighbour_grace_s}", where=where)
    if cfg.frame_slot_s is not None and not cfg.frame_slot_s > 0:
        raise ConfigError(f"clock.frame_slot_s must be > 0, found {cfg.frame_slot_s}", where=where)
    if cfg.overhead_bytes < 0:
        raise ConfigError(f"radio.overhead_bytes must be ≥ 0, found {cfg.overhead_bytes}", where=where)
    if not cfg.range_m > 0:
        raise ConfigError(f"radio.range_m must be > 0, found {cfg.range_m}", where=where)
    if cfg.lease_ms < 100:
        raise ConfigError(f"zenoh.lease_ms must be ≥ 100, found {cfg.lease_ms}", where=where)
    if cfg.neighbours is not None and cfg.node_id in cfg.neighbours:
        raise ConfigError(f"node.neighbours must not list the node itself ({cfg.node_id})", where=where)


def daemon_zenoh_config(cfg: DaemonConfig):
    """The daemon's zenoh.Config: `[zenoh] config_file` with the table's overrides. Without `mode` the file's
    mode holds (an enrolled client stays a client, docs/security.md); without a file the daemon is a router."""
    from camnet.transport.zenoh_transport import zenoh_config

    return zenoh_config(config_file=cfg.zenoh_config, mode=cfg.zenoh_mode or (None if cfg.zenoh_config else "router"),
                        listen=None if cfg.listen is None else list(cfg.listen),
                        connect=None if cfg.connect is None else list(cfg.connect),
                        lease_ms=cfg.lease_ms, where="[zenoh]")


def load_daemon_config(path: str | Path) -> DaemonConfig:
    p = Path(path)
    if not p.is_file():
        raise ConfigError("node config file not found", where=str(p))
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(p)) from None
    except ValueError as e:  # tomllib.TOMLDecodeError, or an integer past Python's digit limit
        raise ConfigError(f"not valid TOML: {e}", where=str(p)) from None
    return daemon_config_from_dict(raw, str(p), p.parent)


# ------------------------------------------------------------------------------------------------
# Clock
# ------------------------------------------------------------------------------------------------
class SharedClock:
    """The clock shared by the cameras: CLOCK_REALTIME (NTP/PTP-disciplined on every node) minus the network's
    epoch, in seconds, without the wall clock's steps: CLOCK_MONOTONIC plus the realtime−monotonic offset measured
    at start. On Linux the two clocks differ only by that offset, which changes only when the wall clock is set
    (a step: `date -s`, an NTP step); NTP's slewing moves both. So the shared clock follows NTP's discipline, and a
    step during the run is measured (`wall_step_s`, status `clock`) and not followed: timers, capture times and the
    brains' times stay continuous. A restart adopts the wall clock. Capture stamps on CLOCK_MONOTONIC are moved
    onto it with the same offset; the wire carries them as u32 milliseconds, so the epoch must be less than 49
    days ago."""

    def __init__(self, epoch_unix_s: float, frame_slot_s: float | None = None, clocks=None) -> None:
        from camnet.daemon_devices import TimeSource

        self.epoch_unix_s = float(epoch_unix_s)
        self.frame_slot_s = frame_slot_s
        self.clocks = clocks or TimeSource()
        self.mono_to_real_s = self.clocks.wall_s() - self.clocks.monotonic_s()

    def now_s(self) -> float:
        return self.clocks.monotonic_s() + self.mono_to_real_s - self.epoch_unix_s

    def wall_step_s(self) -> float:
        """How far the wall clock has been set away from the shared clock since start (s; + is ahead)."""
        return self.clocks.wall_s() - self.clocks.monotonic_s() - self.mono_to_real_s

    def capture_s(self, t_capture_ns: int, clock: str) -> float:
        t = t_capture_ns * 1e-9
        if clock == "monotonic":
            t = t + self.mono_to_real_s - self.epoch_unix_s
        elif clock == "media":
            raise ConfigError("a file:// camera has media timestamps, not a clock shared with other cameras; "
                              "replay recordings with `camnet sim run --observations` instead", where="node.camera")
        # "scenario": mock cameras opened by the daemon are aligned to the shared clock already
        if self.frame_slot_s:
            t = round(t / self.frame_slot_s) * self.frame_slot_s
        return t


def align_mock_url(url: str, clock: SharedClock) -> str:
    """A mock:// wand, PTZ or scene camera starts at the shared clock's "now", on its frame grid (so every daemon's
    frames share capture instants; scenario and room time are the shared clock) and paced on that clock (a frame
    comes when the clock reaches its capture time), unless the URL says otherwise."""
    if not url.startswith(("mock://wand", "mock://targets", "mock://scene")):
        return url
    from camnet.drivers.camera.url import parse_camera_url

    s = parse_camera_url(url)
    extra = []
    if "t0=" not in url:
        fps = float(s.fps) if s.fps else None
        if fps is None:
            from camnet.world.scenarios import build_scenario

            fps = float(build_scenario(s.scenario, s.seed).config.rate_hz)
        t0 = math.ceil(max(0.0, clock.now_s()) * fps) / fps
        if url.startswith("mock://targets") and t0 >= s.duration_s:
            raise ConfigError(f"the shared clock is at {t0:.0f} s, past the end of mock://targets' walks "
                              f"(duration_s = {s.duration_s:g}): set clock.epoch_unix_s to the network's start, "
                              "or a longer duration_s", where="node.camera")
        extra.append(f"t0={t0!r}")
    if "realtime=" not in url:
        extra.append("realtime=1")
    if "epoch=" not in url:
        extra.append(f"epoch={clock.epoch_unix_s!r}")  # capture stamps on the shared clock, not ahead of it
    if not extra:
        return url
    return url + ("&" if "?" in url else "?") + "&".join(extra)


# ------------------------------------------------------------------------------------------------
# The daemon
# ------------------------------------------------------------------------------------------------
class Coverage:
    """Where the wand has been seen in this camera's image (COVERAGE_GRID cells, both LEDs)."""

    def __init__(self, width: int, height: int, counts: list | None = None) -> None:
        self.width, self.height = width, height
        gx, gy = COVERAGE_GRID
        self.counts = np.zeros((gy, gx), int) if counts is None else np.asarray(counts, int).reshape(gy, gx)

    def add(self, uv: np.ndarray) -> None:
        gx, gy = COVERAGE_GRID
        for u, v in uv:
            cx = min(gx - 1, max(0, int(u / self.width * gx)))
            cy = min(gy - 1, max(0, int(v / self.height * gy)))
            self.counts[cy, cx] += 1

    @property
    def fraction(self) -> float:
        return float((self.counts > 0).mean())

    def empty_cells(self) -> list[str]:
        """Names of the image regions never covered, as a person points: 'top-left', 'centre', ..."""
        gy, gx = self.counts.shape
        return [name for name, r, c in coverage_regions(gy, gx) if (self.counts[r, c] == 0).mean() > 0.5]


def coverage_regions(rows: int, cols: int) -> list[tuple[str, slice, slice]]:
    """The nine named regions of a coverage grid, as a person points ('top-left', 'centre', ...): (name, rows,
    columns) with the grid's cells as slices (the status' `coverage.empty` names them; the operator's page
    outlines them)."""
    out = []
    for r, rn in ((slice(0, rows // 3), "top"), (slice(rows // 3, rows - rows // 3), "middle"),
                  (slice(rows - rows // 3, rows), "bottom")):
        for c, cn in ((slice(0, cols // 3), "left"), (slice(cols // 3, cols - cols // 3), "centre"),
                      (slice(cols - cols // 3, cols), "right")):
            out.append(("centre" if (rn, cn) == ("middle", "centre") else f"{rn}-{cn}", r, c))
    return out


BrainFactory = Callable[[PinholeCamera, dict | None], Brain]


class Daemon:
    """One camera's body. `brain_factory(camera, saved)` makes the calibration brain (a fresh one for
    `saved=None`, else restored from its snapshot); the default is camnet.node's, a test may pass its own.
    `clocks` (camnet.daemon_devices.TimeSource) are the wall and monotonic clocks it reads; a test may pass its own
    (a wall clock that is set ahead or back)."""

    def __init__(self, config: DaemonConfig, *, session=None, brain_factory: BrainFactory | None = None,
                 clocks=None) -> None:
        self.cfg = config
        self.clock = SharedClock(config.epoch_unix_s, config.frame_slot_s, clocks)  # clocks: a TimeSource
        self.stop_event = threading.Event()
        self.state_dir = Path(config.state_dir)
        self.session = session  # None: opened by run()
        self.brain_factory = brain_factory or self._calibration_brain
        self.brains: dict[str, Brain] = {}
        self.factories: dict[str, Callable[[dict | None], Brain]] = {}  # name → brain from a snapshot (None: new)
        self.tracking = None  # the tracker brain's body part (camnet.daemon_track), when it is hosted
        self.graph = None  # the vision-graph brain's body part (camnet.daemon_graph), when it is hosted
        self.cam_model: PinholeCamera | None = None
        self.transports: dict[str, object] = {}
        self.zenoh = None
        self.camera = None
        self.camera_link = None  # the camera's thread and its reconnects (camnet.daemon_devices.CameraLink)
        self.clock_steps = 0  # wall-clock steps seen (not followed: SharedClock)
        self._wall_step_seen = 0.0
        self.budget = Budget(config.budget, self.clock.now_s())
        self.starts = 1
        self.restored_from: str | None = None
        self.last_error: str | None = None
        self.errors = 0
        self.brain_errors: dict[str, int] = {}
        self._failures_logged: set[tuple] = set()
        self._good: dict[str, dict] = {}  # the last good snapshot of each brain (restored after a failure)
        self.latencies_s: deque[float] = deque(maxlen=2000)
        self.pose_age = PoseAge()
        self.frames = 0
        self.detections = 0
        self._status_json = b"{}"
        self._status_lock = threading.Lock()
        self._obs_file = None
        self.coverage: Coverage | None = None
        self._t_started = self.clock.now_s()
        self.end_of_stream = False
        self._budget_told: tuple | None = None
        self.discovery: Discovery | None = None  # neighbours from sightings (no node.neighbours configured)
        self.digests_malformed = 0
        self._going: dict[int, float] = {}  # neighbours whose token went away: NeighbourDown after the grace

    @property
    def node(self) -> Brain | None:
        """The calibration brain."""
        return self.brains.get(CALIBRATION)

    @property
    def transport(self):
        return self.transports.get(CALIBRATION)

    # -- set-up ---------------------------------------------------------------------------------------
    def _intrinsics(self):
        cam_model = getattr(self.camera, "camera", None)  # mock:// cameras carry their model
        if self.cfg.intrinsics:
            from camnet.calib.formats import read_intrinsics

            intr = read_intrinsics(self.cfg.intrinsics)
            key = self.cfg.intrinsics_camera or str(self.cfg.node_id)
            if key not in intr:
                raise ConfigError(f"camera {key!r} is not in the intrinsics file (it has "
                                  f"{', '.join(intr)})", where="node.intrinsics_camera")
            cam_model = intr[key]
        if cam_model is None:
            raise ConfigError("this camera needs an intrinsics file (node.intrinsics); only mock:// cameras "
                              "bring their own (run `camnet vision intrinsics` to make one)", where="node.intrinsics")
        return cam_model

    def _calibration_brain(self, cam_model: PinholeCamera, saved: dict | None) -> Brain:
        from camnet.node import make_node, restore_node

        if saved is not None:
            return restore_node(saved)
        return make_node(self.cfg.node_id, cam_model, self.cfg.calibration,
                         np.random.default_rng([self.cfg.node_id, 20261212]))

    def _load_state(self) -> dict | None:
        from camnet.calib.formats import atomic_leftovers

        path = self.state_dir / "state.json"
        for tmp in atomic_leftovers(path):  # a save the process was killed in: state.json is the save before
            log.info("removing %s, left by a save that did not finish", tmp.name)
            tmp.unlink(missing_ok=True)
        if not path.is_file():
            return None
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ConfigError(f"state file unreadable ({e}); move it away to start from zero",
                              where=str(path)) from None
        if d.get("format") != STATE_FORMAT:
            raise ConfigError(f"not a daemon state file of this camnet (format {d.get('format')!r}, expected "
                              f"{STATE_FORMAT!r}); move it away to start from zero", where=str(path))
        if int(d["node_id"]) != self.cfg.node_id:
            raise ConfigError(f"state is of node {d['node_id']}, the config says node.id = {self.cfg.node_id}",
                              where=str(path))
        self.starts = int(d.get("starts", 1)) + 1
        self.restored_from = str(path)
        return d

    def open(self) -> None:
        from camnet.drivers.camera import open_camera
        from camnet.transport.memory import load_radio_config
        from camnet.transport.zenoh_transport import ZenohNode, ZenohStats, open_session
        from camnet.vision.colours import parse_colour
        from camnet.vision.detector import DetectorConfig, WandDetector

        cfg = self.cfg
        self.state_dir.mkdir(parents=True, exist_ok=True)
        radio = load_radio_config(cfg.radio_config)
        calibrates = CALIBRATION in cfg.brains
        if calibrates:
            self.detector = WandDetector(DetectorConfig(led1=parse_colour(cfg.led1, where="detector.led1"),
                                                        led2=parse_colour(cfg.led2, where="detector.led2")))
        self.camera_url = align_mock_url(cfg.camera, self.clock)
        self.camera = open_camera(self.camera_url)
        restored = self._load_state()
        saved = {} if restored is None else restored.get("brains", {})
        brains = []
        if calibrates:
            cam_model = self._intrinsics()
            brains.append(self.brain_factory(cam_model, saved.get(CALIBRATION)))
            self.cam_model = cam_model
            self.factories[CALIBRATION] = lambda snap: self.brain_factory(self.cam_model, snap)
        if TRACKING in cfg.brains:
            from camnet.daemon_devices import Backoff
            from camnet.daemon_track import TrackingPart

            self.tracking = TrackingPart(cfg.node_id, cfg.tracking, self.camera, self.state_dir,
                                         backoff=Backoff(cfg.reconnect_min_s, cfg.reconnect_max_s),
                                         monotonic=self.clock.clocks.monotonic_s, clock=self.clock.now_s)
            self.tracking.open()
            brains.append(self.tracking.brain(saved.get(TRACKING)))
            self.factories[TRACKING] = self.tracking.brain
        if GRAPH in cfg.brains:
            from camnet.daemon_graph import GraphPart

            self.graph = GraphPart(cfg.node_id, cfg.graph, self._intrinsics(), self.clock.now_s())
            brains.append(self.graph.brain(saved.get(GRAPH)))
            self.factories[GRAPH] = self.graph.brain
        stats = ZenohStats()
        if restored is not None:
            stats = ZenohStats.from_dict(restored.get("stats", {}))
            self.frames = int(restored.get("frames", 0))
            self.detections = int(restored.get("detections", 0))
            self.errors = int(restored.get("errors", 0))
            self.brain_errors = {str(k): int(v) for k, v in restored.get("brain_errors", {}).items()}
            self.last_error = restored.get("last_error")
        if calibrates:
            self.coverage = Coverage(self.cam_model.width, self.cam_model.height,
                                     None if restored is None else restored.get("coverage"))
        if self.session is None:
            self.session = open_session(daemon_zenoh_config(cfg), where="[zenoh]")
        self.zenoh = ZenohNode(self.session, cfg.network, cfg.node_id, clock=self.clock.now_s,
                               allowed=None if cfg.neighbours is None else set(cfg.neighbours),
                               overhead_bytes=cfg.overhead_bytes, radio=radio, range_m=cfg.range_m, stats=stats)
        if cfg.neighbours is None and calibrates:  # neighbours from wand sightings (tracking: every present node)
            from camnet.state import from_json

            saved_d = None if restored is None else restored.get("discovery")
            self.discovery = Discovery(cfg.node_id, cfg.discovery,
                                       None if saved_d is None else from_json(DiscoveryState, saved_d))
            self.zenoh.share_sightings()
            self.zenoh.set_allowed(set(self.discovery.state.neighbours))
        for brain in brains:
            self._host(brain)
        now = self.clock.now_s()
        self.budget = Budget(cfg.budget, now, stats.energy_tx_j + stats.energy_rx_j)
        if restored is not None and restored.get("budget"):
            self.budget.restore(restored["budget"], now, stats.energy_tx_j + stats.energy_rx_j)
        self._msg_cost_j = self._measurement_cost_j(radio)
        self.queryable = self.session.declare_queryable(self.zenoh.keys.status(cfg.node_id), self._on_query)
        if cfg.log_observations and calibrates:
            from camnet.calib.formats import write_intrinsics
            from camnet.daemon_devices import open_log

            self._obs_file = open_log(self.state_dir / "observations.csv", "camera_id,timestamp,u1,v1,u2,v2\n")

            write_intrinsics(self.state_dir / "intrinsics.json", {str(cfg.node_id): self.cam_model})
        log.info("node %d up: camera %s, network %s, brains %s, %s", cfg.node_id, self.camera_url, cfg.network,
                 ", ".join(cfg.brains),
                 f"resumed from {self.restored_from} (start {self.starts})" if self.restored_from else "fresh state")

    def _host(self, brain: Brain) -> None:
        """Give a brain its keys on the network and remember its state as good."""
        tr = self.transports.get(brain.name) or self.zenoh.endpoint(brain.name)
        tr.declare_channels(brain.channels)
        tr.set_interest(brain.wants)
        self.brains[brain.name] = brain
        self.transports[brain.name] = tr
        self._good[brain.name] = brain.snapshot()

    def _measurement_cost_j(self, radio) -> float:
        from camnet.node.correspondences import MEAS_BYTES
        from camnet.transport.memory import tx_energy_j

        return tx_energy_j(radio, 8 * (MEAS_BYTES + 1 + self.cfg.overhead_bytes), self.cfg.range_m)

    # -- the loop -------------------------------------------------------------------------------------
    def _send(self, name: str, outputs, t_frame_perf: float | None = None) -> None:
        from camnet.brain import Broadcast
        from camnet.transport.base import send

        tr = self.transports[name]
        for o in outputs:
            if isinstance(o, HeadCommand):
                try:
                    self.tracking.command(o)
                except CamnetError as e:
                    self._error(str(e))
                continue
            try:
                send(tr, (o,))
            except Exception as e:
                self._error(f"send failed: {e}")
            else:
                if t_frame_perf is not None and isinstance(o, Broadcast) and o.kind == "measurement":
                    self.latencies_s.append(time.perf_counter() - t_frame_perf)

    def _error(self, text: str) -> None:
        self.errors += 1
        self.last_error = f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {text}"
        log.warning("%s", text)

    def handle(self, event, t_frame_perf: float | None = None, only: str | None = None) -> None:
        """One event to every brain that takes it (or to brain `only`)."""
        for name, brain in list(self.brains.items()):
            if only is not None and name != only:
                continue
            try:
                out = brain.handle(event)
            except Exception as e:  # a brain's bug must not stop the camera (docs/daemon.md, "Errors")
                self._brain_failed(name, event, e)
                continue
            self._send(name, out, t_frame_perf)

    def _brain_failed(self, name: str, event, e: Exception) -> None:
        """Counted, shown in status, logged once per kind with the event and its traceback; the brain goes back
        to its last good state (at most save_interval_s of its data is lost) and carries on."""
        import traceback

        tb = traceback.extract_tb(e.__traceback__)
        where = f"{tb[-1].filename}:{tb[-1].lineno}" if tb else "?"
        key = (name, type(e).__name__, where)
        self.brain_errors[name] = self.brain_errors.get(name, 0) + 1
        self.errors += 1
        self.last_error = (f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} brain {name}: "
                           f"{type(e).__name__}: {e} (handling {type(event).__name__}, at {where})")
        if key not in self._failures_logged:
            self._failures_logged.add(key)
            log.error("brain %s failed handling %r; it goes back to its last good state (further failures of this "
                      "kind are counted, not logged)", name, event, exc_info=e)
        try:
            self._host(self._restore(name))
        except Exception as e2:
            log.error("brain %s could not be restored from its last good state: %s", name, e2)

    def _restore(self, name: str) -> Brain:
        return self.factories[name](self._good[name])

    def _on_frame(self, frame) -> None:
        self.frames += 1
        if self.tracking is not None:
            self._on_tracking_frame(frame)
        if CALIBRATION in self.brains:
            self._on_wand_frame(frame)
        if self.graph is not None and GRAPH in self.brains:
            self._on_graph_frame(frame)

    def _on_graph_frame(self, frame) -> None:
        t_cap = self.clock.capture_s(frame.t_capture_ns, frame.clock)
        ev = self.graph.image(frame, t_cap, self.brains[GRAPH])
        if ev is not None:
            self.handle(ev, only=GRAPH)

    def _on_tracking_frame(self, frame) -> None:
        t_cap = self.clock.capture_s(frame.t_capture_ns, frame.clock)
        try:
            ev = self.tracking.image(frame, t_cap, self.clock.now_s(), len(self.brains[TRACKING].tracks))
        except CamnetError as e:
            self._error(str(e))
            return
        if ev is not None:
            self.handle(ev, only=TRACKING)

    def _on_wand_frame(self, frame) -> None:
        t_perf = time.perf_counter()
        det = self.detector.detect(frame.image)
        if det.found == 0:
            return
        t_cap = self.clock.capture_s(frame.t_capture_ns, frame.clock)
        nan = np.array([np.nan, np.nan])
        uv = np.stack([nan if det.uv1 is None else det.uv1, nan if det.uv2 is None else det.uv2])
        if self._obs_file is not None:
            cells = ["" if not np.isfinite(x) else f"{x:.3f}" for x in uv.ravel()]
            self._obs_file.write(f"{self.cfg.node_id},{t_cap:.6f},{','.join(cells)}\n")
        if det.found < 2:
            return
        self.detections += 1
        if self.discovery is not None:
            self.discovery.own(t_cap)
        self.coverage.add(uv)
        self.budget.update(self.clock.now_s(), self._spent())
        if self.budget.config.enabled and not self.zenoh.neighbours():
            return  # nobody to hear it (neighbours not yet discovered): keep the energy for when they are
        if not self.budget.may_publish(self._msg_cost_j):
            return  # fewer measurements published: the budget would be exceeded
        ev = WandSighting(self.clock.now_s(), t_cap, uv)
        for name, brain in list(self.brains.items()):
            if WandSighting in brain.senses:
                self.handle(ev, t_perf, only=name)

    def _camera_link(self):
        from camnet.daemon_devices import Backoff, CameraLink
        from camnet.drivers.camera import open_camera

        self.camera_link = CameraLink(self.camera_url, self.camera, open_camera, stall_s=self.cfg.camera_stall_s,
                                      backoff=Backoff(self.cfg.reconnect_min_s, self.cfg.reconnect_max_s),
                                      clocks=self.clock.clocks, on_open=self._camera_reopened)
        return self.camera_link

    def _camera_reopened(self, camera) -> None:
        """A reopened camera (on the camera's thread, before its first read): the brains keep their state; the
        tracking part renders and reads through it."""
        self.camera = camera
        if self.tracking is not None:
            self.tracking.attach_camera(camera)

    def _check_wall_clock(self) -> None:
        """A step of the wall clock is reported, not followed (SharedClock)."""
        ws = self.clock.wall_step_s()
        if abs(ws - self._wall_step_seen) > self.cfg.wall_step_s:
            self.clock_steps += 1
            self._error(f"wall clock stepped by {ws - self._wall_step_seen:+.1f} s (now {ws:+.1f} s from the shared "
                        "clock); the shared clock runs on without it (a restart adopts the wall clock)")
            self._wall_step_seen = ws

    def _spent(self) -> float:
        s = self.zenoh.stats
        return s.energy_tx_j + s.energy_rx_j

    def _tell_budget(self, now: float) -> None:
        """The budget's state to the brains when it changed (they give up traffic first; subscriptions follow)."""
        b = self.budget
        told = (b.config.enabled, round(b.headroom(), 2), b.receivers_on())
        if told != self._budget_told:
            self._budget_told = told
            self.handle(RadioBudget(now, told[0], b.headroom(), told[2]))

    def _discover(self, now: float) -> None:
        """Neighbours from the sighting digests: publish the own, hear the others', set who may be a neighbour."""
        from camnet import wire
        from camnet.errors import WireError

        for payload in self.zenoh.digests():
            try:
                msg = wire.decode(payload)
            except WireError:
                self.digests_malformed += 1
                continue
            if isinstance(msg, wire.SightingDigestMsg):
                self.discovery.heard(msg)
        digest = self.discovery.tick(now)
        if digest is not None:
            try:
                self.zenoh.publish_digest(wire.encode(digest))
            except Exception as e:
                self._error(f"sighting digest not sent: {e}")
        self.zenoh.set_allowed(self.discovery.neighbours(self.zenoh.present()))

    def step(self, t_wait_s: float) -> None:
        """Everything but the camera: presence, arrivals, tick, subscriptions, status, state."""
        changed: set[str] = set()  # transports whose brain heard something: its role or neighbours may change
        for name, tr in list(self.transports.items()):
            for up, peer in tr.presence_changes():
                if up:
                    if self._going.pop((name, peer), None) is None:  # back within the grace: it only restarted
                        self.handle(NeighbourUp(self.clock.now_s(), peer), only=name)
                        changed.add(name)
                else:
                    self._going[(name, peer)] = self.clock.now_s() + self.cfg.neighbour_grace_s
        for (name, peer), t_down in list(self._going.items()):
            if self.clock.now_s() >= t_down:
                del self._going[(name, peer)]
                self.handle(NeighbourDown(self.clock.now_s(), peer), only=name)
                changed.add(name)
        for name, tr in list(self.transports.items()):
            for r in tr.receive():
                self.handle(MessageReceived(self.clock.now_s(), r.src, r.payload), only=name)
                changed.add(name)
        for name in changed:  # subscriptions follow at once (a new cluster member drops its receivers)
            self.transports[name].refresh_interest()
        now = self.clock.now_s()
        if now >= self._next_tick:
            self._next_tick = now + self._tick_s
            self.handle(Tick(now))
            self._check_wall_clock()
            if self.tracking is not None and (err := self.tracking.maintain()) is not None:
                self._error(err)
            self.budget.update(now, self._spent())
            self._tell_budget(now)
            if self.discovery is not None:
                self._discover(now)
            for tr in self.transports.values():
                tr.refresh_interest()  # a tick may change a brain's role, and discovery its neighbours
        if now >= self._next_status:
            self._next_status = now + self.cfg.status_interval_s
            self.refresh_status()
        if now >= self._next_save:
            self._next_save = now + self.cfg.save_interval_s
            self.save_state()
        if t_wait_s > 0:
            self.zenoh.arrived.wait(t_wait_s)

    def run(self, *, max_frames: int | None = None, install_signals: bool = True) -> None:
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self.stop_event.set())
        try:
            self.open()
            self._tick_s = min([self.cfg.tick_s] + [b.tick_s for b in self.brains.values()])
            self._next_tick = self._next_status = self._next_save = self.clock.now_s()
            self._tell_budget(self.clock.now_s())
            for tr in self.transports.values():
                tr.refresh_interest()
            n = 0
            reader = self._camera_link()
            try:
                while not self.stop_event.is_set():
                    if self.end_of_stream:
                        self.step(0.05)
                        continue
                    kind, item = reader.get(self._tick_s)
                    if kind == "error":
                        self._error(str(item))
                    elif kind == "end":
                        self.end_of_stream = True
                        log.info("camera stream ended after %d frames; serving estimates", self.frames)
                        self.handle(EndOfData(self.clock.now_s()))  # the wand session is over
                    elif kind == "frame":
                        self._on_frame(item)
                        n += 1
                        if max_frames is not None and n >= max_frames:
                            break
                    self.step(0.0)
            finally:
                reader.stop()
        finally:
            self.close()

    # -- status and state -------------------------------------------------------------------------
    def status(self) -> dict:
        from camnet.status import node_status

        return node_status(self)

    def refresh_status(self) -> None:
        try:
            data = json.dumps(_jsonable(self.status())).encode()
        except Exception as e:
            self._error(f"status: {e}")
            return
        with self._status_lock:
            self._status_json = data

    def _on_query(self, query) -> None:
        import zenoh

        with self._status_lock:
            data = self._status_json
        with query:
            query.reply(self.zenoh.keys.status(self.cfg.node_id), data, encoding=zenoh.Encoding.APPLICATION_JSON)

    def save_state(self) -> None:
        from camnet.calib.formats import atomic_write_json
        from camnet.state import to_json

        if not self.brains:
            return
        snaps = {}
        for name, brain in self.brains.items():
            try:
                snaps[name] = brain.snapshot()
            except Exception as e:  # a brain that cannot write its state keeps its last good one on disk
                self._error(f"brain {name}: snapshot failed: {type(e).__name__}: {e}")
                snaps[name] = self._good[name]
            self._good[name] = snaps[name]
        d = {
            "format": STATE_FORMAT,
            "node_id": self.cfg.node_id,
            "saved_unix_s": time.time(),
            "starts": self.starts,
            "brains": snaps,
            "stats": self.zenoh.stats.to_dict() if self.zenoh else {},
            "budget": self.budget.to_json(),
            "frames": self.frames,
            "detections": self.detections,
            "errors": self.errors,
            "brain_errors": dict(self.brain_errors),
            "last_error": self.last_error,
            "coverage": None if self.coverage is None else self.coverage.counts.tolist(),
            "discovery": None if self.discovery is None else to_json(self.discovery.state),
        }
        try:
            atomic_write_json(self.state_dir / "state.json", _jsonable(d))
        except OSError as e:
            self._error(f"cannot save state: {e}")

    def close(self) -> None:
        try:
            if self.brains and self.zenoh is not None:
                self.save_state()
        finally:
            if self._obs_file is not None:
                self._obs_file.close()
                self._obs_file = None
            if self.tracking is not None:
                self.tracking.close()
            if self.camera is not None:
                self.camera.close()
            if self.zenoh is not None:
                self.zenoh.close()
            elif self.session is not None:
                self.session.close()
            log.info("node %d down (state saved in %s)", self.cfg.node_id, self.state_dir)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def run_daemon(config_path: str | Path) -> None:
    cfg = load_daemon_config(config_path)
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    Daemon(cfg).run()
