"""Top-level `camnet daemon`, `camnet router`, `camnet demo`, and `camnet calibrate status|export`
(docs/daemon.md). `NAME = None`: the commands are merged into the root app; `status` and `export` are
registered on the `calibrate` group from here."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from camnet import cli_calibrate
from camnet.errors import CamnetError, InputError

NAME = None
app = typer.Typer()


# ------------------------------------------------------------------------------------------------
# camnet daemon / camnet router
# ------------------------------------------------------------------------------------------------
@app.command("daemon")
def daemon_cmd(
    config: Path = typer.Option(..., "--config", "-c", help="Node config TOML (configs/node.example.toml)."),
) -> None:
    """Run one camera node: camera → wand detector → online calibration → Zenoh, until SIGINT/SIGTERM.

    The node finds its neighbours through Zenoh liveliness (optionally only those in node.neighbours),
    answers `camnet calibrate status`, and keeps its calibration state in node.state_dir so a restart resumes.

    Example: camnet daemon --config configs/node.example.toml
    """
    from camnet.daemon import run_daemon

    run_daemon(config)


@app.command("router")
def router_cmd(
    listen: list[str] = typer.Option(None, "--listen", "-l", help="Endpoint(s) to listen on (repeat the option "
                                     "for several; default tcp/0.0.0.0:7447, or the --zenoh-config's)."),
    connect: list[str] = typer.Option([], "--connect", help="Other routers to link to (repeat the option)."),
    zenoh_config: Path = typer.Option(None, "--zenoh-config", help="Zenoh JSON5 config passed through "
                                      "(e.g. configs/zenoh/router-tls.json5); --listen/--connect override it."),
) -> None:
    """An in-process Zenoh router, for nodes that span subnets (daemons in client mode connect to it; routers
    link to each other and route multi-hop). Runs until SIGINT/SIGTERM. Zenoh's own `zenohd` works the same.

    Example: camnet router --listen tcp/0.0.0.0:7447
    (enrolled: camnet router --zenoh-config pki/lab/zenoh/router-hub.json5, docs/security.md)
    """
    import threading

    from camnet.transport.zenoh_transport import open_session
    from camnet.transport.zenoh_transport import zenoh_config as zc

    if not listen and not zenoh_config:
        listen = ["tcp/0.0.0.0:7447"]
    cfg = zc(config_file=str(zenoh_config) if zenoh_config else None, mode="router", listen=listen or None,
             connect=connect or None, where="--zenoh-config" if zenoh_config else "--listen")
    listening = json.loads(cfg.get_json("listen/endpoints"))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(cfg, where="--zenoh-config" if zenoh_config else "--listen")
    try:
        eps = listening.get("router", []) if isinstance(listening, dict) else listening  # per-mode or a list
        typer.echo(f"camnet router {session.info.zid()} listening on {', '.join(eps)}", err=True)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()


# ------------------------------------------------------------------------------------------------
# camnet calibrate status / export
# ------------------------------------------------------------------------------------------------
_CONNECT_HELP = ("Zenoh endpoint of any daemon or router of the network (repeat for several), e.g. "
                 "tcp/127.0.0.1:7447 (or give --zenoh-config).")
# the options every operator status command takes (camnet calibrate status, camnet track status)
NetworkOption = Annotated[str, typer.Option("--network", "-n", help="Network name (node.network in the configs).")]
ConnectOption = Annotated[list[str], typer.Option("--connect", help=_CONNECT_HELP)]
ZenohConfigOption = Annotated[Path | None, typer.Option("--zenoh-config",
                                                        help="Zenoh JSON5 config for the operator session.")]
WatchOption = Annotated[bool, typer.Option("--watch", "-w", help="Refresh every --interval seconds until Ctrl-C.")]
IntervalOption = Annotated[float, typer.Option("--interval", help="Seconds between refreshes with --watch.")]
TimeoutOption = Annotated[float, typer.Option("--timeout", help="Seconds to wait for the nodes' replies.")]


WIDE_PLAIN_WIDTH = 1000  # `status --wide` into a file: lines as long as the table, never folded


@cli_calibrate.app.command("status")
def status_cmd(
    network: NetworkOption = "camnet",
    connect: ConnectOption = [],  # noqa: B006 - typer copies the default
    zenoh_config: ZenohConfigOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the status replies as one JSON document.")] = False,
    watch: Annotated[bool, typer.Option("--watch", "-w", help="Refresh every --interval seconds until Ctrl-C, "
                                        "marking with * (and reversed) the cells that changed since the previous "
                                        "refresh.")] = False,
    wide: Annotated[bool, typer.Option("--wide", help="Every column (role, position, rotation, the residual, "
                                       "neighbours, bits, the budget and the error in full); wider than a "
                                       "terminal.")] = False,
    interval_s: IntervalOption = 1.0,
    timeout_s: TimeoutOption = 2.0,
) -> None:
    """Every node of a network, one line each within 100 columns, then where to wave next.

    The columns: calibrated, its reference, the 1σ position and rotation
    uncertainty, the pose's age, pairs with a pose of its neighbours' pairs,
    measurements, the radio energy (or the share of its budget spent) and the
    last error. --wide adds role, position, rotation vector, the residual
    (RMS px of the camera's own sightings in its last neighbourhood
    adjustment), neighbours and bits, with the budget and the error in full;
    --json gives every figure.

    With --watch a counter that grows by itself (age, measurements, bits,
    energy) is marked only when it drops: a new pose, a restarted daemon.

    Example: camnet calibrate status --network lab --connect tcp/192.0.2.10:7447 --watch
    """
    from camnet.status import DEFAULT_WIDTH, WatchView, calibration_view, guidance

    def as_doc(snap: dict) -> dict:
        return {**snap, "guidance": guidance(snap)}

    def once(snap: dict) -> list:
        return calibration_view(snap, wide=wide)

    status_view(network, connect, zenoh_config, as_json, watch, interval_s, timeout_s, as_doc,
                WatchView(wide) if watch else once, plain_width=WIDE_PLAIN_WIDTH if wide else DEFAULT_WIDTH)


def status_view(network: str, connect: list[str], zenoh_config: Path | None, as_json: bool, watch: bool,
                interval_s: float, timeout_s: float, as_doc, view, plain_width: int | None = None) -> None:
    """The operator's status commands: every node's reply over Zenoh, as one JSON document (``as_doc`` of the
    snapshot) or the rich renderables ``view`` makes of it, once or every ``interval_s`` until Ctrl-C. Into a
    file or a pipe the lines are ``plain_width`` characters (rich's own 80 would squeeze a 100-column table)."""
    from rich.console import Console, Group
    from rich.live import Live

    from camnet.daemon import _jsonable
    from camnet.status import operator_session, query_status

    if interval_s <= 0 or timeout_s <= 0:
        raise InputError("--interval and --timeout must be > 0", where="--interval/--timeout")
    session = operator_session(list(connect) or None, str(zenoh_config) if zenoh_config else None)
    try:
        if as_json:
            while True:
                typer.echo(json.dumps(_jsonable(as_doc(query_status(session, network, timeout_s)))))
                if not watch:
                    return
                time.sleep(interval_s)
        console = Console() if sys.stdout.isatty() or plain_width is None else Console(width=plain_width)
        if not watch:
            for r in view(query_status(session, network, timeout_s)):
                console.print(r)
            return
        with Live(console=console, refresh_per_second=2) as live:
            while True:
                live.update(Group(*view(query_status(session, network, timeout_s))))
                time.sleep(interval_s)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()


@cli_calibrate.app.command("export")
def export_cmd(
    output: Path = typer.Option(..., "--output", "-o", help="File to write (a directory for --format colmap)."),
    fmt: str = typer.Option("json", "--format", "-f", help="json: camnet.calibration/1. opencv: FileStorage YAML "
                            "(camera_<id> maps; K, distortion, both pose directions). colmap: a directory with "
                            "cameras.txt, images.txt, points3D.txt. anipose or pose2sim: calibration.toml, the same "
                            "file for both (world to camera, Rodrigues rotation, metres). blender: a .py that builds "
                            "the cameras in Blender. docs/formats.md has each convention and how to load it."),
    source: Path = typer.Option(None, "--from", help="Convert this calibration file instead of asking the network: "
                                "calibration.json (camnet), calibration.toml (anipose/Pose2Sim) or .yaml/.yml/.xml "
                                "(OpenCV FileStorage)."),
    intrinsics: Path = typer.Option(None, "--intrinsics", help="With --from: intrinsics JSON for the cameras (needed "
                                    "for a calibration.json, which has none; replaces a file's own per camera)."),
    sensor_width_mm: float = typer.Option(36.0, "--sensor-width-mm", help="--format blender: the camera's sensor "
                                          "width; the lens is fx·width/W mm (Blender's default 36 mm film)."),
    network: str = typer.Option("camnet", "--network", "-n", help="Network name."),
    connect: list[str] = typer.Option([], "--connect", help=_CONNECT_HELP),
    zenoh_config: Path = typer.Option(None, "--zenoh-config", help="Zenoh JSON5 config for the operator session."),
    timeout_s: float = typer.Option(2.0, "--timeout", help="Seconds to wait for the nodes' replies."),
    world_frame: Path = typer.Option(None, "--world-frame", help="A calibration.json written by `camnet calibrate "
                                     "frame`: its world frame (set in the frame of the same reference camera) is "
                                     "applied to the poses exported, the network's or --from's."),
) -> None:
    """Write a calibration for another tool: the running network's, or a
    file's with --from.

    From the network: the daemons' poses in the frame of the lowest
    reference camera (nodes not linked to it are listed as uncalibrated),
    with the intrinsics they report. With --from: the file's poses in its
    own world frame, with the intrinsics it carries or --intrinsics. With
    --world-frame, in the world frame `camnet calibrate frame` set (the
    floor) instead of the reference camera's.

    Every format but json stores the pose world to camera, OpenCV's
    x_cam = R x_world + t; lengths are metres.

    Examples:

    camnet calibrate export -n lab --connect tcp/192.0.2.10:7447 -f opencv -o lab.yaml

    camnet calibrate export --from calibration.json --intrinsics intr.json -f anipose -o calibration.toml

    camnet calibrate export --from calibration.toml -f blender -o cameras.py; blender --python cameras.py
    """
    from camnet.export import FORMATS, calibration_from_files, calibration_from_status, write_export

    if fmt not in FORMATS:
        raise InputError(f"must be one of {', '.join(FORMATS)}, found {fmt!r}", where="--format")
    if source is not None:
        cal, intr = calibration_from_files(source, intrinsics)
        origin = f"from {source}"
    else:
        if intrinsics is not None:
            raise InputError("--intrinsics goes with --from (the network reports its own)", where="--intrinsics")
        from camnet.status import operator_session, query_status

        session = operator_session(list(connect) or None, str(zenoh_config) if zenoh_config else None)
        try:
            snap = query_status(session, network, timeout_s)
        finally:
            session.close()
        if not snap["nodes"]:
            raise InputError(f"no node of network {network!r} answered within {timeout_s:g} s", where="--network")
        cal, intr = calibration_from_status(snap)
        origin = f"in the frame of camera {cal.reference_camera}"
    if world_frame is not None:
        from camnet.calib.world_frame import reframe, world_frame_of

        block = world_frame_of(world_frame)
        cal = reframe(cal, block, source=str(source) if source is not None else f"network {network}")
        origin += f", moved to the world frame of {world_frame} ({block.get('method')})"
    paths = write_export(cal, intr, fmt, output, sensor_width_mm=sensor_width_mm)
    typer.echo(f"{len(cal.cameras)} camera(s) {origin}"
               f"{'' if not cal.uncalibrated else f', {len(cal.uncalibrated)} uncalibrated'}: "
               + ", ".join(str(p) for p in paths))


# ------------------------------------------------------------------------------------------------
# A local network of daemon processes (camnet demo, tests/daemon)
# ------------------------------------------------------------------------------------------------
def free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _toml_value(v) -> str:
    """A scalar as TOML writes it (Python's repr of True, None or a string is not TOML)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: double quotes, backslash escapes
    raise InputError(f"cannot write {v!r} ({type(v).__name__}) as a TOML value")


TOPOLOGIES = ("star", "mesh")


@dataclass
class LocalNetwork:
    """Daemons as separate processes on loopback, mock cameras of one scenario. Each daemon is a Zenoh router
    listening on its own port; `topology` says how they are linked (docs/daemon.md, "Topology"): ``star``, each
    linked to one hub, a `camnet router` process started first (a tree: one route between any two daemons, so
    nothing is delivered twice, and a daemon killed takes no one else's route with it); ``mesh``, each linked to
    every lower id (cycles: routers deliver samples more than once while their link state converges)."""

    out_dir: Path
    scenario: str = "ring6"
    seed: int = 0
    network: str = "demo"
    approach: str = "p2p"
    width: int = 320
    height: int = 240
    overhead_bytes: int = 30
    budgets: dict[int, dict] = field(default_factory=dict)  # node id -> [budget] table
    node_params: dict = field(default_factory=dict)
    extra_url: str = ""
    camera_extra: dict[int, str] = field(default_factory=dict)  # node id -> more URL options for its camera alone
    all_neighbours: bool = False  # node.neighbours = every other daemon (no discovery from sightings)
    topology: str = "star"
    ids: list[int] = field(default_factory=list)
    ports: dict[int, int] = field(default_factory=dict)
    hub_port: int = 0
    procs: dict[int, subprocess.Popen] = field(default_factory=dict)
    hub: subprocess.Popen | None = None
    epoch_unix_s: float = 0.0

    def __post_init__(self) -> None:
        if self.topology not in TOPOLOGIES:
            raise InputError(f"topology must be one of {', '.join(TOPOLOGIES)}, found {self.topology!r}")

    def prepare(self) -> None:
        from camnet.world.scenarios import build_scenario

        sc = build_scenario(self.scenario, self.seed)
        self.cam_ids = sc.camera_ids
        self.wand_length_m = sc.wand_length_m
        self._write_configs(list(range(len(self.cam_ids))))

    def _write_configs(self, ids: list[int]) -> None:
        """Ports, the network's epoch (now) and every daemon's config file."""
        self.ids = ids
        *ports, self.hub_port = free_ports(len(self.ids) + 1)
        self.ports = dict(zip(self.ids, ports, strict=True))
        self.epoch_unix_s = time.time()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        for i in self.ids:
            self.write_config(i)

    def _shared_lines(self, i: int) -> list[str]:
        """The [clock] and [zenoh] tables: the shared epoch, a router on its port linked to the hub (star) or to
        the lower ids (mesh)."""
        links = [self.hub_endpoint()] if self.topology == "star" else [self.endpoint(j) for j in self.ids if j < i]
        return ["[clock]", f"epoch_unix_s = {self.epoch_unix_s!r}", "",
                "[zenoh]", 'mode = "router"', f'listen = ["{self.endpoint(i)}"]',
                "connect = [" + ", ".join(f'"{e}"' for e in links) + "]",
                "lease_ms = 3000", ""]

    def endpoint(self, i: int) -> str:
        return f"tcp/127.0.0.1:{self.ports[i]}"

    def hub_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.hub_port}"

    def config_path(self, i: int) -> Path:
        return self.out_dir / f"node{i}.toml"

    def state_dir(self, i: int) -> Path:
        return self.out_dir / f"state{i}"

    def write_config(self, i: int) -> None:
        url = (f"mock://wand?scenario={self.scenario}&camera={self.cam_ids[i]}&seed={self.seed}"
               f"&width={self.width}&height={self.height}{self.extra_url}{self.camera_extra.get(i, '')}")
        lines = [
            "[node]", f"id = {i}", f'camera = "{url}"', f'network = "{self.network}"',
            f'state_dir = "{self.state_dir(i)}"',
            *([f"neighbours = {[j for j in self.ids if j != i]}"] if self.all_neighbours else []), "",
            *self._shared_lines(i),
            "[radio]", f"overhead_bytes = {self.overhead_bytes}", "",
        ]
        lines += ["[calibration]", f'approach = "{self.approach}"', f"wand_length_m = {self.wand_length_m!r}"]
        tables: dict[str, list[str]] = {}
        for k, v in self.node_params.items():  # dotted keys: "factors.epoch_s" -> [calibration.factors]
            sec, _, name = k.rpartition(".")
            if sec:
                tables.setdefault(sec, []).append(f"{name} = {_toml_value(v)}")
            else:
                lines.append(f"{name} = {_toml_value(v)}")
        lines.append("")
        for sec, body in tables.items():
            lines += [f"[calibration.{sec}]", *body, ""]
        if i in self.budgets:
            lines += ["[budget]"] + [f"{k} = {_toml_value(v)}" for k, v in self.budgets[i].items()] + [""]
        self.config_path(i).write_text("\n".join(lines))

    def start(self, i: int) -> subprocess.Popen:
        """Daemon i as a process (the star's hub first, if it is not running: the daemon links only to it)."""
        if self.topology == "star" and (self.hub is None or self.hub.poll() is not None):
            self.start_hub()
        log = open(self.out_dir / f"node{i}.log", "ab")  # noqa: SIM115 - owned by the child
        env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        p = subprocess.Popen([sys.executable, "-m", "camnet", "-v", "daemon", "--config", str(self.config_path(i))],
                             stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, env=env)
        log.close()
        self.procs[i] = p
        return p

    def start_hub(self, timeout_s: float = 30.0) -> None:
        """The star's hub, a `camnet router` process, once it listens (the daemons link to it)."""
        log_path = self.out_dir / "router.log"
        log = open(log_path, "ab")  # noqa: SIM115 - owned by the child
        start = log.tell()  # the log is appended to: only this run's lines say it listens
        self.hub = subprocess.Popen([sys.executable, "-m", "camnet", "router", "--listen", self.hub_endpoint()],
                                    stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        log.close()
        deadline = time.monotonic() + timeout_s
        while b"listening on" not in log_path.read_bytes()[start:]:
            if self.hub.poll() is not None or time.monotonic() > deadline:
                self._stop_hub()
                raise CamnetError(f"the hub router did not come up; see {log_path}")
            time.sleep(0.1)

    def start_all(self) -> None:
        for i in self.ids:
            self.start(i)

    def kill(self, i: int, sig: int = signal.SIGKILL) -> None:
        p = self.procs.get(i)
        if p is not None and p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, sig)
            p.wait(timeout=10)

    def stop_all(self, timeout_s: float = 10.0) -> dict[int, int | None]:
        """SIGTERM every daemon (a clean shutdown saves state); SIGKILL what is still there after timeout_s."""
        for p in self.procs.values():
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        codes: dict[int, int | None] = {}
        for i, p in self.procs.items():
            try:
                codes[i] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                codes[i] = None
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        self._stop_hub()
        return codes

    def _stop_hub(self) -> None:
        """The hub goes after the daemons (their last saves and goodbyes still route)."""
        h = self.hub
        if h is None or h.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(h.pid, signal.SIGTERM)
        try:
            h.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(h.pid, signal.SIGKILL)
            h.wait(timeout=10)

    def truth(self):
        from camnet.calib.formats import Calibration, CameraPose
        from camnet.world.scenarios import build_scenario

        sc = build_scenario(self.scenario, self.seed)
        return Calibration(str(self.ids[0]), sc.wand_length_m,
                           {str(i): CameraPose(sc.T_world_cam[c][:3, :3].copy(), sc.T_world_cam[c][:3, 3].copy())
                            for i, c in zip(self.ids, self.cam_ids, strict=True)})

    def logged_observations(self):
        """Every daemon's detections (state_dir/observations.csv), merged: what a central solve would get."""
        import numpy as np

        from camnet.calib.formats import Observations, read_intrinsics, read_observations

        parts, intr = [], {}
        for i in self.ids:
            p = self.state_dir(i) / "observations.csv"
            if p.is_file() and p.stat().st_size > 40:
                parts.append(read_observations(p))
                intr.update(read_intrinsics(self.state_dir(i) / "intrinsics.json"))
        obs = Observations(np.concatenate([o.camera_id for o in parts]), np.concatenate([o.timestamp for o in parts]),
                           np.concatenate([o.uv1 for o in parts]), np.concatenate([o.uv2 for o in parts]))
        return obs.sorted_by_time(), intr


@dataclass
class TrackingNetwork(LocalNetwork):
    """The tracking daemons of the paper's room on loopback: one per camera of ucr3, each a mock PTZ camera
    (`mock://targets`) whose view follows its own emulated VISCA head (`viscaemu://`), the tracker brain taking
    its turns and steering the head (docs/tracking.md, "The daemon")."""

    targets: int = 3
    fps: float = 2.0
    profile: str = "evi-d70"
    tracking: dict = field(default_factory=dict)  # extra [tracking] keys

    def prepare(self) -> None:
        self._write_configs([0, 1, 2])

    def camera_url(self, i: int) -> str:
        return (f"mock://targets?room=ucr3&camera={i}&targets={self.targets}&seed={self.seed}&fps={self.fps}"
                f"&profile={self.profile}{self.extra_url}")

    def write_config(self, i: int) -> None:
        lines = [
            "[node]", f"id = {i}", f'camera = "{self.camera_url(i)}"', f'network = "{self.network}"',
            f'state_dir = "{self.state_dir(i)}"', 'brains = ["track"]', "",
            *self._shared_lines(i),
            "[tracking]", 'cameras = "ucr3"', f'head = "viscaemu://{self.profile}"', f'profile = "{self.profile}"',
            *(f"{k} = {_toml_value(v)}" for k, v in self.tracking.items()), "",
        ]
        self.config_path(i).write_text("\n".join(lines))

    def walkers(self):
        """The people the mock cameras render (camnet.world.rooms.Walkers), for the truth."""
        from camnet.drivers.camera.url import MockTargetsSettings
        from camnet.world.rooms import Walkers

        s = MockTargetsSettings(targets=self.targets, seed=self.seed)
        return Walkers(s.targets, s.duration_s, s.seed, s.walk, s.speed)


def wait_until(pred, timeout_s: float, what: str, detail=None, *, poll_s: float = 0.2):
    """Poll `pred` until it returns something true and return that; after `timeout_s` raise TimeoutError saying
    what was awaited, with `detail()` (how things looked) when given. For the tests, benchmarks and scripts that
    drive local networks of daemons."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(poll_s)
    raise TimeoutError(f"timed out after {timeout_s:.0f} s waiting for {what}" + (f": {detail()}" if detail else ""))


def wait_for_session(net: LocalNetwork, timeout_s: float):
    """An operator client session to daemon 0, once it listens (its interpreter and imports take a while)."""
    from camnet.errors import ConfigError
    from camnet.status import operator_session

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return operator_session([net.endpoint(0)])
        except ConfigError:
            if time.monotonic() > deadline or net.procs[0].poll() is not None:
                raise
            time.sleep(0.3)


def _start_demo_ui(net: LocalNetwork, port: int):
    """`camnet ui` on the demo's network, on its own operator session; on any free port if `port` is taken."""
    from camnet.ui.server import OperatorUi

    try:
        page = OperatorUi(net.network, wait_for_session(net, 30.0), port=port)
    except CamnetError:
        if port == 0:
            raise
        page = OperatorUi(net.network, wait_for_session(net, 30.0), port=0)
    return page.start()


@app.command("demo")
def demo_cmd(
    nodes_scenario: str = typer.Option("ring6", "--scenario", help="Scenario of the mock cameras' shared world "
                                       "(configs/scenarios/; one daemon per camera)."),
    seed: int = typer.Option(0, "--seed", help="Scenario seed."),
    out: Path = typer.Option(None, "--out", "-o", help="Directory for configs, state, logs and calibration.json "
                             "(default: a new temporary directory)."),
    approach: str = typer.Option("p2p", "--approach",
                                 help="p2p or cluster (docs/p2p.md, docs/cluster_calibration.md)."),
    timeout_s: float = typer.Option(120.0, "--timeout", help="Give up waiting for every node to calibrate after "
                                    "this many seconds."),
    settle_s: float = typer.Option(10.0, "--settle", help="Seconds to keep running after all are calibrated "
                                   "(estimates improve)."),
    budget_j_per_hour: float = typer.Option(None, "--budget-j-per-hour",
                                            help="Give every node this radio-power budget."),
    ui: bool = typer.Option(False, "--ui", help="Also serve the operator's web page (camnet ui) and print its "
                            "address; in a terminal the demo then waits for Enter before it stops the daemons."),
    ui_port: int = typer.Option(8470, "--ui-port", help="Port of the page with --ui (taken: any free port)."),
    topology: str = typer.Option("star", "--topology", help="star: every daemon linked to one hub router (a "
                                 "tree, nothing delivered twice); mesh: every daemon linked to every lower id "
                                 "(cycles: duplicates while routes converge, dropped by the daemons)."),
) -> None:
    """A small network of daemons as separate processes, mock cameras of one shared world, real Zenoh on
    loopback: shows the live status while they calibrate, then the result against the ground truth.
    With --ui the same network is shown live in a web page on this machine (docs/ui.md).

    Example: camnet demo --scenario ring6 --out out/demo --ui
    """
    import tempfile

    from rich.console import Console, Group
    from rich.live import Live
    from rich.text import Text

    from camnet.calib.score import score
    from camnet.export import calibration_from_status, write_export
    from camnet.status import guidance, network_calibrated, network_reference, query_status, render_table

    out = out or Path(tempfile.mkdtemp(prefix="camnet-demo-"))
    net = LocalNetwork(out, nodes_scenario, seed, network=f"demo{os.getpid()}", approach=approach,
                       budgets={}, topology=topology)
    net.prepare()
    if budget_j_per_hour is not None:
        net.budgets = {i: {"energy_j_per_hour": budget_j_per_hour} for i in net.ids}
        for i in net.ids:
            net.write_config(i)
    console = Console() if sys.stdout.isatty() else Console(width=170)
    console.print(f"[bold]camnet demo[/bold]: {len(net.ids)} daemons on scenario {nodes_scenario!r}, "
                  f"network {net.network!r}, linked as a {topology}, files in {out}")
    session = None
    snap = None
    page = None
    try:
        net.start_all()
        session = wait_for_session(net, 30.0)
        if ui:
            page = _start_demo_ui(net, ui_port)
            console.print(f"[bold]operator page[/bold]: {page.url}")
        t0 = time.monotonic()
        t_all = None
        with Live(console=console, refresh_per_second=2) as live:
            while True:
                snap = query_status(session, net.network, 2.0)
                n_cal = sum(1 for s in snap["nodes"].values() if s["calibrated"])
                done = network_calibrated(snap, len(net.ids))
                elapsed = time.monotonic() - t0
                head = Text(f"t = {elapsed:5.1f} s: {len(snap['nodes'])}/{len(net.ids)} answering, "
                            f"{n_cal} calibrated" + ("" if page is None else f"; page {page.url}"))
                live.update(Group(head, render_table(snap), *[Text(f"• {g}") for g in guidance(snap)]))
                if done and t_all is None:
                    t_all = elapsed
                if t_all is not None and elapsed - t_all >= settle_s:
                    break
                if elapsed > timeout_s:
                    break
                for i, p in net.procs.items():
                    if p.poll() is not None:
                        raise CamnetError(f"daemon {i} exited with code {p.returncode}; see {out}/node{i}.log")
                time.sleep(1.0)
        console.print()
        if t_all is None:
            console.print(f"[yellow]not every node calibrated within {timeout_s:g} s[/yellow]")
        else:
            console.print(f"all {len(net.ids)} nodes calibrated in the frame of camera {network_reference(snap)}, "
                          f"{t_all:.1f} s after start")
        cal, intr = calibration_from_status(snap, net.wand_length_m)
        write_export(cal, intr, "json", out / "calibration.json")
        if len(cal.cameras) > 1:
            s = score(net.truth(), cal)
            console.print(f"result against ground truth (frame of camera {cal.reference_camera}): "
                          f"translation RMSE {s['translation_rmse_m'] * 1e3:.1f} mm, "
                          f"rotation RMSE {s['rotation_rmse_deg']:.3f}°"
                          + (f", mean NEES {s['mean_nees']:.2f}" if s.get("mean_nees") is not None else "")
                          + f" over {len(cal.cameras)} cameras; calibration in {out / 'calibration.json'}")
            tot = sum(s["traffic"]["bits_received"] for s in snap["nodes"].values())
            dup = sum(s["traffic"]["duplicates_dropped"] for s in snap["nodes"].values())
            console.print(f"traffic: {tot / len(snap['nodes']) / 8e3:.1f} kB received per node "
                          f"(payload + {net.overhead_bytes} B/message overhead), {dup} duplicates dropped")
        if page is not None and sys.stdin.isatty():
            console.print(f"the daemons keep running for the page at {page.url}: press Enter to stop them")
            with contextlib.suppress(EOFError):
                input()
    finally:
        if page is not None:
            page.close()
        if session is not None:
            session.close()
        codes = net.stop_all()
        bad = {i: c for i, c in codes.items() if c != 0}
        if bad:
            console.print(f"[yellow]daemons that did not exit cleanly: {bad}[/yellow]")
