"""The daemon's tracking part (docs/daemon.md, "Tracking"): the tracking cameras' models, the camera's PTZ head
over VISCA, and per image the frame → detections (coloured markers, or people) → the tracker brain, the brain's
head commands → the head.

Glue only: the tracker brain (camnet.tracking.tracker) decides everything; a marker detection carries its
colour as the target's identity, a person's has none (the tracker associates). Every tracking daemon builds the same
`ControlSetup` from the same cameras description (`cameras = "ucr3"`, the room `mock://targets` renders, or a
`camnet.ptz_cameras/1` JSON file), so their turns plan with the same models. Inside camnet a head's zoom is the
focal length in pixels (the value's search spaces zoom geometrically); the head's profile converts it to and from
its raw zoom units here, at the device boundary.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from camnet.brain import HeadCommand
from camnet.errors import CamnetError, ConfigError, DeviceError
from camnet.tracking.control import PtzLimits, SearchParams
from camnet.tracking.ptz_model import PtzCameraModel
from camnet.tracking.tracker import TargetDetections, TrackerConfig, TrackerNode
from camnet.tracking.turns import ControlSetup, TurnConfig
from camnet.tracking.value import ValueParams
from camnet.tracking.views import PtzSetting, TargetCamera

log = logging.getLogger("camnet.daemon")

CAMERAS_FORMAT = "camnet.ptz_cameras/1"
DETECTORS = ("markers", "people")
HEAD_FAILURES_TO_REOPEN = 2  # failed requests in a row that close the head's port (each already retried by the driver)
TRACK_LOG_HEADER = ("t_capture_s,cycle,reached_pan_deg,reached_tilt_deg,reached_focal_px,"
                    "commanded_pan_deg,commanded_tilt_deg,commanded_focal_px,detections,tracks\n")


@dataclass(frozen=True)
class TrackingConfig:
    """The `[tracking]` table of a daemon config (docs/daemon.md, "Tracking")."""

    cameras: str = "ucr3"  # the tracking cameras: "ucr3" (mock://targets' room) or a camnet.ptz_cameras/1 file
    head: str | None = None  # the VISCA head's port URL; None: a fixed camera at its start setting
    profile: str = "evi-d70"  # the head's PTZ profile (configs/ptz): its axes' ranges and its zoom's focal lengths
    address: int = 1  # the head's VISCA address on its line
    steer: bool = True  # take turns at choosing the settings and command the head (False: track only)
    image_period_s: float = 1.0  # one image per period goes to the tracker (the paper's 1 image/s)
    sigma_px: float = 2.0  # the marker detector's pixel noise floor
    size_fraction: float = 0.1  # and its part proportional to the target's image (docs/tracking.md)
    marker_height_m: float = 1.8  # the markers' height above the floor (mock://targets' cap lights)
    detect: str = "markers"  # "markers" (coloured lights: each colour a target's identity) or "people" (HOG)
    plan_s: float = TurnConfig.plan_s
    max_turns: int = TurnConfig.max_turns

    def validate(self, where: str) -> None:
        checks = [("image_period_s", self.image_period_s > 0), ("sigma_px", self.sigma_px > 0),
                  ("size_fraction", self.size_fraction >= 0), ("plan_s", 0 < self.plan_s < self.image_period_s),
                  ("max_turns", self.max_turns >= 1), ("address", 1 <= self.address <= 7),
                  ("detect", self.detect in DETECTORS)]
        bad = [k for k, ok in checks if not ok]
        if bad:
            raise ConfigError(f"tracking.{bad[0]} out of range: {getattr(self, bad[0])!r}"
                              + (" (must be below tracking.image_period_s)" if bad[0] == "plan_s" else "")
                              + (f" (one of {', '.join(DETECTORS)})" if bad[0] == "detect" else ""),
                              where=where)
        if self.steer and self.head is None:
            raise ConfigError("tracking.steer = true needs tracking.head (the VISCA port URL, e.g. /dev/ttyUSB0 or "
                              "viscaemu://evi-d70 for an emulated head); set steer = false to track with a fixed "
                              "camera", where=where)


@dataclass
class CameraSpec:
    """One tracking camera: where its head stands and how it is mounted, its image, its head's profile."""

    T_world_base: np.ndarray
    width_px: int
    height_px: int
    profile: object  # PtzProfile


def load_cameras(cameras: str, default_profile: str, width_px: int, height_px: int) -> dict[int, CameraSpec]:
    """The tracking cameras by node id: the built-in room "ucr3" (every head of `default_profile`, images of this
    camera's size) or a camnet.ptz_cameras/1 JSON file."""
    from camnet.drivers.ptz.profiles import load_profile

    if cameras == "ucr3":
        from camnet.world.rooms import ucr3_ptz_models

        prof = load_profile(default_profile)
        return {i: CameraSpec(np.asarray(m.T_world_base, float), width_px, height_px, prof)
                for i, m in enumerate(ucr3_ptz_models(lambda f: f, width_px, height_px))}
    p = Path(cameras)
    if not p.is_file():
        raise ConfigError("tracking cameras: not \"ucr3\" and no such file", where=str(p))
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ConfigError(f"tracking cameras file unreadable: {e}", where=str(p)) from None
    if not isinstance(d, dict) or d.get("format") != CAMERAS_FORMAT or not isinstance(d.get("cameras"), dict):
        raise ConfigError(f"not a {CAMERAS_FORMAT} file (expected {{\"format\": \"{CAMERAS_FORMAT}\", "
                          "\"cameras\": {\"<node id>\": {...}}})", where=str(p))
    out = {}
    for key, c in d["cameras"].items():
        where = f"{p}: cameras.{key}"
        try:
            T = np.asarray(c["T_world_base"], float)
            spec = CameraSpec(T, int(c["width_px"]), int(c["height_px"]),
                              load_profile(c.get("profile", default_profile)))
            node = int(key)
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"needs T_world_base (4×4), width_px, height_px and optionally profile: {e}",
                              where=where) from None
        if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
            raise ConfigError("T_world_base must be a 4×4 rigid transform", where=where)
        out[node] = spec
    if not out:
        raise ConfigError("the cameras file lists no camera", where=str(p))
    return out


def _limits(prof, width_px: int) -> PtzLimits:
    z = prof.zoom
    return PtzLimits((math.radians(prof.pan.min_deg), math.radians(prof.pan.max_deg)),
                     (math.radians(prof.tilt.min_deg), math.radians(prof.tilt.max_deg)),
                     (z.focal_px(z.min_units, width_px), z.focal_px(z.max_optical_units, width_px)))


class TrackingPart:
    """The tracking glue of one daemon: builds the brain, feeds it one image per period, steers the head."""

    def __init__(self, node_id: int, config: TrackingConfig, camera, state_dir: Path, *, backoff=None,
                 monotonic=None, clock=None) -> None:
        import time

        from camnet.daemon_devices import Backoff

        self.node_id = node_id
        self.cfg = config
        w, h = camera.resolution
        self.specs = load_cameras(config.cameras, config.profile, w, h)
        if node_id not in self.specs:
            raise ConfigError(f"node {node_id} is not one of the tracking cameras ({sorted(self.specs)})",
                              where="tracking.cameras")
        self.cameras = {i: TargetCamera(PtzCameraModel(s.T_world_base, s.width_px, s.height_px, lambda f: float(f)),
                                        sigma_px=config.sigma_px,
                                        target_height_m=0.0 if config.detect == "people" else config.marker_height_m,
                                        size_fraction=config.size_fraction)
                        for i, s in self.specs.items()}
        self.limits = {i: _limits(s.profile, s.width_px) for i, s in self.specs.items()}
        widest = {i: PtzSetting(0.0, 0.0, lim.zoom[0]) for i, lim in self.limits.items()}
        self.start = {i: self.limits[i].clip(s) for i, s in widest.items()}
        self.value = ValueParams()
        self.control = None
        if config.steer:
            self.control = ControlSetup(self.cameras, self.limits, self.start, self.value,
                                        SearchParams(), TurnConfig(plan_s=config.plan_s, max_turns=config.max_turns))
        self.tracker_config = TrackerConfig(image_period_s=config.image_period_s)
        self.profile = self.specs[node_id].profile
        self.width_px = w
        self.camera = camera
        self.ptz = None
        self.last_cycle: int | None = None
        self.commanded: dict[float, PtzSetting] = {}  # for_capture_s → the setting commanded for that image
        self.head_errors = 0
        # the head's link (docs/daemon.md, "Faults"): reopened after a port failure or HEAD_FAILURES_TO_REOPEN
        # failed requests in a row, on the backoff's schedule
        self.head_state: str | None = None if config.head is None else "ok"
        self.head_reconnects = 0
        self.head_open_failures = 0
        self.head_last_error: str | None = None
        self._head_failures = 0  # failed requests in a row
        self._backoff = backoff or Backoff(0.5, 30.0)
        self._monotonic = monotonic or time.monotonic
        self._clock = clock  # the brain's events' clock (the shared clock): a turn's search ends by the deadline
        self._t_retry: float | None = None
        self._last_head = None  # the head's last reading (a mock camera renders through it while the head is down)
        self.last_reached: PtzSetting | None = None
        self.last_command: HeadCommand | None = None
        if config.detect == "people":
            from camnet.vision.people import PeopleDetector

            self.detector = PeopleDetector()
        else:
            from camnet.vision.markers import MarkerDetector

            self.detector = MarkerDetector()
        self._log_path = state_dir / "track.csv"
        self._log = None

    # -- set-up ---------------------------------------------------------------------------------------
    def open(self) -> None:
        if self.cfg.head is not None:
            from camnet.drivers.ptz.visca_serial import ViscaPtz

            self.ptz = ViscaPtz(self.cfg.head, self.profile, address=self.cfg.address)
            if hasattr(self.camera, "follow"):  # a mock PTZ camera renders through the head it is mounted on
                self.camera.follow(self._head_reading)
        from camnet.daemon_devices import open_log

        self._log = open_log(self._log_path, TRACK_LOG_HEADER)

    def attach_camera(self, camera) -> None:
        """A reopened camera: a mock PTZ camera renders through the head again."""
        self.camera = camera
        if self.cfg.head is not None and hasattr(camera, "follow"):
            camera.follow(self._head_reading)

    # -- the head's link ------------------------------------------------------------------------------
    def _head_reading(self):
        """A mock PTZ camera's view of its head (on the camera's thread): read through the driver; while the
        head's link is down or a read fails, the last reading (the head stays where it was)."""
        from camnet.drivers.camera.mock_targets import driver_head

        ptz = self.ptz
        if ptz is not None:
            try:
                self._last_head = driver_head(ptz)()
            except CamnetError:
                if self._last_head is None:
                    raise
        if self._last_head is None:
            raise DeviceError("the head has not been read yet")
        return self._last_head

    def _head_failed(self, e: CamnetError) -> None:
        """A request failed: counted; the port failing, or HEAD_FAILURES_TO_REOPEN failures in a row (a silent
        head, a garbled line), close the port, which `maintain` reopens on the backoff's schedule."""
        self.head_errors += 1
        self.head_last_error = str(e)
        self._head_failures += 1
        if self.ptz is None or not (isinstance(e, DeviceError) or self._head_failures >= HEAD_FAILURES_TO_REOPEN):
            return
        ptz, self.ptz = self.ptz, None
        try:
            ptz.close()
        except Exception as e2:  # a vanished port may fail to close: it is gone either way
            log.debug("head close after failure: %s", e2)
        self.head_state = "reconnecting"
        self._t_retry = self._monotonic() + self._backoff.next_s()
        log.warning("PTZ head %s closed (%s); reopening with backoff", self.cfg.head, e)

    def maintain(self) -> str | None:
        """Reopen a closed head when its retry is due (at the daemon's ticks); the reopened port must answer a
        position inquiry. Returns the error text of a failed reopen."""
        if self.cfg.head is None or self.ptz is not None or self._monotonic() < (self._t_retry or 0.0):
            return None
        from camnet.drivers.ptz.visca_serial import ViscaPtz

        ptz = None
        try:
            ptz = ViscaPtz(self.cfg.head, self.profile, address=self.cfg.address)
            ptz.position()
        except CamnetError as e:
            if ptz is not None:
                ptz.close()
            self.head_open_failures += 1
            self.head_last_error = f"reopen failed: {e}"
            self._t_retry = self._monotonic() + self._backoff.next_s()
            return f"head reopen failed: {e}"
        self.ptz, self.head_state, self._t_retry, self._head_failures = ptz, "ok", None, 0
        self.head_reconnects += 1
        self._backoff.reset()
        log.info("PTZ head %s reopened (reconnect %d)", self.cfg.head, self.head_reconnects)
        return None

    def brain(self, saved: dict | None) -> TrackerNode:
        cam = self.cameras[self.node_id]
        if saved is not None:
            return TrackerNode.restore(saved, cam, self.control, clock=self._clock)
        return TrackerNode(self.node_id, cam, len(self.cameras), self.tracker_config, self.control, clock=self._clock)

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None
        if self.ptz is not None:
            self.ptz.close()
            self.ptz = None

    # -- images ---------------------------------------------------------------------------------------
    def image(self, frame, t_capture_s: float, now_s: float, tracks: int) -> TargetDetections | None:
        """The tracker's event for a frame that is the image of a new period, else None."""
        T = self.cfg.image_period_s
        k = round(t_capture_s / T)
        if (self.last_cycle is not None and k <= self.last_cycle) or abs(t_capture_s - k * T) > 0.25 * T:
            return None  # this period's image went already, or the frame lies between two periods' instants
        self.last_cycle = k
        reached = self._reached(frame)
        det = self.detector.detect(frame.image)
        uv = np.asarray(det.uv, float).reshape(-1, 2)
        self.last_reached = reached
        cmd = self.commanded.pop(round(k * T, 6), None)
        self.commanded = {t: s for t, s in self.commanded.items() if t > k * T}
        if self._log is not None:
            c = ["", "", ""] if cmd is None else [f"{math.degrees(cmd.pan_rad):.4f}",
                                                  f"{math.degrees(cmd.tilt_rad):.4f}", f"{cmd.zoom:.2f}"]
            self._log.write(f"{t_capture_s:.6f},{k},{math.degrees(reached.pan_rad):.4f},"
                            f"{math.degrees(reached.tilt_rad):.4f},{reached.zoom:.2f},{','.join(c)},{len(uv)},"
                            f"{tracks}\n")
        labels = np.asarray(det.colour, int).reshape(-1) if self.cfg.detect == "markers" else None
        return TargetDetections(now_s, t_capture_s, reached, uv, labels)

    def _reached(self, frame) -> PtzSetting:
        """The head's setting when the frame was taken: the mock camera's reading at its render, else the head's
        inquiries now (a real camera's frame is a few ms old), else the fixed start setting."""
        head = frame.meta.get("head") if frame.meta else None
        if head is None and self.cfg.head is not None:
            if self.ptz is None:
                raise DeviceError("head not connected (reconnecting): the image's setting is unknown")
            try:
                p = self.ptz.position()
                head = (p.pan_deg, p.tilt_deg, self.ptz.zoom_units())
            except CamnetError as e:
                self._head_failed(e)
                raise DeviceError(f"head inquiry failed: {e}") from None
            self._head_failures = 0
        if head is None:
            return self.start[self.node_id]
        pan_deg, tilt_deg, units = head
        return PtzSetting(math.radians(pan_deg), math.radians(tilt_deg),
                          self.profile.zoom.focal_px(units, self.width_px))

    # -- the head -------------------------------------------------------------------------------------
    def command(self, cmd: HeadCommand) -> None:
        """Send the brain's setting to the head (the moves run while the next image is awaited)."""
        s = self.limits[self.node_id].clip(PtzSetting(cmd.pan_rad, cmd.tilt_rad, cmd.zoom))
        self.last_command = cmd
        self.commanded[round(cmd.for_capture_s, 6)] = s
        if self.ptz is None:
            return  # no head, or its link is down (head_state): the brain's setting is not applied
        try:
            self.ptz.goto(math.degrees(s.pan_rad), math.degrees(s.tilt_rad), wait=False)
            self.ptz.zoom_to(focal_px=s.zoom, image_width_px=self.width_px, wait=False)
        except CamnetError as e:
            self._head_failed(e)
            raise DeviceError(f"head command failed: {e}") from None
        self._head_failures = 0

    def serving(self, tracks: dict) -> dict:
        """What the camera serves at its last image's setting: the tracks in its view and their height in pixels;
        "imaging" the tallest when it is within the imaging band (ValueParams' r̄_px − σ_r_px or more), else
        "tracking"."""
        s = self.last_reached
        if s is None or not tracks:
            return {"in_view": {}, "serving": "tracking", "imaging": None}
        cam = self.cameras[self.node_id]
        ids = sorted(tracks)
        x = np.array([tracks[t].est.x for t in ids])
        proj = cam.project(s, x)
        seen = proj.in_front & proj.camera.in_image(proj.uv_px)
        px = cam.size_px(proj)
        in_view = {int(t): float(p) for t, p, ok in zip(ids, px, seen, strict=True) if ok}
        v = self.value
        best = max(in_view, key=in_view.get, default=None)
        imaging = best if best is not None and in_view[best] >= v.r_bar_px - v.sigma_r_px else None
        return {"in_view": in_view, "serving": "tracking" if imaging is None else "imaging", "imaging": imaging}

    def status(self) -> dict:
        def deg(s: PtzSetting | None):
            return None if s is None else {"pan_deg": math.degrees(s.pan_rad), "tilt_deg": math.degrees(s.tilt_rad),
                                           "focal_px": s.zoom}

        c = self.last_command
        return {"head": self.cfg.head, "profile": self.profile.name, "steer": self.cfg.steer,
                "image_period_s": self.cfg.image_period_s, "cameras": sorted(self.cameras),
                "reached": deg(self.last_reached),
                "commanded": None if c is None else deg(PtzSetting(c.pan_rad, c.tilt_rad, c.zoom)),
                "head_errors": self.head_errors, "head_state": self.head_state,
                "head_reconnects": self.head_reconnects, "head_open_failures": self.head_open_failures,
                "head_last_error": self.head_last_error}
