"""A bumped camera in the simulated p2p network, over seeds (docs/p2p.md, "A moved camera"): per seed one camera
(1 + seed mod 5, never the reference) turned by --deg about its own x, y or z axis (by seed) at --bump-s, and the
same world unbumped. Prints per run the time to detection, the time until the bumped camera is back within
10 mm / 0.1° of its moved pose, its error at the end, the others' largest pose change over the bump and against the
unbumped run (in their σ), and the false alarms (detections by cameras not bumped, in both runs) per camera-hour.
The moved-camera watch's defaults were set on seeds 0-2 (--seeds 0,1,2); report the others as held out.

    PYTHONPATH=. nice -n 10 python tests/bench/bench_bumped_camera.py --seeds 0,1,2 --workers 2
    PYTHONPATH=. nice -n 10 python tests/bench/bench_bumped_camera.py --seeds 3,4,5,6,7 --workers 2
    PYTHONPATH=. nice -n 10 python tests/bench/bench_bumped_camera.py --seeds 0 --node-param factors.enabled=false
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

ROOM_PARAMS = {"pairs.capacity": 600, "frames.adjust_interval_s": 5.0, "factors.lambda_min": 0.05}
AXES = ("y", "x", "z")


def one(args: tuple[str, int, float, float, float, dict]) -> dict:
    from camnet.sim.bumped import against_unbumped, run_bumped
    from camnet.world.bump import Bump
    from camnet.world.scenarios import build_scenario

    scenario, seed, bump_s, after_s, deg, extra = args
    params = {**ROOM_PARAMS, **extra}
    n = len(build_scenario(scenario, seed).camera_ids)
    cam = str(1 + seed % (n - 1))
    t0 = time.perf_counter()
    b = run_bumped(scenario, seed, Bump(cam, bump_s, deg, AXES[seed % 3]), t_end_s=bump_s + after_s, node=params)
    c = run_bumped(scenario, seed, None, t_end_s=bump_s + after_s, t_mark_s=bump_s, node=params)
    vs = against_unbumped(b, c)
    return {"seed": seed, "camera": cam, "axis": AXES[seed % 3], "detect_s": b.t_detect_s,
            "recal_s": b.t_recalibrate_s, "err_mm": 1e3 * b.bumped_error_m, "err_deg": b.bumped_error_deg,
            "change_sigma": b.others_max_sigma, "clean_change_sigma": c.others_max_sigma,
            "status_sigma": max(b.others_status_sigma.values(), default=math.nan),
            "clean_status_sigma": max(c.others_status_sigma.values(), default=math.nan),
            "vs_clean_sigma": max(vs.values(), default=math.nan), "false_alarms": b.false_alarms + c.false_alarms,
            "camera_hours": b.camera_hours + c.camera_hours, "wall_s": time.perf_counter() - t0}


def _f(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="ring6")
    ap.add_argument("--seeds", default="3,4,5,6,7")
    ap.add_argument("--bump-s", type=float, default=45.0, help="the bump's time on the scenario clock")
    ap.add_argument("--after-s", type=float, default=45.0, help="how long the run goes on after it")
    ap.add_argument("--deg", type=float, default=2.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--node-param", action="append", default=[], metavar="KEY=VALUE",
                    help="a node parameter over the room's (TOML value), e.g. factors.enabled=false")
    a = ap.parse_args()
    import tomllib

    extra = {k: tomllib.loads(f"v = {v}")["v"] for k, v in (p.split("=", 1) for p in a.node_param)}
    seeds = [int(s) for s in a.seeds.split(",")]
    jobs = [(a.scenario, s, a.bump_s, a.after_s, a.deg, extra) for s in seeds]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as ex:
            rows = list(ex.map(one, jobs))
    else:
        rows = [one(j) for j in jobs]
    print(f"{a.scenario}, {a.deg}° at {a.bump_s:.0f} s, {a.after_s:.0f} s after; seeds {a.seeds}; {extra or ''}")
    print("| seed | camera | axis | detected (s) | within 10 mm / 0.1° (s) | end error (mm / °) | others' change "
          "(max σ) | unbumped run's change (max σ) | others vs unbumped run (max σ) | others' change as status "
          "(max σ) | unbumped, as status | false alarms |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['seed']} | {r['camera']} | {r['axis']} | {_f(r['detect_s'], '.1f')} | {_f(r['recal_s'], '.1f')} "
              f"| {_f(r['err_mm'], '.1f')} / {_f(r['err_deg'], '.3f')} | {_f(r['change_sigma'], '.2f')} "
              f"| {_f(r['clean_change_sigma'], '.2f')} | {_f(r['vs_clean_sigma'], '.2f')} "
              f"| {_f(r['status_sigma'], '.2f')} | {_f(r['clean_status_sigma'], '.2f')} | {r['false_alarms']} |")
    det = [r["detect_s"] for r in rows if r["detect_s"] is not None]
    rec = [r["recal_s"] for r in rows if r["recal_s"] is not None]
    hours = sum(r["camera_hours"] for r in rows)
    fa = sum(r["false_alarms"] for r in rows)
    print(f"detected {len(det)}/{len(rows)} (median {_f(float(np.median(det)) if det else None, '.1f')} s), "
          f"recalibrated {len(rec)}/{len(rows)} (median {_f(float(np.median(rec)) if rec else None, '.1f')} s); "
          f"false alarms {fa} in {hours:.2f} camera-hours; wall {sum(r['wall_s'] for r in rows):.0f} s")


if __name__ == "__main__":
    main()
