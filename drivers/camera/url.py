"""Camera URLs parsed into typed, frozen settings. Pure: no driver, no device, no heavy import.

Grammar (every option is optional; an unknown scheme or option is an InputError that restates this):

    v4l2:///dev/videoN?width=&height=&fps=&fourcc=&exposure=&gain=&buffers=
    depthai://[mxid-or-ip]?socket=&fps=&resolution=&exposure=&iso=
    file:///path/clip.mp4?loop=&realtime=&fps=
    mock://wand?scenario=&camera=&seed=&fps=&t0=&frames=&width=&height=&exposure=&noise=&clutter=
               &lights=&same_colour_lights=&occlusion=&led1=&led2=&led_radius_m=&bloom=&psf=&realtime=
               &render=&lighting=&led_level=&room_level=&crosstalk=&blooming=&bayer=&jpeg=&rolling_shutter_us=
               &indicators=&blink=&glints=&exit_signs=&screens=&windows=&device=&stall_while=
               &bump_at_s=&bump_deg=&bump_axis=&bump_dx_m=&bump_dy_m=&bump_dz_m=
    mock://board?pattern=&cols=&rows=&square_m=&width=&height=&fx=&k1=&k2=&views=&seed=&noise=
    mock://targets?room=&camera=&seed=&targets=&walk=&speed=&duration_s=&fps=&t0=&frames=&width=&height=
                  &profile=&noise=&marker_radius_m=&marker_height_m=&bodies=&realtime=&device=&stall_while=
    mock://scene?kind=&views=&camera=&seed=&width=&height=&noise=&fps=&t0=&frames=&realtime=&device=&stall_while=
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass
from urllib.parse import parse_qsl, unquote, urlsplit

from camnet.errors import InputError

GRAMMAR = __doc__.split("Grammar", 1)[1].split(":", 1)[1].strip("\n")


def _unquote_path(text: str) -> str:
    """Percent-decoding that leaves printf patterns of image sequences alone: %04d stays %04d (0x04 is a
    control character, never a path's), %20 becomes a space."""
    return re.sub(r"%([0-9A-Fa-f]{2})", lambda m: chr(int(m[1], 16)) if int(m[1], 16) >= 0x20 else m[0], text)


def _bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected 0/1, true/false, yes/no or on/off")


@dataclass(frozen=True)
class V4l2Settings:
    """`v4l2:///dev/video0?width=1280&height=720&fps=60&fourcc=MJPG&exposure=2000&gain=0` (OpenCV V4L2)."""

    device: str = "/dev/video0"
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    fourcc: str | None = None  # e.g. MJPG, YUYV
    exposure: float | None = None  # microseconds; manual exposure (auto exposure off). None = leave as is
    gain: float | None = None  # sensor gain in the driver's units; None = leave as is
    buffers: int = 2  # V4L2 buffer count: few buffers keep latency low

    def validate(self) -> None:
        if self.fourcc is not None and len(self.fourcc) != 4:
            raise ValueError(f"fourcc must be 4 characters (e.g. MJPG, YUYV), found {self.fourcc!r}")
        for name in ("width", "height", "fps", "exposure", "buffers"):
            v = getattr(self, name)
            if v is not None and v <= 0:
                raise ValueError(f"{name} must be > 0, found {v}")


@dataclass(frozen=True)
class DepthaiSettings:
    """`depthai://<mxid or IP>?socket=CAM_A&fps=30&resolution=1280x720&exposure=2000&iso=400`."""

    device_id: str = ""  # empty: the first available device
    socket: str = "CAM_A"  # dai.CameraBoardSocket name
    fps: float = 30.0
    resolution: tuple[int, int] = (1280, 720)
    exposure: float | None = None  # microseconds, manual exposure
    iso: int | None = None  # sensitivity with manual exposure (100..1600); default 400 with exposure

    def validate(self) -> None:
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, found {self.fps}")
        if not self.socket.startswith("CAM_"):
            raise ValueError(f"socket must be a board socket name such as CAM_A, found {self.socket!r}")
        if self.exposure is not None and not 1 <= self.exposure <= 33000:
            raise ValueError(f"exposure must be within 1..33000 microseconds, found {self.exposure}")
        if self.iso is not None and not 100 <= self.iso <= 1600:
            raise ValueError(f"iso must be within 100..1600, found {self.iso}")


@dataclass(frozen=True)
class FileSettings:
    """`file:///data/clip.mp4?loop=1&realtime=1` (OpenCV capture; any container FFmpeg reads)."""

    path: str = ""
    loop: bool = False  # restart at the end instead of ending the stream
    realtime: bool = False  # pace frames at the file's frame rate instead of as fast as possible
    fps: float | None = None  # override the container's frame rate (for timestamps and pacing)

    def validate(self) -> None:
        if not self.path:
            raise ValueError("a path is required: file:///absolute/path/clip.mp4")
        if self.fps is not None and self.fps <= 0:
            raise ValueError(f"fps must be > 0, found {self.fps}")


@dataclass(frozen=True)
class MockWandSettings:
    """`mock://wand?scenario=room12&camera=0&seed=1`: a scenario camera's view of the LED wand."""

    scenario: str = "room12"
    camera: str = "0"
    seed: int = 0
    fps: float | None = None  # default: the scenario's wand.rate_hz
    t0: float = 0.0  # scenario time of frame 0, seconds
    frames: int | None = None  # end the stream after this many frames (default: the scenario's duration)
    end_s: float | None = None  # scenario time at which the stream ends, if before the scenario's end
    width: int | None = None  # render at another size (intrinsics scaled to it)
    height: int | None = None
    exposure: float = 2000.0  # microseconds; motion blur integrates the wand over it
    noise: float = 2.0  # sensor noise, standard deviation in grey levels
    clutter: float = 1.0  # background clutter amount, 0 = flat grey
    lights: int = 6  # other bright lights in the background (white and off-colour)
    same_colour_lights: int = 0  # small lights of the LEDs' own colours (the hard case)
    occlusion: float = 0.0  # probability per LED per frame that it is hidden
    led1: str = "red"
    led2: str = "green"
    led_radius_m: float = 0.012  # radius of the LED's glowing diffuser
    bloom: float = 1.0  # halo strength, 0 = none
    psf: float = 0.8  # lens point-spread function, Gaussian sigma in pixels
    realtime: bool = False  # pace frames at fps on the wall clock (frames that cannot keep up are dropped)
    epoch: float | None = None  # with realtime: frame k is due at Unix time epoch + t0 + k/fps (a shared clock)
    # render=physical (drivers/camera/mock_physical.py): a colour sensor's view, distractors of real rooms
    render: str = "basic"  # basic: LEDs saturate in their own channel | physical: cross-talk, clipping, ISP
    lighting: str = "dark"  # physical: dark = exposure as given | lit = auto-exposed for the room
    led_level: float = 6.0  # physical: an LED core's brightest channel, full wells per ms of exposure
    room_level: float = 0.04  # physical: a white surface, full wells per ms
    crosstalk: float = 1.0  # physical: scale of the LEDs' response in the other colour channels
    blooming: float = 0.15  # physical: share of the charge above full well spilling to neighbours
    bayer: bool = True  # physical: RGGB mosaic and demosaicing
    jpeg: int = 0  # physical: JPEG quality of the delivered frame, 0 = lossless
    rolling_shutter_us: float = 0.0  # physical: readout time from the first row to the last, 0 = global
    indicators: int = 0  # physical: equipment indicator LEDs (red, green, blue, amber)
    blink: float = 0.5  # physical: share of indicator lights that blink
    glints: int = 0  # physical: reflections of the LEDs in glossy surfaces (elongated, moving)
    exit_signs: int = 0  # physical
    screens: int = 0  # physical
    windows: int = 0  # physical
    # faults at the device boundary (docs/drivers.md, "Faults"): files a test creates and removes
    device: str | None = None  # the camera is plugged in while this file exists (a device node's stand-in)
    stall_while: str | None = None  # while this file exists the camera is open but delivers no frame
    # a bumped camera (camnet/world/bump.py): from scenario time bump_at_s on it sees the world from its pose turned
    # by bump_deg about its own axis bump_axis (x tilt, y pan, z roll) and shifted by bump_d*_m in its own frame
    bump_at_s: float | None = None
    bump_deg: float = 0.0
    bump_axis: str = "y"
    bump_dx_m: float = 0.0
    bump_dy_m: float = 0.0
    bump_dz_m: float = 0.0

    def validate(self) -> None:
        if self.bump_axis not in ("x", "y", "z"):
            raise ValueError(f"bump_axis must be x, y or z (the camera's own axes), found {self.bump_axis!r}")
        if self.bump_at_s is None and (self.bump_deg or self.bump_dx_m or self.bump_dy_m or self.bump_dz_m):
            raise ValueError("a bump (bump_deg, bump_d*_m) needs its time: bump_at_s")
        if self.fps is not None and self.fps <= 0:
            raise ValueError(f"fps must be > 0, found {self.fps}")
        if self.render not in ("basic", "physical"):
            raise ValueError(f"render must be basic or physical, found {self.render!r}")
        if self.lighting not in ("dark", "lit"):
            raise ValueError(f"lighting must be dark or lit, found {self.lighting!r}")
        if self.led_level <= 0 or self.room_level <= 0:
            raise ValueError("led_level and room_level must be > 0")
        if min(self.crosstalk, self.blooming, self.rolling_shutter_us) < 0:
            raise ValueError("crosstalk, blooming and rolling_shutter_us must be ≥ 0")
        if not 0 <= self.jpeg <= 100:
            raise ValueError(f"jpeg must be a quality in 0..100 (0 = lossless), found {self.jpeg}")
        if not 0 <= self.blink <= 1:
            raise ValueError(f"blink must be in [0, 1], found {self.blink}")
        if min(self.indicators, self.glints, self.exit_signs, self.screens, self.windows) < 0:
            raise ValueError("indicators, glints, exit_signs, screens and windows must be ≥ 0")
        if (self.width is None) != (self.height is None):
            raise ValueError("give both width and height, or neither")
        if self.width is not None and (self.width < 16 or self.height < 16):
            raise ValueError(f"width and height must be ≥ 16, found {self.width}x{self.height}")
        if min(self.exposure, self.noise, self.clutter, self.bloom, self.psf) < 0:
            raise ValueError("exposure, noise, clutter, bloom and psf must be ≥ 0")
        if not 0 <= self.occlusion < 1:
            raise ValueError(f"occlusion must be in [0, 1), found {self.occlusion}")
        if self.lights < 0 or self.same_colour_lights < 0:
            raise ValueError("lights and same_colour_lights must be ≥ 0")
        if self.led_radius_m <= 0:
            raise ValueError(f"led_radius_m must be > 0, found {self.led_radius_m}")
        if self.frames is not None and self.frames < 0:
            raise ValueError(f"frames must be ≥ 0, found {self.frames}")
        if self.end_s is not None and self.end_s < 0:  # before t0 is an empty stream (a daemon started late)
            raise ValueError(f"end_s must be ≥ 0, found {self.end_s}")


@dataclass(frozen=True)
class MockBoardSettings:
    """`mock://board?pattern=chessboard&cols=9&rows=6`: a calibration board seen at random poses."""

    pattern: str = "chessboard"  # chessboard | charuco
    cols: int = 9  # chessboard: inner corners per row; charuco: squares per row
    rows: int = 6
    square_m: float = 0.03
    width: int = 1280
    height: int = 720
    fx: float = 900.0  # true focal length (fy = fx), pixels
    k1: float = -0.12  # true radial distortion
    k2: float = 0.05
    views: int = 25  # frames in the stream
    seed: int = 0
    noise: float = 1.5

    def validate(self) -> None:
        if self.pattern not in ("chessboard", "charuco"):
            raise ValueError(f"pattern must be chessboard or charuco, found {self.pattern!r}")
        if self.cols < 3 or self.rows < 3:
            raise ValueError(f"cols and rows must be ≥ 3, found {self.cols}x{self.rows}")
        if self.square_m <= 0 or self.fx <= 0 or self.views < 1 or self.noise < 0:
            raise ValueError("square_m, fx and views must be > 0 and noise ≥ 0")


@dataclass(frozen=True)
class MockTargetsSettings:
    """`mock://targets?room=ucr3&camera=0&targets=5`: a PTZ camera of a room watching people walk, each with a
    glowing marker of its own colour; the view follows the head (`MockTargetCamera.follow`)."""

    room: str = "ucr3"  # the paper's three cameras over a 12 m × 12 m floor (camnet.world.rooms)
    camera: int = 0  # which of the room's cameras
    seed: int = 0
    targets: int = 5
    walk: str = "waypoint"  # waypoint | wandering (camnet.world.rooms.WALKS)
    speed: float = 1.0  # walking speed, m/s
    duration_s: float = 600.0  # the walks' length; the stream ends there
    fps: float = 2.0
    t0: float = 0.0  # room time of frame 0, seconds
    frames: int | None = None  # end the stream after this many frames
    width: int = 640
    height: int = 480
    profile: str = "evi-d70"  # the head's PTZ profile: its zoom gives the focal length (configs/ptz)
    noise: float = 2.0  # sensor noise, standard deviation in grey levels
    marker_radius_m: float = 0.08
    marker_height_m: float = 1.8  # a cap light
    bodies: bool = False  # render each walker's body (a figure 1.7 m tall), for the people detector
    realtime: bool = False  # pace frames at fps on the wall clock
    epoch: float | None = None  # with realtime: frame k is due at Unix time epoch + t0 + k/fps (a shared clock)
    device: str | None = None  # as mock://wand's
    stall_while: str | None = None

    def validate(self) -> None:
        if self.room != "ucr3":
            raise ValueError(f"room must be ucr3 (the only room so far), found {self.room!r}")
        if not 0 <= self.camera < 3:
            raise ValueError(f"camera must be 0, 1 or 2 in room ucr3, found {self.camera}")
        if self.walk not in ("waypoint", "wandering"):
            raise ValueError(f"walk must be waypoint or wandering, found {self.walk!r}")
        if self.targets < 0 or self.targets > 64:
            raise ValueError(f"targets must be in 0..64, found {self.targets}")
        for name in ("speed", "duration_s", "fps", "marker_radius_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, found {getattr(self, name)}")
        if self.width < 16 or self.height < 16:
            raise ValueError(f"width and height must be ≥ 16, found {self.width}x{self.height}")
        if self.noise < 0 or self.marker_height_m < 0:
            raise ValueError("noise and marker_height_m must be ≥ 0")
        if self.frames is not None and self.frames < 0:
            raise ValueError(f"frames must be ≥ 0, found {self.frames}")


@dataclass(frozen=True)
class MockSceneSettings:
    """`mock://scene?kind=building&views=6&camera=2&seed=0`: camera `camera` of a textured scene of `views` cameras
    (camnet.world.textured), the scene the vision-graph brain calibrates from."""

    kind: str = "building"  # building | room | courtyard (docs/scenes.md)
    views: int = 6  # the scene's cameras (its layout draws them all: every camera of one network names the same)
    camera: int = 0  # which of them this is
    seed: int = 0
    width: int = 640
    height: int = 480
    noise: float = 2.0  # sensor noise, standard deviation in grey levels (render_view's default)
    fps: float = 1.0  # a static scene: the graph brain takes one image
    t0: float = 0.0  # scenario time of frame 0, seconds
    frames: int | None = None  # end the stream after this many frames (default: endless)
    realtime: bool = False  # pace frames at fps on the wall clock
    epoch: float | None = None  # with realtime: frame k is due at Unix time epoch + t0 + k/fps (a shared clock)
    device: str | None = None  # as mock://wand's
    stall_while: str | None = None

    def validate(self) -> None:
        if self.kind not in ("building", "room", "courtyard"):
            raise ValueError(f"kind must be building, room or courtyard, found {self.kind!r}")
        if self.views < 2:
            raise ValueError(f"views must be ≥ 2, found {self.views}")
        if not 0 <= self.camera < self.views:
            raise ValueError(f"camera must be in 0..views-1 = 0..{self.views - 1}, found {self.camera}")
        if self.seed < 0:
            raise ValueError(f"seed must be ≥ 0, found {self.seed}")
        if self.width < 32 or self.height < 32:
            raise ValueError(f"width and height must be ≥ 32, found {self.width}x{self.height}")
        if self.noise < 0:
            raise ValueError(f"noise must be ≥ 0, found {self.noise}")
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, found {self.fps}")
        if self.frames is not None and self.frames < 0:
            raise ValueError(f"frames must be ≥ 0, found {self.frames}")


Settings = (V4l2Settings | DepthaiSettings | FileSettings | MockWandSettings | MockBoardSettings | MockTargetsSettings
            | MockSceneSettings)


def _convert(text: str, typ: typing.Any, name: str) -> typing.Any:
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(typ) if a is not type(None)]
        if text.strip().lower() in ("", "none", "auto"):
            return None
        return _convert(text, inner[0], name)
    if typ is bool:
        return _bool(text)
    if typ is int:
        return int(text)
    if typ is float:
        v = float(text)
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v
    if typ is str:
        return text
    if origin is tuple:  # "1280x720"
        parts = text.lower().split("x")
        if len(parts) != 2:
            raise ValueError("expected WIDTHxHEIGHT, e.g. 1280x720")
        return (int(parts[0]), int(parts[1]))
    raise TypeError(f"unsupported option type {typ}")


def _build(cls: type, url: str, positional: dict[str, typing.Any], query: str) -> Settings:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    options = [n for n in names if n not in positional]
    kwargs = dict(positional)
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in options:
            raise InputError(f"unknown option {key!r} for {url.split(':', 1)[0]}://; options: "
                             f"{', '.join(options)}\n{GRAMMAR}", where=url)
        try:
            kwargs[key] = _convert(value, hints[key], key)
        except ValueError as e:
            raise InputError(f"option {key}={value!r}: {e}", where=url) from None
    s = cls(**kwargs)
    try:
        s.validate()
    except ValueError as e:
        raise InputError(str(e), where=url) from None
    return s


def parse_camera_url(url: str) -> Settings:
    """URL → typed settings. Raises InputError naming the URL, the option and the grammar."""
    if not isinstance(url, str) or "://" not in url:
        raise InputError(f"expected a camera URL of the form scheme://...; found {url!r}\n{GRAMMAR}", where="url")
    try:
        parts = urlsplit(url)
    except ValueError as e:  # e.g. a bracketed host that is not an IPv6 address
        raise InputError(f"not a URL: {e}\n{GRAMMAR}", where=url) from None
    scheme = parts.scheme.lower()
    if scheme == "v4l2":
        dev = unquote(parts.netloc + parts.path) or "/dev/video0"
        if dev.isdigit():
            dev = f"/dev/video{dev}"
        return _build(V4l2Settings, url, {"device": dev}, parts.query)
    if scheme == "depthai":
        return _build(DepthaiSettings, url, {"device_id": unquote(parts.netloc + parts.path.strip("/"))},
                      parts.query)
    if scheme == "file":
        return _build(FileSettings, url, {"path": _unquote_path(parts.netloc + parts.path)}, parts.query)
    if scheme == "mock":
        kind = (parts.netloc or parts.path.strip("/")).lower()
        if kind == "wand":
            return _build(MockWandSettings, url, {}, parts.query)
        if kind == "board":
            return _build(MockBoardSettings, url, {}, parts.query)
        if kind == "targets":
            return _build(MockTargetsSettings, url, {}, parts.query)
        if kind == "scene":
            return _build(MockSceneSettings, url, {}, parts.query)
        raise InputError(f"unknown mock source {kind!r}; expected mock://wand, mock://board, mock://targets or "
                         f"mock://scene\n{GRAMMAR}", where=url)
    raise InputError(f"unknown camera scheme {parts.scheme!r}; expected v4l2, depthai, file or mock\n{GRAMMAR}",
                     where=url)
