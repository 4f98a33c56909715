"""Run the pure nodes on the simulated radio: a virtual clock, the wand frames in observation-time order,
deliveries in arrival order, ticks, and the metrics of the paper's Figs. 5–9 sampled over time.

The same loop replays a recorded data set (observations, intrinsics, ground truth): the ground truth's camera
centres place the nodes for the radio and score the result. Nodes discover their vision neighbours from
co-visibility (their measurements meet in time), never from the ground truth.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from camnet.brain import Broadcast, Unicast
from camnet.calib.formats import (
    Calibration,
    CameraPose,
    Observations,
    read_calibration,
    read_intrinsics,
    read_observations,
    sorted_ids,
)
from camnet.errors import InputError
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import CalibrationBrain
from camnet.sim.hosts import END, RX, SIGHT, TICK, UP, Build, LocalHosts, ProcessHosts
from camnet.sim.nodes import sim_configs
from camnet.transport.memory import RadioConfig, SimRadio


@dataclass
class Dataset:
    name: str
    obs: Observations
    intrinsics: dict[str, PinholeCamera]
    truth: Calibration  # ground truth poses (scenario world frame)
    wand_length_m: float
    sigma_px: float | None = None
    extra_wands: list[Observations] = field(default_factory=list)  # wands 1, 2, ... (target ids), same world

    @property
    def camera_ids(self) -> list[str]:
        return sorted_ids(self.intrinsics)


def dataset_from_scenario(name: str, seed: int = 0, overrides: dict | None = None) -> Dataset:
    from camnet.world.scenarios import build_scenario, for_wand

    sc = build_scenario(name, seed, overrides)
    obs, _ = sc.observations()
    truth = Calibration(
        sc.camera_ids[0],
        sc.wand_length_m,
        {c: CameraPose(T[:3, :3].copy(), T[:3, 3].copy()) for c, T in sc.T_world_cam.items()},
    )
    extra = [for_wand(sc, w).observations()[0] for w in range(1, sc.config.wand_count)]
    return Dataset(f"{sc.config.name}/seed{seed}", obs, dict(sc.intrinsics), truth, sc.wand_length_m,
                   extra_wands=extra)


def dataset_from_files(
    observations: str | Path, intrinsics: str | Path, ground_truth: str | Path, wand_length_m: float
) -> Dataset:
    if not wand_length_m > 0:
        raise InputError(f"--wand-length must be > 0 m, found {wand_length_m}", where="--wand-length")
    obs = read_observations(observations)
    intr = read_intrinsics(intrinsics)
    truth = read_calibration(ground_truth)
    missing = [c for c in obs.camera_ids if c not in intr]
    if missing:
        raise InputError(
            f"camera(s) {', '.join(missing)} have observations but no intrinsics", where=str(intrinsics)
        )
    no_pos = [c for c in intr if c not in truth.cameras]
    if no_pos:
        raise InputError(
            f"camera(s) {', '.join(no_pos)} have no position in the ground truth (needed to place "
            f"the nodes for the radio)",
            where=str(ground_truth),
        )
    return Dataset(Path(observations).stem, obs, intr, truth, float(wand_length_m))


@dataclass
class RunOptions:
    approach: str = "p2p"
    radio: RadioConfig = field(default_factory=RadioConfig)
    node: dict = field(default_factory=dict)  # node parameter overrides by dotted key (camnet.sim.nodes)
    steps: int | None = None  # wand frames to run (None: all)
    tick_s: float = 0.5
    sample_s: float = 10.0
    settle_s: float = 30.0  # simulated time after the last frame (estimates propagate; offline calibrates)
    seed: int = 0
    sync_tolerance_s: float = 1e-3
    workers: int = 1  # processes the nodes are spread over (1: the simulator's own); results do not depend on it
    keep_nodes: bool = False  # with workers > 1: rebuild the nodes here from their snapshots (RunResult.nodes)


@dataclass
class RunResult:
    approach: str
    calibration: Calibration | None
    score: dict | None
    timeline: list[dict]
    per_node: dict[str, dict]
    summary: dict
    ids: list[str]
    nodes: dict = field(default_factory=dict, repr=False)  # by index; empty from worker processes unless keep_nodes
    radio: object = None


def _frames(obs: Observations, tol_s: float) -> list[tuple[float, list[int]]]:
    order = np.argsort(obs.timestamp, kind="stable")
    out: list[tuple[float, list[int]]] = []
    for r in order:
        t = float(obs.timestamp[r])
        if out and t - out[-1][0] <= tol_s:
            out[-1][1].append(int(r))
        else:
            out.append((t, [int(r)]))
    return out


def estimates_to_calibration(
    ests: dict[int, object], ids: list[str], wand_length_m: float
) -> Calibration | None:
    """Merge node estimates into one calibration in the frame of the lowest reference they agree on."""
    if not ests:
        return None
    ref_idx = min(e.reference for e in ests.values())
    cams = {ids[ref_idx]: CameraPose(np.eye(3), np.zeros(3), np.zeros((6, 6)))}
    unc = {}
    for i, e in ests.items():
        if e.reference != ref_idx:
            unc[ids[i]] = f"in the frame of camera {ids[e.reference]}, not linked to {ids[ref_idx]}"
            continue
        T = e.T_world_cam
        cams[ids[i]] = CameraPose(
            T[:3, :3].copy(), T[:3, 3].copy(), se3.cov_left_to_center_rot(T, e.cov), {"hops": int(e.hops)}
        )
    for j, c in enumerate(ids):
        if c not in cams and c not in unc:
            unc[c] = "no estimate"
            del j
    return Calibration(ids[ref_idx], wand_length_m, cams, unc or None)


class Observer:
    """What a caller of `run_network` may watch without touching the nodes: every output a node sends (with the
    simulated time and its sender) and the nodes at every metrics sample."""

    def sent(self, t_s: float, src: int, output) -> None:
        """A node's output, as it goes on the radio."""

    def sampled(self, t_s: float, nodes: dict[int, CalibrationBrain]) -> None:
        """The nodes at a metrics sample (read them, do not change them)."""


def run_network(
    ds: Dataset, opts: RunOptions, progress: Callable[[float, float, str], None] | None = None,
    observer: Observer | None = None,
) -> RunResult:

    wall0 = time.perf_counter()
    ids = ds.camera_ids
    idx = {c: i for i, c in enumerate(ids)}
    pos = {idx[c]: ds.truth.cameras[c].t_world_camera for c in ids}
    radio = SimRadio(pos, opts.radio, np.random.default_rng([opts.seed, 8]))
    overrides = {"wand_length_m": ds.wand_length_m}
    if ds.sigma_px is not None:
        overrides["sigma_px"] = ds.sigma_px
    overrides.update(opts.node)
    cfg, baseline = sim_configs(opts.approach, overrides)
    extra = {}
    if opts.approach == "centralized":
        extra = {"intrinsics": {idx[c]: ds.intrinsics[c] for c in ids}, "ids": ids}
    if opts.workers > 1 and observer is not None:
        raise InputError("an observer watches the nodes in this process: run it with workers = 1", where="--workers")
    build = Build(opts.approach, cfg.to_dict(), asdict(baseline), opts.seed,
                  {idx[c]: ds.intrinsics[c] for c in ids}, {i: radio.neighbours(i) for i in idx.values()}, extra)
    hosts = LocalHosts(build, sorted(idx.values())) if opts.workers <= 1 else ProcessHosts(
        build, sorted(idx.values()), opts.workers)
    try:
        return _run(ds, opts, progress, observer, ids, radio, cfg, hosts, wall0)
    finally:
        hosts.close()


def _run(ds, opts, progress, observer, ids, radio, cfg, hosts, wall0) -> RunResult:
    from camnet.calib.score import score

    idx = {c: i for i, c in enumerate(ids)}
    probe = hosts.nodes if isinstance(hosts, LocalHosts) else None
    tick_s = min(opts.tick_s, hosts.tick_s())

    frames = _frames(ds.obs, opts.sync_tolerance_s)
    if opts.steps is not None:
        frames = frames[: max(0, opts.steps)]
    wand_obs = [ds.obs, *ds.extra_wands]
    if ds.extra_wands and opts.approach not in ("cluster", "cluster-faithful"):
        raise InputError(f"approach {opts.approach!r} does not tell wands apart; {len(wand_obs)} wands need "
                         "--approach cluster or cluster-faithful", where="--approach")
    # (time, wand, rows) of every wand, in time order; wand w's frames carry target id w
    wand_frames = sorted(((t, 0, rows) for t, rows in frames), key=lambda f: f[0])
    for w, ob in enumerate(ds.extra_wands, start=1):
        fw = _frames(ob, opts.sync_tolerance_s)
        if opts.steps is not None:
            fw = fw[: max(0, opts.steps)]
        wand_frames += [(t, w, rows) for t, rows in fw]
    wand_frames.sort(key=lambda f: (f[0], f[1]))
    if not frames:
        raise InputError("no frames to run (check --steps and the observations)")
    t0 = wand_frames[0][0]
    t_end_data = wand_frames[-1][0]
    t_end_mark = t_end_data + 1e-6  # EndOfData, just after the last frame
    t_stop = t_end_data + opts.settle_s
    all_ids = sorted(idx.values())
    timeline: list[dict] = []
    peak_mem = {i: 0 for i in all_ids}
    n_events = 0

    def sample(t: float) -> None:
        if observer is not None:
            observer.sampled(t, probe)
        ests = {}
        mems = {}
        for i, (e, m) in hosts.sample().items():
            ests.update(e)
            mems[i] = m
            peak_mem[i] = max(peak_mem[i], m)
        cal = estimates_to_calibration(ests, ids, ds.wand_length_m)
        row = {
            "t_s": t - t0,
            "cameras_calibrated": 0,
            "translation_rmse_m": math.nan,
            "rotation_rmse_deg": math.nan,
            "bits_sent": sum(s.bits_sent for s in radio.stats.values()),
            "bits_received": sum(s.bits_received for s in radio.stats.values()),
            "max_memory_bytes": max(mems.values()),
            "peak_memory_bytes": max(peak_mem.values()),
        }
        row.update(_split_bits(radio))
        if opts.approach in ("cluster", "cluster-faithful"):
            row["clusters"], row["protocol_messages"] = hosts.cluster_figures()
        if cal is not None and len(cal.cameras) > 1:
            s = score(ds.truth, cal)
            row.update(
                cameras_calibrated=len(cal.cameras),
                reference=cal.reference_camera,
                translation_rmse_m=s["translation_rmse_m"],
                rotation_rmse_deg=s["rotation_rmse_deg"],
                mean_nees=s.get("mean_nees", math.nan),
            )
        timeline.append(row)

    # Time advances in windows of the radio's latency: what a node sends in a window arrives after it, so the
    # nodes' events in a window are independent and the hosts may handle them in any process. A node's events
    # at one instant go in the order UP, RX, TICK, SIGHT, END (a sighting after what arrived by then).
    lookahead = opts.radio.latency_s
    fi, next_tick, next_sample, ended, first = 0, t0, t0 + opts.sample_s, False, True
    while True:
        cands = [x for x in (wand_frames[fi][0] if fi < len(wand_frames) else None, radio.next_arrival_s(),
                             next_tick, None if ended else t_end_mark) if x is not None]
        t = min(cands)
        if t > t_stop:
            break
        bound, closed = (t + lookahead, False) if lookahead > 0 else (t, True)
        if next_tick < bound and next_tick >= next_sample:
            bound, closed = next_tick, True  # a sample sees the nodes right after its tick
        bound = min(bound, t_stop)
        closed = closed or bound == t_stop

        def inside(x: float, bound=bound, closed=closed) -> bool:
            return x <= bound if closed else x < bound

        batch: dict[int, list] = {}
        if first:
            for i in all_ids:
                batch.setdefault(i, []).append(((t0, UP, 0), (UP, t0)))
            first = False
        for d in radio.due_until(bound, before=not closed):
            e = (RX, d.t_rx_s, d.src, d.payload, d.channel)
            batch.setdefault(d.dst, []).append(((d.t_rx_s, RX, len(batch.get(d.dst, ()))), e, d))
        sampled_tick = None
        if inside(next_tick):
            for i in all_ids:
                batch.setdefault(i, []).append(((next_tick, TICK, 0), (TICK, next_tick)))
            if next_tick >= next_sample:
                sampled_tick = next_tick
            next_tick += tick_s
        while fi < len(wand_frames) and inside(wand_frames[fi][0]):
            tf, w, rows = wand_frames[fi]
            ob = wand_obs[w]
            for r in rows:
                i = idx[str(ob.camera_id[r])]
                uv = np.stack([ob.uv1[r], ob.uv2[r]])
                batch.setdefault(i, []).append(((tf, SIGHT, len(batch.get(i, ()))),
                                                (SIGHT, tf, float(ob.timestamp[r]), uv, w)))
            if progress is not None and fi % 50 == 0:
                progress(tf - t0, t_stop - t0, opts.approach)
            fi += 1
        if not ended and inside(t_end_mark):
            for i in all_ids:
                batch.setdefault(i, []).append(((t_end_mark, END, 0), (END, t_end_mark)))
            ended = True
        for lst in batch.values():
            lst.sort(key=lambda x: x[0])
        results = hosts.run({i: [x[1] for x in lst] for i, lst in batch.items()})
        sends = []
        for i in sorted(batch):
            for j, (x, res) in enumerate(zip(batch[i], results[i], strict=True)):
                if x[1][0] == RX:
                    radio.heard(x[2], res is not None)
                if res is None:
                    continue
                n_events += 1
                for m, o in enumerate(res):
                    sends.append(((x[0][0], i, j, m), o))
        sends.sort(key=lambda s: s[0])
        for (t_send, i, _, _), o in sends:
            if o[0] == "b":
                if observer is not None:
                    observer.sent(t_send, i, Broadcast(o[1], o[2], o[3]))
                radio.broadcast(i, o[1], t_send, o[2], o[3])
            else:
                if observer is not None:
                    observer.sent(t_send, i, Unicast(o[1], o[2], o[3]))
                radio.unicast(i, o[1], o[2], t_send, o[3])
        if sampled_tick is not None:
            sample(sampled_tick)
            next_sample += opts.sample_s
    sample(t_stop)
    if progress is not None:
        progress(t_stop - t0, t_stop - t0, opts.approach)
    outcome = hosts.outcome()
    nodes = hosts.final_nodes() if isinstance(hosts, LocalHosts) or opts.keep_nodes else {}

    ests = {}
    for e, _ in outcome.values():
        ests.update(e)
    cal = estimates_to_calibration(ests, ids, ds.wand_length_m)
    sc = score(ds.truth, cal) if cal is not None and len(cal.cameras) > 1 else None
    wall = time.perf_counter() - wall0
    per_node = {}
    for i, (_, counters) in sorted(outcome.items()):
        st = radio.stats[i].to_dict()
        st.update(
            peak_memory_bytes=peak_mem[i],
            counters=counters,
            radio_neighbours=len(radio.neighbours(i)),
        )
        per_node[ids[i]] = st
    hop_from_ref = radio.hop_counts(0)
    tot_sent = sum(s.bits_sent for s in radio.stats.values())
    tot_recv = sum(s.bits_received for s in radio.stats.values())
    kinds: dict[str, int] = {}
    for s in radio.stats.values():
        for k, v in s.by_kind_bits_sent.items():
            kinds[k] = kinds.get(k, 0) + v
    kinds_rx: dict[str, int] = {}
    for s in radio.stats.values():
        for k, v in s.by_kind_bits_received.items():
            kinds_rx[k] = kinds_rx.get(k, 0) + v
    summary = {
        "dataset": ds.name,
        "approach": opts.approach,
        "node_params": dict(opts.node),  # the node parameter overrides of the run
        "cameras": len(ids),
        "frames": len(frames),
        "wand_frames": len(wand_frames),  # frames of every wand (= frames with one wand)
        "simulated_s": t_stop - t0,
        "wall_s": wall,
        "steps_per_s": len(frames) / wall,
        "events": n_events,
        "radio": {
            "range_m": opts.radio.range_m,
            "loss": opts.radio.loss,
            "latency_s": opts.radio.latency_s,
            "jitter_s": opts.radio.jitter_s,
            "dropped_deliveries": radio.dropped,
            "radio_diameter_hops": max(hop_from_ref.values()),
            "radio_connected": len(hop_from_ref) == len(ids),
            "mean_radio_neighbours": float(np.mean([len(radio.neighbours(i)) for i in outcome])),
        },
        "bits_sent": tot_sent,
        "bits_received": tot_recv,
        "bits_sent_by_kind": kinds,
        "bits_received_by_kind": kinds_rx,
        **_split_bits(radio),
        "bits_unheard_receiver_off": sum(radio.unheard_bits.values()),
        "bits_sent_per_node": tot_sent / len(ids),
        "bits_received_per_node": tot_recv / len(ids),
        "energy_j": sum(s.energy_tx_j + s.energy_rx_j for s in radio.stats.values()),
        "max_peak_memory_bytes": max(peak_mem.values()),
        "cameras_calibrated": 0 if cal is None else len(cal.cameras),
        "node_config": cfg.to_dict(),
    }
    if sc is not None:
        summary.update(
            translation_rmse_m=sc["translation_rmse_m"],
            rotation_rmse_deg=sc["rotation_rmse_deg"],
            fitted_translation_rmse_m=sc["fitted_translation_rmse_m"],
            fitted_rotation_rmse_deg=sc["fitted_rotation_rmse_deg"],
            mean_nees=sc.get("mean_nees"),
            reference_camera=sc["reference_camera"],
        )
    if cal is not None:
        cal.summary = {"approach": opts.approach, "dataset": ds.name}
    return RunResult(opts.approach, cal, sc, timeline, per_node, summary, ids, nodes, radio)


PROTOCOL_KIND_PREFIX = "protocol:"  # radio kinds of cluster-maintenance messages; every other kind is data


def _split_bits(radio: SimRadio) -> dict:
    """Bits received, split into protocol (cluster maintenance) and data (measurements, estimates, ...)."""
    proto = sum(v for s in radio.stats.values() for k, v in s.by_kind_bits_received.items()
                if k.startswith(PROTOCOL_KIND_PREFIX))
    total = sum(s.bits_received for s in radio.stats.values())
    return {"bits_received_protocol": proto, "bits_received_data": total - proto}


def write_run(result: RunResult, out_dir: str | Path) -> dict[str, Path]:
    """calibration.json (the shared calibration format) and metrics.json for one approach."""
    from camnet.calib.formats import atomic_write_json, write_calibration

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    if result.calibration is not None:
        paths["calibration"] = out / "calibration.json"
        write_calibration(paths["calibration"], result.calibration)
    metrics = {
        "format": "camnet.sim_metrics/1",
        "summary": result.summary,
        "timeline": result.timeline,
        "score": None if result.score is None else {k: v for k, v in result.score.items()},
        "per_node": result.per_node,
    }
    paths["metrics"] = out / "metrics.json"
    atomic_write_json(paths["metrics"], _jsonable(metrics))
    return paths


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x
