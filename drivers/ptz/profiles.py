"""PTZ camera profiles: per-model VISCA variants, ranges, units, speeds and zoom optics (configs/ptz/*.toml).

The API speaks degrees, degrees per second, horizontal field of view and focal length in pixels; a profile
converts to and from the raw VISCA units. camnet's angle convention (docs/ptz.md): +pan_deg turns the camera
to the right seen from behind it, +tilt_deg turns it up; ``pan.sign`` maps that to the model's unit sign.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from camnet.errors import ConfigError
from camnet.packaged import packaged_file, packaged_names

# CAM_VersionInq ids with a source (visca.md §1.1): Sony FCB manuals give vendor 0020 (FCB-EV7500 = 0467);
# obs-ptz maps vendor 0001 to Sony (BRC-300 = 0001:040F, SRG-120DH = 0001:0511) and lists BirdDog and AVer.
VENDOR_NAMES: dict[int, str] = {0x0001: "Sony", 0x0020: "Sony", 0x0109: "BirdDog", 0x2574: "AVer"}
MODEL_NAMES: dict[tuple[int, int], str] = {
    (0x0001, 0x040F): "BRC-300",
    (0x0001, 0x0511): "SRG-120DH",
    (0x0020, 0x0467): "FCB-EV7500",
}


def describe_ids(vendor_id: int, model_id: int) -> str:
    """``vendor 0001 (Sony) model 040F (BRC-300)``; names only where a source gives them."""
    vendor = VENDOR_NAMES.get(vendor_id)
    model = MODEL_NAMES.get((vendor_id, model_id))
    return (
        f"vendor {vendor_id:04X}{f' ({vendor})' if vendor else ''} model {model_id:04X}{f' ({model})' if model else ''}"
    )


@dataclass(frozen=True)
class AxisProfile:
    min_units: int
    max_units: int
    deg_per_unit: float
    sign: int
    speed_min: int
    speed_max: int
    speed_deg_s: tuple[float, ...]  # index i -> speed byte speed_min + i
    accel_deg_s2: float

    def units_from_deg(self, deg: float) -> int:
        return round(self.sign * deg / self.deg_per_unit)

    def deg_from_units(self, units: int) -> float:
        return self.sign * units * self.deg_per_unit

    @property
    def min_deg(self) -> float:
        return min(self.deg_from_units(self.min_units), self.deg_from_units(self.max_units))

    @property
    def max_deg(self) -> float:
        return max(self.deg_from_units(self.min_units), self.deg_from_units(self.max_units))

    def speed_for_byte(self, speed_byte: int) -> float:
        """deg/s for a speed byte (clamped into the model's range)."""
        i = min(max(speed_byte, self.speed_min), self.speed_max) - self.speed_min
        return self.speed_deg_s[i]

    def byte_for_speed(self, speed_deg_s: float | None) -> int:
        """The fastest speed byte not faster than ``speed_deg_s`` (None = the maximum), at least speed_min."""
        if speed_deg_s is None:
            return self.speed_max
        best = self.speed_min
        for i, v in enumerate(self.speed_deg_s):
            if v <= speed_deg_s + 1e-9:
                best = self.speed_min + i
        return best


@dataclass(frozen=True)
class ZoomProfile:
    min_units: int
    max_optical_units: int
    max_units: int
    hfov_wide_deg: float
    image_width_px: int
    optical_units: tuple[int, ...]
    optical_magnification: tuple[float, ...]
    digital_units: tuple[int, ...]
    digital_magnification: tuple[float, ...]
    wide_to_tele_s: tuple[float, float]  # full optical travel time at variable speed 0 and speed_max
    speed_max: int

    def magnification(self, zoom_units: int | float) -> float:
        """Total magnification (optical × digital) at a zoom position, piecewise-linear in the tables."""
        z = float(min(max(zoom_units, self.min_units), self.max_units))
        m = float(np.interp(min(z, self.max_optical_units), self.optical_units, self.optical_magnification))
        if z > self.max_optical_units and self.digital_units:
            m *= float(np.interp(z, self.digital_units, self.digital_magnification))
        return m

    def hfov_deg(self, zoom_units: int | float) -> float:
        half = math.radians(self.hfov_wide_deg) / 2
        return math.degrees(2 * math.atan(math.tan(half) / self.magnification(zoom_units)))

    def focal_px(self, zoom_units: int | float, image_width_px: int | None = None) -> float:
        """Focal length in pixels for an image ``image_width_px`` wide (default: the profile's width)."""
        w = self.image_width_px if image_width_px is None else image_width_px
        return (w / 2) / math.tan(math.radians(self.hfov_deg(zoom_units)) / 2)

    def units_for_magnification(self, m: float) -> int:
        """Inverse of :meth:`magnification` (tables are monotonic)."""
        m_opt_max = self.optical_magnification[-1]
        if m <= m_opt_max or not self.digital_units:
            m = min(max(m, self.optical_magnification[0]), m_opt_max)
            return round(float(np.interp(m, self.optical_magnification, self.optical_units)))
        m_dig = min(m / m_opt_max, self.digital_magnification[-1])
        return round(float(np.interp(m_dig, self.digital_magnification, self.digital_units)))

    def units_for_hfov(self, hfov_deg: float) -> int:
        if not 0 < hfov_deg < 180:
            raise ConfigError(
                f"horizontal field of view must be in (0, 180) degrees, got {hfov_deg}", where="--hfov-deg"
            )
        m = math.tan(math.radians(self.hfov_wide_deg) / 2) / math.tan(math.radians(hfov_deg) / 2)
        return self.units_for_magnification(m)

    def units_for_focal_px(self, focal_px: float, image_width_px: int | None = None) -> int:
        w = self.image_width_px if image_width_px is None else image_width_px
        return self.units_for_hfov(math.degrees(2 * math.atan((w / 2) / focal_px)))

    def rate_units_s(self, speed: int | None) -> float:
        """Zoom drive rate (units/s) at variable speed 0..speed_max (None = standard speed = the middle)."""
        p = self.speed_max // 2 if speed is None else min(max(speed, 0), self.speed_max)
        slow, fast = self.wide_to_tele_s
        # travel time interpolated geometrically between the slowest and fastest speeds
        t = slow * (fast / slow) ** (p / self.speed_max)
        return (self.max_optical_units - self.min_units) / t


@dataclass(frozen=True)
class PtzProfile:
    name: str
    description: str
    pan_nibbles: int
    single_speed: bool
    reject_zero_speed: bool
    vendor_id: int
    model_id: int
    rom_version: int
    max_socket: int
    baud: int
    command_spacing_s: float
    inquiry_spacing_s: float
    ack_timeout_s: float
    processing_latency_s: float
    pan: AxisProfile
    tilt: AxisProfile
    zoom: ZoomProfile
    focus_min_units: int
    focus_max_units: int
    source: str = ""
    # version-inquiry ids a source gives for this model (empty: none known); vendor_id/model_id above are what
    # the emulator answers and may be estimates
    known_vendor_ids: tuple[int, ...] = ()
    known_model_ids: tuple[tuple[int, int], ...] = ()

    def move_time_s(self, dpan_deg: float, dtilt_deg: float, pan_speed_byte: int, tilt_speed_byte: int) -> float:
        """Time of a trapezoidal move (ideal, ignoring the camera's own latency): the slower axis."""

        def axis(d: float, ax: AxisProfile, sb: int) -> float:
            v, a, d = ax.speed_for_byte(sb), ax.accel_deg_s2, abs(d)
            if d <= v * v / a:  # triangular profile
                return 2 * math.sqrt(d / a)
            return d / v + v / a

        return max(axis(dpan_deg, self.pan, pan_speed_byte), axis(dtilt_deg, self.tilt, tilt_speed_byte))


def profile_names() -> list[str]:
    """The packaged profiles (configs/ptz/)."""
    return packaged_names("ptz")


def _get(d: dict[str, Any], key: str, typ: type | tuple[type, ...], where: str) -> Any:
    if key not in d:
        raise ConfigError(f"missing key '{key}'", where=where)
    v = d[key]
    if isinstance(typ, tuple) and float in typ and isinstance(v, int) and not isinstance(v, bool):
        v = float(v) if _finite(v) else math.inf
    if not isinstance(v, typ) or (isinstance(v, bool) and typ is not bool):
        raise ConfigError(f"key '{key}' must be {typ}, got {v!r}", where=where)
    if isinstance(v, float) and not math.isfinite(v):
        raise ConfigError(f"key '{key}' must be finite, got {v!r}", where=where)
    return v


def _opt(d: dict[str, Any], key: str, typ: type | tuple[type, ...], default: Any, where: str) -> Any:
    """An optional key: its default when absent, else checked like a required one."""
    return _get(d, key, typ, where) if key in d else default


def _finite(x: float) -> bool:
    """math.isfinite without its OverflowError on an integer beyond the float range (TOML allows any size)."""
    return abs(x) < 2**1023 if isinstance(x, int) else math.isfinite(x)


def _floats(v: Any, where: str) -> tuple[float, ...]:
    v = _list(v, where)
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) or not _finite(x) for x in v):
        raise ConfigError(f"expected a list of finite numbers, got {v!r:.80}", where=where)
    return tuple(float(x) for x in v)


def _list(v: Any, where: str) -> list:
    if not isinstance(v, list):
        raise ConfigError(f"expected a list, got {v!r}", where=where)
    return v


def _ints(v: Any, where: str, length: int | None = None) -> list[int]:
    v = _list(v, where)
    if any(not isinstance(x, int) or isinstance(x, bool) for x in v) or (length is not None and len(v) != length):
        raise ConfigError(f"expected a list of {length or 'any number of'} integers, got {v!r}", where=where)
    return v


def _axis(d: dict[str, Any], where: str) -> AxisProfile:
    num = (int, float)
    ax = AxisProfile(
        min_units=_get(d, "min_units", int, where),
        max_units=_get(d, "max_units", int, where),
        deg_per_unit=_get(d, "deg_per_unit", num, where),
        sign=_opt(d, "sign", int, 1, where),
        speed_min=_get(d, "speed_min", int, where),
        speed_max=_get(d, "speed_max", int, where),
        speed_deg_s=_floats(_get(d, "speed_deg_s", list, where), f"{where}.speed_deg_s"),
        accel_deg_s2=_get(d, "accel_deg_s2", num, where),
    )
    if ax.sign not in (1, -1):
        raise ConfigError(f"sign must be 1 or -1, got {ax.sign}", where=f"{where}.sign")
    if len(ax.speed_deg_s) != ax.speed_max - ax.speed_min + 1:
        raise ConfigError(
            f"speed_deg_s needs {ax.speed_max - ax.speed_min + 1} entries (speed_min..speed_max), "
            f"got {len(ax.speed_deg_s)}",
            where=f"{where}.speed_deg_s",
        )
    if any(b < a for a, b in zip(ax.speed_deg_s, ax.speed_deg_s[1:], strict=False)) or ax.speed_deg_s[0] <= 0:
        raise ConfigError("speed_deg_s must be positive and not decrease", where=f"{where}.speed_deg_s")
    if not ax.min_units < 0 < ax.max_units or ax.deg_per_unit <= 0 or ax.accel_deg_s2 <= 0:
        raise ConfigError("need min_units < 0 < max_units, deg_per_unit > 0, accel_deg_s2 > 0", where=where)
    return ax


def load_profile(name_or_path: str | Path) -> PtzProfile:
    """Load a profile by name (``evi-d70``), one of the packaged configs/ptz/, or from a .toml path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = packaged_file("ptz", f"{name_or_path}.toml")
        if not path.is_file():
            raise ConfigError(
                f"unknown PTZ model '{name_or_path}'; expected one of {profile_names()} (configs/ptz/) or a .toml path",
                where="--model",
            )
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:  # TOMLDecodeError, UnicodeDecodeError, an integer past the digit limit
        raise ConfigError(f"cannot read PTZ profile: {e}", where=str(path)) from None
    w = str(path)
    for sec in ("visca", "pan", "tilt", "zoom", "focus"):
        if not isinstance(raw.get(sec), dict):
            raise ConfigError(f"missing table [{sec}]", where=w)
    v, z, f = raw["visca"], raw["zoom"], raw["focus"]
    num = (int, float)
    zoom = ZoomProfile(
        min_units=_get(z, "min_units", int, f"{w}:zoom"),
        max_optical_units=_get(z, "max_optical_units", int, w),
        max_units=_get(z, "max_units", int, f"{w}:zoom"),
        hfov_wide_deg=_get(z, "hfov_wide_deg", num, w),
        image_width_px=_get(z, "image_width_px", int, f"{w}:zoom"),
        optical_units=tuple(_ints(_get(z, "optical_units", list, f"{w}:zoom"), f"{w}:zoom.optical_units")),
        optical_magnification=_floats(_get(z, "optical_magnification", list, f"{w}:zoom"),
                                      f"{w}:zoom.optical_magnification"),
        digital_units=tuple(_ints(z.get("digital_units", []), f"{w}:zoom.digital_units")),
        digital_magnification=_floats(z.get("digital_magnification", []), f"{w}:zoom.digital_magnification"),
        wide_to_tele_s=_floats(_get(z, "wide_to_tele_s", list, f"{w}:zoom"), f"{w}:zoom.wide_to_tele_s"),
        speed_max=_opt(z, "speed_max", int, 7, f"{w}:zoom"),
    )
    if (
        len(zoom.optical_units) != len(zoom.optical_magnification)
        or len(zoom.optical_units) < 2
        or len(zoom.digital_units) != len(zoom.digital_magnification)
    ):
        raise ConfigError(
            "zoom tables: *_units and *_magnification need the same length (>= 2 optical)", where=f"{w}:zoom"
        )
    if list(zoom.optical_units) != sorted(zoom.optical_units) or zoom.optical_units[-1] != zoom.max_optical_units:
        raise ConfigError("zoom.optical_units must increase and end at max_optical_units", where=f"{w}:zoom")
    p = PtzProfile(
        name=str(raw.get("name", Path(path.name).stem)),
        description=str(raw.get("description", "")),
        pan_nibbles=_get(v, "pan_nibbles", int, f"{w}:visca"),
        single_speed=_opt(v, "single_speed", bool, False, f"{w}:visca"),
        reject_zero_speed=_opt(v, "reject_zero_speed", bool, False, f"{w}:visca"),
        vendor_id=_get(v, "vendor_id", int, f"{w}:visca"),
        model_id=_get(v, "model_id", int, f"{w}:visca"),
        rom_version=_opt(v, "rom_version", int, 0, f"{w}:visca"),
        max_socket=_opt(v, "max_socket", int, 2, f"{w}:visca"),
        baud=_opt(v, "baud", int, 9600, f"{w}:visca"),
        command_spacing_s=_opt(v, "command_spacing_s", num, 0.0, f"{w}:visca"),
        inquiry_spacing_s=_opt(v, "inquiry_spacing_s", num, 0.0, f"{w}:visca"),
        ack_timeout_s=_opt(v, "ack_timeout_s", num, 0.2, f"{w}:visca"),
        processing_latency_s=_opt(v, "processing_latency_s", num, 0.0, f"{w}:visca"),
        pan=_axis(raw["pan"], f"{w}:pan"),
        tilt=_axis(raw["tilt"], f"{w}:tilt"),
        zoom=zoom,
        focus_min_units=_get(f, "min_units", int, f"{w}:focus"),
        focus_max_units=_get(f, "max_units", int, w),
        source=w,
        known_vendor_ids=tuple(_ints(v.get("known_vendor_ids", []), f"{w}:visca.known_vendor_ids")),
        known_model_ids=tuple(
            tuple(_ints(pair, f"{w}:visca.known_model_ids", length=2))
            for pair in _list(v.get("known_model_ids", []), f"{w}:visca.known_model_ids")
        ),
    )
    if p.pan_nibbles not in (4, 5):
        raise ConfigError(f"visca.pan_nibbles must be 4 or 5, got {p.pan_nibbles}", where=f"{w}:visca")
    return p


@dataclass(frozen=True)
class VersionFit:
    """What a CAM_VersionInq answer says about a profile, from ids with a source only."""

    fits: tuple[str, ...]  # profiles a source gives these ids for
    conflict: str | None  # why the ids contradict the profile; None: no contradiction known
    unknown: str | None  # "no profile known for vendor .. model .." when no source ties them to a profile


def version_fit(profile: PtzProfile, vendor_id: int, model_id: int, profiles: list[PtzProfile]) -> VersionFit:
    """Compare a camera's vendor and model ids with ``profile`` and the other ``profiles``."""
    ids = describe_ids(vendor_id, model_id)
    fits = tuple(p.name for p in profiles if (vendor_id, model_id) in p.known_model_ids)
    unknown = None if fits else f"no profile known for {ids}"
    if profile.name in fits:
        return VersionFit(fits, None, None)
    if fits:
        return VersionFit(fits, f"the camera reports {ids}, the ids of {', '.join(fits)}", None)
    if profile.known_vendor_ids and vendor_id not in profile.known_vendor_ids:
        vendors = "/".join(f"{v:04X}" for v in profile.known_vendor_ids)
        names = sorted({VENDOR_NAMES[v] for v in profile.known_vendor_ids if v in VENDOR_NAMES})
        vendor = f"vendor {vendors}{f' ({names[0]})' if len(names) == 1 else ''}"
        return VersionFit(fits, f"the camera reports {ids}, an {profile.name} reports {vendor}", unknown)
    return VersionFit(fits, None, unknown)


def all_profiles(extra: PtzProfile | None = None) -> list[PtzProfile]:
    """The profiles in configs/ptz/, plus ``extra`` (a profile loaded from elsewhere) if its name is new."""
    profiles = [load_profile(n) for n in profile_names()]
    if extra is not None and extra.name not in {p.name for p in profiles}:
        profiles.append(extra)
    return profiles
