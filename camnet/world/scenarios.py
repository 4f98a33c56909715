"""Synthetic worlds: cameras at known poses and an LED wand moving through them.

A scenario is defined by a TOML file: one of configs/scenarios/ by name (packaged with camnet, docs/configs.md)
or any path (docs/scenarios.md says what each key means).
`build_scenario(name_or_path, seed)` gives a `Scenario`, deterministic by seed, that
* knows every camera's intrinsics and true pose (`T_world_cam`),
* gives the wand's two LED positions at any time (`wand_at(t)`, continuous, for the mock camera),
* renders the observations file rows the cameras would produce (`observations()`), with pixel noise and
  the realism options (dropped LEDs, reflections, identity swaps).

World frame: metres, z up. Camera frames follow docs/conventions.md.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from camnet.calib.formats import Observations, sorted_ids
from camnet.errors import ConfigError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.packaged import packaged_file, packaged_names

_TRAJ_RATE_HZ = 100.0  # internal sampling of the wand trajectory before spline interpolation


# --------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Realism:
    drop_rate: float = 0.0  # per LED per camera-frame: the LED is not reported
    reflection_rate: float = 0.0  # per camera-frame row: one LED replaced by a stray blob nearby
    reflection_offset_px: tuple[float, float] = (8.0, 60.0)
    swap_rate: float = 0.0  # per camera-frame row with both LEDs: LED identities exchanged
    min_separation_px: float = 4.0  # LEDs closer than this in an image are unresolvable: the row is dropped


@dataclass(frozen=True)
class ScenarioConfig:
    name: str
    description: str
    layout: str  # "cube_planes" | "room_ceiling" | "corridor"
    size_m: tuple[float, float, float]
    camera_count: int
    layout_options: dict[str, Any]
    resolutions: tuple[tuple[int, int, float, float], ...]  # (width, height, f_min_px, f_max_px)
    principal_jitter_px: float
    distortion: dict[str, tuple[float, float]]  # coefficient -> (min, max)
    sigma_px: float
    wand_length_m: float
    wand_speed_mps: float
    wand_wall_margin_m: float
    wand_height_range_m: tuple[float, float] | None
    wand_turn_rate_rad_s: float
    rate_hz: float
    duration_s: float
    realism: Realism = field(default_factory=Realism)
    wand_count: int = 1  # wands moving at once, each on its own trajectory (Scenario.for_wand)
    wand_path: str = "billiard"  # generator of the centre's path, a key of _WAND_PATHS
    wand_pause_s: float = 0.0  # waypoints, sweeps: stop this long at each waypoint / end of a pass
    wand_regions: int = 4  # regions: sub-boxes of the wand's box, a grid in x and y
    wand_region_s: float = 150.0  # regions: time spent in one before moving on to the next
    # free-running cameras ([clocks], docs/scenarios.md): each camera's frame rate picked from these (None: every
    # camera at rate_hz), its clock's offset (s) and drift (ppm) drawn from these ranges, its first frame at
    # "aligned" (true time 0) or "random" (a uniform fraction of its frame period) phase
    clock_rates_hz: tuple[float, ...] | None = None
    clock_offset_s: tuple[float, float] = (0.0, 0.0)
    clock_drift_ppm: tuple[float, float] = (0.0, 0.0)
    clock_phase: str = "aligned"

    @property
    def frame_count(self) -> int:
        return round(self.duration_s * self.rate_hz)


def scenario_names() -> list[str]:
    """The packaged scenarios (configs/scenarios/)."""
    return packaged_names("scenarios")


def _resolve(name_or_path: str | Path) -> Path | Traversable:
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.is_file():
        return p
    cand = packaged_file("scenarios", f"{name_or_path}.toml")
    if cand.is_file():
        return cand
    raise ConfigError(f"unknown scenario {str(name_or_path)!r}; known: {', '.join(scenario_names())} "
                      f"(or give a path to a .toml file)")


def _get(d: dict, key: str, typ, where: str, default=None):
    if key not in d:
        if default is not None:
            return default
        raise ConfigError(f"missing key '{key}'", where=where)
    v = d[key]
    if typ is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v) if _finite(v) else math.inf
    if not isinstance(v, typ) or (isinstance(v, bool) and typ is not bool):
        raise ConfigError(f"'{key}' must be {typ.__name__}, found {v!r:.60}", where=where)
    return v


# wand.path's own keys, and the paths that use each (given with another path, one is an error, not ignored)
_PATH_KEYS: dict[str, tuple[str, ...]] = {"pause_s": ("waypoints", "sweeps"), "regions": ("regions",),
                                          "region_s": ("regions",)}
_MAX_REGIONS = 16
_MIN_REGION_M = 1.0  # narrowest region (x and y) a wand can wander in


# Every key a scenario TOML may hold (docs/scenarios.md); a typo is an error, not a silently ignored key.
_KNOWN_KEYS: dict[str, set[str]] = {
    "": {"name", "description", "world", "cameras", "noise", "wand", "realism", "clocks"},
    "world": {"layout", "size_m"},
    "cameras": {"count", "resolutions", "principal_jitter_px", "distortion",
                # cube_planes
                "planes", "tilt_deg", "edge_margin_m",
                # room_ceiling (and corridor)
                "mount_height_m", "wall_inset_m", "aim_margin_m", "aim_height_m", "roll_jitter_deg",
                # corridor
                "aim_spread_m"},
    "cameras.distortion": {"k1", "k2", "p1", "p2", "k3"},
    "noise": {"sigma_px"},
    "wand": {"length_m", "speed_mps", "wall_margin_m", "height_range_m", "turn_rate_rad_s", "rate_hz",
             "duration_s", "count", "path", "pause_s", "regions", "region_s"},
    "realism": {"drop_rate", "reflection_rate", "reflection_offset_px", "swap_rate", "min_separation_px"},
    "clocks": {"rates_hz", "offset_s", "drift_ppm", "phase"},
}


def _check_keys(raw: dict, where: str, prefix: str = "") -> None:
    known = _KNOWN_KEYS[prefix]
    for k, v in raw.items():
        full = f"{prefix}.{k}" if prefix else k
        if k not in known:
            if prefix == "cameras.distortion":
                raise ConfigError(f"unknown distortion coefficient {k!r}; expected k1, k2, p1, p2, k3",
                                  where=f"{where} [cameras.distortion]")
            raise ConfigError(f"unknown key {full!r}; expected one of {', '.join(sorted(known))}",
                              where=f"{where} [{prefix or 'top level'}]")
        if full in _KNOWN_KEYS:
            if not isinstance(v, dict):
                raise ConfigError(f"{full!r} must be a table, found {v!r}", where=where)
            _check_keys(v, where, full)


def _num(d: dict, key: str, where: str, default: float) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
        raise ConfigError(f"'{key}' must be a finite number, found {v!r:.60}", where=where)
    return float(v)


def _finite(x: float) -> bool:
    """math.isfinite without its OverflowError on an integer beyond the float range (TOML allows any size)."""
    return abs(x) < 2**1023 if isinstance(x, int) else math.isfinite(x)


def _nums(d: dict, key: str, where: str, n: int, default=None) -> tuple[float, ...]:
    v = d.get(key, default)
    if (not isinstance(v, (list, tuple)) or len(v) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and _finite(x)
                       for x in v)):
        raise ConfigError(f"'{key}' must be a list of {n} numbers, found {v!r:.80}", where=where)
    return tuple(float(x) for x in v)


def load_scenario_config(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> ScenarioConfig:
    path = _resolve(name_or_path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(path)) from None
    except ValueError as e:  # tomllib.TOMLDecodeError, or an integer past Python's digit limit
        raise ConfigError(f"not valid TOML: {e}", where=str(path)) from None
    for k, v in (overrides or {}).items():
        # dotted overrides: {"realism.swap_rate": 0.01, "wand.duration_s": 30, "cameras.distortion.k1": [..]}
        *secs, key = k.split(".")
        tgt = raw
        for sec in secs:
            tgt = tgt.setdefault(sec, {})
            if not isinstance(tgt, dict):
                raise ConfigError(f"override {k!r}: {sec!r} is not a table", where=str(path))
        tgt[key] = v
    w = str(path)
    _check_keys(raw, w)
    world = raw.get("world", {})
    cams = raw.get("cameras", {})
    wand = raw.get("wand", {})
    noise = raw.get("noise", {})
    real = raw.get("realism", {})
    res_list = _get(cams, "resolutions", list, f"{w} [cameras]")
    resolutions = []
    for r in res_list:
        ok = (isinstance(r, list) and len(r) == 4 and all(isinstance(x, int) and not isinstance(x, bool)
                                                         and x > 0 for x in r[:2])
              and all(isinstance(x, (int, float)) and not isinstance(x, bool) and _finite(x) and x > 0
                      for x in r[2:])
              and r[2] <= r[3])
        if not ok:
            raise ConfigError("each of cameras.resolutions must be [width, height, f_min_px, f_max_px] with "
                              f"integer width, height > 0 and 0 < f_min_px <= f_max_px, found {r!r}",
                              where=f"{w} [cameras]")
        resolutions.append((int(r[0]), int(r[1]), float(r[2]), float(r[3])))
    dist_raw = cams.get("distortion", {})
    dist = {k: _nums(dist_raw, k, f"{w} [cameras.distortion]", 2) for k in dist_raw}
    for k, (lo_k, hi_k) in dist.items():
        if lo_k > hi_k:
            raise ConfigError(f"'{k}' must be [min, max] with min <= max, found {[lo_k, hi_k]}",
                              where=f"{w} [cameras.distortion]")
    hr = wand.get("height_range_m")
    if hr is not None:
        hr = _nums(wand, "height_range_m", f"{w} [wand]", 2)
    path_name = _wand_path_options(wand, f"{w} [wand]")
    clocks = raw.get("clocks", {})
    rates = clocks.get("rates_hz")
    if rates is not None:
        if (not isinstance(rates, list) or not rates
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and 0 < x < math.inf
                           for x in rates)):
            raise ConfigError(f"'rates_hz' must be a non-empty list of frame rates > 0, found {rates!r}",
                              where=f"{w} [clocks]")
        rates = tuple(float(x) for x in rates)
    offset_s = _nums(clocks, "offset_s", f"{w} [clocks]", 2, (0.0, 0.0))
    drift_ppm = _nums(clocks, "drift_ppm", f"{w} [clocks]", 2, (0.0, 0.0))
    for key, (lo_c, hi_c) in (("offset_s", offset_s), ("drift_ppm", drift_ppm)):
        if lo_c > hi_c:
            raise ConfigError(f"'{key}' must be [min, max] with min <= max, found {[lo_c, hi_c]}",
                              where=f"{w} [clocks]")
    phase = _get(clocks, "phase", str, f"{w} [clocks]", "aligned")
    if phase not in ("aligned", "random"):
        raise ConfigError(f"clocks.phase must be 'aligned' or 'random', found {phase!r}", where=f"{w} [clocks]")
    cfg = ScenarioConfig(
        name=str(raw.get("name", Path(path.name).stem)),
        description=str(raw.get("description", "")),
        layout=_get(world, "layout", str, f"{w} [world]"),
        size_m=_nums(world, "size_m", f"{w} [world]", 3, default=_get(world, "size_m", list, f"{w} [world]")),
        camera_count=_get(cams, "count", int, f"{w} [cameras]"),
        layout_options={k: v for k, v in cams.items() if k not in ("count", "resolutions", "distortion",
                                                                   "principal_jitter_px")},
        resolutions=tuple(resolutions),
        principal_jitter_px=_num(cams, "principal_jitter_px", f"{w} [cameras]", 0.0),
        distortion=dist,
        sigma_px=_get(noise, "sigma_px", float, f"{w} [noise]"),
        wand_length_m=_get(wand, "length_m", float, f"{w} [wand]"),
        wand_speed_mps=_get(wand, "speed_mps", float, f"{w} [wand]"),
        wand_wall_margin_m=_get(wand, "wall_margin_m", float, f"{w} [wand]"),
        wand_height_range_m=hr,
        wand_turn_rate_rad_s=_num(wand, "turn_rate_rad_s", f"{w} [wand]", 1.0),
        rate_hz=_get(wand, "rate_hz", float, f"{w} [wand]"),
        duration_s=_get(wand, "duration_s", float, f"{w} [wand]"),
        realism=Realism(
            drop_rate=_num(real, "drop_rate", f"{w} [realism]", 0.0),
            reflection_rate=_num(real, "reflection_rate", f"{w} [realism]", 0.0),
            reflection_offset_px=_nums(real, "reflection_offset_px", f"{w} [realism]", 2, (8.0, 60.0)),
            swap_rate=_num(real, "swap_rate", f"{w} [realism]", 0.0),
            min_separation_px=_num(real, "min_separation_px", f"{w} [realism]", 4.0),
        ),
        wand_count=_get(wand, "count", int, f"{w} [wand]", 1),
        wand_path=path_name,
        wand_pause_s=_num(wand, "pause_s", f"{w} [wand]", 2.0 if path_name == "sweeps" else 0.0),
        wand_regions=_get(wand, "regions", int, f"{w} [wand]", 4),
        wand_region_s=_num(wand, "region_s", f"{w} [wand]", 150.0),
        clock_rates_hz=rates,
        clock_offset_s=offset_s,
        clock_drift_ppm=drift_ppm,
        clock_phase=phase,
    )
    if not 1 <= cfg.wand_count <= 255:
        raise ConfigError(f"wand.count must be in 1..255 (one target id each), found {cfg.wand_count}", where=w)
    if cfg.layout not in ("cube_planes", "room_ceiling", "corridor"):
        raise ConfigError(f"world.layout must be 'cube_planes', 'room_ceiling' or 'corridor', found {cfg.layout!r}",
                          where=w)
    if cfg.wand_length_m <= 0 or cfg.rate_hz <= 0 or cfg.duration_s <= 0 or cfg.camera_count < 2:
        raise ConfigError("wand.length_m, wand.rate_hz and wand.duration_s must be > 0 and cameras.count ≥ 2",
                          where=w)
    if cfg.sigma_px < 0 or cfg.wand_speed_mps <= 0:
        raise ConfigError(f"noise.sigma_px must be ≥ 0 and wand.speed_mps > 0, found {cfg.sigma_px} and "
                          f"{cfg.wand_speed_mps}", where=w)
    for name in ("drop_rate", "reflection_rate", "swap_rate"):
        v = getattr(cfg.realism, name)
        if not 0.0 <= v < 1.0:
            raise ConfigError(f"realism.{name} must be in [0, 1), found {v}", where=w)
    _check_wand_path(cfg, f"{w} [wand]")
    return cfg


def _wand_path_options(wand: dict, where: str) -> str:
    """wand.path, checked, after checking that no key of another path is given."""
    name = _get(wand, "path", str, where, "billiard")
    if name not in _WAND_PATHS:
        raise ConfigError(f"unknown wand.path {name!r}; expected one of {', '.join(_WAND_PATHS)}", where=where)
    for key, paths in _PATH_KEYS.items():
        if key in wand and name not in paths:
            raise ConfigError(f"wand.{key} applies to wand.path {' or '.join(map(repr, paths))}, not {name!r}",
                              where=where)
    return name


def _check_wand_path(cfg: ScenarioConfig, where: str) -> None:
    if cfg.wand_pause_s < 0:
        raise ConfigError(f"wand.pause_s must be ≥ 0, found {cfg.wand_pause_s}", where=where)
    if cfg.wand_region_s <= 0:
        raise ConfigError(f"wand.region_s must be > 0, found {cfg.wand_region_s}", where=where)
    if not 2 <= cfg.wand_regions <= _MAX_REGIONS:
        raise ConfigError(f"wand.regions must be in 2..{_MAX_REGIONS}, found {cfg.wand_regions}", where=where)
    box_lo, box_hi = _wand_box(cfg)
    if cfg.wand_path == "regions" and np.all(box_hi > box_lo):  # an empty box is reported by build_scenario
        lo, hi = _region_boxes(cfg)[0]
        if min(hi[:2] - lo[:2]) < _MIN_REGION_M:
            raise ConfigError(f"wand.regions = {cfg.wand_regions} makes regions of {hi[0] - lo[0]:.2f} x "
                              f"{hi[1] - lo[1]:.2f} m; each must be at least {_MIN_REGION_M} m across in x and y",
                              where=where)


# --------------------------------------------------------------------------------------------
# Scenario
# --------------------------------------------------------------------------------------------
def look_rotation(forward: np.ndarray, down_hint: np.ndarray) -> np.ndarray:
    """R_world_cam whose z axis is `forward` and whose y axis (image down) is closest to `down_hint`."""
    z = forward / np.linalg.norm(forward)
    y = down_hint - np.dot(down_hint, z) * z
    if np.linalg.norm(y) < 1e-6:
        y = np.cross(z, [1.0, 0.0, 0.0])
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def _tilt(normal: np.ndarray, tilt_rad: float, azimuth_rad: float) -> np.ndarray:
    a = np.cross(normal, [0.0, 0.0, 1.0])
    if np.linalg.norm(a) < 1e-6:
        a = np.array([1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    axis = math.cos(azimuth_rad) * a + math.sin(azimuth_rad) * b
    return so3.exp(axis * tilt_rad) @ normal


@dataclass(frozen=True)
class CameraClock:
    """A free-running camera's frames and clock: it captures at true times `phase_s + k / rate_hz` and stamps each
    frame `offset_s + (1 + drift_ppm · 1e-6) · t_true` (s)."""

    rate_hz: float
    phase_s: float = 0.0
    offset_s: float = 0.0
    drift_ppm: float = 0.0

    def stamp(self, t_true_s: np.ndarray) -> np.ndarray:
        return self.offset_s + (1.0 + 1e-6 * self.drift_ppm) * np.asarray(t_true_s, dtype=float)

    def as_dict(self) -> dict[str, float]:
        return {"rate_hz": self.rate_hz, "phase_s": self.phase_s, "offset_s": self.offset_s,
                "drift_ppm": self.drift_ppm}


def _draw_clocks(cfg: ScenarioConfig, seed: int) -> list[CameraClock]:
    """Each camera's clock from `default_rng([seed, 4])`, four draws per camera whatever the ranges (rate, phase,
    offset, drift), so a scenario with offsets and its copy with offsets of zero have the same rates and phases."""
    rng = np.random.default_rng([seed, 4])
    rates = cfg.clock_rates_hz or (cfg.rate_hz,)
    out = []
    for _ in range(cfg.camera_count):
        rate = rates[int(rng.integers(len(rates)))]
        ph, off, dr = rng.uniform(0.0, 1.0, 3)
        phase_s = ph / rate if cfg.clock_phase == "random" else 0.0
        lo_o, hi_o = cfg.clock_offset_s
        lo_d, hi_d = cfg.clock_drift_ppm
        out.append(CameraClock(float(rate), float(phase_s), float(lo_o + off * (hi_o - lo_o)),
                               float(lo_d + dr * (hi_d - lo_d))))
    return out


@dataclass
class Scenario:
    config: ScenarioConfig
    seed: int
    intrinsics: dict[str, PinholeCamera]
    T_world_cam: dict[str, np.ndarray]
    frame_times_s: np.ndarray
    _center: CubicSpline
    _dir_t: np.ndarray
    _dir_q: np.ndarray
    wand_index: int = 0  # which of config.wand_count wands this view follows (for_wand)
    clocks: dict[str, CameraClock] = field(default_factory=dict)  # camera id -> its clock ([clocks])

    @property
    def free_running(self) -> bool:
        """Whether any camera's frames or stamps differ from the shared clock's `frame_times_s`."""
        return any(c != CameraClock(self.config.rate_hz) for c in self.clocks.values())

    def capture_times_s(self, camera_id: str) -> np.ndarray:
        """The true times (s, the world's clock) at which a camera captures its frames: `frame_times_s` for a
        camera on the shared clock, else `phase_s + k / rate_hz` within the duration."""
        clk = self.clocks.get(camera_id)
        if clk is None or (clk.rate_hz == self.config.rate_hz and clk.phase_s == 0.0):
            return self.frame_times_s
        n = math.floor((self.config.duration_s - clk.phase_s) * clk.rate_hz - 1e-9) + 1
        return clk.phase_s + np.arange(max(n, 0)) / clk.rate_hz

    @property
    def camera_ids(self) -> list[str]:
        return sorted_ids(self.intrinsics)

    @property
    def wand_length_m(self) -> float:
        return self.config.wand_length_m

    def wand_at(self, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """LED 1 and LED 2 world positions at time(s) t (continuous; clamped to the trajectory's span)."""
        t = np.clip(np.asarray(t_s, dtype=float), self._dir_t[0], self._dir_t[-1])
        # the spline overshoots samples that were clipped at the volume's faces by ~0.5 mm: clip again
        lo, hi = _wand_box(self.config)
        c = np.clip(self._center(t), lo, hi)
        u = self._direction(t)
        h = 0.5 * self.config.wand_length_m
        return c + h * u, c - h * u

    def _direction(self, t: np.ndarray) -> np.ndarray:
        # linear interpolation of unit vectors, renormalised (samples are 10 ms apart: error ≪ 1e-4 rad)
        idx = np.clip(np.searchsorted(self._dir_t, t, side="right") - 1, 0, len(self._dir_t) - 2)
        t0, t1 = self._dir_t[idx], self._dir_t[idx + 1]
        a = ((t - t0) / (t1 - t0))[..., None]
        u = (1 - a) * self._dir_q[idx] + a * self._dir_q[idx + 1]
        return u / np.linalg.norm(u, axis=-1, keepdims=True)

    def project(self, camera_id: str, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True (noise-free, distorted) pixels of world points in a camera and a visibility mask."""
        cam = self.intrinsics[camera_id]
        T = self.T_world_cam[camera_id]
        p_cam = (np.asarray(p_world) - T[:3, 3]) @ T[:3, :3]
        z = p_cam[..., 2]
        safe = np.where(z[..., None] > 1e-6, p_cam, np.array([0.0, 0.0, 1.0]))
        uv = cam.project(safe)
        # distortion polynomials fold back far outside the image: require the undistorted point inside too
        xy = safe[..., :2] / safe[..., 2:3]
        ideal = cam.normalized_to_pixel(xy)
        visible = (z > 0.05) & cam.in_image(uv) & cam.in_image(ideal, margin_px=-0.25 * cam.width)
        return uv, visible

    def observations(self, *, with_noise: bool = True) -> tuple[Observations, dict]:
        """Observation rows for all frames, and a record of the injected corruptions."""
        cfg = self.config
        rng = np.random.default_rng([self.seed, 2] if self.wand_index == 0 else [self.seed, 2, self.wand_index])
        shared = self.wand_at(self.frame_times_s)
        rows_cam, rows_t, rows_a, rows_b = [], [], [], []
        for cid in self.camera_ids:
            times = self.capture_times_s(cid)
            P1, P2 = shared if times is self.frame_times_s else self.wand_at(times)
            stamps = times if cid not in self.clocks else self.clocks[cid].stamp(times)
            uv1, vis1 = self.project(cid, P1)
            uv2, vis2 = self.project(cid, P2)
            sep = np.linalg.norm(uv1 - uv2, axis=1)
            keep = (vis1 | vis2) & ~(vis1 & vis2 & (sep < cfg.realism.min_separation_px))
            idx = np.flatnonzero(keep)
            a = np.where(vis1[idx, None], uv1[idx], np.nan)
            b = np.where(vis2[idx, None], uv2[idx], np.nan)
            rows_cam.append(np.full(len(idx), cid, dtype=object))
            rows_t.append(stamps[idx])
            rows_a.append(a)
            rows_b.append(b)
        cam = np.concatenate(rows_cam)
        t = np.concatenate(rows_t)
        a = np.concatenate(rows_a)
        b = np.concatenate(rows_b)
        if with_noise:
            a = a + rng.normal(0.0, cfg.sigma_px, a.shape)
            b = b + rng.normal(0.0, cfg.sigma_px, b.shape)
            # a detector cannot report a centroid outside the image: noise that pushes one out drops it
            for arr in (a, b):
                for cid in self.camera_ids:
                    sel = cam == cid
                    out = sel & ~np.isnan(arr[:, 0])
                    out[out] = ~self.intrinsics[cid].in_image(arr[out])
                    arr[out] = np.nan
        injected = self._corrupt(rng, cam, t, a, b)
        keep = ~(np.isnan(a[:, 0]) & np.isnan(b[:, 0]))
        obs = Observations(cam[keep], t[keep], a[keep], b[keep]).sorted_by_time()
        return obs, injected

    def _corrupt(self, rng, cam, t, a, b) -> dict:
        r = self.config.realism
        n = len(t)
        injected: dict[str, Any] = {"dropped_leds": 0, "reflections": [], "swaps": []}
        if r.drop_rate > 0:
            for arr in (a, b):
                d = (rng.random(n) < r.drop_rate) & ~np.isnan(arr[:, 0])
                arr[d] = np.nan
                injected["dropped_leds"] += int(d.sum())
        if r.reflection_rate > 0:
            for i in np.flatnonzero(rng.random(n) < r.reflection_rate):
                led = int(rng.integers(2))
                arr = a if led == 0 else b
                if np.isnan(arr[i, 0]):
                    arr = b if led == 0 else a
                    led = 1 - led
                cam_model = self.intrinsics[str(cam[i])]
                for _ in range(20):
                    ang = rng.uniform(0, 2 * math.pi)
                    rad = rng.uniform(*r.reflection_offset_px)
                    p = arr[i] + rad * np.array([math.cos(ang), math.sin(ang)])
                    if cam_model.in_image(p):
                        arr[i] = p
                        injected["reflections"].append([str(cam[i]), round(float(t[i]), 6), led + 1])
                        break
        if r.swap_rate > 0:
            both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
            for i in np.flatnonzero((rng.random(n) < r.swap_rate) & both):
                a[i], b[i] = b[i].copy(), a[i].copy()
                injected["swaps"].append([str(cam[i]), round(float(t[i]), 6)])
        return injected


def for_wand(sc: Scenario, wand: int) -> Scenario:
    """The same world seen with wand `wand` (0..wand_count-1) instead: its own trajectory and pixel noise
    (wand 0 is the scenario itself, so every single-wand figure stays the same)."""
    if not 0 <= wand < sc.config.wand_count:
        raise ConfigError(f"wand {wand} does not exist: the scenario has wand.count = {sc.config.wand_count}")
    if wand == 0:
        return sc
    t_samples, centers, dirs = _wand_trajectory(sc.config, np.random.default_rng([sc.seed, 1, wand]))
    return replace(sc, _center=CubicSpline(t_samples, centers, axis=0), _dir_t=t_samples,
                               _dir_q=dirs, wand_index=wand)


def build_scenario(name_or_path: str | Path = "cube50", seed: int = 0,
                   overrides: dict[str, Any] | None = None) -> Scenario:
    cfg = load_scenario_config(name_or_path, overrides)
    rng_cams = np.random.default_rng([seed, 0])
    rng_wand = np.random.default_rng([seed, 1])
    if cfg.layout == "cube_planes":
        poses = _layout_cube_planes(cfg, rng_cams)
    elif cfg.layout == "corridor":
        poses = _layout_corridor(cfg, rng_cams)
    else:
        poses = _layout_room_ceiling(cfg, rng_cams)
    intr = _draw_intrinsics(cfg, rng_cams)
    ids = [str(i) for i in range(cfg.camera_count)]
    t_samples, centers, dirs = _wand_trajectory(cfg, rng_wand)
    frame_times = np.arange(cfg.frame_count) / cfg.rate_hz
    clocks = dict(zip(ids, _draw_clocks(cfg, seed), strict=True)) if _has_clocks(cfg) else {}
    return Scenario(cfg, seed, dict(zip(ids, intr, strict=True)), dict(zip(ids, poses, strict=True)),
                    frame_times, CubicSpline(t_samples, centers, axis=0), t_samples, dirs, clocks=clocks)


def _has_clocks(cfg: ScenarioConfig) -> bool:
    """Whether [clocks] asks for anything but every camera on the shared clock at rate_hz."""
    return (cfg.clock_rates_hz not in (None, (cfg.rate_hz,)) or cfg.clock_offset_s != (0.0, 0.0)
            or cfg.clock_drift_ppm != (0.0, 0.0) or cfg.clock_phase != "aligned")


def focal_guesses(intrinsics: dict[str, PinholeCamera], error_rel: float, seed: int) -> dict[str, PinholeCamera]:
    """The cameras with every focal length off by exactly ±error_rel (fx and fy alike; the sign per camera from
    `default_rng([seed, 3])`, a stream the scenario's own draws do not use): the start of a solve that estimates
    the focal lengths, the truth kept to score it."""
    rng = np.random.default_rng([seed, 3])
    out = {}
    for cid in sorted_ids(intrinsics):
        cam = intrinsics[cid]
        k = 1.0 + error_rel * float(rng.choice([-1.0, 1.0]))
        out[cid] = replace(cam, fx=cam.fx * k, fy=cam.fy * k)
    return out


def _draw_intrinsics(cfg: ScenarioConfig, rng) -> list[PinholeCamera]:
    out = []
    for _ in range(cfg.camera_count):
        w, h, fmin, fmax = cfg.resolutions[int(rng.integers(len(cfg.resolutions)))]
        f = rng.uniform(fmin, fmax)
        j = cfg.principal_jitter_px
        cx = (w - 1) / 2 + rng.uniform(-j, j)
        cy = (h - 1) / 2 + rng.uniform(-j, j)
        dist = tuple(float(rng.uniform(*cfg.distortion[k])) if k in cfg.distortion else 0.0
                     for k in ("k1", "k2", "p1", "p2", "k3"))
        out.append(PinholeCamera(w, h, f, f, cx, cy, dist))
    return out


def _layout_cube_planes(cfg: ScenarioConfig, rng) -> list[np.ndarray]:
    sx, sy, sz = cfg.size_m
    planes = cfg.layout_options.get("planes", ["x-", "x+", "y-", "y+", "top"])
    tmin, tmax = (math.radians(v) for v in cfg.layout_options.get("tilt_deg", [2.0, 20.0]))
    edge = float(cfg.layout_options.get("edge_margin_m", 0.5))
    out = []
    for _ in range(cfg.camera_count):
        plane = planes[int(rng.integers(len(planes)))]
        u, v = rng.uniform(0.0, 1.0, 2)
        if plane == "x-":
            c = np.array([0.0, edge + u * (sy - 2 * edge), edge + v * (sz - 2 * edge)])
            n = np.array([1.0, 0.0, 0.0])
        elif plane == "x+":
            c = np.array([sx, edge + u * (sy - 2 * edge), edge + v * (sz - 2 * edge)])
            n = np.array([-1.0, 0.0, 0.0])
        elif plane == "y-":
            c = np.array([edge + u * (sx - 2 * edge), 0.0, edge + v * (sz - 2 * edge)])
            n = np.array([0.0, 1.0, 0.0])
        elif plane == "y+":
            c = np.array([edge + u * (sx - 2 * edge), sy, edge + v * (sz - 2 * edge)])
            n = np.array([0.0, -1.0, 0.0])
        elif plane == "top":
            c = np.array([edge + u * (sx - 2 * edge), edge + v * (sy - 2 * edge), sz])
            n = np.array([0.0, 0.0, -1.0])
        elif plane == "bottom":
            c = np.array([edge + u * (sx - 2 * edge), edge + v * (sy - 2 * edge), 0.0])
            n = np.array([0.0, 0.0, 1.0])
        else:
            raise ConfigError(f"unknown plane {plane!r}; expected x-, x+, y-, y+, top, bottom",
                              where="[cameras] planes")
        fwd = _tilt(n, rng.uniform(tmin, tmax), rng.uniform(0, 2 * math.pi))
        if plane in ("top", "bottom"):
            ang = rng.uniform(0, 2 * math.pi)
            down = np.array([math.cos(ang), math.sin(ang), 0.0])
        else:
            down = np.array([0.0, 0.0, -1.0])
        T = np.eye(4)
        T[:3, :3] = look_rotation(fwd, down)
        T[:3, 3] = c
        out.append(T)
    return out


def _layout_room_ceiling(cfg: ScenarioConfig, rng) -> list[np.ndarray]:
    """Cameras spread around the perimeter just below the ceiling, aimed at points in the capture volume."""
    sx, sy, sz = cfg.size_m
    o = cfg.layout_options
    hmin, hmax = o.get("mount_height_m", [sz - 0.4, sz - 0.1])
    inset = float(o.get("wall_inset_m", 0.2))
    aim_margin = float(o.get("aim_margin_m", 1.5))
    aim_z = o.get("aim_height_m", [0.5, 1.2])
    n = cfg.camera_count
    perim = 2 * (sx + sy)
    out = []
    for k in range(n):
        s = ((k + rng.uniform(-0.3, 0.3)) / n) % 1.0 * perim
        if s < sx:
            c = [s, inset]
        elif s < sx + sy:
            c = [sx - inset, s - sx]
        elif s < 2 * sx + sy:
            c = [sx - (s - sx - sy), sy - inset]
        else:
            c = [inset, sy - (s - 2 * sx - sy)]
        c = np.array([np.clip(c[0], inset, sx - inset), np.clip(c[1], inset, sy - inset),
                      rng.uniform(hmin, hmax)])
        aim = np.array([rng.uniform(aim_margin, sx - aim_margin), rng.uniform(aim_margin, sy - aim_margin),
                        rng.uniform(*aim_z)])
        T = np.eye(4)
        roll = math.radians(float(o.get("roll_jitter_deg", 3.0)))
        R = look_rotation(aim - c, np.array([0.0, 0.0, -1.0]))
        T[:3, :3] = R @ so3.exp(np.array([0.0, 0.0, rng.uniform(-roll, roll)]))
        T[:3, 3] = c
        out.append(T)
    return out


def _layout_corridor(cfg: ScenarioConfig, rng) -> list[np.ndarray]:
    """Cameras below the ceiling along both long walls of a corridor (x is its length), evenly spaced and
    alternating walls, each aimed across the corridor at a point within `aim_spread_m` of its own position along
    it: a camera shares the wand with the few cameras near it, not with the whole corridor."""
    sx, sy, _ = cfg.size_m
    o = cfg.layout_options
    hmin, hmax = o.get("mount_height_m", [2.2, 2.4])
    inset = float(o.get("wall_inset_m", 0.2))
    spread = float(o.get("aim_spread_m", 1.0))
    aim_z = o.get("aim_height_m", [0.8, 1.4])
    roll = math.radians(float(o.get("roll_jitter_deg", 3.0)))
    n = cfg.camera_count
    out = []
    for k in range(n):
        x = (k + 0.5) / n * sx
        y = inset if k % 2 == 0 else sy - inset
        c = np.array([x, y, rng.uniform(hmin, hmax)])
        aim = np.array([np.clip(x + rng.uniform(-spread, spread), 0.0, sx), 0.5 * sy, rng.uniform(*aim_z)])
        T = np.eye(4)
        T[:3, :3] = look_rotation(aim - c, np.array([0.0, 0.0, -1.0])) @ so3.exp(
            np.array([0.0, 0.0, rng.uniform(-roll, roll)]))
        T[:3, 3] = c
        out.append(T)
    return out


def _wand_box(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """The box the wand's centre stays in: wall_margin_m inside the walls, height_range_m if given."""
    lo = np.full(3, cfg.wand_wall_margin_m)
    hi = np.asarray(cfg.size_m) - cfg.wand_wall_margin_m
    if cfg.wand_height_range_m is not None:
        lo[2], hi[2] = cfg.wand_height_range_m
    return lo, hi


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _unit(a) -> list[float]:
    n = math.sqrt(_dot(a, a))
    return [a[0] / n, a[1] / n, a[2] / n]


def _rotate(axis, angle: float, v) -> list[float]:
    """Rodrigues: v rotated by `angle` (rad) about the unit vector `axis`."""
    c, s = math.cos(angle), math.sin(angle)
    kxv = _cross(axis, v)
    kv = _dot(axis, v) * (1.0 - c)
    return [v[i] * c + kxv[i] * s + axis[i] * kv for i in range(3)]


def _wand_trajectory(cfg: ScenarioConfig, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wand at _TRAJ_RATE_HZ: sample times (s), centres (world, m) and unit axis directions. The centre
    follows the generator wand.path names (_WAND_PATHS); the direction is the same process for every path."""
    lo, hi = _wand_box(cfg)
    if np.any(hi <= lo):
        raise ConfigError("the wand's allowed volume is empty (world.size_m vs wand.wall_margin_m)")
    return _WAND_PATHS[cfg.wand_path](cfg, rng)


def _sample_count(cfg: ScenarioConfig) -> int:
    return math.ceil(cfg.duration_s * _TRAJ_RATE_HZ) + 2


def _wand_billiard(cfg: ScenarioConfig, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre: constant speed; the heading turns smoothly at random (an Ornstein-Uhlenbeck turn rate) and is
    steered away from the walls of the allowed volume at a bounded turn rate, like a billiard ball with
    rounded bounces. Its stationary density is close to uniform over the volume, corners included (random waypoints
    would crowd the centre and starve the cameras that look into corners)."""
    lo, hi = _wand_box(cfg)
    centers, _ = _billiard_centres(rng, lo, hi, cfg.wand_speed_mps, _sample_count(cfg))
    return _with_directions(cfg, rng, centers)


def _billiard_centres(rng, lo: np.ndarray, hi: np.ndarray, speed: float, n: int,
                      start: tuple[list[float], list[float]] | None = None
                      ) -> tuple[np.ndarray, tuple[list[float], list[float]]]:
    """n billiard samples (m) in the box [lo, hi] and the state (position, unit heading) that follows the last;
    from `start` if given, else from a random point and heading."""
    dt = 1.0 / _TRAJ_RATE_HZ
    span = float(np.min(hi - lo))
    r_wall = max(0.1, min(0.5, span / 8))  # tightest turn, used to bounce off a wall
    d_wall = 2.0 * r_wall  # start turning this far from a wall
    max_turn = speed / r_wall * dt
    wander = speed / max(1.0, span / 4)  # std of the random turn rate (rad/s): curves of ~span/4 radius
    tau_turn = 1.0
    # Plain-float 3-vector arithmetic: numpy's per-call overhead on (3,) arrays is what dominates otherwise.
    lo_f, hi_f = lo.tolist(), hi.tolist()
    if start is None:
        p = rng.uniform(lo + d_wall, hi - d_wall).tolist()
        h = _unit(rng.normal(0, 1, 3).tolist())
    else:
        p, h = list(start[0]), list(start[1])
    omega = [0.0, 0.0, 0.0]
    kick = wander * math.sqrt(2 * dt / tau_turn)
    noise = rng.normal(0, 1, (n, 3)).tolist()
    step = speed * dt
    centers = np.empty((n, 3))
    for k in range(n):
        centers[k] = p
        # random turning: OU turn-rate vector, kept perpendicular to the heading
        omega = [omega[i] * (1 - dt / tau_turn) + kick * noise[k][i] for i in range(3)]
        along = _dot(omega, h)
        omega = [omega[i] - along * h[i] for i in range(3)]
        rate = math.sqrt(_dot(omega, omega))
        if rate > 1e-12:
            h = _rotate([x / rate for x in omega], min(rate * dt, max_turn), h)
        # walls: reflect the heading component that points at a wall closer than d_wall
        want = list(h)
        for i in range(3):
            if (p[i] - lo_f[i] < d_wall and h[i] < 0) or (hi_f[i] - p[i] < d_wall and h[i] > 0):
                want[i] = -h[i]
        if want != h:
            want = _unit(want)
            ang = math.acos(min(1.0, max(-1.0, _dot(h, want))))
            axis = _cross(h, want)
            if ang > 1e-9 and _dot(axis, axis) > 1e-18:
                h = _rotate(_unit(axis), min(ang, max_turn), h)
        p = [min(hi_f[i], max(lo_f[i], p[i] + step * h[i])) for i in range(3)]
    return centers, (p, h)


def _with_directions(cfg: ScenarioConfig, rng, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sample times and the wand's axis for a path of centres, drawn after the path from the same rng."""
    # OU angular velocity, so the wand "turns randomly" but smoothly; only the rotation's first column (the
    # wand's axis) is needed
    n = len(centers)
    dt = 1.0 / _TRAJ_RATE_HZ
    tau = 1.0
    sigma_w = cfg.wand_turn_rate_rad_s
    w = rng.normal(0, sigma_w, 3).tolist()
    u = so3.exp(rng.normal(0, math.pi, 3))[:, 0].tolist()
    kick = sigma_w * math.sqrt(2 * dt / tau)
    noise = rng.normal(0, 1, (n, 3)).tolist()  # the same stream as n draws of 3
    dirs = np.empty((n, 3))
    for k in range(n):
        dirs[k] = u
        w = [w[i] + (-w[i] / tau) * dt + kick * noise[k][i] for i in range(3)]
        ang = math.sqrt(_dot(w, w)) * dt
        if ang > 0.0:
            u = _rotate([x * dt / ang for x in w], ang, u)
    t = np.arange(n) * dt
    return t, centers, dirs


# --- paths through chosen points, their corners rounded by a moving average ---------------------------------
_SMOOTH_S = 1.0  # width of the Hann window rounding corners and pauses: a turn of the hand, like billiard bounces


def _smoothing_kernel() -> np.ndarray:
    k = 2 * round(0.5 * _SMOOTH_S * _TRAJ_RATE_HZ) + 1
    w = np.hanning(k + 2)[1:-1]  # without the zero weights at the ends
    return w / w.sum()


def _polyline_span_s(n: int) -> float:
    """How long (s) a polyline must last to give n smoothed samples."""
    return (n + len(_smoothing_kernel()) - 2) / _TRAJ_RATE_HZ


def _smoothed_polyline(stops: list[tuple[np.ndarray, float]], speed: float, n: int,
                       lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """n samples (m) of the path through `stops` (point, hold there in s) at `speed` (m/s), averaged over a Hann
    window: the velocity is continuous, corners are rounded and a hold is entered and left smoothly. An average
    of points in a box is in the box, so the path stays in [lo, hi] if the stops do."""
    knot_t, knot_p = [0.0], [stops[0][0]]
    if stops[0][1] > 0:
        knot_t.append(stops[0][1])
        knot_p.append(stops[0][0])
    for q, hold_s in stops[1:]:
        leg_s = float(np.linalg.norm(q - knot_p[-1])) / speed
        if leg_s > 0:  # np.interp needs increasing knot times
            knot_t.append(knot_t[-1] + leg_s)
            knot_p.append(q)
        if hold_s > 0:
            knot_t.append(knot_t[-1] + hold_s)
            knot_p.append(q)
    kernel = _smoothing_kernel()
    t = np.arange(n + len(kernel) - 1) / _TRAJ_RATE_HZ
    if knot_t[-1] < t[-1]:
        raise ValueError(f"the stops last {knot_t[-1]:.2f} s, {t[-1]:.2f} s are needed")
    P = np.asarray(knot_p)
    raw = np.stack([np.interp(t, knot_t, P[:, i]) for i in range(3)], axis=1)
    smooth = np.stack([np.convolve(raw[:, i], kernel, mode="valid") for i in range(3)], axis=1)
    return np.clip(smooth, lo, hi)  # rounding of the weights' sum: ≤ 1e-14 m outside


def _wand_waypoints(cfg: ScenarioConfig, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random-waypoint motion: straight at speed_mps to a uniformly random point of the box, pause_s there,
    on to the next; corners rounded over _SMOOTH_S. The legs cross the middle more often than they reach the
    corners, so the middle of the volume is crowded: the opposite bias of billiard."""
    lo, hi = _wand_box(cfg)
    n = _sample_count(cfg)
    need_s = _polyline_span_s(n)
    stops = [(rng.uniform(lo, hi), cfg.wand_pause_s)]
    total_s = cfg.wand_pause_s
    while total_s < need_s:
        q = rng.uniform(lo, hi)
        total_s += float(np.linalg.norm(q - stops[-1][0])) / cfg.wand_speed_mps + cfg.wand_pause_s
        stops.append((q, cfg.wand_pause_s))
    return _with_directions(cfg, rng, _smoothed_polyline(stops, cfg.wand_speed_mps, n, lo, hi))


_SWEEP_PASSES = 5  # passes in a layer: spaced a fifth of the box apart, a camera's view is crossed several times
_SWEEP_LAYERS = 3  # layers in a raster, one in each third of the box


def _wand_sweeps(cfg: ScenarioConfig, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A person painting the volume: rasters of layers, each layer _SWEEP_PASSES straight passes across the whole
    box along x or y, back and forth (a serpentine), at speed_mps, holding still pause_s at both ends of every
    pass (a stroke starts and ends at rest). A raster's layers are horizontal (at _SWEEP_LAYERS heights) or
    vertical (at as many depths); its axes, the layers' order and positions (one in each third of the box)
    and the passes' offset are drawn afresh for each raster, so rasters cover the volume at different places."""
    lo, hi = _wand_box(cfg)
    span = hi - lo
    n = _sample_count(cfg)
    need_s = _polyline_span_s(n)
    stops: list[tuple[np.ndarray, float]] = []
    total_s = 0.0
    while total_s < need_s:
        a = int(rng.integers(2))  # passes along x or y
        vertical = bool(rng.integers(2))
        b, c = (2, 1 - a) if vertical else (1 - a, 2)  # passes step along b; layers stacked along c
        layers = (np.arange(_SWEEP_LAYERS) + rng.uniform(0, 1, _SWEEP_LAYERS)) / _SWEEP_LAYERS
        if rng.integers(2):
            layers = layers[::-1]
        for layer in layers:
            passes = (np.arange(_SWEEP_PASSES) + rng.uniform(0, 1)) / _SWEEP_PASSES
            if rng.integers(2):
                passes = passes[::-1]
            first_end = int(rng.integers(2))
            for j, pass_at in enumerate(passes):
                ends = []
                for e in ((first_end + j) % 2, (first_end + j + 1) % 2):
                    q = np.empty(3)
                    q[a] = lo[a] + e * span[a]
                    q[b] = lo[b] + pass_at * span[b]
                    q[c] = lo[c] + layer * span[c]
                    ends.append(q)
                if stops:
                    total_s += float(np.linalg.norm(ends[0] - stops[-1][0])) / cfg.wand_speed_mps
                stops += [(ends[0], cfg.wand_pause_s), (ends[1], cfg.wand_pause_s)]
                total_s += span[a] / cfg.wand_speed_mps + 2 * cfg.wand_pause_s
    return _with_directions(cfg, rng, _smoothed_polyline(stops, cfg.wand_speed_mps, n, lo, hi))


# --- regions: billiard in one part of the box at a time ------------------------------------------------------
def _region_boxes(cfg: ScenarioConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """The wand's box cut into wand.regions cells of a grid in x and y, as square as the count allows (4: the
    quadrants), the longer side of the box cut more often; each cell spans the box's full height."""
    lo, hi = _wand_box(cfg)
    count = cfg.wand_regions
    n_short = max(d for d in range(1, math.isqrt(count) + 1) if count % d == 0)
    nx, ny = count // n_short, n_short
    if hi[1] - lo[1] > hi[0] - lo[0]:
        nx, ny = ny, nx
    xs, ys = np.linspace(lo[0], hi[0], nx + 1), np.linspace(lo[1], hi[1], ny + 1)
    return [(np.array([xs[i], ys[j], lo[2]]), np.array([xs[i + 1], ys[j + 1], hi[2]]))
            for j in range(ny) for i in range(nx)]


def _transit(rng, state: tuple[list[float], list[float]], lo_r: np.ndarray, hi_r: np.ndarray, lo: np.ndarray,
             hi: np.ndarray, speed: float) -> tuple[np.ndarray, tuple[list[float], list[float]]]:
    """From `state` (position, heading) into the region [lo_r, hi_r], inside by billiard's wall distance: at
    constant speed, heading for a random point of the region's middle and turning no faster than a billiard
    bounce (so the path stays C1). Samples (m) until it is in, and the state that follows them."""
    dt = 1.0 / _TRAJ_RATE_HZ
    r_wall = max(0.1, min(0.5, float(np.min(hi_r - lo_r)) / 8))  # as in _billiard_centres
    inner_lo, inner_hi = lo_r + 2.0 * r_wall, hi_r - 2.0 * r_wall
    goal = (inner_lo + (inner_hi - inner_lo) * rng.uniform(0.25, 0.75, 3)).tolist()
    max_turn = speed / r_wall * dt
    step = speed * dt
    lo_f, hi_f, in_lo, in_hi = lo.tolist(), hi.tolist(), inner_lo.tolist(), inner_hi.tolist()
    p, h = list(state[0]), list(state[1])
    # the goal is ≥ a quarter of the inner box from its faces, so the pursuit gets in long before this
    max_steps = math.ceil((float(np.linalg.norm(hi - lo)) / speed + 2 * math.pi * r_wall / speed) / dt) * 4
    out = []
    for _ in range(max_steps):
        if all(in_lo[i] <= p[i] <= in_hi[i] for i in range(3)):
            return np.array(out).reshape(-1, 3), (p, h)
        out.append(p)
        want = _unit([goal[i] - p[i] for i in range(3)])
        ang = math.acos(min(1.0, max(-1.0, _dot(h, want))))
        if ang > 1e-9:
            axis = _cross(h, want)
            if _dot(axis, axis) < 1e-18:  # heading straight away: turn about any perpendicular
                axis = _cross(h, [0.0, 0.0, 1.0] if abs(h[2]) < 0.9 else [1.0, 0.0, 0.0])
            h = _rotate(_unit(axis), min(ang, max_turn), h)
        p = [min(hi_f[i], max(lo_f[i], p[i] + step * h[i])) for i in range(3)]
    raise RuntimeError(f"the wand did not reach region {lo_r.tolist()}..{hi_r.tolist()} in {max_steps} steps")


def _wand_regions(cfg: ScenarioConfig, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wand that leaves cameras for minutes: billiard inside one region (_region_boxes) for region_s, then a
    transit at the same speed into the next; the regions are visited in a random order, all of them before
    any again, never the same twice in a row. A camera that sees one region sees no wand while it is elsewhere."""
    lo, hi = _wand_box(cfg)
    boxes = _region_boxes(cfg)
    speed = cfg.wand_speed_mps
    n = _sample_count(cfg)
    dwell = max(1, round(cfg.wand_region_s * _TRAJ_RATE_HZ))
    order = [int(i) for i in rng.permutation(len(boxes))]
    here = order.pop(0)
    seg, state = _billiard_centres(rng, *boxes[here], speed, min(dwell, n))
    segs, count = [seg], len(seg)
    while count < n:
        if not order:
            order = [int(i) for i in rng.permutation(len(boxes))]
            if order[0] == here:
                order.append(order.pop(0))
        here = order.pop(0)
        seg, state = _transit(rng, state, *boxes[here], lo, hi, speed)
        segs.append(seg)
        count += len(seg)
        if count < n:
            seg, state = _billiard_centres(rng, *boxes[here], speed, min(dwell, n - count), start=state)
            segs.append(seg)
            count += len(seg)
    return _with_directions(cfg, rng, np.concatenate(segs)[:n])


_WAND_PATHS = {"billiard": _wand_billiard, "waypoints": _wand_waypoints, "sweeps": _wand_sweeps,
               "regions": _wand_regions}
