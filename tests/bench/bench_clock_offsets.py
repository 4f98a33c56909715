"""Free-running cameras: the central solve with each camera's clock offset estimated, against the same run with
perfect sync and against ignoring the offsets (not collected by pytest).

    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_clock_offsets.py --scenario cube50-clocks --seeds 0-1
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_clock_offsets.py --scenario cube50-clocks --seeds 2-5
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_clock_offsets.py --scenario room12-clocks --seeds 0-3

The scenario (default cube50-clocks: 25/30/60 Hz cameras, offsets U(0, 0.5 s), random phase; cut to
`--duration-s`, default 120 s) is rendered twice from one seed: with its offsets, and with offsets of zero (the same
cameras, rates, phases, wand and pixel noise: only the stamps differ). Three solves:

* sync: the zero-offset rows, the offsets given as zero (`SolveOptions.clock_offsets_s`): perfect sync;
* estimated: the rows with offsets, estimated (`clock_offsets="auto"`: the timestamps do not group); a camera
  whose offset the wand does not determine is left out (`leave_out_undetermined`) of all three solves;
* ignored: the rows with offsets, the offsets given as zero.

All three resample every camera's track at the same common instants (the lowest rate), so the ratio
estimated / sync is what estimating the offsets costs. Per seed: translation and rotation RMSE in the reference
camera's frame (no fit, as `camnet calibrate score`) of each, the ratios to sync, the cameras calibrated, the
offset error (ms, estimated minus true, relative to the reference camera: median and max |error|, and the largest
|error| / σ) and the solve times.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from camnet.calib.formats import Calibration, CameraPose
from camnet.calib.score import score
from camnet.calib.solve import SolveOptions, solve
from camnet.errors import CamnetError
from camnet.world.scenarios import build_scenario


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def _solve(obs, sc, opts) -> tuple[dict | None, float]:
    t0 = time.perf_counter()
    try:
        res = solve(obs, sc.intrinsics, sc.wand_length_m, opts)
    except CamnetError as e:
        return {"error": str(e)[:120]}, time.perf_counter() - t0
    return {"res": res}, time.perf_counter() - t0


def run(scenario: str, seed: int, duration_s: float, clock_rounds: int | None = None) -> dict:
    sc = build_scenario(scenario, seed=seed, overrides={"wand.duration_s": duration_s})
    sync = build_scenario(scenario, seed=seed, overrides={"wand.duration_s": duration_s, "clocks.offset_s": [0, 0]})
    obs, _ = sc.observations()
    obs_sync, _ = sync.observations()
    truth = Calibration(sc.camera_ids[0], sc.wand_length_m,
                        {c: CameraPose(T[:3, :3], T[:3, 3]) for c, T in sc.T_world_cam.items()})
    zero = {c: 0.0 for c in sc.camera_ids}
    rounds = {} if clock_rounds is None else {"clock_rounds": clock_rounds}
    est = _solve(obs, sc, SolveOptions(seed=seed, leave_out_undetermined=True, **rounds))
    # a camera whose offset the wand does not determine is left out of all three solves
    left_out = sorted(c for c, why in ((est[0]["res"].calibration.uncalibrated or {}) if "res" in est[0] else {}
                                       ).items() if why.startswith("left out"))
    obs = obs.subset(~np.isin(obs.camera_id, left_out))
    obs_sync = obs_sync.subset(~np.isin(obs_sync.camera_id, left_out))
    runs = {"sync": _solve(obs_sync, sync, SolveOptions(seed=seed, clock_offsets_s=zero)), "estimated": est,
            "ignored": _solve(obs, sc, SolveOptions(seed=seed, clock_offsets_s=zero))}
    out = {"seed": seed, "cameras": len(sc.camera_ids), "left_out": left_out}
    for name, (r, t) in runs.items():
        out[f"time_{name}"] = t
        if "error" in r:
            out[name] = r["error"]
            continue
        cal = r["res"].calibration
        s = score(truth, cal)
        out[name] = {"t_mm": 1000 * s["translation_rmse_m"], "r_deg": s["rotation_rmse_deg"],
                     "calibrated": len(cal.cameras)}
    est = runs["estimated"][0]
    if "res" in est:
        res = est["res"]
        ref = res.calibration.reference_camera
        err, z = [], []
        for c, v in res.clocks.items():
            if c == ref:
                continue
            true = sc.clocks[c].offset_s - sc.clocks[ref].offset_s
            err.append(1000 * (v["offset_s"] - true))
            z.append(abs(v["offset_s"] - true) / v["sigma_offset_s"])
        err = np.abs(np.array(err))
        out["note"] = next((n for n in res.notes if "refined" in n), "")
        out["offset_ms"] = {"median": float(np.median(err)), "max": float(err.max()), "max_z": float(max(z)),
                            "sigma_median_ms": float(np.median([1000 * v["sigma_offset_s"] for c, v in
                                                                res.clocks.items() if c != ref]))}
    return out


def _fmt(row: dict) -> str:
    def part(name):
        v = row[name]
        if isinstance(v, str):
            return f"{name}: failed ({v})"
        return f"{name} {v['t_mm']:.2f} mm {v['r_deg']:.4f}° ({v['calibrated']} cams)"

    s = [f"seed {row['seed']}", part("sync"), part("estimated"), part("ignored"),
         f"left out {','.join(row['left_out']) or 'none'}"]
    if isinstance(row["sync"], dict):
        for name in ("estimated", "ignored"):
            if isinstance(row[name], dict):
                s.append(f"{name}/sync t {row[name]['t_mm'] / row['sync']['t_mm']:.2f}× "
                         f"r {row[name]['r_deg'] / row['sync']['r_deg']:.2f}×")
    if "offset_ms" in row:
        o = row["offset_ms"]
        s.append(f"offset error median {o['median']:.3f} ms, max {o['max']:.3f} ms, max |err|/σ {o['max_z']:.1f}, "
                 f"σ median {o['sigma_median_ms']:.3f} ms")
    s.append(row.get("note", ""))
    s.append("times " + " ".join(f"{k[5:]} {row[k]:.0f} s" for k in row if k.startswith("time_")))
    return "; ".join(s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="cube50-clocks")
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--duration-s", type=float, default=120.0)
    ap.add_argument("--clock-rounds", type=int, default=None, help="SolveOptions.clock_rounds (default: its own)")
    args = ap.parse_args()
    rows = []
    for seed in _seeds(args.seeds):
        row = run(args.scenario, seed, args.duration_s, args.clock_rounds)
        rows.append(row)
        print(_fmt(row), flush=True)
    ok = [r for r in rows if all(isinstance(r[k], dict) for k in ("sync", "estimated"))]
    if ok:
        t = [r["estimated"]["t_mm"] / r["sync"]["t_mm"] for r in ok]
        rr = [r["estimated"]["r_deg"] / r["sync"]["r_deg"] for r in ok]
        print(f"{args.scenario} seeds {args.seeds}: estimated/sync translation median {np.median(t):.2f}× max "
              f"{max(t):.2f}×, rotation median {np.median(rr):.2f}× max {max(rr):.2f}×; offset error max "
              f"{max(r['offset_ms']['max'] for r in ok):.3f} ms")


if __name__ == "__main__":
    main()
