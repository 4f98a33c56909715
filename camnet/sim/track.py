"""The tracking simulator: PTZ cameras of a room, walking targets, the tracker brains on the simulated radio, and
the choice of every head's next setting (papers/002's loop, Fig. 2: image, estimate, choose, move).

Per image k (period T): every camera detects the targets in its frame at the setting its head *reached*
(pixels with the camera's noise model); the tracker brains run their consensus rounds over the radio; from the
tracks' priors at the next image the cameras take their turns at choosing the settings (camnet/tracking/control.py,
all turns in this process, as the paper's simulation has them, with ``max_turns`` as the optimisation interval
of Fig. 2); each head then moves towards its new setting at its pan, tilt and zoom rates for the rest of the
period.

With ``compute_time`` the nodes' compute takes simulated time, as it does on a network of cameras: a handler's
processor time (the thread's CPU clock: each camera has its own processor, the machine running the simulation may
be shared) advances its node's clock (the clock its brain is given, which ends a turn's search by the deadline),
its messages leave when it ends, and an event that reaches a node still busy waits until it is free. The turns of
an image then run one after another in simulated time, as the token has them, and the run reports when each
image's last turn ended. Without it (the default, deterministic) a handler takes no simulated time.

Controls: ``cooperative`` (the biased ordering of Eqs. 20-24), ``sequential`` (the cameras in turn, no bias),
``best`` (always the camera with the largest β), ``fixed`` (every camera at its wide start setting, no control).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from camnet.brain import HeadCommand, MessageReceived, NeighbourUp, Tick
from camnet.errors import InputError
from camnet.tracking.control import PARAMS, PtzLimits, SearchParams, alignment_weights, biased_order
from camnet.tracking.filters import (
    Gaussian,
    InfoPair,
    consensus_estimate,
    consensus_round,
    consensus_start,
    information_update,
    pixel_information,
)
from camnet.tracking.motion import ConstantVelocity
from camnet.tracking.tracker import TargetDetections, TrackerConfig, TrackerNode, TrackWeights
from camnet.tracking.turns import ControlSetup, TurnConfig
from camnet.tracking.value import ValueParams
from camnet.tracking.views import PtzSetting, TargetCamera
from camnet.transport.base import send
from camnet.transport.memory import MemoryTransport, RadioConfig, SimRadio
from camnet.vision.colours import MARKER_COLOURS
from camnet.world.rooms import PIXEL_PITCH_MM, ROOMS, detect, room_cameras, wandering_walk, waypoint_walk

CONTROLS = ("cooperative", "sequential", "best", "fixed")
ROOM_ZOOM_PX = (5.0 / PIXEL_PITCH_MM, 50.0 / PIXEL_PITCH_MM)  # the simulated rooms' 5-50 mm lens: 104° wide
WALKS = {"waypoints": waypoint_walk, "wandering": wandering_walk}


def sequential_order(model, terms, settings, last, rng) -> int:
    """Baseline: the cameras take turns in id order, without the bias."""
    return 0 if last is None else (last + 1) % len(model.cameras)


def best_camera_order(model, terms, settings, last, rng) -> int:
    """Baseline: always the camera with the largest β (the paper's 'best-camera' approach)."""
    return int(np.argmax(alignment_weights(model, terms, settings, last)))


ORDERS = {"cooperative": biased_order, "sequential": sequential_order, "best": best_camera_order}


@dataclass(frozen=True)
class HeadRates:
    """How fast a head reaches a new setting: pan and tilt in rad/s, zoom in the zoom unit per second."""

    pan_rad_s: float = math.radians(100.0)
    tilt_rad_s: float = math.radians(100.0)
    zoom_per_s: float = 1200.0  # focal pixels per second: 5 → 50 mm in about two seconds

    def move(self, reached: PtzSetting, commanded: PtzSetting, dt_s: float) -> PtzSetting:
        rates = {"pan_rad": self.pan_rad_s, "tilt_rad": self.tilt_rad_s, "zoom": self.zoom_per_s}
        out = {}
        for k in PARAMS:
            a, b = getattr(reached, k), getattr(commanded, k)
            step = rates[k] * dt_s
            out[k] = b if abs(b - a) <= step else a + math.copysign(step, b - a)
        return PtzSetting(**out)


@dataclass(frozen=True)
class TrackOptions:
    control: str = "cooperative"
    targets: int = 5
    weights: tuple[float, ...] = ()  # per target (default 1 each)
    walk: str = "waypoints"
    steps: int = 120
    seed: int = 0
    loss: float = 0.0
    sigma_px: float = 2.0
    size_fraction: float = 0.1
    max_turns: int = 9  # turns per image at most (three per camera)
    plan_s: float = TurnConfig.plan_s  # the turns end this long after the image (Fig. 2's t_ε); the heads then move
    identified: bool = False  # the targets carry markers of distinct colours: each detection shows its target's
    zoom_px: tuple[float, float] = ROOM_ZOOM_PX  # the lens's focal lengths (pixels), widest and longest
    room: str = "ucr3"  # camnet.world.rooms.ROOMS: ucr3 (the paper's three cameras), hall10 (ten)
    compute_time: bool = False  # the nodes' processor time in their handlers advances their simulated clocks
    value: ValueParams = field(default_factory=ValueParams)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    rates: HeadRates = field(default_factory=HeadRates)

    def __post_init__(self) -> None:
        if self.control not in CONTROLS:
            raise InputError(f"control must be one of {', '.join(CONTROLS)}, got {self.control!r}", where="--control")
        if self.room not in ROOMS:
            raise InputError(f"room must be one of {', '.join(ROOMS)}, got {self.room!r}", where="--room")
        if self.walk not in WALKS:
            raise InputError(f"walk must be one of {', '.join(WALKS)}, got {self.walk!r}", where="--walk")
        if self.targets < 1 or self.steps < 2:
            raise InputError("a run needs at least one target and two images", where="--targets/--steps")
        if not 0 < self.zoom_px[0] <= self.zoom_px[1]:
            raise InputError(f"zoom must be two focal lengths, widest first, found {self.zoom_px}", where="--zoom-px")
        if self.weights and len(self.weights) != self.targets:
            raise InputError(f"{len(self.weights)} weights for {self.targets} targets", where="--weights")


def room_limits(n: int, zoom_px: tuple[float, float] = ROOM_ZOOM_PX) -> list[PtzLimits]:
    """Heads that pan ±90° from facing their aim, tilt from level to 80° down, zoom over ``zoom_px`` (focal
    lengths in pixels, widest and longest)."""
    return [PtzLimits((-math.pi / 2, math.pi / 2), (math.radians(-80.0), 0.0), tuple(zoom_px))] * n


def room_wide(n: int, zoom_px: tuple[float, float] = ROOM_ZOOM_PX) -> list[PtzSetting]:
    """The fixed cameras' setting: widest zoom, 35° down, facing their aim."""
    return [PtzSetting(0.0, math.radians(-35.0), zoom_px[0])] * n


@dataclass
class TrackRun:
    rows: list[dict]
    summary: dict
    cameras: list[TargetCamera]  # for the figures (camnet.sim.track_plots)
    floor_m: tuple[tuple[float, float], tuple[float, float]]
    weights: np.ndarray


def run_tracking(opts: TrackOptions) -> TrackRun:
    rng = np.random.default_rng([opts.seed, 1])
    cams: list[TargetCamera] = room_cameras(opts.room, opts.sigma_px, size_fraction=opts.size_fraction)
    limits, wide = room_limits(len(cams), opts.zoom_px), room_wide(len(cams), opts.zoom_px)
    area = ROOMS[opts.room].walk_area_m()
    C, T_s = len(cams), opts.tracker.image_period_s
    weights = np.asarray(opts.weights or (1.0,) * opts.targets, float)
    walk = WALKS[opts.walk]
    truth = np.stack([walk(np.random.default_rng([opts.seed, 2, j]), opts.steps, T_s, floor_m=area)
                      for j in range(opts.targets)], axis=1)  # (steps, targets, 4)
    radio = SimRadio({i: np.asarray(cams[i].model.T_world_base[:3, 3]) for i in range(C)},
                     RadioConfig(range_m=100.0, loss=opts.loss), np.random.default_rng([opts.seed, 3]))
    control = None
    if opts.control != "fixed":
        control = ControlSetup(dict(enumerate(cams)), dict(enumerate(limits)), dict(enumerate(wide)), opts.value,
                               SearchParams(), TurnConfig(plan_s=opts.plan_s, max_turns=opts.max_turns))
    free_s = [0.0] * C  # when each node's last handler ended (compute_time)
    started = [(0.0, 0.0)] * C  # each node's running handler: its simulated start and the thread's CPU clock then

    def clock_of(i: int):
        def now_s() -> float:
            t0, w0 = started[i]
            return t0 + (time.thread_time() - w0)
        return now_s

    nodes = [TrackerNode(i, cams[i], C, opts.tracker, control, ORDERS.get(opts.control),
                         clock_of(i) if opts.compute_time else None) for i in range(C)]
    transports = [MemoryTransport(i, radio.neighbours(i)) for i in range(C)]
    for i, n in enumerate(nodes):
        transports[i].set_interest(n.wants)
        for up, k in transports[i].presence_changes():
            if up:
                n.handle(NeighbourUp(0.0, k))
    reached, commanded = list(wide), list(wide)
    rows, compute_s, turns_end_s = [], [], []
    busy = [0.0] * C  # each node's processor time in its handlers this image
    last_turn_s = [0.0]  # this image's last turn's end, after the capture (compute_time)

    def drive(i: int, ev) -> None:
        if opts.compute_time and free_s[i] > ev.t_s:
            ev = replace(ev, t_s=free_s[i])  # the node is busy until then
        w0 = time.thread_time()
        started[i] = (ev.t_s, w0)
        turns_before = nodes[i].counters.get("turns", 0)
        out = nodes[i].handle(ev)
        dt = time.thread_time() - w0
        busy[i] += dt
        t_end = ev.t_s + dt if opts.compute_time else ev.t_s
        free_s[i] = t_end
        transports[i].set_time(t_end)
        send(transports[i], out)
        if nodes[i].counters.get("turns", 0) > turns_before:
            last_turn_s[0] = max(last_turn_s[0], t_end - t)
        for o in out:
            if isinstance(o, HeadCommand):
                commanded[i] = limits[i].clip(PtzSetting(o.pan_rad, o.tilt_rad, o.zoom))
        for t_sent, msg in transports[i].take_outbox():
            radio.broadcast(i, msg.payload, t_sent, msg.kind, msg.channel)

    tick_s = min(n.tick_s for n in nodes)
    for k in range(opts.steps):
        t = k * T_s
        x_true = truth[k]
        busy[:] = [0.0] * C
        last_turn_s[0] = 0.0
        for i, cam in enumerate(cams):
            drive(i, TrackWeights(t, _weights_of_tracks(nodes[i], x_true, weights)))
            uv, seen = detect(cam, reached[i], x_true, rng)
            labels = np.flatnonzero(seen) % len(MARKER_COLOURS) if opts.identified else None
            drive(i, TargetDetections(t, t, reached[i], uv, labels))
        t_now, t_tick = t, t + tick_s
        while t_now < t + T_s - 1e-9:  # the period: the rounds, the turns until the deadline, the heads' commands
            nxt = radio.next_arrival_s()
            if nxt is not None and nxt <= t_tick:
                for d in radio.due_until(nxt):
                    ok = transports[d.dst].deliver(d.src, d.payload, d.t_rx_s, d.channel)
                    radio.heard(d, ok)
                    for r in transports[d.dst].receive():
                        drive(d.dst, MessageReceived(r.t_rx_s, r.src, r.payload))
                t_now = nxt
            else:
                t_now, t_tick = t_tick, t_tick + tick_s
                for i in range(C):
                    drive(i, Tick(t_now))
        compute_s.append(max(busy))
        turns_end_s.append(last_turn_s[0])
        rows.append(_score(k, t, x_true, weights, nodes, cams, reached, opts))
        # the heads move from the deadline to the next image
        reached = [opts.rates.move(reached[i], commanded[i], T_s - opts.plan_s) for i in range(C)]
    return TrackRun(rows, _summary(rows, opts, radio, compute_s, nodes, turns_end_s), cams, ROOMS[opts.room].floor_m,
                    weights)


def _weights_of_tracks(node: TrackerNode, x_true: np.ndarray, weights: np.ndarray) -> dict[int, float]:
    """Each track's imaging weight: the weight of the target it follows (the nearest; an operator's weights
    belong to targets, not to track ids)."""
    return {tid: float(weights[int(np.argmin(np.linalg.norm(x_true[:, :2] - tr.est.x[:2], axis=1)))])
            for tid, tr in node.tracks.items()}


def _score(k, t, x_true, weights, nodes, cams, reached, opts) -> dict:
    """Per image: each target's error to its track (node 0's, matched by least total distance), its σ, whether it
    is tracked to the specification, and its height in pixels in the camera that sees it largest."""
    P_bar = opts.value.P_bar_m
    tracks = list(nodes[0].tracks.values())
    n_t = len(x_true)
    err, sd = np.full(n_t, np.inf), np.full(n_t, np.inf)
    track_m, cov_m2 = [None] * n_t, [None] * n_t
    if tracks:
        D = np.linalg.norm(x_true[:, None, :2] - np.array([tr.est.x[:2] for tr in tracks])[None], axis=2)
        r, c = linear_sum_assignment(D)
        err[r], sd[r] = D[r, c], [tracks[j].sd_m() for j in c]
        for j, ti in zip(r, c, strict=True):
            est = tracks[ti].est
            track_m[j] = est.x[:2].tolist()
            cov_m2[j] = [float(est.P[0, 0]), float(est.P[0, 1]), float(est.P[1, 1])]
    pixels = np.zeros(n_t)
    for i, cam in enumerate(cams):
        proj = cam.project(reached[i], x_true)
        seen = proj.in_front & proj.camera.in_image(proj.uv_px)
        pixels = np.maximum(pixels, np.where(seen, cam.size_px(proj), 0.0))
    p = opts.value
    quality = np.exp(-(((pixels - p.r_bar_px) / p.sigma_r_px) ** 2)) * (pixels > 0)
    def listed(a):  # JSON: a target without a track has no error
        return [float(v) if np.isfinite(v) else None for v in a]

    return {"k": k, "t_s": t, "truth_m": x_true[:, :2].tolist(), "track_m": track_m, "cov_m2": cov_m2,
            "error_m": listed(err), "sd_m": listed(sd),
            "tracked": ((sd <= P_bar) & (err <= P_bar)).tolist(), "pixels": pixels.tolist(),
            "imaging": float(np.sum(weights * quality)), "tracks": len(tracks),
            "settings": [[s.pan_rad, s.tilt_rad, s.zoom] for s in reached]}


def _summary(rows, opts, radio, compute_s, nodes, turns_end_s) -> dict:
    burn = min(10, len(rows) // 4)  # the start: tracks are born
    rs = rows[burn:]
    err = np.array([[np.inf if v is None else v for v in r["error_m"]] for r in rs])
    tracked = np.array([r["tracked"] for r in rs])
    finite = np.isfinite(err)
    w = np.asarray(opts.weights or (1.0,) * opts.targets, float)
    high = w >= w.max() if w.max() > w.min() else np.ones_like(w, bool)
    return {
        "control": opts.control, "targets": opts.targets, "images": len(rows), "seed": opts.seed,
        "loss": opts.loss, "walk": opts.walk,
        "rmse_m": float(np.sqrt(np.mean(err[finite] ** 2))) if finite.any() else None,
        "all_tracked_fraction": float(np.mean(tracked.all(axis=1))),
        "target_tracked_fraction": float(np.mean(tracked)),
        "worst_target_tracked_fraction": float(tracked.mean(axis=0).min()),
        "worst_target_rmse_m": _worst_rmse(err),
        "imaging_utility_mean": float(np.mean([r["imaging"] for r in rs])),
        "pixels_on_high_weight_median": float(np.median(np.array([r["pixels"] for r in rs])[:, high])),
        "bits_sent_per_node_per_image": float(np.mean([s.bits_sent for s in radio.stats.values()]) / len(rows)),
        "bits_per_target_per_image": float(np.mean([s.by_kind_bits_sent.get("track_share", 0)
                                                    for s in radio.stats.values()]) / len(rows) / opts.targets),
        "turn_bits_per_node_per_image": float(np.mean([s.by_kind_bits_sent.get("turn", 0)
                                                       for s in radio.stats.values()]) / len(rows)),
        "turns_per_image": float(sum(n.counters.get("turns", 0) for n in nodes) / len(rows)),
        "compute_s_median": float(np.median(compute_s)),
        "compute_s_max": float(np.max(compute_s)),
        # with compute_time: when each image's last turn ended, after its capture (against plan_s)
        "turns_end_s_median": float(np.median(turns_end_s)) if opts.compute_time else None,
        "turns_end_s_max": float(np.max(turns_end_s)) if opts.compute_time else None,
        "counters": {k: int(np.sum([n.counters.get(k, 0) for n in nodes]))
                     for k in sorted({k for n in nodes for k in n.counters})},
    }


def _worst_rmse(err: np.ndarray) -> float | None:
    """The largest of the targets' RMSEs (images × targets errors; images a target has no track in left out)."""
    per = [float(np.sqrt(np.mean(e[np.isfinite(e)] ** 2))) for e in err.T if np.isfinite(e).any()]
    return max(per) if per else None


def consensus_against_central(cams: list[TargetCamera], setting: PtzSetting, neighbours: dict[int, list[int]],
                              truth: np.ndarray, x0: np.ndarray, P0: np.ndarray, motion: ConstantVelocity,
                              rng: np.random.Generator, rounds: int = 10, epsilon: float = 0.3, loss: float = 0.0,
                              dt_s: float = 1.0, burn: int = 20) -> tuple[float, float, float]:
    """One target walking `truth` (steps, 4) past fixed cameras: the nodes' consensus filter (each share of a round
    lost with probability `loss`) and the centralised filter on the same detections. The position RMSE of the
    nodes and of the centralised filter after `burn` images, and the fraction of (image, camera) that saw it."""
    n = len(cams)
    nodes = [Gaussian(x0.copy(), P0) for _ in range(n)]
    central = Gaussian(x0.copy(), P0)
    sq_nodes, sq_central, seen = [], [], 0
    for k, x in enumerate(truth):
        own, all_info = [], InfoPair.zero()
        for i, cam in enumerate(cams):
            uv, in_view = detect(cam, setting, x[None], rng)
            if in_view[0]:
                own.append(pixel_information(cam, setting, uv[0], nodes[i].x))
                all_info = all_info + pixel_information(cam, setting, uv[0], central.x)
                seen += 1
            else:
                own.append(InfoPair.zero())
        shares = [consensus_start(nodes[i], own[i], n) for i in range(n)]
        for _ in range(rounds):
            heard = [[shares[j] for j in neighbours[i] if rng.random() >= loss] for i in range(n)]
            shares = [consensus_round(shares[i], heard[i], epsilon) for i in range(n)]
        post = [consensus_estimate(s, n) for s in shares]
        central = information_update(central, all_info)
        if k >= burn:  # past the start-up transient
            sq_nodes += [float(np.sum((p.x[:2] - x[:2]) ** 2)) for p in post]
            sq_central.append(float(np.sum((central.x[:2] - x[:2]) ** 2)))
        nodes = [p.predict(motion, dt_s) for p in post]
        central = central.predict(motion, dt_s)
    return float(np.sqrt(np.mean(sq_nodes))), float(np.sqrt(np.mean(sq_central))), seen / (len(truth) * n)
