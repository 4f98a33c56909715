"""Benchmark: the moving-targets comparison of the tracking issue, over seeds and both walk generators.

The same runs (`camnet sim track`: the paper's room, five walkers, w = [1, 1, 1, 1, 10], 120 images; or
`--room hall10 --targets N`, the last target weighing 10) with each
control: camnet's cooperative control (biased ordering), sequential turns without the bias, best camera only,
and fixed wide cameras. Per run the tracking RMSE, the share of images in which every target is tracked (σ and
error ≤ P̄), the worst target's share and its RMSE, the imaging utility and the high-weight target's pixels;
then the must-shows per run: cooperative beats fixed on imaging while every target is tracked ≥ 95 % of the
time, and the biased ordering beats the unbiased one on the worst target (its share of the images tracked, and
its RMSE). The value's defaults were chosen looking at waypoint seeds 0-3 and wandering seeds 0-1 (`LOOKED_AT`);
the checks are also counted over the seeds after those.

    .venv/bin/python tests/bench/bench_track_controls.py [--seeds 0-5] [--walks waypoints,wandering]
        [--lens room|evi-d70] [--identified] [--saturation-sd-m 0.2] [--room hall10 --targets 10]
        [--steps 120] [--jobs 2] [--json out.json]

`--lens evi-d70` is a real PTZ's 48° lens (719-12937 focal pixels), always with marker identities; `--identified`
gives the room's lens the identities too (each detection shows its target, as distinct marker colours do).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from camnet.sim.track import CONTROLS, TrackOptions, run_tracking
from camnet.tracking.value import ValueParams

LENSES = {"room": {}, "evi-d70": {"zoom_px": (719.0, 12937.0), "identified": True}}
HIGH_WEIGHT = 10.0  # the last target's imaging weight; the others' 1
LOOKED_AT = {"waypoints": 4, "wandering": 2}  # seeds below these were looked at when the defaults were chosen
KEYS = ("rmse_m", "all_tracked_fraction", "worst_target_tracked_fraction", "worst_target_rmse_m",
        "imaging_utility_mean", "pixels_on_high_weight_median")


def weights(targets: int) -> tuple[float, ...]:
    return (1.0,) * (targets - 1) + (HIGH_WEIGHT,)


def one(args: tuple) -> tuple[tuple[str, int, str], dict]:
    control, walk, seed, lens, steps, identified, saturation_sd_m, room, targets = args
    opts = TrackOptions(control=control, targets=targets, weights=weights(targets), walk=walk, steps=steps,
                        seed=seed, room=room, value=ValueParams(saturation_sd_m=saturation_sd_m),
                        **{"identified": identified, **LENSES[lens]})
    s = run_tracking(opts).summary
    return (walk, seed, control), {k: s[k] for k in KEYS}


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(x) for x in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0-5")
    ap.add_argument("--walks", default="waypoints,wandering")
    ap.add_argument("--controls", default=",".join(CONTROLS))
    ap.add_argument("--lens", choices=sorted(LENSES), default="room")
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--room", default="ucr3", help="ucr3 or hall10 (camnet.world.rooms)")
    ap.add_argument("--targets", type=int, default=5)
    ap.add_argument("--identified", action="store_true", help="the targets carry markers of distinct colours")
    ap.add_argument("--saturation-sd-m", type=float, default=ValueParams.saturation_sd_m,
                    help="the value's tracking saturation (0: the paper's Eq. 18)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", help="write every run's figures here")
    a = ap.parse_args()
    controls = a.controls.split(",")
    jobs = [(c, w, s, a.lens, a.steps, a.identified, a.saturation_sd_m, a.room, a.targets)
            for w in a.walks.split(",") for s in seeds_of(a.seeds) for c in controls]
    with ProcessPoolExecutor(a.jobs) as pool:
        res = dict(pool.map(one, jobs))
    print(f"room {a.room}, lens {a.lens}{', identified' if a.identified else ''}, tracking saturates at σ "
          f"{a.saturation_sd_m} m, w = {list(weights(a.targets))}, {a.steps} images; "
          f"defaults chosen looking at seeds below "
          f"{LOOKED_AT}")
    print(f"{'walk':10s} {'seed':>4s} {'control':12s} {'RMSE m':>7s} {'all':>5s} {'worst':>6s} {'worst m':>8s} "
          f"{'imaging':>8s} {'hw px':>6s}")
    checks = []
    for (walk, seed, control), r in res.items():
        print(f"{walk:10s} {seed:4d} {control:12s} {r['rmse_m']:7.3f} {r['all_tracked_fraction']:5.0%} "
              f"{r['worst_target_tracked_fraction']:6.0%} {r['worst_target_rmse_m']:8.3f} "
              f"{r['imaging_utility_mean']:8.2f} "
              f"{r['pixels_on_high_weight_median']:6.0f}")
    for walk in a.walks.split(","):
        for seed in seeds_of(a.seeds):
            coop, fixed, seq = (res.get((walk, seed, c)) for c in ("cooperative", "fixed", "sequential"))
            if coop is None or fixed is None or seq is None:
                continue
            checks.append((seed >= LOOKED_AT.get(walk, 0), coop["imaging_utility_mean"] > fixed["imaging_utility_mean"],
                           coop["all_tracked_fraction"] >= 0.95,
                           coop["worst_target_tracked_fraction"] > seq["worst_target_tracked_fraction"],
                           coop["worst_target_tracked_fraction"] >= seq["worst_target_tracked_fraction"],
                           coop["worst_target_rmse_m"] < seq["worst_target_rmse_m"]))
    for name, sel in (("all seeds", checks), ("held-out seeds", [x for x in checks if x[0]])):
        if not sel:
            continue
        c = np.array([x[1:] for x in sel])
        print(f"{name}: cooperative beats fixed on imaging in {c[:, 0].sum()}/{len(c)} runs, every target tracked "
              f"≥ 95 % in {c[:, 1].sum()}/{len(c)}, biased beats sequential on the worst target in "
              f"{c[:, 2].sum()}/{len(c)} (ties or better in {c[:, 3].sum()}/{len(c)}), and on the worst target's RMSE "
              f"in {c[:, 4].sum()}/{len(c)}")
    for control in controls:
        rows = [r for (_, _, c), r in res.items() if c == control]
        print(f"median {control:12s} " + ", ".join(f"{k} {np.median([r[k] for r in rows]):.3f}" for k in KEYS))
    if a.json:
        with open(a.json, "w") as f:
            json.dump([{"walk": w, "seed": s, "control": c, **r} for (w, s, c), r in res.items()], f, indent=1)


if __name__ == "__main__":
    main()
