"""Benchmark: the exact optimum of the information one-hop nodes own, against the central solve on every frame.

For a scenario and a radio range, each node keeps its multi-view frames as the node does (its own sighting and every
radio neighbour's of a capture, in a `LocalFrames` of `--capacity`, fed in time order, giving up the frames it does
not own first) and owns those in which it holds more of the capture's sightings than any observing neighbour (ties:
`factors.tie_rank`): the node's census, with the ownership known at once. The
owned frames of all nodes are then solved jointly by one bundle adjustment (the central solve's engine, camera 0
fixed, from the truth): the best any solver of those factors can do, what the online factor solve is measured
against. The selection of kept frames is random (eviction within the most crowded cell), so the optimum is given
for `--selections` draws; `--ownership partition` instead splits every capture's sightings greedily into disjoint
pieces of ≥ 2 held by one node each, observer or not (a bound that needs two-hop knowledge, not a protocol).
The baseline in the same process is the central solve (`camnet.calib.solve`) on every frame. The errors printed
are in camera 0's frame; `--json` also holds each selection's poses (`T_world_cam`), which `scripts/results.py`
scores in the frame of the reference and over the cameras of the online run it compares with (a weak camera 0 would
otherwise make the yardstick its own uncertainty).

    .venv/bin/python tests/bench/bench_one_hop_optimum.py --scenario cube50 --seed 0 --selections 5
    .venv/bin/python tests/bench/bench_one_hop_optimum.py --scenario cube50 --range-m 40   # every camera a neighbour
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from camnet.calib.bundle import BAState, WandBundleAdjuster
from camnet.calib.score import score
from camnet.calib.solve import solve
from camnet.geometry import se3
from camnet.node.factors import tie_rank
from camnet.node.local_ba import LocalFrames, frame_observations, wand_start
from camnet.world.scenarios import build_scenario


def neighbours(sc, range_m: float) -> dict[int, list[int]]:
    ids = sc.camera_ids
    c = np.stack([sc.T_world_cam[k][:3, 3] for k in ids])
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    return {i: [j for j in range(len(ids)) if j != i and d[i, j] <= range_m] for i in range(len(ids))}


def census_owned(sc, f, nbrs, capacity: int, rng) -> list[dict]:
    ids = sc.camera_ids

    def rank(k, t):  # the census's order: sightings held, then the tie rank
        return (sum(1 for j in [k, *nbrs[k]] if t in f[ids[j]]), tie_rank(t, k))

    def owns(i, t):
        return rank(i, t) > max(rank(k, t) for k in nbrs[i] if t in f[ids[k]])

    frames = []
    for i, c in enumerate(ids):
        lf = LocalFrames(capacity, (sc.intrinsics[c].width, sc.intrinsics[c].height))
        for t in sorted(f[c]):
            views = {j: f[ids[j]][t] for j in nbrs[i] if t in f[ids[j]]}
            if views:
                lf.add(t, f[c][t], views, rng, keep=lambda fr, i=i: [owns(i, t_ms) for t_ms, _ in fr])
        for t, u, views in zip(lf.t_ms, lf.own, lf.nbr, strict=True):
            if owns(i, t):
                frames.append({**views, i: u})
    return frames


def partition_owned(sc, f, nbrs) -> list[dict]:
    ids = sc.camera_ids
    n = len(ids)
    closed = {k: {k, *nbrs[k]} for k in range(n)}
    frames = []
    for t in sorted(set().union(*(f[c].keys() for c in ids))):
        left = {j for j in range(n) if t in f[ids[j]]}
        while True:
            host = max(range(n), key=lambda k: (len(left & closed[k]), -k))
            piece = left & closed[host]
            if len(piece) < 2:
                break
            frames.append({j: f[ids[j]][t] for j in piece})
            left -= piece
    return frames


def optimum(sc, frames) -> tuple[float, float, dict[str, np.ndarray]]:
    """The bundle adjustment of the owned frames (camera 0 held at the truth): its error in camera 0's frame
    (translation m, rotation °) and every camera's T_world_cam, to score in another camera's frame."""
    ids = sc.camera_ids
    truth_cw = np.stack([se3.inverse(sc.T_world_cam[c]) for c in ids])
    cams = [sc.intrinsics[c] for c in ids]
    obs = frame_observations(frames, {i: i for i in range(len(ids))})
    ba = WandBundleAdjuster(cams, obs, len(frames), sc.wand_length_m, {0})
    res = ba.solve(BAState(truth_cw.copy(), *wand_start(obs, cams, truth_cw, len(frames))), max_iterations=30)
    e = [se3.distance(se3.inverse(res.state.T_cam_world[j]), se3.inverse(truth_cw[j])) for j in range(1, len(ids))]
    poses = {c: se3.inverse(res.state.T_cam_world[j]) for j, c in enumerate(ids)}
    return (float(np.sqrt(np.mean([a**2 for a, _ in e]))), float(np.degrees(np.sqrt(np.mean([b**2 for _, b in e])))),
            poses)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--range-m", type=float, default=10.0)
    ap.add_argument("--capacity", type=int, default=1000)
    ap.add_argument("--selections", type=int, default=5)
    ap.add_argument("--ownership", choices=("census", "partition"), default="census")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    sc = build_scenario(args.scenario, args.seed)
    obs = sc.observations()[0]
    f = {c: {} for c in sc.camera_ids}  # a camera that never sees the wand has no frames
    f.update(obs.wand_frames())
    t0 = time.perf_counter()
    central = solve(obs, dict(sc.intrinsics), sc.wand_length_m)
    from camnet.calib.formats import Calibration, CameraPose

    truth = Calibration(sc.camera_ids[0], sc.wand_length_m, {c: CameraPose(T[:3, :3], T[:3, 3])
                                                              for c, T in sc.T_world_cam.items()})
    sc_c = score(truth, central.calibration)
    print(f"{args.scenario} seed {args.seed}: central solve on every frame {sc_c['translation_rmse_m'] * 1e3:.2f} mm "
          f"/ {sc_c['rotation_rmse_deg']:.4f}° ({time.perf_counter() - t0:.0f} s)")
    nbrs = neighbours(sc, args.range_m)
    rows, solutions = [], []
    draws = range(args.selections) if args.ownership == "census" else [0]
    for s in draws:
        frames = (census_owned(sc, f, nbrs, args.capacity, np.random.default_rng(s)) if args.ownership == "census"
                  else partition_owned(sc, f, nbrs))
        t_m, r_deg, poses = optimum(sc, frames)
        rows.append((t_m, r_deg))
        solutions.append({c: T.tolist() for c, T in poses.items()})
        print(f"  {args.ownership} (selection {s}): {len(frames)} frames, {sum(len(x) for x in frames)} sightings: "
              f"optimum {t_m * 1e3:.2f} mm / {r_deg:.4f}° ({t_m / sc_c['translation_rmse_m']:.2f}x, "
              f"{r_deg / sc_c['rotation_rmse_deg']:.2f}x central)", flush=True)
    ts, rs = [r[0] * 1e3 for r in rows], [r[1] for r in rows]
    if len(rows) > 1:
        print(f"  median {statistics.median(ts):.2f} mm / {statistics.median(rs):.4f}° (range {min(ts):.2f}-"
              f"{max(ts):.2f} mm, {min(rs):.4f}-{max(rs):.4f}°) over {len(rows)} selections")
    if args.json:
        args.json.write_text(json.dumps({
            "scenario": args.scenario, "seed": args.seed, "range_m": args.range_m, "ownership": args.ownership,
            "central_mm_deg": [sc_c["translation_rmse_m"] * 1e3, sc_c["rotation_rmse_deg"]],
            "optimum_mm_deg": [[t, r] for t, r in zip(ts, rs, strict=True)],
            "median_mm_deg": [statistics.median(ts), statistics.median(rs)],
            "T_world_cam": solutions}, indent=1))


if __name__ == "__main__":
    main()
