"""The wand-path generators (wand.path, docs/scenarios.md) and the scenarios that differ from cube50 only in
the wand: each path is deterministic by seed, stays in the wand's box and has the property it is there for.

Trajectories are 120-300 s (under 0.3 s to build each); the regions and dense checks use the shipped 600 s.
"""

from __future__ import annotations

import functools
import tomllib

import numpy as np
import pytest

from camnet.errors import ConfigError
from camnet.packaged import packaged_file
from camnet.world.scenarios import _wand_box, _wand_trajectory, build_scenario, load_scenario_config

PATHS = ("billiard", "waypoints", "sweeps", "regions")
SHORT = {"wand.duration_s": 300.0}
SLOW_MPS = 0.2


def _path(name: str, path: str, seed: int = 0, **extra):
    return _built(name, path, seed, tuple(sorted(extra.items())))


@functools.cache  # several tests look at the same 300 s worlds; none changes one
def _built(name: str, path: str, seed: int, extra: tuple):
    return build_scenario(name, seed, overrides={**SHORT, "wand.path": path, **dict(extra)})


def _path_120s(path: str, seed: int):
    return _path("cube50", path, seed, **{"wand.duration_s": 120.0})


def _centres_m(sc) -> np.ndarray:
    """The wand's centre at the trajectory's own 100 Hz samples (where the spline passes through them)."""
    t_s = np.arange(round(sc.config.duration_s * 100) + 1) / 100
    P1, P2 = sc.wand_at(t_s)
    return 0.5 * (P1 + P2)


def _speeds_mps(sc) -> np.ndarray:
    return np.linalg.norm(np.diff(_centres_m(sc), axis=0), axis=1) * 100


# --------------------------------------------------------------------------------------------------
# Every path
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", PATHS)
def test_deterministic_by_seed(path):
    t_s = np.linspace(0.0, 120.0, 1201)
    ov = {"wand.duration_s": 120.0, "wand.path": path}
    a, b, c = (build_scenario("cube50", seed, overrides=ov) for seed in (3, 3, 4))
    for P_a, P_b in zip(a.wand_at(t_s), b.wand_at(t_s), strict=True):
        assert np.array_equal(P_a, P_b)
    assert np.abs(a.wand_at(t_s)[0] - c.wand_at(t_s)[0]).max() > 1.0


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("name", ["cube50", "room12"])
def test_stays_in_the_box_with_a_rigid_turning_wand(name, path):
    sc = _path(name, path)
    lo, hi = _wand_box(sc.config)
    _, samples_m, _ = _wand_trajectory(sc.config, np.random.default_rng([0, 1]))
    assert np.all(samples_m >= lo) and np.all(samples_m <= hi)
    t_s = np.linspace(0.0, 300.0, 300001)  # between the 100 Hz samples too
    spline_m = sc._center(t_s)  # before wand_at's clip: its overshoot at the faces is ~0.5 mm
    assert np.all(spline_m >= lo - 2e-3) and np.all(spline_m <= hi + 2e-3)
    P1, P2 = sc.wand_at(t_s)
    centre = 0.5 * (P1 + P2)
    np.testing.assert_allclose(np.linalg.norm(P1 - P2, axis=1), sc.config.wand_length_m, atol=1e-12)
    # the whole box is used, not one corner (each path spans ≥ 60 % of it along every axis)
    assert np.all(centre.max(axis=0) - centre.min(axis=0) > 0.6 * (hi - lo))
    # no path is faster than speed_mps (the smoothed ones are averages of velocities of that speed)
    assert _speeds_mps(sc).max() <= sc.config.wand_speed_mps * (1 + 1e-6)
    u = (P1 - P2)[::10000]
    assert np.min(u @ u[0]) < 0.5 * sc.config.wand_length_m ** 2  # the shared direction process turns it


def test_direction_process_is_the_same_for_every_path():
    # the direction is drawn after the path from the same stream, so it differs between paths, but its
    # statistics do not: the wand's axis turns at the configured rate on every path
    for path in PATHS:
        u = _path_120s(path, 0)._dir_q
        rate_rad_s = np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=1), -1, 1)) * 100
        # |w ⟂ u| of an isotropic OU with std 1 rad/s per axis: mean ≈ sqrt(pi/2) ≈ 1.25 rad/s
        assert 0.9 < rate_rad_s.mean() < 1.6, (path, rate_rad_s.mean())


# --------------------------------------------------------------------------------------------------
# billiard: unchanged
# --------------------------------------------------------------------------------------------------
# cube50 seed 0 with duration_s = 300, computed with the generator before wand.path existed (commit 7f94ed6)
_BILLIARD_T_S = [0.0, 0.05, 37.3, 150.0, 299.95]
_BILLIARD_LEDS_M = [
    ((15.883027462271315, 11.068934097200366, 14.965006888632757),
     (15.809136276072714, 10.645207408986423, 14.062235718126406)),
    ((15.839843048996478, 11.02115096099585, 15.042512205600014),
     (15.784920294262445, 10.655497945976037, 14.113382847749696)),
    ((4.767813291200086, 6.510127442762676, 4.403830457319313),
     (4.821252990850252, 6.525094952204081, 5.402289355903737)),
    ((6.486068527116624, 3.166932732308005, 3.369460706143471),
     (7.172579440747432, 3.378951293439607, 2.6739386754345373)),
    ((13.807086219559235, 16.792850351230353, 6.5620758168838975),
     (13.30175222970275, 17.26968434698406, 7.281288510868981)),
]


@pytest.mark.parametrize("overrides", [SHORT, {**SHORT, "wand.path": "billiard"}])
def test_billiard_is_unchanged(overrides):
    sc = build_scenario("cube50", 0, overrides=overrides)
    assert sc.config.wand_path == "billiard"
    P1, P2 = sc.wand_at(np.array(_BILLIARD_T_S))
    expected = np.array(_BILLIARD_LEDS_M)
    np.testing.assert_allclose(P1, expected[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(P2, expected[:, 1], rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------------------
# waypoints, sweeps, regions: what each is for
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("path", "within_2pct"), [("waypoints", 0.85), ("regions", 0.97), ("sweeps", 0.8)])
@pytest.mark.parametrize("seed", [0, 1])
def test_moves_at_the_configured_speed(path, within_2pct, seed):
    sc = _path("cube50", path, seed)
    v = sc.config.wand_speed_mps
    speed = _speeds_mps(sc)
    moving = speed[speed > SLOW_MPS]
    assert abs(np.median(moving) / v - 1) < 0.005
    # slower only in rounded corners (waypoints, sweeps) or while sliding along a face (regions, as billiard)
    assert np.mean(np.abs(moving / v - 1) < 0.02) > within_2pct


@pytest.mark.parametrize("seed", [0, 1])
def test_waypoints_crowd_the_middle_of_the_volume(seed):
    def middle_fraction(sc):
        lo, hi = _wand_box(sc.config)
        c = _centres_m(sc)
        return np.mean(np.all((c > lo + (hi - lo) / 4) & (c < hi - (hi - lo) / 4), axis=1))

    # the middle half of each axis is 1/8 of the box: billiard spends less than that there, waypoints more
    billiard, waypoints = middle_fraction(_path("cube50", "billiard", seed)), middle_fraction(
        _path("cube50", "waypoints", seed))
    assert waypoints > 0.25 and waypoints > 2 * billiard, (waypoints, billiard)


def test_waypoints_pause_holds_the_wand_still():
    still = [np.mean(_speeds_mps(_path("cube50", "waypoints", 0, **{"wand.pause_s": p})) < SLOW_MPS)
             for p in (0.0, 3.0)]
    # a leg is ~11 m (7.5 s at 1.5 m/s): a 3 s pause, less ~0.5 s of smoothing, is about a quarter of the time
    assert still[0] < 0.01 and 0.15 < still[1] < 0.35, still


@pytest.mark.parametrize("seed", [0, 1])
def test_sweeps_dwell(seed):
    sc = _path("cube50", "sweeps", seed)
    assert sc.config.wand_pause_s == 2.0  # the sweeps default
    slow = _speeds_mps(sc) < SLOW_MPS
    assert slow.mean() > 0.12
    assert np.mean(_speeds_mps(_path("cube50", "billiard", seed)) < SLOW_MPS) < 0.02
    # the stillness comes in stretches: ≥ 1 s still at the ends of passes, many of them
    edges = np.flatnonzero(np.diff(np.r_[0, slow.astype(int), 0]))
    runs_s = (edges[1::2] - edges[::2]) / 100
    assert np.sum(runs_s >= 1.0) >= 20, runs_s


def test_regions_dwell_in_each_quadrant_in_turn():
    sc = build_scenario("cube50-regions", 0)
    c = _centres_m(sc)
    quadrant = (c[:, 0] > 10.0).astype(int) + 2 * (c[:, 1] > 10.0)
    # billiard slides along a region's faces: within 1 mm of a dividing plane, a sample keeps the last quadrant
    clear = np.flatnonzero(np.all(np.abs(c[:, :2] - 10.0) > 1e-3, axis=1))
    quadrant = quadrant[clear[np.maximum(np.searchsorted(clear, np.arange(len(c)), side="right") - 1, 0)]]
    edges = np.flatnonzero(np.diff(quadrant)) + 1
    starts, ends = np.r_[0, edges], np.r_[edges, len(quadrant)]
    stays = [(int(quadrant[s]), (e - s) / 100) for s, e in zip(starts, ends, strict=True) if e - s > 1000]
    # four stays of ≥ region_s (150 s) plus the transit's time inside, one per quadrant; the last is cut at 600 s
    assert sorted(q for q, _ in stays) == [0, 1, 2, 3], stays
    assert all(150.0 <= d < 165.0 for _, d in stays[:-1]) and stays[-1][1] > 100.0, stays


def _longest_absence_s(sc) -> np.ndarray:
    """Per camera, the longest stretch (s) of frames in which it sees no LED of the wand."""
    P1, P2 = sc.wand_at(sc.frame_times_s)
    out = []
    for cid in sc.camera_ids:
        seen = sc.project(cid, P1)[1] | sc.project(cid, P2)[1]
        edges = np.flatnonzero(np.diff(np.r_[1, seen.astype(int), 1]))
        out.append((edges[1::2] - edges[::2]).max(initial=0) / sc.config.rate_hz)
    return np.array(out)


def test_regions_leave_cameras_without_the_wand_for_minutes():
    billiard = _longest_absence_s(build_scenario("cube50", 0))
    regions = _longest_absence_s(build_scenario("cube50-regions", 0))
    # billiard's cameras also go a minute or more without the wand (each sees part of a 20 m cube), but
    # with regions a third or more of them miss it for a whole region's 150 s, and some for twice that
    assert np.sum(regions >= 150.0) >= 15 and np.sum(billiard >= 150.0) <= 10, (regions, billiard)
    assert regions.max() >= 300.0 and billiard.max() < 300.0
    assert np.median(regions) > 1.4 * np.median(billiard)


# --------------------------------------------------------------------------------------------------
# The scenario files
# --------------------------------------------------------------------------------------------------
_PATH_KEYS = {"path", "pause_s", "regions", "region_s"}
_VARIANTS = {"cube50-waypoints": "waypoints", "cube50-sweeps": "sweeps", "cube50-regions": "regions",
             "cube50-dense": "billiard"}


def _raw(name: str) -> dict:
    return tomllib.loads(packaged_file("scenarios", f"{name}.toml").read_text())


@pytest.mark.parametrize(("name", "path"), _VARIANTS.items())
def test_variants_are_cube50_but_for_the_wand_path(name, path):
    base, raw = _raw("cube50"), _raw(name)
    assert raw["name"] == name and "\n" not in raw["description"] and raw["description"]
    assert raw.get("wand", {}).get("path", "billiard") == path
    for d in (base, raw):
        del d["name"], d["description"]
        for k in _PATH_KEYS:
            d["wand"].pop(k, None)
    if name == "cube50-dense":
        assert raw["wand"].pop("rate_hz") == 2 * base["wand"].pop("rate_hz")
    assert raw == base
    # so a seed gives cube50's cameras and intrinsics
    a, b = build_scenario("cube50", 5, overrides={"wand.duration_s": 1.0}), build_scenario(
        name, 5, overrides={"wand.duration_s": 1.0})
    assert a.intrinsics == b.intrinsics
    assert all(np.array_equal(a.T_world_cam[c], b.T_world_cam[c]) for c in a.camera_ids)


def test_dense_is_cube50_with_twice_the_frames():
    base, dense = load_scenario_config("cube50"), load_scenario_config("cube50-dense")
    assert (dense.duration_s, dense.rate_hz) == (base.duration_s, 2 * base.rate_hz) == (600.0, 20.0)
    assert dense.frame_count == 2 * base.frame_count == 12000
    # the same path, only sampled twice as often (300 s of it: the path does not depend on the frame rate)
    a, b = build_scenario("cube50", 0, overrides=SHORT), build_scenario("cube50-dense", 0, overrides=SHORT)
    np.testing.assert_array_equal(b.frame_times_s, np.arange(6000) / 20.0)
    assert np.array_equal(b.frame_times_s[::2], a.frame_times_s)
    t_s = np.linspace(0.0, 300.0, 3001)
    for P_a, P_b in zip(a.wand_at(t_s), b.wand_at(t_s), strict=True):
        assert np.array_equal(P_a, P_b)


def test_path_defaults():
    assert load_scenario_config("cube50").wand_path == "billiard"
    wp, sw, rg = (load_scenario_config("cube50", {"wand.path": p}) for p in ("waypoints", "sweeps", "regions"))
    assert wp.wand_pause_s == 0.0 and sw.wand_pause_s == 2.0
    assert (rg.wand_regions, rg.wand_region_s) == (4, 150.0)


# --------------------------------------------------------------------------------------------------
# Bad keys
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "overrides", "expect"), [
    ("cube50", {"wand.path": "spiral"},
     "unknown wand.path 'spiral'; expected one of billiard, waypoints, sweeps, regions"),
    ("cube50", {"wand.path": 2}, "'path' must be str"),
    ("cube50", {"wand.path": "waypoints", "wand.pause_s": -1.0}, "wand.pause_s must be ≥ 0, found -1.0"),
    ("cube50", {"wand.path": "sweeps", "wand.pause_s": "long"}, "'pause_s' must be a finite number"),
    ("cube50", {"wand.pause_s": 1.0}, "wand.pause_s applies to wand.path 'waypoints' or 'sweeps', not 'billiard'"),
    ("cube50", {"wand.path": "sweeps", "wand.regions": 4}, "wand.regions applies to wand.path 'regions', not"),
    ("cube50-regions", {"wand.path": "billiard"}, "wand.regions applies to wand.path 'regions', not 'billiard'"),
    ("cube50", {"wand.path": "regions", "wand.regions": 1}, "wand.regions must be in 2..16, found 1"),
    ("cube50", {"wand.path": "regions", "wand.regions": 17}, "wand.regions must be in 2..16, found 17"),
    ("cube50", {"wand.path": "regions", "wand.regions": 4.0}, "'regions' must be int"),
    ("cube50", {"wand.path": "regions", "wand.region_s": 0.0}, "wand.region_s must be > 0, found 0.0"),
    ("room12", {"wand.path": "regions", "wand.regions": 7},
     "wand.regions = 7 makes regions of 0.86 x 4.00 m; each must be at least 1.0 m across"),
])
def test_bad_wand_path_keys(name, overrides, expect):
    with pytest.raises(ConfigError) as ei:
        load_scenario_config(name, overrides)
    msg = str(ei.value)
    assert f"{name}.toml [wand]" in msg and expect in msg, msg
