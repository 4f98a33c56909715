"""Realism options: corruptions happen at the requested rates and the `injected` record says exactly what
was changed.

A clean and a corrupted build with the same seed draw identical pixel noise (the noise comes first in
the observation stream), so the two can be compared row by row.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet.world.scenarios import build_scenario

DURATION = {"wand.duration_s": 20.0}


def _rows(obs) -> dict[tuple[str, float], tuple[np.ndarray, np.ndarray]]:
    return {(str(c), round(float(t), 6)): (a, b)
            for c, t, a, b in zip(obs.camera_id, obs.timestamp, obs.uv1, obs.uv2, strict=True)}


def _pair(seed: int, **rates):
    ov = {**DURATION, **{f"realism.{k}": v for k, v in rates.items()}}
    clean, none = build_scenario("cube50", seed, overrides=DURATION).observations()
    assert none == {"dropped_leds": 0, "reflections": [], "swaps": []}
    sc = build_scenario("cube50", seed, overrides=ov)
    corrupted, injected = sc.observations()
    return sc, _rows(clean), _rows(corrupted), injected


def _within_binomial(k: int, n: int, p: float, z: float = 4.0) -> bool:
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))


def _same(x, y) -> bool:
    return np.array_equal(x, y, equal_nan=True)


NAN2 = np.array([np.nan, np.nan])


def test_drops_at_the_requested_rate_and_recorded():
    rate = 0.1
    _, clean, corr, inj = _pair(1, drop_rate=rate)
    assert set(corr) <= set(clean)
    eligible = dropped = 0
    for key, (a, b) in clean.items():
        ca, cb = corr.get(key, (NAN2, NAN2))  # a row whose every LED was dropped disappears
        for before, after in ((a, ca), (b, cb)):
            if np.isnan(before[0]):
                assert np.isnan(after[0])
                continue
            eligible += 1
            if np.isnan(after[0]):
                dropped += 1
            else:
                assert _same(before, after)  # a kept LED is untouched
    assert dropped == inj["dropped_leds"] > 0
    assert _within_binomial(dropped, eligible, rate), (dropped, eligible)
    assert inj["reflections"] == [] and inj["swaps"] == []


def test_reflections_at_the_requested_rate_and_recorded():
    rate = 0.05
    sc, clean, corr, inj = _pair(2, reflection_rate=rate)
    assert set(corr) == set(clean)
    recorded = {(c, t): led for c, t, led in inj["reflections"]}
    assert len(recorded) == len(inj["reflections"])  # a row is reflected at most once
    lo, hi = sc.config.realism.reflection_offset_px
    for key, (a, b) in clean.items():
        ca, cb = corr[key]
        if key not in recorded:
            assert _same(a, ca) and _same(b, cb)
            continue
        moved, fixed = ((a, ca), (b, cb)) if recorded[key] == 1 else ((b, cb), (a, ca))
        assert _same(*fixed)
        assert not np.isnan(moved[0][0])
        assert lo - 1e-9 <= np.linalg.norm(moved[1] - moved[0]) <= hi + 1e-9
        assert sc.intrinsics[key[0]].in_image(moved[1])
    assert _within_binomial(len(recorded), len(clean), rate), (len(recorded), len(clean))
    assert inj["dropped_leds"] == 0 and inj["swaps"] == []


def test_swaps_at_the_requested_rate_and_recorded():
    rate = 0.05
    _, clean, corr, inj = _pair(3, swap_rate=rate)
    assert set(corr) == set(clean)
    swapped = {(c, t) for c, t in inj["swaps"]}
    both = 0
    for key, (a, b) in clean.items():
        ca, cb = corr[key]
        has_both = not (np.isnan(a[0]) or np.isnan(b[0]))
        both += has_both
        if key in swapped:
            assert has_both  # a swap needs two LEDs
            assert _same(ca, b) and _same(cb, a)
        else:
            assert _same(a, ca) and _same(b, cb)
    assert _within_binomial(len(swapped), both, rate), (len(swapped), both)


def test_all_options_together_are_fully_accounted_for():
    """Order: drops, then reflections (on a remaining LED), then swaps; a reflection's LED number is its
    identity before any swap. Undoing the recorded swaps and reflections leaves only the recorded drops."""
    _, clean, corr, inj = _pair(4, drop_rate=0.08, reflection_rate=0.05, swap_rate=0.05)
    swapped = {(c, t) for c, t in inj["swaps"]}
    reflected = {(c, t): led for c, t, led in inj["reflections"]}
    assert swapped and reflected and inj["dropped_leds"]
    dropped = 0
    for key, (a, b) in clean.items():
        ca, cb = corr.get(key, (NAN2, NAN2))
        if key in swapped:
            ca, cb = cb, ca
        leds = [(a, ca), (b, cb)]
        for k, (before, after) in enumerate(leds, start=1):
            if np.isnan(before[0]):
                assert np.isnan(after[0])
            elif np.isnan(after[0]):
                dropped += 1
                assert reflected.get(key) != k  # a dropped LED is never the reflected one
            elif reflected.get(key) == k:
                assert not _same(before, after)
            else:
                assert _same(before, after)
    assert dropped == inj["dropped_leds"]


@pytest.mark.parametrize("key", ["drop_rate", "reflection_rate", "swap_rate"])
def test_zero_rates_inject_nothing(key):
    sc = build_scenario("cube50", 0, overrides={"wand.duration_s": 3.0, f"realism.{key}": 0.0})
    assert sc.observations()[1] == {"dropped_leds": 0, "reflections": [], "swaps": []}
